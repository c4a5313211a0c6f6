//! Renders a scene several times in one process (the volume's acceleration structures built by
//! the first render, as in a viewer) and prints each render's seconds: a profiling driver.
//!
//!     cargo run --release -p raysplit-io --example repeat_render -- SCENE [WxH] [N] [scalar]

use raysplit::{render, RenderControl};
use raysplit_io::scene::Scene;
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).ok_or("usage: repeat_render SCENE [WxH] [N] [scalar]")?;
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
    let mut opts = scene.options()?;
    opts.simd = args.get(4).map(String::as_str) != Some("scalar");
    let ctrl = RenderControl::default();
    for i in 0..=n {
        let t0 = std::time::Instant::now();
        render(&vol, &tf, &cam, &opts, &ctrl)?;
        let s = t0.elapsed().as_secs_f64();
        if i > 0 {
            println!("{s:.4}");
        }
    }
    Ok(())
}
