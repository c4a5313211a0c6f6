//! The render options' public vocabulary: every option parses from and prints to the strings
//! the scene JSON, the CLI and Python use, and [`Overrides`] is the one routine that lays a
//! front end's options over a base and validates the result once.

use std::fmt;
use std::str::FromStr;

use crate::error::{invalid, Error, Result};
use crate::{Emission, Method, Precision, Quadrature, RenderOptions, Shading};

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl Precision {
    /// The public name (`f32`, `f64`).
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::F64 => "f64",
        }
    }
}

impl fmt::Display for Precision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl Emission {
    /// The public name (`by_parts`, `direct`).
    pub fn name(self) -> &'static str {
        match self {
            Emission::ByParts => "by_parts",
            Emission::Direct => "direct",
        }
    }
}

impl fmt::Display for Emission {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Emission {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "by_parts" => Ok(Emission::ByParts),
            "direct" => Ok(Emission::Direct),
            other => Err(invalid("emission", format!("{other:?}: expected by_parts or direct"))),
        }
    }
}

impl Quadrature {
    /// The public name (`adaptive`, `simpson`); the Simpson sample count is `samples`.
    pub fn name(self) -> &'static str {
        match self {
            Quadrature::Adaptive => "adaptive",
            Quadrature::Simpson(_) => "simpson",
        }
    }

    /// The quadrature a name and a sample count give: `simpson` with `samples` (default 10),
    /// `adaptive`; `samples` alone implies `simpson`; neither: `None` (keep what was set).
    pub fn from_parts(name: Option<&str>, samples: Option<usize>) -> Result<Option<Self>> {
        match (name, samples) {
            (None, None) => Ok(None),
            (None, Some(n)) | (Some("simpson"), Some(n)) => Ok(Some(Quadrature::Simpson(n))),
            (Some("simpson"), None) => Ok(Some(Quadrature::Simpson(10))),
            (Some("adaptive"), _) => Ok(Some(Quadrature::Adaptive)),
            (Some(other), _) => Err(invalid("quadrature", format!("{other:?}: expected adaptive or simpson"))),
        }
    }
}

impl fmt::Display for Quadrature {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Quadrature::Adaptive => f.write_str("adaptive"),
            Quadrature::Simpson(n) => write!(f, "simpson({n})"),
        }
    }
}

/// Where a render runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// The CPU renderer (every method, f32 and f64).
    #[default]
    Cpu,
    /// The GPU backend (split and stepping in f32).
    Gpu,
}

impl Backend {
    /// The public name (`cpu`, `gpu`).
    pub fn name(self) -> &'static str {
        match self {
            Backend::Cpu => "cpu",
            Backend::Gpu => "gpu",
        }
    }
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Backend {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "cpu" => Ok(Backend::Cpu),
            "gpu" => Ok(Backend::Gpu),
            other => Err(invalid("backend", format!("{other:?}: expected cpu or gpu"))),
        }
    }
}

/// Render options as a front end states them, by their public names; unset ones keep the
/// base's. A scene's `render`, the CLI's flags and Python's keywords all become this, and
/// [`Overrides::apply`] is where they are parsed and validated.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    /// `split`, `stepping`, `reference`, `preintegrated`, `scale_invariant`, `isosurfaces`.
    pub method: Option<String>,
    /// ε per premultiplied channel.
    pub tolerance: Option<f64>,
    /// Step in voxels.
    pub step: Option<f64>,
    /// `adaptive` or `simpson`.
    pub quadrature: Option<String>,
    /// Simpson sub-intervals (alone it implies `simpson`).
    pub samples: Option<usize>,
    /// `by_parts` or `direct`.
    pub emission: Option<String>,
    /// `f32` or `f64`.
    pub precision: Option<String>,
    /// Worker threads.
    pub threads: Option<usize>,
    /// Pre-integration table side.
    pub table_size: Option<usize>,
    /// Isovalues (`isosurfaces`); their colours default to translucent white.
    pub isovalues: Option<Vec<f64>>,
    /// RGBA per isovalue.
    pub iso_colors: Option<Vec<[f64; 4]>>,
    /// Phong shading with these coefficients.
    pub shading: Option<Shading>,
    /// `scale_invariant` by stepping.
    pub si_stepping: Option<bool>,
    /// Skip empty macro-cells (exact either way).
    pub skip_empty: Option<bool>,
    /// The vector front end where the processor has AVX-512 or AVX2 (exact either way).
    pub simd: Option<bool>,
}

