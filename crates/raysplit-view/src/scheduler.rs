//! The render scheduler: every render of a viewer runs here, on one of two lanes, and every
//! one of them can be cancelled.
//!
//! - The **frame lane** renders, for the newest state, a preview and then the exact frame. A
//!   newer state cancels the exact frame at once and the preview once it has run for
//!   [`PREVIEW_PATIENCE`] (a drag's previews take about 30 ms and finish, so a drag keeps
//!   getting frames); a preview stops at [`PREVIEW_LIMIT`] whatever happens, and the next one
//!   is sized from the rate it reached.
//! - The **save lane** renders Save PNG and `snapshot` requests one at a time from a queue of
//!   at most [`SAVE_QUEUE`] (waiting or running), one per client; a client that hangs up (its
//!   [`Ticket`] dropped) cancels its job, waiting or running. A save of the state the last
//!   exact frame shows encodes that frame.
//!
//! Request handlers never render: they swap the state (`Viewer::update`, which calls
//! [`Scheduler::state_changed`]), submit a save and await its ticket, or await a frame.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use raysplit::{Camera, Image, Method, RenderControl, RenderOptions};

use crate::{err, lock, Frame, State, ViewError, Viewer, MIN_PREVIEW_PIXELS, PREVIEW_SECONDS, PREVIEW_TOLERANCE};

/// A preview that a newer state finds running longer than this gives way to it.
pub const PREVIEW_PATIENCE: Duration = Duration::from_millis(100);
/// A preview stops after this long, newer state or not (the exact frame follows).
pub const PREVIEW_LIMIT: Duration = Duration::from_secs(1);
/// Saves (Save PNG, `snapshot`) waiting or running at once, all clients together.
pub const SAVE_QUEUE: usize = 4;

/// What a save job answers.
pub(crate) enum Want {
    /// The PNG Save PNG downloads (scene chunk; certified with `render.certify`).
    Png,
    /// The exact image (`snapshot`).
    Image,
}

/// A save job's answer.
pub(crate) enum Output {
    Png(Vec<u8>),
    Image(Arc<Image>),
}

/// Why a save was not queued.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SaveRefused {
    /// This client has a save waiting or running (HTTP 429).
    Busy,
    /// [`SAVE_QUEUE`] saves wait or run already (HTTP 503).
    Full,
    /// The viewer is closing (HTTP 503).
    Closed,
}

impl std::fmt::Display for SaveRefused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SaveRefused::Busy => {
                f.write_str("a Save PNG of this client is still rendering; wait for it before asking again")
            }
            SaveRefused::Full => write!(f, "{SAVE_QUEUE} saves are rendering or waiting already; try again shortly"),
            SaveRefused::Closed => f.write_str("the viewer is shutting down"),
        }
    }
}

type Reply = tokio::sync::oneshot::Sender<Result<Output, ViewError>>;

struct SaveJob {
    st: Arc<State>,
    want: Want,
    client: Option<String>,
    cancel: Arc<AtomicBool>,
    reply: Reply,
}

/// A queued save: await it; dropping it first cancels the job (a client that hung up).
pub(crate) struct Ticket {
    cancel: Arc<AtomicBool>,
    rx: Option<tokio::sync::oneshot::Receiver<Result<Output, ViewError>>>,
}

impl Ticket {
    fn answer(
        r: Result<Result<Output, ViewError>, tokio::sync::oneshot::error::RecvError>,
    ) -> Result<Output, ViewError> {
        r.unwrap_or_else(|_| Err(err("the save was cancelled: the viewer is shutting down")))
    }

    /// The job's answer.
    pub(crate) async fn wait(mut self) -> Result<Output, ViewError> {
        // Awaited in place: if this future is dropped first, `self` still holds the receiver
        // and its drop cancels the job.
        let r = match self.rx.as_mut() {
            Some(rx) => rx.await,
            None => return Err(err("internal: a ticket awaited twice")),
        };
        self.rx = None;
        Ticket::answer(r)
    }

    /// The job's answer, blocking this thread (never call it on an async runtime's thread).
    pub(crate) fn wait_blocking(mut self) -> Result<Output, ViewError> {
        match self.rx.take() {
            Some(rx) => Ticket::answer(rx.blocking_recv()),
            None => Err(err("internal: a ticket awaited twice")),
        }
    }
}

