//! The `raysplit` binary end to end: outputs, and clear errors with a non-zero exit.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_raysplit"))
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("raysplit-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn fails_with(args: &[&str], needle: &str) -> String {
    let out = bin().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{args:?} succeeded");
    assert!(err.contains(needle), "{args:?}: stderr does not mention {needle:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    err
}

#[test]
fn renders_default_scene_to_png_and_npy() {
    let png = tmp("ml.png");
    let out = bin().args(["render", "--size", "48x32", "-o"]).arg(&png).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // IHDR: width 48, height 32, bit depth 8, colour type 2 (RGB).
    assert_eq!(&bytes[16..26], &[0, 0, 0, 48, 0, 0, 0, 32, 8, 2]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("Mrays/s"), "{stderr}");

    let png16 = tmp("ml16.png");
    let out = bin().args(["render", "--size", "8x8", "--png16", "-o"]).arg(&png16).output().unwrap();
    assert!(out.status.success());
    assert_eq!(std::fs::read(&png16).unwrap()[24], 16);

    let npy = tmp("ml.npy");
    let out = bin()
        .args(["render", "--size", "20x10", "--method", "stepping", "--step", "0.5", "-o"])
        .arg(&npy)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bytes = std::fs::read(&npy).unwrap();
    let header = String::from_utf8_lossy(&bytes[10..128]);
    assert!(header.contains("'descr': '<f4'") && header.contains("'shape': (10, 20, 4)"), "{header}");
    assert_eq!(bytes.len(), 128 + 10 * 20 * 4 * 4);
}

#[test]
fn every_method_renders_from_the_cli() {
    for args in [
        vec!["--method", "preintegrated", "--step", "0.5", "--table-size", "64"],
        vec!["--method", "scale_invariant"],
        vec!["--method", "scale_invariant", "--si-stepping"],
        vec!["--method", "isosurfaces", "--isovalues", "0.3,0.6", "--iso-colors", "1,0,0,0.5;0,0,1,0.5", "--shading"],
        vec!["--shading"],
        vec!["--method", "stepping", "--shading"],
        vec!["--method", "reference"],
    ] {
        let out = bin().args(["render", "--size", "12x12", "-q", "-o"]).arg(tmp("m.png")).args(&args).output().unwrap();
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    }
}

#[test]
fn example_scene_equals_embedded_default() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../examples/marschner_lobb.json");
    let file: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let embedded: serde_json::Value = serde_json::from_str(raysplit_io::DEFAULT_SCENE).unwrap();
    assert_eq!(file, embedded);
}

