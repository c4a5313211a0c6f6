//! `raysplit bench`: the paper's Marschner–Lobb comparison (DESIGN §9) as a harness. Every
//! method renders the same scene in one run; errors are measured against `reference`.
//! Timings are reported, never asserted.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};

use raysplit::{Camera, Method, Quadrature, RenderControl, RenderOptions, TransferFunction};

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Smaller scene (64³ → 128²): seconds instead of a minute.
    #[arg(long)]
    pub(crate) quick: bool,
    /// Run the evaluation harness (`python bench/harness.py` of the checkout), which writes
    /// report.json, report.md and PNG plots into --out: Marschner–Lobb with REC curves, the CT
    /// head Table 1 with converged stepping, VTK peers. Needs the Python package installed.
    #[arg(long)]
    pub(crate) report: bool,
    /// Harness size with --report: tiny | quick | standard | full.
    #[arg(long, default_value = "quick")]
    level: String,
    /// Marschner–Lobb vertices per axis (default 128; 64 with --quick).
    #[arg(long)]
    n: Option<usize>,
    /// Image side in pixels (default 512; 128 with --quick).
    #[arg(long)]
    size: Option<usize>,
    /// Peak widths to run, comma separated.
    #[arg(long, default_value = "0.05,0.002", value_delimiter = ',')]
    widths: Vec<f64>,
    /// Stepping sizes in voxels, comma separated.
    #[arg(long, default_value = "0.1,0.01", value_delimiter = ',')]
    steps: Vec<f64>,
    /// Pre-integration step sizes in voxels, comma separated (empty: none).
    #[arg(long, default_value = "0.1,0.01", value_delimiter = ',')]
    preint_steps: Vec<f64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Working precision of the methods under test (f32 | f64); the reference is always f64.
    #[arg(long, default_value = "f64")]
    precision: String,
    /// Write report.json and report.md (gpu-bench.json/.md with --gpu) into this directory.
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
    /// The GPU backend beside the CPU: Marschner–Lobb 128³ → 512² and, with --ct, the CT head
    /// → 1920×1080; errors against the CPU reference (smaller scenes with --quick).
    #[arg(long)]
    pub(crate) gpu: bool,
    /// CT head volume for --gpu (e.g. ../shared/data/ct-head.nrrd).
    #[arg(long)]
    pub(crate) ct: Option<PathBuf>,
}

/// Peak TF of the benchmark: three peaks at 0.25, 0.5, 0.75. Height 2/width keeps each
/// surface's optical depth about the same as the peaks narrow.
pub fn bench_tf(width: f64) -> raysplit::Result<TransferFunction> {
    TransferFunction::peaks(
        &[0.25, 0.5, 0.75],
        width,
        &[2.0 / width],
        &[[0.9, 0.25, 0.1], [0.2, 0.8, 0.3], [0.15, 0.35, 0.95]],
    )
}

struct Row {
    width: f64,
    step: Option<f64>,
    method: String,
    seconds: f64,
    max_err: f64,
    mean_err: f64,
}

/// Per-channel differences from `reference`: (max, mean absolute, mean square).
pub fn errors(a: &raysplit::Image, reference: &raysplit::Image) -> (f64, f64, f64) {
    let (mut max, mut sum, mut sq) = (0f64, 0f64, 0f64);
    for (x, y) in a.data.iter().zip(&reference.data) {
        let e = (f64::from(*x) - f64::from(*y)).abs();
        max = max.max(e);
        sum += e;
        sq += e * e;
    }
    let n = a.data.len() as f64;
    (max, sum / n, sq / n)
}

/// Runs the Python harness with this process's arguments.
fn report(args: &BenchArgs) -> Result<()> {
    let out = args.out.as_ref().ok_or_else(|| anyhow::anyhow!("--report needs --out DIR"))?;
    if !["tiny", "quick", "standard", "full"].contains(&args.level.as_str()) {
        anyhow::bail!("--level {:?}: expected tiny, quick, standard or full", args.level);
    }
    // The harness lives in the source tree, not in the package: this checkout's, or
    // `bench/harness.py` below the working directory.
    let built = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../bench/harness.py");
    let harness = [built, PathBuf::from("bench/harness.py")].into_iter().find(|p| p.exists()).ok_or_else(|| {
        anyhow::anyhow!("bench/harness.py not found: run `raysplit bench --report` from a raysplit checkout")
    })?;
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let status = std::process::Command::new(&python)
        .arg(&harness)
        .args([&format!("--{}", args.level), "--out"])
        .arg(out)
        .status()
        .with_context(|| format!("starting {python} (set PYTHON to the interpreter that has raysplit installed)"))?;
    if !status.success() {
        anyhow::bail!("the harness failed ({status}); is the Python package installed (pip install .)?");
    }
    Ok(())
}

