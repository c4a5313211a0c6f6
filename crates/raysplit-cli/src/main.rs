//! The `raysplit` command-line tool: render scenes, benchmark methods.

mod bench;
mod bench_gpu;
mod progress;

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};

use raysplit::{RenderControl, RenderOptions};
use raysplit_io::scene::{Scene, TfSpec};

#[derive(Parser)]
#[command(name = "raysplit", version, about = "Controlled-precision direct volume rendering by analytic ray splitting")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene (or the built-in Marschner–Lobb scene) to an image.
    Render(RenderArgs),
    /// Time methods against the f64 reference on Marschner–Lobb (a harness, not a test).
    /// `--report` runs the full evaluation harness instead (plots, CT Table 1, VTK peers).
    Bench(bench::BenchArgs),
    /// Open the interactive viewer in the browser: previews while you drag, the exact frame
    /// at rest, a transfer function editor over the histogram, Save PNG (exact, with its scene).
    View(ViewArgs),
    /// Print a volume file's shape, dtype, spacing, origin, orientation, value range, missing
    /// (NaN) voxels and histogram; or, with --cpu, the vector path CPU renders take.
    Info {
        /// Volume file (.nrrd, .nhdr, .nii, .nii.gz, .hdr, .tif/.tiff, .dcm, .npy, .cvol, .dat,
        /// .json/.raw) or a folder holding a DICOM series.
        #[arg(required_unless_present = "cpu")]
        file: Option<PathBuf>,
        /// Print the vector path `split` renders take on this processor (avx512, avx2, neon or
        /// scalar; --no-simd forces scalar).
        #[arg(long)]
        cpu: bool,
        /// The DICOM series to read from a folder holding several (SeriesInstanceUID or SeriesNumber).
        #[arg(long, value_name = "UID|NUMBER")]
        series: Option<String>,
    },
    /// Convert a volume file to .nrrd (gzip) or .npy, keeping dtype, spacing and origin.
    Convert {
        /// Input volume file or DICOM folder.
        input: PathBuf,
        /// The DICOM series to read from a folder holding several (SeriesInstanceUID or SeriesNumber).
        #[arg(long, value_name = "UID|NUMBER")]
        series: Option<String>,
        /// Output file (.nrrd or .npy).
        output: PathBuf,
        /// Replace NaN voxels (missing data) by this value.
        #[arg(long, allow_negative_numbers = true)]
        nan_value: Option<f64>,
    },
}

/// Options shared by render and bench that override a scene's `render` block.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct MethodArgs {
    /// split | stepping | reference | preintegrated | scale_invariant | isosurfaces
    #[arg(long)]
    method: Option<String>,
    /// Step in voxels (stepping).
    #[arg(long)]
    step: Option<f64>,
    /// Absolute error bound per premultiplied channel (below about 1e-12 in f64, 1e-6 in
    /// f32, as accurate as rounding allows).
    #[arg(long)]
    tolerance: Option<f64>,
    /// simpson | adaptive
    #[arg(long)]
    quadrature: Option<String>,
    /// Simpson sub-intervals, an odd count rounded up to even (implies --quadrature simpson when that is not given).
    #[arg(long)]
    samples: Option<usize>,
    /// by_parts | direct: the integrand the split quadrature sees.
    #[arg(long)]
    emission: Option<String>,
    /// f32 | f64 working precision.
    #[arg(long)]
    precision: Option<String>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Pre-integration table side (preintegrated).
    #[arg(long)]
    table_size: Option<usize>,
    /// Isovalues, comma separated (isosurfaces).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    isovalues: Option<Vec<f64>>,
    /// RGBA per isovalue, "r,g,b,a" separated by ';' (isosurfaces; default white, 0.5).
    #[arg(long)]
    iso_colors: Option<String>,
    /// Phong shading with a headlight (split, stepping, isosurfaces).
    #[arg(long)]
    shading: bool,
    /// scale_invariant by constant stepping instead of analytic splitting.
    #[arg(long)]
    si_stepping: bool,
    /// Do not skip empty macro-cells (exact either way; for measuring what skipping saves).
    #[arg(long)]
    no_skip_empty: bool,
    /// Do not use the vector path (AVX-512, AVX2 or NEON, whichever the processor has; exact
    /// either way: for measuring what it saves).
    #[arg(long)]
    no_simd: bool,
}