impl Drop for Ticket {
    fn drop(&mut self) {
        // Still waiting (not answered): nobody will read the answer, so stop the work.
        if self.rx.is_some() {
            self.cancel.store(true, Ordering::SeqCst);
        }
    }
}

#[derive(Default)]
struct Inner {
    /// The newest state's version.
    latest: u64,
    saves: VecDeque<SaveJob>,
    /// The running save's client and cancel flag.
    running: Option<(Option<String>, Arc<AtomicBool>)>,
    /// The exact frame in progress: its state's version and cancel flag.
    exact: Option<(u64, Arc<AtomicBool>)>,
}

/// The scheduler's shared side: the lanes' mailboxes, the frames, the last exact image.
pub(crate) struct Scheduler {
    inner: Mutex<Inner>,
    frame_wake: Condvar,
    save_wake: Condvar,
    closed: AtomicBool,
    frames: tokio::sync::watch::Sender<Option<Arc<Frame>>>,
    last_exact: Mutex<Option<(u64, Arc<Image>)>>,
}

impl Scheduler {
    pub(crate) fn new() -> Scheduler {
        Scheduler {
            inner: Mutex::new(Inner { latest: 1, ..Inner::default() }),
            frame_wake: Condvar::new(),
            save_wake: Condvar::new(),
            closed: AtomicBool::new(false),
            frames: tokio::sync::watch::Sender::new(None),
            last_exact: Mutex::new(None),
        }
    }

    fn latest(&self) -> u64 {
        lock(&self.inner).latest
    }

    /// Whether the save lane is rendering or encoding a job.
    #[cfg(test)]
    pub(crate) fn save_running(&self) -> bool {
        lock(&self.inner).running.is_some()
    }

    pub(crate) fn is_closed(&self) -> bool {
        self.closed.load(Ordering::SeqCst)
    }

    /// A state of `version` replaced the last: the exact frame in progress is cancelled and the
    /// frame lane wakes (the preview in progress gives way after its patience).
    pub(crate) fn state_changed(&self, version: u64) {
        let mut g = lock(&self.inner);
        g.latest = g.latest.max(version);
        // Only a state newer than the frame's: the frame lane may have taken up this very
        // state (swapped in just before this call) already.
        if let Some((v, c)) = &g.exact {
            if *v < version {
                c.store(true, Ordering::SeqCst);
            }
        }
        self.frame_wake.notify_all();
    }

    /// Queues a save of `st` for `client` (`None`: not limited per client, still counted).
    pub(crate) fn submit(&self, st: Arc<State>, want: Want, client: Option<String>) -> Result<Ticket, SaveRefused> {
        let mut g = lock(&self.inner);
        if self.is_closed() {
            return Err(SaveRefused::Closed);
        }
        // Jobs whose clients hung up are gone already as far as the limits go.
        g.saves.retain(|j| !j.cancel.load(Ordering::SeqCst));
        if let Some(c) = &client {
            let running =
                g.running.as_ref().is_some_and(|(rc, flag)| rc.as_ref() == Some(c) && !flag.load(Ordering::SeqCst));
            if running || g.saves.iter().any(|j| j.client.as_ref() == Some(c)) {
                return Err(SaveRefused::Busy);
            }
        }
        if g.saves.len() + usize::from(g.running.is_some()) >= SAVE_QUEUE {
            return Err(SaveRefused::Full);
        }
        let cancel = Arc::new(AtomicBool::new(false));
        let (reply, rx) = tokio::sync::oneshot::channel();
        g.saves.push_back(SaveJob { st, want, client, cancel: Arc::clone(&cancel), reply });
        self.save_wake.notify_all();
        Ok(Ticket { cancel, rx: Some(rx) })
    }

    /// Waits for a frame newer than `after` (up to `timeout`); `None` on timeout or once closed.
    pub(crate) async fn next_frame(&self, after: u64, timeout: Duration) -> Option<Arc<Frame>> {
        let mut rx = self.frames.subscribe();
        let found = tokio::time::timeout(timeout, async {
            rx.wait_for(|f| self.is_closed() || f.as_ref().is_some_and(|f| f.id > after))
                .await
                .ok()
                .and_then(|f| f.clone())
                .filter(|f| f.id > after)
        })
        .await;
        found.ok().flatten()
    }

