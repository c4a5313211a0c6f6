//! The WGSL source validated by naga (no device needed), and the host's `#[repr(C)]` twins
//! checked member by member against naga's layout of the shader's structs.

use naga::valid::{Capabilities, ValidationFlags, Validator};
use raysplit_gpu::{GpuInterval, Params, RayState, SHADER};

fn module() -> naga::Module {
    naga::front::wgsl::parse_str(SHADER).unwrap_or_else(|e| panic!("{}", e.emit_to_string(SHADER)))
}

#[test]
fn shader_parses_and_validates() {
    let m = module();
    Validator::new(ValidationFlags::all(), Capabilities::empty())
        .validate(&m)
        .unwrap_or_else(|e| panic!("{}", e.emit_to_string(SHADER)));
    let entries: Vec<&str> = m.entry_points.iter().map(|e| e.name.as_str()).collect();
    assert_eq!(entries, ["split_main", "stepping_main"]);
    for e in &m.entry_points {
        assert_eq!(e.workgroup_size, [raysplit_gpu::WORKGROUP, 1, 1], "{}", e.name);
    }
}

/// (name, offset) of each member and the span of WGSL struct `name`.
fn wgsl_layout(m: &naga::Module, name: &str) -> (Vec<(String, u32)>, u32) {
    for (_, ty) in m.types.iter() {
        if ty.name.as_deref() == Some(name) {
            if let naga::TypeInner::Struct { members, span } = &ty.inner {
                return (members.iter().map(|x| (x.name.clone().unwrap_or_default(), x.offset)).collect(), *span);
            }
        }
    }
    panic!("struct {name} not in the shader");
}

/// (name, offset) of the listed members of host struct `$t`.
macro_rules! host_layout {
    ($t:ty; $($f:ident),*) => {
        vec![$((stringify!($f).to_string(), std::mem::offset_of!($t, $f) as u32)),*]
    };
}

/// The WGSL struct `name` has the host struct's size and exactly these members at these offsets.
fn assert_layout(m: &naga::Module, name: &str, size: usize, host: Vec<(String, u32)>) {
    let (members, span) = wgsl_layout(m, name);
    assert_eq!(span as usize, size, "{name}: size");
    assert_eq!(members, host, "{name}: members");
}

#[test]
fn host_structs_match_the_shader_layout() {
    let m = module();
    let mut params = host_layout!(Params; dims, bdims, n_rays, ray_offset, quadrature, simpson_n, max_depth,
        skip_empty, debug_ray, max_records, quad_tol, ert, step, pass_budget, first_pass);
    // The host's `_pad: [u32; 3]` is the shader's three scalar pads.
    let pad = std::mem::offset_of!(Params, _pad) as u32;
    params.extend((0..3).map(|i| (format!("_pad{i}"), pad + 4 * i)));
    assert_layout(&m, "Params", std::mem::size_of::<Params>(), params);
    assert_layout(&m, "RayState", std::mem::size_of::<RayState>(), host_layout!(RayState; s0, s1, cell));
    assert_layout(&m, "Interval", std::mem::size_of::<GpuInterval>(), host_layout!(GpuInterval; a, c0, cs));
}