fn parse_iso_colors(s: &str) -> Result<Vec<[f64; 4]>> {
    s.split(';')
        .map(|c| {
            let v: Vec<f64> = c
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<std::result::Result<_, _>>()
                .map_err(|_| anyhow::anyhow!("--iso-colors: {c:?} is not a list of numbers"))?;
            <[f64; 4]>::try_from(v)
                .map_err(|v| anyhow::anyhow!("--iso-colors: {c:?} has {} values, expected r,g,b,a", v.len()))
        })
        .collect()
}

impl MethodArgs {
    fn apply(&self, o: RenderOptions) -> Result<RenderOptions> {
        let iso_colors = self.iso_colors.as_deref().map(parse_iso_colors).transpose()?;
        let overrides = raysplit::Overrides {
            method: self.method.clone(),
            tolerance: self.tolerance,
            step: self.step,
            quadrature: self.quadrature.clone(),
            samples: self.samples,
            emission: self.emission.clone(),
            precision: self.precision.clone(),
            threads: self.threads,
            table_size: self.table_size,
            isovalues: self.isovalues.clone(),
            iso_colors,
            shading: self.shading.then(raysplit::Shading::default),
            si_stepping: self.si_stepping.then_some(true),
            skip_empty: self.no_skip_empty.then_some(false),
            simd: self.no_simd.then_some(false),
        };
        Ok(overrides.apply(o)?)
    }
}

#[derive(clap::Args)]
struct RenderArgs {
    /// Scene file (JSON, see docs/scene-format.md), a volume file or a DICOM folder (rendered
    /// with a fitted camera and the automatic TF); omitted renders the built-in scene.
    scene: Option<PathBuf>,
    /// The DICOM series to read from a folder holding several (SeriesInstanceUID or SeriesNumber).
    #[arg(long, value_name = "UID|NUMBER")]
    series: Option<String>,
    /// Transfer function file (JSON: any scene `transfer_function` form, or a scene whose TF is
    /// taken), replacing the scene's.
    #[arg(long, value_name = "TF.json", conflicts_with = "colormap")]
    tf: Option<PathBuf>,
    /// The automatic TF with this built-in colormap (viridis, magma, inferno, plasma, cividis,
    /// gray, bone), replacing the scene's TF.
    #[arg(long, value_name = "NAME")]
    colormap: Option<String>,
    /// Output image: .png (8-bit sRGB), .npy (float32 premultiplied linear RGBA).
    #[arg(short, long, default_value = "raysplit.png")]
    output: PathBuf,
    /// Write a 16-bit PNG instead of 8-bit.
    #[arg(long)]
    png16: bool,
    /// PNG with alpha instead of composited over the background.
    #[arg(long)]
    transparent: bool,
    /// Certified PNG: every channel equals the rounding of the exact value (rays whose
    /// rounding ε leaves open are integrated again at a tighter ε); split or reference only.
    /// With a .npy output: the float image it certifies and OUT.bound.npy, each pixel's bound.
    #[arg(long)]
    certify: bool,
    /// Image size WxH, overriding the scene's.
    #[arg(long, value_parser = parse_size)]
    size: Option<(usize, usize)>,
    #[command(flatten)]
    method: MethodArgs,
    /// Replace NaN voxels (missing data, by default transparent) by this value.
    #[arg(long, allow_negative_numbers = true)]
    nan_value: Option<f64>,
    /// cpu | gpu (split and stepping in f32 on a Vulkan/Metal/DX12 device).
    #[arg(long, default_value = "cpu")]
    backend: String,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
    /// Also print one JSON line on stdout: the render's seconds, size, rays per second, backend
    /// and options (the scene's `render` form), for scripts and benchmarks.
    #[arg(long)]
    timing_json: bool,
}

#[derive(clap::Args)]
struct ViewArgs {
    /// Scene file, volume file or DICOM folder (automatic TF), or a PNG raysplit saved; omitted:
    /// the built-in scene.
    scene: Option<PathBuf>,
    /// The DICOM series to read from a folder holding several (SeriesInstanceUID or SeriesNumber).
    #[arg(long, value_name = "UID|NUMBER")]
    series: Option<String>,
    /// Port to listen on; 0 picks a free one.
    #[arg(long, default_value_t = 0)]
    port: u16,
    /// Address to bind. Anything but loopback lets other machines reach the viewer (the token
    /// still guards it).
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// Do not open a browser.
    #[arg(long)]
    no_browser: bool,
    /// cpu | gpu (split and stepping on the GPU; other options fall back to the CPU).
    #[arg(long, default_value = "cpu")]
    backend: String,
    /// Transfer function file, replacing the scene's (as in `render`).
    #[arg(long, value_name = "TF.json", conflicts_with = "colormap")]
    tf: Option<PathBuf>,
    /// The automatic TF with this built-in colormap (as in `render`).
    #[arg(long, value_name = "NAME")]
    colormap: Option<String>,
    /// Replace NaN voxels (missing data, by default transparent) by this value.
    #[arg(long, allow_negative_numbers = true)]
    nan_value: Option<f64>,
    /// Most pixels of a preview frame (frames no larger go straight to the exact one).
    #[arg(long, default_value_t = raysplit_view::PREVIEW_PIXELS)]
    preview_pixels: usize,
}