#[test]
fn bad_input_gives_clear_errors() {
    let err = fails_with(&["render", "/no/such/scene.json"], "/no/such/scene.json");
    // The cause once, not once by the file error's text and again as its source.
    assert_eq!(err.matches("os error").count(), 1, "{err}");
    fails_with(&["render", "--size", "0x5"], "at least 1");
    fails_with(&["render", "--size", "10"], "WxH");
    fails_with(&["render", "--method", "magic", "--size", "4x4", "-o", "x.png"], "method");
    fails_with(&["render", "--tolerance=-1", "--size", "4x4", "-o", "x.png"], "tolerance");
    fails_with(&["render", "--size", "4x4", "-o", "x.tiff"], "extension");
    fails_with(&["render", "--size", "4x4", "--method", "isosurfaces", "-o", "x.png"], "isovalues");
    fails_with(
        &[
            "render",
            "--size",
            "4x4",
            "--method",
            "isosurfaces",
            "--isovalues",
            "0.5",
            "--iso-colors",
            "1,1",
            "-o",
            "x.png",
        ],
        "iso-colors",
    );
    let bad_tf = tmp("bad_tf.json");
    std::fs::write(
        &bad_tf,
        r#"{"volume": {"type": "marschner_lobb", "n": 8},
            "transfer_function": {"type": "points", "density": [0.5, 0.2], "absorption": [1, 1], "color": [[1,1,1],[1,1,1]]}}"#,
    )
    .unwrap();
    fails_with(&["render", bad_tf.to_str().unwrap()], "tf.density");
    let bad_cam = tmp("bad_cam.json");
    std::fs::write(
        &bad_cam,
        r#"{"volume": {"type": "marschner_lobb", "n": 8},
            "transfer_function": {"type": "peaks", "centers": [0.5], "width": 0.1, "absorption": [5], "colors": [[1,1,1]]},
            "camera": {"type": "look_at", "eye": [1,1,1], "target": [1,1,1], "up": [0,0,1]}}"#,
    )
    .unwrap();
    fails_with(&["render", bad_cam.to_str().unwrap()], "camera.target");
    let bad_up = tmp("bad_up.json");
    std::fs::write(
        &bad_up,
        r#"{"volume": {"type": "marschner_lobb", "n": 8},
            "transfer_function": {"type": "peaks", "centers": [0.5], "width": 0.1, "absorption": [5], "colors": [[1,1,1]]},
            "camera": {"type": "look_at", "eye": [0,0,5], "target": [0,0,0], "up": [0,0,1]}}"#,
    )
    .unwrap();
    fails_with(&["render", bad_up.to_str().unwrap()], "camera.up");
    let nan_vol = tmp("nan.npy");
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    let mut h = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 2, 2), }".to_string();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    bytes.extend_from_slice(&(h.len() as u16).to_le_bytes());
    bytes.extend_from_slice(h.as_bytes());
    for i in 0..8 {
        bytes.extend_from_slice(&(if i == 5 { f32::INFINITY } else { 1.0 }).to_le_bytes());
    }
    std::fs::write(&nan_vol, &bytes).unwrap();
    let nan_scene = tmp("nan.json");
    std::fs::write(
        &nan_scene,
        r#"{"volume": {"type": "file", "path": "nan.npy"},
            "transfer_function": {"type": "peaks", "centers": [0.5], "width": 0.1, "absorption": [5], "colors": [[1,1,1]]}}"#,
    )
    .unwrap();
    let err = fails_with(&["render", nan_scene.to_str().unwrap()], "not finite");
    assert_eq!(err.matches("not finite").count(), 1, "{err}");
    let truncated = tmp("short.npy");
    std::fs::write(&truncated, &bytes[..bytes.len() - 3]).unwrap();
    let short_scene = tmp("short.json");
    std::fs::write(
        &short_scene,
        r#"{"volume": {"type": "file", "path": "short.npy"},
            "transfer_function": {"type": "peaks", "centers": [0.5], "width": 0.1, "absorption": [5], "colors": [[1,1,1]]}}"#,
    )
    .unwrap();
    fails_with(&["render", short_scene.to_str().unwrap()], "truncated");
}

#[test]
fn bench_runs_at_a_tiny_size() {
    let dir = tmp("bench");
    let out = bin()
        .args([
            "bench",
            "--n",
            "8",
            "--size",
            "8",
            "--widths",
            "0.05",
            "--steps",
            "0.5",
            "--preint-steps",
            "0.5",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["rows"].as_array().map(Vec::len), Some(5));
    assert!(String::from_utf8_lossy(&out.stdout).contains("split adaptive"));
}

fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

#[test]
fn info_cpu_names_the_vector_path() {
    let out = bin().args(["info", "--cpu"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let path = text.trim().strip_prefix("vector path: ").unwrap_or_else(|| panic!("{text}"));
    assert_eq!(path, raysplit::render::vector_path().name());
    // Neither a file nor --cpu: an error naming the file it needs.
    let out = bin().arg("info").output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("<FILE>"));
}

#[test]
fn info_and_convert() {
    let fixture = root().join("tests/fixtures/ct-head-crop.nrrd");
    let out = bin().arg("info").arg(&fixture).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("(32, 64, 64)") && text.contains("int16") && text.contains("-873 … 967"), "{text}");
    assert!(text.contains("histogram"));
    assert!(text.contains("orientation: LPS (header frame LPS) → RAS; reversed along x, y"), "{text}");
    // Anatomical input converts to a RAS NRRD at the same place: read back, the same volume.
    let ras = tmp("crop-ras.nrrd");
    assert!(bin().arg("convert").arg(&fixture).arg(&ras).status().unwrap().success());
    let (a, b) =
        (raysplit_io::load_volume(&fixture, None, None).unwrap(), raysplit_io::load_volume(&ras, None, None).unwrap());
    assert_eq!((a.dims(), a.spacing(), a.origin()), (b.dims(), b.spacing(), b.origin()));
    assert_eq!(a.value(3, 40, 17), b.value(3, 40, 17));
    let out = bin().arg("info").arg(&ras).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).contains("orientation: RAS (header frame RAS) → RAS; array unchanged"));
    let npy = tmp("crop.npy");
    let nrrd = tmp("crop.nrrd");
    assert!(bin().arg("convert").arg(&fixture).arg(&npy).status().unwrap().success());
    assert!(bin().arg("convert").arg(&npy).arg(&nrrd).status().unwrap().success());
    let a = raysplit_io::load_volume(&fixture, None, None).unwrap();
    let b = raysplit_io::load_volume(&nrrd, None, None).unwrap();
    assert_eq!(a.dims(), b.dims());
    for (i, j, k) in [(0, 0, 0), (5, 9, 13), (63, 63, 31)] {
        assert_eq!(a.value(i, j, k), b.value(i, j, k));
    }
    fails_with(&["info", "/no/such.nii"], "/no/such.nii");
    fails_with(&["convert", fixture.to_str().unwrap(), "out.tiff"], "written as");
}