pub fn run(args: &BenchArgs) -> Result<()> {
    if args.report {
        return report(args);
    }
    let n = args.n.unwrap_or(if args.quick { 64 } else { 128 });
    let size = args.size.unwrap_or(if args.quick { 128 } else { 512 });
    let vol = raysplit::marschner_lobb(n, 6.0, 0.25)?;
    let cam = Camera::orbit(vol.bounds(), 30.0, 25.0, None, 45.0, size, size)?;
    let ctrl = RenderControl::default();
    let base = RenderOptions { threads: args.threads, precision: args.precision.parse()?, ..RenderOptions::default() };
    let mut methods: Vec<(String, RenderOptions)> = Vec::new();
    for &s in &args.steps {
        methods
            .push((format!("stepping {s} voxel"), RenderOptions { method: Method::Stepping, step: s, ..base.clone() }));
    }
    for &s in &args.preint_steps {
        methods.push((
            format!("preintegrated {s} voxel"),
            RenderOptions { method: Method::Preintegrated, step: s, ..base.clone() },
        ));
    }
    methods.push(("split simpson-10".into(), RenderOptions { quadrature: Quadrature::Simpson(10), ..base.clone() }));
    methods.push(("split adaptive 1e-3".into(), RenderOptions { tolerance: 1e-3, ..base.clone() }));
    let mut rows = Vec::new();
    for &w in &args.widths {
        let tf = bench_tf(w)?;
        eprintln!("width {w}: reference …");
        let t0 = Instant::now();
        let reference =
            raysplit::render(&vol, &tf, &cam, &RenderOptions { method: Method::Reference, ..base.clone() }, &ctrl)?;
        let t_ref = t0.elapsed().as_secs_f64();
        rows.push(Row {
            width: w,
            step: None,
            method: "reference (f64)".into(),
            seconds: t_ref,
            max_err: 0.0,
            mean_err: 0.0,
        });
        for (name, o) in &methods {
            let t0 = Instant::now();
            let img = raysplit::render(&vol, &tf, &cam, o, &ctrl)?;
            let secs = t0.elapsed().as_secs_f64();
            let (max_err, mean_err, _) = errors(&img, &reference);
            eprintln!("width {w}: {name}: {secs:.3} s, max error {max_err:.2e}");
            rows.push(Row {
                width: w,
                step: (o.method == Method::Stepping).then_some(o.step),
                method: name.clone(),
                seconds: secs,
                max_err,
                mean_err,
            });
        }
    }
    let threads = args.threads.unwrap_or_else(rayon_threads);
    let mut md = format!(
        "Marschner–Lobb {n}³ → {s}×{s}, three peaks, {threads} threads; errors are per channel against `reference`.\n\n\
         | peak width | method | time (s) | time / stepping {fine} | max error | mean error |\n|---|---|---|---|---|---|\n",
        n = n,
        s = size,
        fine = args.steps.iter().copied().fold(f64::INFINITY, f64::min),
    );
    for w in &args.widths {
        let fine = rows
            .iter()
            .filter(|r| r.width == *w && r.step.is_some())
            .min_by(|a, b| a.step.partial_cmp(&b.step).unwrap_or(std::cmp::Ordering::Equal))
            .map_or(f64::NAN, |r| r.seconds);
        for r in rows.iter().filter(|r| r.width == *w) {
            md.push_str(&format!(
                "| {} | {} | {:.3} | {:.3} | {:.2e} | {:.2e} |\n",
                r.width,
                r.method,
                r.seconds,
                r.seconds / fine,
                r.max_err,
                r.mean_err
            ));
        }
    }
    crate::print_out(&format!("{md}\n"))?;
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let json: Vec<serde_json::Value> = rows
            .iter()
            .map(|r| {
                serde_json::json!({"width": r.width, "method": r.method, "step_voxels": r.step, "seconds": r.seconds,
                                   "max_error": r.max_err, "mean_error": r.mean_err})
            })
            .collect();
        let doc = serde_json::json!({"volume": format!("marschner_lobb {n}"), "size": size,
                                     "threads": threads, "rows": json});
        std::fs::write(dir.join("report.json"), serde_json::to_string_pretty(&doc)?)?;
        std::fs::write(dir.join("report.md"), &md)?;
    }
    Ok(())
}

fn rayon_threads() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}