/// The scene a `render` or `view` argument names, with `--tf` / `--colormap` applied.
fn open_scene(
    path: Option<&std::path::Path>,
    series: Option<&str>,
    tf: Option<&std::path::Path>,
    colormap: Option<&str>,
) -> Result<Scene> {
    let mut scene = match path {
        Some(p) => Scene::open(p)?,
        None => Scene::default_scene(),
    };
    if let Some(s) = series {
        scene.set_series(s).context("--series")?;
    }
    if let Some(p) = tf {
        scene.transfer_function = TfSpec::load(p)?;
    }
    if let Some(name) = colormap {
        raysplit::Colormap::get(name).context("--colormap")?;
        scene.transfer_function = TfSpec::Auto { colormap: Some(name.to_string()), opacity_scale: 1.0 };
    }
    Ok(scene)
}

fn view(args: &ViewArgs) -> Result<()> {
    let scene =
        open_scene(args.scene.as_deref(), args.series.as_deref(), args.tf.as_deref(), args.colormap.as_deref())?;
    let vol = scene.volume()?;
    let mut volume_json = scene.volume_json()?;
    let vol = match args.nan_value {
        Some(v) => {
            volume_json["nan_value"] = serde_json::json!(v);
            vol.with_nan_value(v).context("--nan-value")?
        }
        None => vol,
    };
    let backend = match args.backend.parse::<raysplit::Backend>().context("--backend")? {
        raysplit::Backend::Cpu => raysplit_view::Backend::Cpu,
        raysplit::Backend::Gpu => {
            let g = raysplit_gpu::Gpu::shared()?;
            eprintln!("GPU: {}", g.adapter_name());
            let gv = g.upload(&vol)?;
            raysplit_view::Backend::Gpu(g, std::sync::Arc::new(gv))
        }
    };
    let viewer = raysplit_view::Viewer::new(vol, &scene, volume_json, backend)?;
    viewer.set_preview_pixels(args.preview_pixels);
    let loopback = matches!(args.host.as_str(), "127.0.0.1" | "localhost" | "::1");
    if !loopback {
        eprintln!(
            "warning: binding {} lets other machines reach the viewer; the token in the address is all that guards it",
            args.host
        );
    }
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let opts = raysplit_view::ServeOptions { host: args.host.clone(), port: args.port, token: None };
    let open_browser = !args.no_browser;
    rt.block_on(async {
        // Handlers are in place before the address is printed: a signal right after it stops
        // the server cleanly.
        let shutdown = shutdown_signal()?;
        raysplit_view::serve(
            std::sync::Arc::clone(&viewer),
            opts,
            |served| {
                // The line tools and tests wait for; flushed at once.
                let _ = print_out(&format!("raysplit view: {}\n", served.url));
                eprintln!("Ctrl-C to stop");
                if open_browser {
                    open_in_browser(&served.url);
                }
            },
            shutdown,
        )
        .await
    })
    .with_context(|| format!("serving on {}:{}", args.host, args.port))?;
    viewer.close();
    // Connection tasks still winding down are dropped, not waited for.
    rt.shutdown_timeout(std::time::Duration::from_millis(200));
    Ok(())
}

/// A future that resolves on Ctrl-C (SIGINT) or SIGTERM, its handlers installed now.
fn shutdown_signal() -> std::io::Result<impl std::future::Future<Output = ()> + Send + 'static> {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        let mut int = signal(SignalKind::interrupt())?;
        let mut term = signal(SignalKind::terminate())?;
        Ok(async move {
            tokio::select! {
                _ = int.recv() => {}
                _ = term.recv() => {}
            }
            exit_soon();
        })
    }
    #[cfg(not(unix))]
    {
        Ok(async {
            let _ = tokio::signal::ctrl_c().await;
            exit_soon();
        })
    }
}

