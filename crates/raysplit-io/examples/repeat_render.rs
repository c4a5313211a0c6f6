//! Renders a scene several times in one process (the volume's acceleration structures built by
//! the first render, as in a viewer) and prints each render's seconds: a profiling driver.
//!
//!     cargo run --release -p raysplit-io --example repeat_render -- SCENE [WxH] [N] [vector|avx2|scalar|both] [lanes|rays]
//!
//! `avx2` takes the AVX2 path on a processor with AVX-512 (the vector path at most AVX2).
//! `lanes` or `rays` makes the vector path walk the cell mask in lanes or ray by ray (by
//! default as the instruction set chooses).

use raysplit::{render, RenderControl};
use raysplit_io::scene::Scene;
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).ok_or("usage: repeat_render SCENE [WxH] [N] [vector|avx2|scalar|both] [lanes|rays]")?;
    let size = match args.get(2) {
        Some(s) => {
            let (w, h) = s.split_once('x').ok_or("size is WxH")?;
            Some((w.parse()?, h.parse()?))
        }
        None => None,
    };
    let n: usize = args.get(3).map_or(Ok(5), |s| s.parse())?;
    let scene = Scene::open(Path::new(path))?;
    let vol = scene.volume()?;
    let tf = scene.transfer_function_for(&vol)?;
    let cam = scene.camera(&vol, size)?;
    let opts = scene.options()?;
    // `both`: the vector and the scalar path alternating, each one's fastest render and median.
    let modes: Vec<bool> = match args.get(4).map(String::as_str) {
        Some("scalar") => vec![false],
        Some("avx2") => {
            raysplit::render::limit_vector_path(raysplit::render::VectorPath::Avx2);
            vec![true]
        }
        Some("both") => vec![true, false],
        _ => vec![true],
    };
    match args.get(5).map(String::as_str) {
        Some("lanes") => raysplit::render::force_lane_walk(Some(true)),
        Some("rays") => raysplit::render::force_lane_walk(Some(false)),
        Some(w) => return Err(format!("walk {w:?}: give lanes or rays").into()),
        None => {}
    }
    let ctrl = RenderControl::default();
    let mut times = vec![Vec::new(); modes.len()];
    for i in 0..=n {
        for (m, &simd) in modes.iter().enumerate() {
            let o = raysplit::RenderOptions { simd, ..opts.clone() };
            let t0 = std::time::Instant::now();
            render(&vol, &tf, &cam, &o, &ctrl)?;
            if i > 0 {
                times[m].push(t0.elapsed().as_secs_f64());
            }
        }
    }
    for (t, simd) in times.iter_mut().zip(&modes) {
        t.sort_by(f64::total_cmp);
        let path = if *simd { "vector" } else { "scalar" };
        if let (Some(min), Some(med)) = (t.first(), t.get(t.len() / 2)) {
            println!("{path}: fastest {min:.4} s, median {med:.4} s");
        }
    }
    Ok(())
}