    /// Cancels every job, fails the waiting saves and wakes every waiter.
    pub(crate) fn close(&self) {
        self.closed.store(true, Ordering::SeqCst);
        let mut g = lock(&self.inner);
        if let Some((_, c)) = &g.exact {
            c.store(true, Ordering::SeqCst);
        }
        if let Some((_, c)) = &g.running {
            c.store(true, Ordering::SeqCst);
        }
        for j in g.saves.drain(..) {
            j.cancel.store(true, Ordering::SeqCst);
            let _ = j.reply.send(Err(err("the save was cancelled: the viewer is shutting down")));
        }
        drop(g);
        self.frame_wake.notify_all();
        self.save_wake.notify_all();
        self.frames.send_modify(|_| {});
    }

    fn send_frame(&self, f: Frame) {
        self.frames.send_replace(Some(Arc::new(f)));
    }
}

/// Starts both lanes' threads (each holds the viewer until it is closed).
pub(crate) fn start(viewer: &Arc<Viewer>) -> std::io::Result<()> {
    let v = Arc::clone(viewer);
    std::thread::Builder::new().name("raysplit-view-frames".into()).spawn(move || frame_lane(&v))?;
    let v = Arc::clone(viewer);
    std::thread::Builder::new().name("raysplit-view-saves".into()).spawn(move || save_lane(&v))?;
    Ok(())
}

/// For each new state a preview, then (unless a newer state came) the exact frame.
fn frame_lane(v: &Viewer) {
    let s = &v.sched;
    let mut done = 0u64;
    let mut frame_id = 0u64;
    // Preview pixels rendered per second (a running estimate): previews are sized to take
    // about PREVIEW_SECONDS, so they keep up with a drag on any machine and scene.
    let mut rate: Option<f64> = None;
    loop {
        {
            let mut g = lock(&s.inner);
            while g.latest == done && !s.is_closed() {
                g = s.frame_wake.wait(g).unwrap_or_else(std::sync::PoisonError::into_inner);
            }
        }
        if s.is_closed() {
            return;
        }
        let st = v.current();
        done = st.version;
        let exact_cancel = Arc::new(AtomicBool::new(false));
        {
            let mut g = lock(&s.inner);
            // A state newer than the one taken: its exact frame is stale before it starts.
            if g.latest > st.version {
                exact_cancel.store(true, Ordering::SeqCst);
            }
            g.exact = Some((st.version, Arc::clone(&exact_cancel)));
        }
        let most = v.preview_pixels.load(Ordering::SeqCst);
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let budget = rate.map_or(most, |r| ((r * PREVIEW_SECONDS) as usize).clamp(MIN_PREVIEW_PIXELS.min(most), most));
        if let Some((c, o)) = preview(&st.cam, &st.opts, budget) {
            let start = Instant::now();
            let rays = AtomicUsize::new(0);
            let cancel = AtomicBool::new(false);
            let give_way = |n: usize, _total: usize| {
                rays.store(n, Ordering::Relaxed);
                let t = start.elapsed();
                if t > PREVIEW_LIMIT || (t > PREVIEW_PATIENCE && s.latest() > st.version) || s.is_closed() {
                    cancel.store(true, Ordering::Relaxed);
                }
            };
            let ctrl = RenderControl { cancel: Some(&cancel), progress: Some(&give_way) };
            let r = v.render(st.crop, &st.tf, &c, &o, &ctrl);
            let secs = start.elapsed().as_secs_f64();
            match r {
                Ok(img) => {
                    #[allow(clippy::cast_precision_loss)]
                    let r = (c.width() * c.height()) as f64 / secs.max(1e-4);
                    rate = Some(rate.map_or(r, |old| 0.5 * old + 0.5 * r));
                    frame_id += 1;
                    let png = raysplit_io::image::encode_png(&img, false, st.background, &[], true).unwrap_or_default();
                    let status = status(false, &o, &c, secs);
                    s.send_frame(Frame { id: frame_id, version: st.version, exact: false, png, status });
                }
                Err(raysplit::Error::Cancelled) => {
                    // The rate it reached sizes the next preview.
                    #[allow(clippy::cast_precision_loss)]
                    let r = rays.load(Ordering::Relaxed).max(1) as f64 / secs.max(1e-4);
                    rate = Some(rate.map_or(r, |old| old.min(r)));
                }
                Err(e) => {
                    frame_id += 1;
                    s.send_frame(error_frame(frame_id, st.version, &e));
                    continue;
                }
            }
            if s.is_closed() || s.latest() > st.version {
                continue;
            }
        }
        let start = Instant::now();
        let ctrl = RenderControl { cancel: Some(&exact_cancel), progress: None };
        match v.render(st.crop, &st.tf, &st.cam, &st.opts, &ctrl) {
            Ok(img) => {
                let secs = start.elapsed().as_secs_f64();
                frame_id += 1;
                let png = raysplit_io::image::encode_png(&img, false, st.background, &[], true).unwrap_or_default();
                let status = status(true, &st.opts, &st.cam, secs);
                *lock(&s.last_exact) = Some((st.version, Arc::new(img)));
                s.send_frame(Frame { id: frame_id, version: st.version, exact: true, png, status });
            }
            Err(raysplit::Error::Cancelled) => {}
            Err(e) => {
                frame_id += 1;
                s.send_frame(error_frame(frame_id, st.version, &e));
            }
        }
    }
}