/// After a stop signal the server cancels its renders and answers what is in flight within a
/// second; should anything still hold the process after 1.5 s, it exits 0 then.
fn exit_soon() {
    let _ = std::thread::Builder::new().name("raysplit-view-exit".into()).spawn(|| {
        std::thread::sleep(std::time::Duration::from_millis(1500));
        std::process::exit(0);
    });
}

fn open_in_browser(url: &str) {
    let cmd = if cfg!(target_os = "macos") {
        ("open", vec![url])
    } else if cfg!(windows) {
        ("cmd", vec!["/C", "start", "", url])
    } else {
        ("xdg-open", vec![url])
    };
    let spawned = std::process::Command::new(cmd.0)
        .args(&cmd.1)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn();
    if spawned.is_err() {
        eprintln!("could not start a browser ({}): open the address above", cmd.0);
    }
}

fn parse_size(s: &str) -> std::result::Result<(usize, usize), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("{s:?}: expected WxH, e.g. 512x512"))?;
    let w = w.parse::<usize>().map_err(|_| format!("{s:?}: width is not a whole number"))?;
    let h = h.parse::<usize>().map_err(|_| format!("{s:?}: height is not a whole number"))?;
    if w == 0 || h == 0 {
        return Err(format!("{s:?}: width and height must be at least 1"));
    }
    Ok((w, h))
}

fn render(args: &RenderArgs) -> Result<()> {
    let scene =
        open_scene(args.scene.as_deref(), args.series.as_deref(), args.tf.as_deref(), args.colormap.as_deref())?;
    let format = raysplit_io::ImageFormat::from_path(&args.output)?;
    let format = if args.png16 {
        if format != raysplit_io::ImageFormat::Png8 {
            bail!("--png16 needs a .png output, got {}", args.output.display());
        }
        raysplit_io::ImageFormat::Png16
    } else {
        format
    };
    let vol = scene.volume()?;
    let vol = match args.nan_value {
        Some(v) => vol.with_nan_value(v).context("--nan-value")?,
        None => vol,
    };
    let tf = scene.transfer_function_for(&vol)?;
    let cam = scene.camera(&vol, args.size)?;
    let vol = scene.cropped(vol)?;
    let opts = args.method.apply(scene.options()?)?;
    let gpu = match args.backend.parse::<raysplit::Backend>().context("--backend")? {
        raysplit::Backend::Cpu => None,
        raysplit::Backend::Gpu => {
            raysplit_gpu::check_options(&opts)?;
            let g = raysplit_gpu::Gpu::shared()?;
            eprintln!("GPU: {}", g.adapter_name());
            Some(g)
        }
    };
    let certify = args.certify || scene.certify();
    if certify {
        return render_certified(args, &scene, &vol, &tf, &cam, &opts, format, gpu.is_some());
    }
    let bar = progress::Bar::new(!args.quiet, "render");
    let report = |done: usize, total: usize| bar.update(done, total);
    let ctrl = RenderControl { cancel: None, progress: Some(&report) };
    let start = Instant::now();
    let img = match &gpu {
        Some(g) => g.render(&vol, &tf, &cam, &opts, &ctrl)?,
        None => raysplit::render(&vol, &tf, &cam, &opts, &ctrl)?,
    };
    let secs = start.elapsed().as_secs_f64();
    bar.finish();
    let background = if args.transparent || scene.transparent() { None } else { Some(scene.background()) };
    raysplit_io::image::save_image_with_text(&args.output, &img, format, background, "image", &[])
        .with_context(|| format!("writing {}", args.output.display()))?;
    let rays = (img.width * img.height) as f64;
    eprintln!(
        "{}: {}×{} {} in {:.3} s ({:.2} Mrays/s) → {}",
        opts.method.name(),
        img.width,
        img.height,
        describe(&opts),
        secs,
        rays / secs / 1e6,
        args.output.display()
    );
    if args.timing_json {
        let backend = if gpu.is_some() { raysplit::Backend::Gpu } else { raysplit::Backend::Cpu };
        timing_line(secs, img.width, img.height, backend, &opts, scene.background(), serde_json::json!({}))?;
    }
    Ok(())
}