#[test]
fn real_scan_scenes_render() {
    for scene in ["ct_head.json", "mri_colin27.json"] {
        let path = root().join("bench/scenes").join(scene);
        if !root().join("../shared/data").exists() {
            assert!(std::env::var_os("CI").is_none(), "shared data missing in CI");
            return;
        }
        let out_path = tmp(&format!("{scene}.npy"));
        let out = bin().arg("render").arg(&path).args(["--size", "24x24", "-q", "-o"]).arg(&out_path).output().unwrap();
        assert!(out.status.success(), "{scene}: {}", String::from_utf8_lossy(&out.stderr));
        let bytes = std::fs::read(&out_path).unwrap();
        // Something is visible: some alpha above 0.1 among the float32 RGBA values.
        let alphas: Vec<f32> =
            bytes[128..].chunks_exact(16).map(|p| f32::from_le_bytes([p[12], p[13], p[14], p[15]])).collect();
        assert!(alphas.iter().any(|&a| a > 0.1), "{scene}: empty image");
    }
}

#[test]
fn bench_report_needs_out_and_a_known_level() {
    fails_with(&["bench", "--report"], "--out");
    fails_with(&["bench", "--report", "--level", "huge", "--out", "x"], "--level");
}

/// `--backend gpu` renders the same image as the CPU to the error bound (on whatever adapter
/// there is; CI has lavapipe), and refuses what the GPU does not do by name.
#[test]
fn gpu_backend_from_the_cli() {
    fails_with(&["render", "--backend", "tpu", "-o", "x.png"], "--backend");
    fails_with(&["render", "--backend", "gpu", "--method", "reference", "-o", "x.png"], "method");
    let (g, c) = (tmp("gpu.npy"), tmp("cpu.npy"));
    let out = bin().args(["render", "--backend", "gpu", "--size", "32x24", "-q", "-o"]).arg(&g).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() && err.contains("no GPU adapter") && std::env::var_os("RAYSPLIT_REQUIRE_GPU").is_none() {
        eprintln!("skipping: {err}");
        return;
    }
    assert!(out.status.success(), "{err}");
    assert!(err.contains("GPU: "), "{err}");
    let out = bin().args(["render", "--size", "32x24", "-q", "-o"]).arg(&c).output().unwrap();
    assert!(out.status.success());
    let read = |p: &PathBuf| -> Vec<f32> {
        std::fs::read(p).unwrap()[128..].chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
    };
    let (a, b) = (read(&g), read(&c));
    assert_eq!(a.len(), 32 * 24 * 4);
    let err = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
    // Both within ε = 1e-3 of the exact image (the default scene's tolerance).
    assert!(err < 2e-3, "GPU and CPU differ by {err}");
}