/// The frame a failed render leaves: no image, its status naming the error. (States are
/// checked when they are accepted; what is left is what only a render finds.)
fn error_frame(id: u64, version: u64, e: &raysplit::Error) -> Frame {
    Frame { id, version, exact: true, png: Vec::new(), status: format!("error: {e}") }
}

/// Saves one at a time, oldest first; jobs whose clients hung up are skipped.
fn save_lane(v: &Viewer) {
    let s = &v.sched;
    loop {
        let job = {
            let mut g = lock(&s.inner);
            loop {
                if s.is_closed() {
                    return;
                }
                match g.saves.pop_front() {
                    Some(j) if j.cancel.load(Ordering::SeqCst) => {}
                    Some(j) => {
                        g.running = Some((j.client.clone(), Arc::clone(&j.cancel)));
                        break j;
                    }
                    None => g = s.save_wake.wait(g).unwrap_or_else(std::sync::PoisonError::into_inner),
                }
            }
        };
        let ctrl = RenderControl { cancel: Some(&job.cancel), progress: None };
        // Its own pool (the core keeps a pool per thread count, apart from the global one the
        // frame lane uses): a save queued behind a long exact frame would otherwise wait for
        // it, and so would its cancellation. The image does not depend on the thread count.
        let mut opts = job.st.opts.clone();
        opts.threads = Some(std::thread::available_parallelism().map_or(2, std::num::NonZero::get));
        let cached = lock(&s.last_exact).as_ref().filter(|(ver, _)| *ver == job.st.version).map(|(_, i)| Arc::clone(i));
        let st = &job.st;
        let out = match job.want {
            Want::Png => v.encode_save(st, &opts, cached.as_deref(), &ctrl).map(Output::Png),
            Want::Image => match cached {
                Some(img) => Ok(Output::Image(img)),
                None => {
                    v.render(st.crop, &st.tf, &st.cam, &opts, &ctrl).map(|i| Output::Image(Arc::new(i))).map_err(err)
                }
            },
        };
        let _ = job.reply.send(out);
        lock(&s.inner).running = None;
    }
}

/// The preview of a frame: the size divided by the smallest whole factor that brings it to
/// at most `pixels`, ε at least [`PREVIEW_TOLERANCE`], `reference` previewed by `split`;
/// `None` when the frame itself is that small.
fn preview(cam: &Camera, opts: &RenderOptions, pixels: usize) -> Option<(Camera, RenderOptions)> {
    let (w, h) = (cam.width(), cam.height());
    if w * h <= pixels {
        return None;
    }
    let mut d = 2;
    while (w / d).max(1) * (h / d).max(1) > pixels {
        d += 1;
    }
    let c = cam.with_size((w / d).max(1), (h / d).max(1)).ok()?;
    let mut o = opts.clone();
    if o.method == Method::Reference {
        o.method = Method::Split;
    }
    o.tolerance = o.tolerance.max(PREVIEW_TOLERANCE);
    Some((c, o))
}