/// The machine-readable line `--timing-json` prints: one JSON object on stdout.
fn timing_line(
    secs: f64,
    width: usize,
    height: usize,
    backend: raysplit::Backend,
    opts: &RenderOptions,
    background: [f64; 3],
    extra: serde_json::Value,
) -> Result<()> {
    let mut render = raysplit_io::scene::render_json(opts, background);
    if extra.get("certified_bits").is_some() {
        render["certify"] = true.into();
    }
    let mut line = serde_json::json!({
        "seconds": secs,
        "width": width,
        "height": height,
        "rays_per_second": (width * height) as f64 / secs,
        "backend": backend.to_string(),
        "render": render,
    });
    if let (Some(line), serde_json::Value::Object(extra)) = (line.as_object_mut(), extra) {
        line.extend(extra);
    }
    print_out(&format!("{line}\n"))
}

#[allow(clippy::too_many_arguments)]
fn render_certified(
    args: &RenderArgs,
    scene: &Scene,
    vol: &raysplit::Volume,
    tf: &raysplit::TransferFunction,
    cam: &raysplit::Camera,
    opts: &RenderOptions,
    format: raysplit_io::ImageFormat,
    gpu: bool,
) -> Result<()> {
    if gpu {
        bail!(
            "--certify renders on the CPU (the GPU's f32 bound cannot be refined to the f64 floor); drop --backend gpu"
        );
    }
    // A .npy output keeps the floats the 8-bit codes were certified from, and beside it
    // OUT.bound.npy: the tolerance each pixel was finally bounded by.
    let bits = match format {
        raysplit_io::ImageFormat::Png16 => 16,
        _ => 8,
    };
    if args.transparent || scene.transparent() {
        bail!("--certify composites over the background; it cannot be combined with --transparent");
    }
    let bar = progress::Bar::new(!args.quiet, "render");
    let report = |done: usize, total: usize| bar.update(done, total);
    let ctrl = RenderControl { cancel: None, progress: Some(&report) };
    let start = Instant::now();
    let c = raysplit_io::certify::render_certified(vol, tf, cam, opts, bits, scene.background(), &ctrl)?;
    let secs = start.elapsed().as_secs_f64();
    bar.finish();
    if format == raysplit_io::ImageFormat::Npy {
        raysplit_io::image::save_image_as(&args.output, &c.image, format, scene.background())
            .with_context(|| format!("writing {}", args.output.display()))?;
        let bound_path = args.output.with_extension("bound.npy");
        raysplit_io::npy::write_f64(&bound_path, &[c.height, c.width], &c.bound)
            .with_context(|| format!("writing {}", bound_path.display()))?;
    } else {
        raysplit_io::certify::save_certified_png(&args.output, &c, &[])
            .with_context(|| format!("writing {}", args.output.display()))?;
    }
    let n = c.width * c.height;
    eprintln!(
        "{}: {}×{} {} certified {}-bit in {:.3} s: {} rays refined ({:.2} %) in {} rounds, {} undecided → {}",
        opts.method.name(),
        c.width,
        c.height,
        describe(opts),
        bits,
        secs,
        c.refined,
        100.0 * c.refined as f64 / n.max(1) as f64,
        c.rounds,
        c.undecided,
        args.output.display()
    );
    if args.timing_json {
        let extra = serde_json::json!({
            "certified_bits": bits, "refined": c.refined, "rounds": c.rounds, "undecided": c.undecided,
        });
        timing_line(secs, c.width, c.height, raysplit::Backend::Cpu, opts, scene.background(), extra)?;
    }
    Ok(())
}

/// Writes `text` to stdout. A closed pipe (`raysplit info FILE | head -3`) ends the program
/// quietly, as Unix tools do, where `println!` would panic.
pub(crate) fn print_out(text: &str) -> Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        r => r.context("writing to stdout"),
    }
}

