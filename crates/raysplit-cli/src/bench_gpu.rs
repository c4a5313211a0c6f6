//! `raysplit bench --gpu`: the GPU backend beside the CPU on the two scenes —
//! Marschner–Lobb 128³ → 512² (peaks 0.05 and 0.002) and the CT head → 1920×1080 (the paper's
//! Table 1 setting) — with every error against the CPU f64 `reference`. GPU frames are timed
//! with the volume resident (what a viewer pays per frame): one warm-up, then the median of up
//! to five. Timings are reported, never asserted.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use raysplit::{Camera, Image, Method, Quadrature, RenderControl, RenderOptions, TransferFunction, Volume};
use raysplit_gpu::Gpu;

use crate::bench::errors;

/// The skin + bone TF of bench/scenes/ct_head.json (HU; σ per mm), from that file (embedded: the
/// bench runs where the checkout is not).
fn ct_tf() -> Result<TransferFunction> {
    let p = Path::new("bench/scenes/ct_head.json");
    Ok(raysplit_io::Scene::parse(include_str!("../../../bench/scenes/ct_head.json"), p, Path::new("."))?
        .transfer_function()?)
}

#[derive(serde::Serialize)]
struct Row {
    scene: String,
    backend: &'static str,
    method: String,
    ms: f64,
    frames: usize,
    max_error: Option<f64>,
    mse: Option<f64>,
}

/// Median frame time (ms) of `f` after one warm-up (which may include the driver compiling the
/// pipeline); fewer repetitions for slow frames.
fn frames(mut f: impl FnMut() -> Result<Image>) -> Result<(Image, f64, usize)> {
    let t = Instant::now();
    let img = f()?;
    let first = t.elapsed().as_secs_f64();
    let reps = if first > 2.0 {
        1
    } else if first > 0.5 {
        2
    } else {
        5
    };
    let mut times = Vec::new();
    for _ in 0..reps {
        let t = Instant::now();
        f()?;
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    Ok((img, times[times.len() / 2] * 1e3, times.len()))
}

struct Scene<'a> {
    name: String,
    vol: &'a Volume,
    tf: &'a TransferFunction,
    cam: &'a Camera,
}

fn split(q: Quadrature) -> RenderOptions {
    RenderOptions { method: Method::Split, quadrature: q, tolerance: 1e-3, ..RenderOptions::default() }
}

fn scene_rows(g: &Gpu, s: &Scene<'_>, gpu_methods: &[(String, RenderOptions)], rows: &mut Vec<Row>) -> Result<()> {
    let ctrl = RenderControl::default();
    let t = Instant::now();
    let reference = raysplit::render(
        s.vol,
        s.tf,
        s.cam,
        &RenderOptions { method: Method::Reference, ..Default::default() },
        &ctrl,
    )?;
    let row = |backend, method: &str, img: Option<&Image>, ms, frames| {
        let e = img.map(|i| errors(i, &reference));
        Row {
            scene: s.name.clone(),
            backend,
            method: method.into(),
            ms,
            frames,
            max_error: e.map(|e| e.0),
            mse: e.map(|e| e.2),
        }
    };
    rows.push(row("cpu", "reference (f64)", None, t.elapsed().as_secs_f64() * 1e3, 1));
    for (name, o) in
        [("split adaptive 1e-3", split(Quadrature::Adaptive)), ("split simpson-10", split(Quadrature::Simpson(10)))]
    {
        let t = Instant::now();
        let img = raysplit::render(s.vol, s.tf, s.cam, &o, &ctrl)?;
        rows.push(row("cpu", name, Some(&img), t.elapsed().as_secs_f64() * 1e3, 1));
        eprintln!("  {}: cpu {name}: {:.1} ms", s.name, rows.last().map_or(0.0, |r| r.ms));
    }
    let t = Instant::now();
    let gv = g.upload(s.vol)?;
    rows.push(row("gpu", "upload volume", None, t.elapsed().as_secs_f64() * 1e3, 1));
    for (name, o) in gpu_methods {
        let (img, ms, n) = frames(|| Ok(g.render_uploaded(&gv, s.vol, s.tf, s.cam, o, &ctrl)?))?;
        rows.push(row("gpu", name, Some(&img), ms, n));
        eprintln!("  {}: gpu {name}: {ms:.2} ms", s.name);
    }
    Ok(())
}