fn status(exact: bool, o: &RenderOptions, c: &Camera, secs: f64) -> String {
    let what = match o.method {
        Method::Stepping => format!("stepping {} voxel", o.step),
        Method::Reference => "reference".to_string(),
        m => format!("{} ε {:.0e}", m.name(), o.tolerance),
    };
    let time = if secs < 1.0 { format!("{:.0} ms", secs * 1e3) } else { format!("{secs:.2} s") };
    format!("{}: {what}, {}×{}, {time}", if exact { "exact" } else { "preview" }, c.width(), c.height())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PREVIEW_PIXELS;

    #[test]
    fn previews_divide_the_size_and_loosen_epsilon() {
        let vol = raysplit::marschner_lobb(9, 6.0, 0.25).unwrap_or_else(|e| panic!("{e}"));
        let cam = Camera::orbit(vol.bounds(), 30.0, 25.0, None, 45.0, 1024, 768).unwrap_or_else(|e| panic!("{e}"));
        let opts = RenderOptions { method: Method::Reference, tolerance: 1e-5, ..RenderOptions::default() };
        let Some((c, o)) = preview(&cam, &opts, PREVIEW_PIXELS) else { panic!("no preview") };
        // 1024×768 / 4 = 256×192 is the first whole factor within 65536 pixels.
        assert_eq!((c.width(), c.height()), (256, 192));
        assert_eq!((o.method, o.tolerance), (Method::Split, PREVIEW_TOLERANCE));
        assert_eq!(c.eye(), cam.eye());
        let small = cam.with_size(200, 100).unwrap_or_else(|e| panic!("{e}"));
        assert!(preview(&small, &opts, PREVIEW_PIXELS).is_none());
    }

    #[test]
    fn only_a_newer_state_cancels_the_exact_frame() {
        // The frame lane can take up a state between its swap and the swapper's call to
        // `state_changed`: that call must not cancel the frame of the very state it announces
        // (the frame would never come: nothing newer follows to restart it).
        let s = Scheduler::new();
        let flag = Arc::new(AtomicBool::new(false));
        lock(&s.inner).exact = Some((5, Arc::clone(&flag)));
        s.state_changed(5);
        assert!(!flag.load(Ordering::SeqCst));
        s.state_changed(6);
        assert!(flag.load(Ordering::SeqCst));
    }

    #[test]
    fn saves_are_limited_per_client_and_in_all_and_a_dropped_ticket_cancels() {
        let s = Scheduler::new();
        let vol = raysplit::marschner_lobb(9, 6.0, 0.25).unwrap_or_else(|e| panic!("{e}"));
        let scene = raysplit_io::Scene::default_scene();
        let st = Arc::new(
            crate::build(
                &vol,
                &crate::AutoSource { counts: vec![], range: (0.0, 1.0), bounds: vol.bounds() },
                std::path::Path::new("."),
                &serde_json::json!({}),
                &scene.normalized(&vol).unwrap_or_else(|e| panic!("{e}")),
                1,
            )
            .unwrap_or_else(|e| panic!("{e}")),
        );
        // No lane runs here: the jobs stay queued.
        let a = s.submit(Arc::clone(&st), Want::Png, Some("a".into())).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.submit(Arc::clone(&st), Want::Png, Some("a".into())).err(), Some(SaveRefused::Busy));
        let mut others: Vec<Ticket> = (0..SAVE_QUEUE - 1)
            .map(|i| s.submit(Arc::clone(&st), Want::Png, Some(format!("c{i}"))).unwrap_or_else(|e| panic!("{e}")))
            .collect();
        assert_eq!(s.submit(Arc::clone(&st), Want::Png, Some("late".into())).err(), Some(SaveRefused::Full));
        // A client that hangs up frees its place, and its job is marked cancelled.
        let flag = Arc::clone(&a.cancel);
        drop(a);
        assert!(flag.load(Ordering::SeqCst));
        let again = s.submit(Arc::clone(&st), Want::Png, Some("a".into()));
        assert!(again.is_ok());
        s.close();
        assert_eq!(s.submit(st, Want::Png, None).err(), Some(SaveRefused::Closed));
        // Closing answers every waiting job.
        let t = others.pop().unwrap_or_else(|| panic!("no ticket"));
        assert!(t.wait_blocking().is_err());
    }
}