impl Overrides {
    /// `base` with these options laid over it, validated; errors name the option.
    pub fn apply(&self, base: RenderOptions) -> Result<RenderOptions> {
        let mut o = base;
        if let Some(m) = &self.method {
            o.method = m.parse()?;
        }
        if let Some(t) = self.tolerance {
            o.tolerance = t;
        }
        if let Some(s) = self.step {
            o.step = s;
        }
        if let Some(q) = Quadrature::from_parts(self.quadrature.as_deref(), self.samples)? {
            o.quadrature = q;
        }
        if let Some(e) = &self.emission {
            o.emission = e.parse()?;
        }
        if let Some(p) = &self.precision {
            o.precision = p.parse()?;
        }
        if self.threads.is_some() {
            o.threads = self.threads;
        }
        if let Some(n) = self.table_size {
            o.table_size = n;
        }
        if let Some(v) = &self.isovalues {
            o.isovalues.clone_from(v);
        }
        if let Some(c) = &self.iso_colors {
            o.iso_colors.clone_from(c);
        } else if !o.isovalues.is_empty() && o.iso_colors.is_empty() {
            o.iso_colors = vec![[1.0, 1.0, 1.0, 0.5]];
        }
        if let Some(s) = self.shading {
            o.shading = Some(s);
        }
        if let Some(b) = self.si_stepping {
            o.si_stepping = b;
        }
        if let Some(b) = self.skip_empty {
            o.skip_empty = b;
        }
        if let Some(b) = self.simd {
            o.simd = b;
        }
        o.validate()?;
        Ok(o)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for m in [
            Method::Split,
            Method::Stepping,
            Method::Reference,
            Method::Preintegrated,
            Method::ScaleInvariant,
            Method::Isosurfaces,
        ] {
            assert_eq!(m.to_string().parse::<Method>().ok(), Some(m));
        }
        for p in [Precision::F32, Precision::F64] {
            assert_eq!(p.to_string().parse::<Precision>().ok(), Some(p));
        }
        for e in [Emission::ByParts, Emission::Direct] {
            assert_eq!(e.to_string().parse::<Emission>().ok(), Some(e));
        }
        for b in [Backend::Cpu, Backend::Gpu] {
            assert_eq!(b.to_string().parse::<Backend>().ok(), Some(b));
        }
        for q in [Quadrature::Adaptive, Quadrature::Simpson(6)] {
            let n = match q {
                Quadrature::Simpson(n) => Some(n),
                Quadrature::Adaptive => None,
            };
            assert_eq!(Quadrature::from_parts(Some(q.name()), n).ok(), Some(Some(q)));
        }
    }

    #[test]
    fn overrides_keep_the_base_and_name_bad_fields() {
        let base = RenderOptions { tolerance: 1e-4, ..RenderOptions::default() };
        assert_eq!(Overrides::default().apply(base.clone()).ok(), Some(base.clone()));
        let o = Overrides { samples: Some(6), ..Overrides::default() }.apply(base.clone()).ok();
        assert_eq!(o.map(|o| o.quadrature), Some(Quadrature::Simpson(6)));
        let iso = Overrides { isovalues: Some(vec![0.5]), ..Overrides::default() }.apply(base.clone()).ok();
        assert_eq!(iso.map(|o| o.iso_colors), Some(vec![[1.0, 1.0, 1.0, 0.5]]));
        for (bad, field) in [
            (Overrides { method: Some("raymarch".into()), ..Overrides::default() }, "method"),
            (Overrides { quadrature: Some("gauss".into()), ..Overrides::default() }, "quadrature"),
            (Overrides { emission: Some("parts".into()), ..Overrides::default() }, "emission"),
            (Overrides { precision: Some("f16".into()), ..Overrides::default() }, "precision"),
            (Overrides { tolerance: Some(f64::NAN), ..Overrides::default() }, "tolerance"),
        ] {
            match bad.apply(base.clone()) {
                Err(Error::InvalidArgument { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
    }
}