/// Halves the GPU stepping size from 1 voxel until no pixel changes by more than 1/256
/// (the paper's "converged stepping"); returns the step and whether it converged before
/// `min_step`.
fn converged_step(g: &Gpu, s: &Scene<'_>, min_step: f64) -> Result<(f64, bool)> {
    let ctrl = RenderControl::default();
    let gv = g.upload(s.vol)?;
    let mut step = 1.0;
    let mut prev: Option<Image> = None;
    loop {
        let o = RenderOptions { method: Method::Stepping, step, ..RenderOptions::default() };
        let img = g.render_uploaded(&gv, s.vol, s.tf, s.cam, &o, &ctrl)?;
        if let Some(p) = &prev {
            if errors(&img, p).0 <= 1.0 / 256.0 {
                return Ok((step, true));
            }
        }
        if step / 2.0 < min_step {
            return Ok((step, false));
        }
        prev = Some(img);
        step /= 2.0;
    }
}

pub fn run(quick: bool, ct: Option<&Path>, out: Option<&PathBuf>) -> Result<()> {
    let g = Gpu::shared()?;
    eprintln!("GPU: {}", g.adapter_name());
    let mut rows = Vec::new();
    let (n, size) = if quick { (64, 128) } else { (128, 512) };
    let vol = raysplit::marschner_lobb(n, 6.0, 0.25)?;
    let cam = Camera::orbit(vol.bounds(), 30.0, 25.0, None, 45.0, size, size)?;
    for width in [0.05, 0.002] {
        let tf = crate::bench::bench_tf(width)?;
        let scene = Scene { name: format!("ML {n}³ → {size}², width {width}"), vol: &vol, tf: &tf, cam: &cam };
        let mut methods = vec![
            ("split simpson-10".to_string(), split(Quadrature::Simpson(10))),
            ("split adaptive 1e-3".to_string(), split(Quadrature::Adaptive)),
        ];
        for step in if quick { vec![0.1] } else { vec![0.1, 0.01] } {
            methods.push((
                format!("stepping {step} voxel"),
                RenderOptions { method: Method::Stepping, step, ..RenderOptions::default() },
            ));
        }
        scene_rows(&g, &scene, &methods, &mut rows)?;
    }
    match ct {
        Some(path) => {
            let vol =
                raysplit_io::load_volume(path, None, None).with_context(|| format!("loading {}", path.display()))?;
            let (w, h) = if quick { (480, 270) } else { (1920, 1080) };
            let cam = Camera::orbit(vol.bounds(), 120.0, 20.0, None, 35.0, w, h)?;
            let tf = ct_tf()?;
            let scene = Scene { name: format!("CT head → {w}×{h}"), vol: &vol, tf: &tf, cam: &cam };
            let (step, converged) = converged_step(&g, &scene, 1.0 / 64.0)?;
            let label = if converged { "converged" } else { "finest tried, not converged" };
            let methods = vec![
                ("split simpson-10".to_string(), split(Quadrature::Simpson(10))),
                ("split adaptive 1e-3".to_string(), split(Quadrature::Adaptive)),
                (
                    format!("stepping {step} voxel ({label})"),
                    RenderOptions { method: Method::Stepping, step, ..RenderOptions::default() },
                ),
            ];
            scene_rows(&g, &scene, &methods, &mut rows)?;
        }
        None => eprintln!("no --ct given: CT head rows skipped"),
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut md = format!(
        "GPU: {} · CPU: {cores} threads · errors against the CPU f64 reference\n\n\
         | scene | backend | method | ms/frame | frames | max error | MSE |\n|---|---|---|---:|---:|---:|---:|\n",
        g.adapter_name()
    );
    for r in &rows {
        let f = |x: Option<f64>| x.map_or("".to_string(), |x| format!("{x:.2e}"));
        md += &format!(
            "| {} | {} | {} | {:.2} | {} | {} | {} |\n",
            r.scene,
            r.backend,
            r.method,
            r.ms,
            r.frames,
            f(r.max_error),
            f(r.mse)
        );
    }
    crate::print_out(&format!("{md}\n"))?;
    if let Some(dir) = out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let json = serde_json::json!({ "adapter": g.adapter_name(), "cpu_threads": cores, "rows": rows });
        std::fs::write(dir.join("gpu-bench.json"), serde_json::to_string_pretty(&json)?)?;
        std::fs::write(dir.join("gpu-bench.md"), &md)?;
        eprintln!("wrote {}", dir.join("gpu-bench.{json,md}").display());
    }
    Ok(())
}