#[test]
fn a_closed_pipe_ends_quietly() {
    // `raysplit info FILE | head -1`: the reader goes away before the output is written; the
    // tool must end without a panic (println! panics on a broken pipe).
    let mut child = bin()
        .args(["info", root().join("tests/fixtures/ct-head-crop.nrrd").to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert!(out.status.success(), "{:?}: {err}", out.status);
}

/// The float32 RGBA values of an .npy image the CLI wrote.
fn npy_pixels(path: &std::path::Path) -> Vec<[f32; 4]> {
    let bytes = std::fs::read(path).unwrap();
    bytes[128..]
        .chunks_exact(16)
        .map(|p| std::array::from_fn(|c| f32::from_le_bytes(p[4 * c..4 * c + 4].try_into().unwrap())))
        .collect()
}

fn render_npy(args: &[&std::ffi::OsStr], name: &str) -> Vec<[f32; 4]> {
    let out_path = tmp(name);
    let out = bin().arg("render").args(args).args(["--size", "40x32", "-q", "-o"]).arg(&out_path).output().unwrap();
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    npy_pixels(&out_path)
}

#[test]
fn a_volume_file_renders_with_a_fitted_camera_and_the_automatic_tf() {
    let fixture = root().join("tests/fixtures/ct-head-crop.nrrd");
    let auto = render_npy(&[fixture.as_os_str()], "auto.npy");
    assert!(auto.iter().any(|p| p[3] > 0.2), "nothing visible");
    // The same as a scene spelling out the documented defaults: the library's automatic TF
    // (viridis) as control points, the default orbit camera.
    let vol = raysplit_io::load_volume(&fixture, None, None).unwrap();
    let tf = raysplit::TransferFunction::auto(&vol, "viridis").unwrap();
    let scene = tmp("auto_scene.json");
    let spelled = serde_json::json!({
        "volume": {"type": "file", "path": fixture},
        "transfer_function": {"type": "points", "density": tf.density(), "absorption": tf.absorption(), "color": tf.color()},
    });
    std::fs::write(&scene, spelled.to_string()).unwrap();
    assert_eq!(auto, render_npy(&[scene.as_os_str()], "spelled.npy"));
    // "type": "auto" in a scene is the same TF.
    let auto_scene = tmp("auto_type.json");
    let spec = serde_json::json!({"volume": {"type": "file", "path": fixture}, "transfer_function": {"type": "auto"}});
    std::fs::write(&auto_scene, spec.to_string()).unwrap();
    assert_eq!(auto, render_npy(&[auto_scene.as_os_str()], "auto_type.npy"));

    // --colormap gray: every point is grey, so the premultiplied channels are equal.
    let gray = render_npy(&[fixture.as_os_str(), "--colormap".as_ref(), "gray".as_ref()], "gray.npy");
    assert!(gray.iter().all(|p| p[0] == p[1] && p[1] == p[2]), "gray is not grey");
    // Opacity is the colour's business only through rounding (the quadrature splits where
    // the emission needs it).
    assert!(gray.iter().zip(&auto).all(|(g, a)| (g[3] - a[3]).abs() < 1e-5), "the colormap changed the opacity");

    // --tf replaces the TF of a scene (or gives one to a volume file).
    let tf_file = tmp("peaks_tf.json");
    let peaks = serde_json::json!({"type": "peaks", "centers": [100.0], "width": 80.0, "absorption": [0.5], "colors": [[1, 0.5, 0.2]]});
    std::fs::write(&tf_file, peaks.to_string()).unwrap();
    let with_tf = render_npy(&[fixture.as_os_str(), "--tf".as_ref(), tf_file.as_os_str()], "with_tf.npy");
    let peaks_scene = tmp("peaks_scene.json");
    let spec = serde_json::json!({"volume": {"type": "file", "path": fixture}, "transfer_function": peaks});
    std::fs::write(&peaks_scene, spec.to_string()).unwrap();
    assert_eq!(with_tf, render_npy(&[peaks_scene.as_os_str()], "peaks_scene.npy"));
    assert_ne!(with_tf, auto);
    // A whole scene given as --tf lends its TF.
    let from_scene = render_npy(&[fixture.as_os_str(), "--tf".as_ref(), peaks_scene.as_os_str()], "tf_scene.npy");
    assert_eq!(with_tf, from_scene);

    fails_with(&["render", fixture.to_str().unwrap(), "--colormap", "rainbow"], "viridis");
    fails_with(
        &["render", fixture.to_str().unwrap(), "--colormap", "gray", "--tf", tf_file.to_str().unwrap()],
        "cannot be used with",
    );
    let bad_tf = tmp("bad_peaks.json");
    std::fs::write(&bad_tf, r#"{"type": "peaks", "centers": [1]}"#).unwrap();
    fails_with(&["render", fixture.to_str().unwrap(), "--tf", bad_tf.to_str().unwrap()], "bad_peaks.json");
    let notes = tmp("notes.txt");
    std::fs::write(&notes, "not a volume").unwrap();
    let err = fails_with(&["render", notes.to_str().unwrap()], "notes.txt");
    assert!(err.contains("scene") && err.contains(".nrrd") && err.contains(".nii.gz"), "{err}");
}

#[test]
fn info_counts_missing_voxels_and_nan_value_fills_them() {
    // 3×3×3 float32 with the centre voxel NaN.
    let path = tmp("holes.npy");
    let values: Vec<f32> = (0..27u8).map(|i| if i == 13 { f32::NAN } else { 1.0 + f32::from(i) }).collect();
    raysplit_io::npy::write_f32(&path, &[3, 3, 3], &values).unwrap();
    let out = bin().arg("info").arg(&path).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("missing:  1 NaN voxels"), "{text}");
    assert!(text.contains("range:    1 … 27"), "{text}");

    // Every cell touches the centre: transparent by default, visible once the hole is filled.
    let empty = render_npy(&[path.as_os_str()], "holes.npy.out.npy");
    assert!(empty.iter().all(|p| p[3] == 0.0), "missing cells are not transparent");
    let filled = render_npy(&[path.as_os_str(), "--nan-value".as_ref(), "14".as_ref()], "filled.npy");
    assert!(filled.iter().any(|p| p[3] > 0.05), "filled volume shows nothing");
    let converted = tmp("filled_copy.nrrd");
    let out = bin().arg("convert").arg(&path).arg(&converted).args(["--nan-value", "-2"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let vol = raysplit_io::load_volume(&converted, None, None).unwrap();
    assert_eq!((vol.nan_count(), vol.value(1, 1, 1)), (0, -2.0));
}

#[test]
fn timing_json_is_one_parsable_line_describing_the_render() {
    let out = bin()
        .args(["render", "--size", "24x16", "--method", "stepping", "--step", "0.5", "-q", "--timing-json", "-o"])
        .arg(tmp("timing.npy"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!((v["width"].as_u64(), v["height"].as_u64()), (Some(24), Some(16)));
    let secs = v["seconds"].as_f64().unwrap();
    assert!(secs > 0.0 && secs < 60.0, "{secs}");
    assert!((v["rays_per_second"].as_f64().unwrap() - 384.0 / secs).abs() < 1e-6 * 384.0 / secs);
    assert_eq!(v["backend"], "cpu");
    assert_eq!((v["render"]["method"].as_str(), v["render"]["step"].as_f64()), (Some("stepping"), Some(0.5)));
    // Without the flag stdout stays empty (the human line goes to stderr).
    let out = bin().args(["render", "--size", "8x8", "-q", "-o"]).arg(tmp("quiet.npy")).output().unwrap();
    assert!(out.status.success() && out.stdout.is_empty());
}

#[test]
fn zarr_stores_name_the_tool_that_reads_them() {
    let store = tmp("store.zarr");
    std::fs::create_dir_all(&store).unwrap();
    std::fs::write(store.join("zarr.json"), r#"{"zarr_format": 3, "node_type": "array"}"#).unwrap();
    let s = store.to_str().unwrap();
    for args in [vec!["info", s], vec!["render", s, "-o", "x.png"], vec!["view", s, "--no-browser"]] {
        fails_with(&args, "raysplit-dask");
    }
    let (input, out) = (root().join("tests/fixtures/ct-head-crop.nrrd"), tmp("out.zarr"));
    fails_with(&["convert", input.to_str().unwrap(), out.to_str().unwrap()], "raysplit-dask");
}