fn info(file: &std::path::Path, series: Option<&str>) -> Result<()> {
    use std::fmt::Write as _;
    let start = Instant::now();
    let (vol, orientation) = raysplit_io::scene::load_volume_oriented(file, series)?;
    let secs = start.elapsed().as_secs_f64();
    let [nz, ny, nx] = vol.shape();
    let (lo, hi) = vol.value_range();
    let s = vol.spacing();
    let o = vol.origin();
    let (b0, b1) = vol.bounds();
    // Written out in one go (see `print_out`).
    let mut t = String::new();
    writeln!(t, "file:     {}", file.display())?;
    writeln!(t, "shape:    ({nz}, {ny}, {nx})  (nz, ny, nx); {} voxels", nx * ny * nz)?;
    writeln!(t, "dtype:    {}", vol.dtype().name())?;
    writeln!(t, "spacing:  ({}, {}, {})  (x, y, z)", s[0], s[1], s[2])?;
    writeln!(t, "origin:   ({}, {}, {})", o[0], o[1], o[2])?;
    writeln!(t, "bounds:   ({:.4}, {:.4}, {:.4}) – ({:.4}, {:.4}, {:.4})", b0[0], b0[1], b0[2], b1[0], b1[1], b1[2])?;
    match orientation {
        Some(o) => writeln!(t, "orientation: {o}")?,
        None => writeln!(t, "orientation: none in the format (array axes are x, y, z)")?,
    }
    writeln!(t, "range:    {lo} … {hi}")?;
    let nan = vol.nan_count();
    if nan > 0 {
        let share = 100.0 * nan as f64 / vol_count(&vol) as f64;
        writeln!(t, "missing:  {nan} NaN voxels ({share:.2} %; the cells they touch are transparent)")?;
    } else {
        writeln!(t, "missing:  none (no NaN voxels)")?;
    }
    writeln!(t, "read in:  {secs:.3} s")?;
    writeln!(t, "histogram (16 bins):")?;
    for (i, (edge, count)) in histogram(&vol, 16).iter().enumerate() {
        let bar = "#".repeat((count * 40).div_ceil(vol_count(&vol).max(1)).min(40));
        writeln!(t, "  {i:2} ≥ {edge:>12.4}  {count:>10}  {bar}")?;
    }
    print_out(&t)
}

fn vol_count(vol: &raysplit::Volume) -> usize {
    vol.dims().iter().product()
}

/// Counts per bin of `bins` equal bins over the value range; returns (left edge, count).
fn histogram(vol: &raysplit::Volume, bins: usize) -> Vec<(f64, usize)> {
    let (lo, hi) = vol.value_range();
    let width = if hi > lo { (hi - lo) / bins as f64 } else { 1.0 };
    #[allow(clippy::cast_possible_truncation)]
    vol.histogram(bins).into_iter().enumerate().map(|(i, c)| (lo + i as f64 * width, c as usize)).collect()
}

fn convert(
    input: &std::path::Path,
    series: Option<&str>,
    output: &std::path::Path,
    nan_value: Option<f64>,
) -> Result<()> {
    let (vol, orientation) = raysplit_io::scene::load_volume_oriented(input, series)?;
    let anatomical = orientation.is_some_and(|o| o.space != raysplit_io::orient::Space::Plain);
    let vol = match nan_value {
        Some(v) => vol.with_nan_value(v).context("--nan-value")?,
        None => vol,
    };
    raysplit_io::scene::save_volume(output, &vol, anatomical)?;
    eprintln!("{} → {} ({:?}, {})", input.display(), output.display(), vol.shape(), vol.dtype().name());
    Ok(())
}

/// A short description of the options that matter for a method.
pub fn describe(o: &RenderOptions) -> String {
    match o.method {
        raysplit::Method::Stepping => format!("step {} voxel", o.step),
        raysplit::Method::Reference => format!("tolerance {:e}", raysplit::REFERENCE_TOLERANCE),
        raysplit::Method::Split => match o.quadrature {
            raysplit::Quadrature::Simpson(n) => format!("simpson n={n}"),
            raysplit::Quadrature::Adaptive => format!("adaptive ε={:e}", o.tolerance),
        },
        raysplit::Method::Preintegrated => format!("step {} voxel, table {}²", o.step, o.table_size),
        raysplit::Method::ScaleInvariant if o.si_stepping => format!("stepping {} voxel", o.step),
        raysplit::Method::ScaleInvariant => format!("analytic ε={:e}", o.tolerance),
        raysplit::Method::Isosurfaces => format!("{} isovalues", o.isovalues.len()),
    }
}

fn main() {
    if let Err(e) = raysplit::cpu_check() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
    let cli = Cli::parse();
    let r = match &cli.command {
        Command::Render(a) => render(a),
        Command::View(a) => view(a),
        // `bench --gpu` has its own module, which uses bench's scenes (one direction only).
        Command::Bench(a) if a.gpu && !a.report => bench_gpu::run(a.quick, a.ct.as_deref(), a.out.as_ref()),
        Command::Bench(a) => bench::run(a),
        Command::Info { cpu: true, .. } => {
            print_out(&format!("vector path: {}\n", raysplit::render::vector_path().name()))
        }
        Command::Info { file: Some(file), series, .. } => info(file, series.as_deref()),
        Command::Info { file: None, .. } => Err(anyhow::anyhow!("info: name a volume file or folder, or --cpu")),
        Command::Convert { input, series, output, nan_value } => convert(input, series.as_deref(), output, *nan_value),
    };
    if let Err(e) = r {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
