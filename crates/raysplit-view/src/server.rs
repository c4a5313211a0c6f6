//! The HTTP side: request guards (Host, token, Origin), the page and script, the scene API,
//! frames by long polling, Save PNG through the scheduler's save lane; connections with a
//! header-read and an idle timeout, a cap on their number, and a shutdown that ends within a
//! second whatever is in flight.

use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::body::{Body, Bytes};
use axum::extract::{Query, Request, State};
use axum::http::{header, HeaderValue, Method, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;

use crate::scheduler::{Output, SaveRefused, Want};
use crate::Viewer;

const PAGE: &str = include_str!("../assets/index.html");
/// The viewer's front end: one ES module, the page's and the notebook widget's.
pub const SCRIPT: &str = include_str!("../assets/viewer.js");
/// The viewer's controls (the page's body, the widget's contents).
pub const MARKUP: &str = include_str!("../assets/viewer.html");
/// Their style sheet (scoped to `.raysplit`).
pub const STYLE: &str = include_str!("../assets/viewer.css");

/// How long a frame request waits for a new frame before answering 204.
const POLL: Duration = Duration::from_secs(20);
/// A client must send a request's headers within this.
pub const HEADER_TIMEOUT: Duration = Duration::from_secs(10);
/// A connection with no request in flight and no byte moved for this long is closed (longer
/// than a frame poll, which moves nothing while it waits).
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(60);
/// Connections open at once; more are closed as they come.
pub const MAX_CONNECTIONS: usize = 256;
/// How long shutdown waits for requests in flight (frame polls and saves are cancelled first).
const SHUTDOWN_GRACE: Duration = Duration::from_millis(800);

/// Where and how to serve.
pub struct ServeOptions {
    /// Address to bind (loopback unless the user asks otherwise).
    pub host: String,
    /// Port; 0 picks a free one.
    pub port: u16,
    /// The session token every request must carry; `None` draws a random one.
    pub token: Option<String>,
}

/// A server that is listening.
pub struct Served {
    /// The bound address.
    pub addr: SocketAddr,
    /// The session token.
    pub token: String,
    /// The page's address, token included.
    pub url: String,
}

/// What a request must name: the Host header's names, the port, the token.
struct Guard {
    token: String,
    port: u16,
    /// Host names a request may name (lower case, IPv6 in brackets).
    hosts: Vec<String>,
    /// Bound to every address: any IP literal is a name of this machine (no DNS, so no
    /// rebinding).
    any_ip: bool,
    csp: String,
}

#[derive(Clone)]
struct App {
    viewer: Arc<Viewer>,
    guard: Arc<Guard>,
}

/// The peer of a request's connection.
#[derive(Clone, Copy)]
struct Peer(SocketAddr);

/// A random token: 128 bits from the standard library's per-process random hash keys, mixed
/// with the time and a counter.
fn random_token() -> String {
    use std::hash::{BuildHasher, Hasher};
    let mut out = String::with_capacity(32);
    for i in 0..2u64 {
        let mut h = std::collections::hash_map::RandomState::new().build_hasher();
        h.write_u64(i);
        h.write_u128(std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos()));
        out.push_str(&format!("{:016x}", h.finish()));
    }
    out
}

/// `name` as the Host header writes it (IPv6 literals in brackets), lower case.
fn host_form(name: &str) -> String {
    let n = name.trim_start_matches('[').trim_end_matches(']').to_ascii_lowercase();
    if n.parse::<std::net::Ipv6Addr>().is_ok() {
        format!("[{n}]")
    } else {
        n
    }
}

impl Guard {
    fn new(token: String, host: &str, addr: SocketAddr) -> Guard {
        let mut hosts: Vec<String> = ["localhost", "127.0.0.1", "[::1]"].iter().map(|s| (*s).to_string()).collect();
        for h in [host_form(host), host_form(&addr.ip().to_string())] {
            if !hosts.contains(&h) {
                hosts.push(h);
            }
        }
        // The page may be framed by itself and by pages of this machine (Jupyter, a VS Code
        // notebook's webview), and by the host it was bound to; by nothing else.
        let mut ancestors = vec!["'self'".to_string()];
        for h in ["localhost", "127.0.0.1"].into_iter().map(str::to_string).chain([host_form(host)]) {
            if h.starts_with('[') || h == "0.0.0.0" {
                continue; // CSP host sources have no IPv6 or wildcard-address form
            }
            for scheme in ["http", "https"] {
                let s = format!("{scheme}://{h}:*");
                if !ancestors.contains(&s) {
                    ancestors.push(s);
                }
            }
        }
        ancestors.push("vscode-webview:".to_string());
        let csp = format!(
            "default-src 'self'; img-src 'self' blob: data:; style-src 'self' 'unsafe-inline'; script-src 'self'; \
             connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'none'; frame-ancestors {}",
            ancestors.join(" ")
        );
        Guard { token, port: addr.port(), hosts, any_ip: addr.ip().is_unspecified(), csp }
    }

    /// Whether `authority` (`name[:port]`) names this server.
    fn allows_authority(&self, authority: &str) -> bool {
        let (name, port) = match authority.rsplit_once(':') {
            Some((n, p)) if !p.contains(']') => (n, Some(p)),
            _ => (authority, None),
        };
        if port.is_some_and(|p| p.parse::<u16>().ok() != Some(self.port)) {
            return false;
        }
        let name = host_form(name);
        self.hosts.contains(&name)
            || (self.any_ip && name.trim_start_matches('[').trim_end_matches(']').parse::<IpAddr>().is_ok())
    }

    /// Whether `origin` (`scheme://authority`) is this server's own.
    fn allows_origin(&self, origin: &str) -> bool {
        origin.strip_prefix("http://").is_some_and(|a| a.contains(':') && self.allows_authority(a))
    }
}

/// Binds `opts.host:opts.port`, then serves `viewer` until `shutdown` resolves; then closes
/// the viewer (cancelling its renders, answering its frame polls) and returns within about a
/// second. `on_ready` is called once the socket listens (the CLI prints the address then).
pub async fn serve(
    viewer: Arc<Viewer>,
    opts: ServeOptions,
    on_ready: impl FnOnce(&Served),
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let token = opts.token.unwrap_or_else(random_token);
    let listener = tokio::net::TcpListener::bind((opts.host.as_str(), opts.port)).await?;
    let addr = listener.local_addr()?;
    let host = if addr.ip().is_unspecified() { "127.0.0.1".to_string() } else { addr.ip().to_string() };
    let host = if host.contains(':') { format!("[{host}]") } else { host };
    let served = Served { addr, url: format!("http://{host}:{}/?token={token}", addr.port()), token: token.clone() };
    on_ready(&served);
    let app = App { viewer: Arc::clone(&viewer), guard: Arc::new(Guard::new(token, &opts.host, addr)) };
    let router = Router::new()
        .route("/", get(page))
        .route("/viewer.js", get(script))
        .route("/api/scene", get(get_scene).put(put_scene))
        .route("/api/histogram", get(histogram))
        .route("/api/frame", get(frame))
        .route("/api/save.png", get(save_png))
        .fallback(|| async { (StatusCode::NOT_FOUND, "not found") })
        .layer(middleware::from_fn_with_state(app.clone(), check_request))
        .with_state(app);
    let slots = Arc::new(tokio::sync::Semaphore::new(MAX_CONNECTIONS));
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let mut conns = tokio::task::JoinSet::new();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            () = &mut shutdown => break,
            accepted = listener.accept() => {
                let (sock, peer) = match accepted {
                    Ok(a) => a,
                    // Out of descriptors and the like: wait instead of spinning.
                    Err(_) => {
                        tokio::time::sleep(Duration::from_millis(50)).await;
                        continue;
                    }
                };
                let Ok(slot) = Arc::clone(&slots).try_acquire_owned() else {
                    drop(sock);
                    continue;
                };
                let (router, stop) = (router.clone(), stop_rx.clone());
                conns.spawn(async move {
                    connection(sock, peer, router, stop).await;
                    drop(slot);
                });
            }
            Some(_) = conns.join_next(), if !conns.is_empty() => {}
        }
    }
    drop(listener);
    viewer.close();
    let _ = stop_tx.send(true);
    let _ = tokio::time::timeout(SHUTDOWN_GRACE, async { while conns.join_next().await.is_some() {} }).await;
    conns.abort_all();
    Ok(())
}

/// Reads and writes through to the socket, noting when a byte last moved.
struct Tracked {
    sock: tokio::net::TcpStream,
    epoch: Instant,
    last: Arc<AtomicU64>,
}

impl Tracked {
    fn touch(&self) {
        #[allow(clippy::cast_possible_truncation)]
        self.last.store(self.epoch.elapsed().as_millis() as u64, Ordering::Relaxed);
    }
}

impl tokio::io::AsyncRead for Tracked {
    fn poll_read(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
        buf: &mut tokio::io::ReadBuf<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        let before = buf.filled().len();
        let r = std::pin::Pin::new(&mut self.sock).poll_read(cx, buf);
        if buf.filled().len() > before {
            self.touch();
        }
        r
    }
}

impl tokio::io::AsyncWrite for Tracked {
    fn poll_write(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
        buf: &[u8],
    ) -> std::task::Poll<std::io::Result<usize>> {
        let r = std::pin::Pin::new(&mut self.sock).poll_write(cx, buf);
        if matches!(r, std::task::Poll::Ready(Ok(n)) if n > 0) {
            self.touch();
        }
        r
    }
    fn poll_flush(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        std::pin::Pin::new(&mut self.sock).poll_flush(cx)
    }
    fn poll_shutdown(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        std::pin::Pin::new(&mut self.sock).poll_shutdown(cx)
    }
}

/// Counts a request in flight while it lives.
struct InFlight(Arc<AtomicUsize>);
impl InFlight {
    fn new(n: &Arc<AtomicUsize>) -> InFlight {
        n.fetch_add(1, Ordering::SeqCst);
        InFlight(Arc::clone(n))
    }
}
impl Drop for InFlight {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Serves one connection: HTTP/1.1 with keep-alive, headers within [`HEADER_TIMEOUT`], closed
/// after [`IDLE_TIMEOUT`] without a request or a byte, and wound down when `stop` turns true.
/// A client that hangs up ends the connection (hyper sees the stream end even while a request
/// is in flight), which drops its request's future and so cancels what it waited for.
async fn connection(
    sock: tokio::net::TcpStream,
    peer: SocketAddr,
    router: Router,
    mut stop: tokio::sync::watch::Receiver<bool>,
) {
    let _ = sock.set_nodelay(true);
    let epoch = Instant::now();
    let last = Arc::new(AtomicU64::new(0));
    let busy = Arc::new(AtomicUsize::new(0));
    let io = hyper_util::rt::TokioIo::new(Tracked { sock, epoch, last: Arc::clone(&last) });
    let in_flight = Arc::clone(&busy);
    let service = hyper::service::service_fn(move |mut req: hyper::Request<hyper::body::Incoming>| {
        req.extensions_mut().insert(Peer(peer));
        let mut router = router.clone();
        let guard = InFlight::new(&in_flight);
        async move {
            let r = tower_service::Service::call(&mut router, req).await;
            drop(guard);
            r
        }
    });
    let conn = hyper::server::conn::http1::Builder::new()
        .timer(hyper_util::rt::TokioTimer::new())
        .header_read_timeout(HEADER_TIMEOUT)
        .serve_connection(io, service);
    tokio::pin!(conn);
    let mut stopping = false;
    loop {
        tokio::select! {
            _ = conn.as_mut() => return,
            changed = stop.changed(), if !stopping => {
                if changed.is_err() || *stop.borrow() {
                    stopping = true;
                    conn.as_mut().graceful_shutdown();
                }
            }
            () = tokio::time::sleep(Duration::from_secs(1)) => {
                let idle = epoch.elapsed().saturating_sub(Duration::from_millis(last.load(Ordering::Relaxed)));
                if busy.load(Ordering::SeqCst) == 0 && idle > IDLE_TIMEOUT {
                    return;
                }
            }
        }
    }
}

/// 403 for a Host header that does not name this server (DNS rebinding); then 401 without a
/// token, 403 with a wrong one; then 403 for a state change from a foreign page (`Origin`).
/// Every answer carries the page's security headers.
async fn check_request(State(app): State<App>, req: Request, next: Next) -> Response {
    let g = &app.guard;
    let host = req.headers().get(header::HOST).and_then(|v| v.to_str().ok());
    let mut r = match host {
        None => forbidden("no Host header: the viewer answers requests that name it"),
        Some(h) if !g.allows_authority(h) => forbidden(&format!(
            "Host {h:?} is not this viewer (it answers to {} on port {})",
            g.hosts.join(", "),
            g.port
        )),
        Some(_) => match token_of(&req) {
            None => (StatusCode::UNAUTHORIZED, "missing token").into_response(),
            Some(t) if !same(t.as_bytes(), g.token.as_bytes()) => {
                (StatusCode::FORBIDDEN, "wrong token").into_response()
            }
            Some(_) => {
                let changes = !matches!(*req.method(), Method::GET | Method::HEAD);
                let origin = req.headers().get(header::ORIGIN).map(|v| v.to_str().unwrap_or("?").to_string());
                match origin {
                    Some(o) if changes && !g.allows_origin(&o) => {
                        forbidden(&format!("a page of origin {o:?} may not change this viewer's state"))
                    }
                    _ => next.run(req).await,
                }
            }
        },
    };
    let h = r.headers_mut();
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    h.insert(header::REFERRER_POLICY, HeaderValue::from_static("no-referrer"));
    if let Ok(v) = HeaderValue::from_str(&g.csp) {
        h.insert(header::CONTENT_SECURITY_POLICY, v);
    }
    r
}

fn token_of(req: &Request) -> Option<String> {
    req.uri()
        .query()
        .unwrap_or("")
        .split('&')
        .find_map(|kv| kv.strip_prefix("token="))
        .map(str::to_string)
        .or_else(|| req.headers().get("x-raysplit-token").and_then(|v| v.to_str().ok()).map(str::to_string))
}

fn forbidden(msg: &str) -> Response {
    (StatusCode::FORBIDDEN, msg.to_string()).into_response()
}

/// Compares without stopping at the first difference.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

fn no_store(mut r: Response) -> Response {
    r.headers_mut().insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    r
}

fn json_response(v: &serde_json::Value) -> Response {
    no_store(([(header::CONTENT_TYPE, "application/json")], v.to_string()).into_response())
}

fn error_response(status: StatusCode, msg: impl std::fmt::Display) -> Response {
    let body = serde_json::json!({ "error": msg.to_string() });
    no_store((status, [(header::CONTENT_TYPE, "application/json")], body.to_string()).into_response())
}

fn client_error(msg: impl std::fmt::Display) -> Response {
    error_response(StatusCode::BAD_REQUEST, msg)
}

async fn page(State(app): State<App>) -> Response {
    // The page is the shell with the controls and their style put in once; the token per request.
    static SHELL: std::sync::LazyLock<String> =
        std::sync::LazyLock::new(|| PAGE.replace("{{STYLE}}", STYLE).replace("{{VIEWER}}", MARKUP));
    let html = SHELL.replace("{{TOKEN}}", &app.guard.token);
    no_store(([(header::CONTENT_TYPE, "text/html; charset=utf-8")], html).into_response())
}

async fn script() -> Response {
    no_store(([(header::CONTENT_TYPE, "text/javascript; charset=utf-8")], SCRIPT).into_response())
}

async fn get_scene(State(app): State<App>, Query(q): Query<std::collections::HashMap<String, String>>) -> Response {
    let mut r = json_response(&app.viewer.scene());
    if q.contains_key("download") {
        r.headers_mut()
            .insert(header::CONTENT_DISPOSITION, HeaderValue::from_static("attachment; filename=\"scene.json\""));
    }
    r
}

async fn put_scene(State(app): State<App>, body: Bytes) -> Response {
    let patch: serde_json::Value = match serde_json::from_slice(&body) {
        Ok(v) => v,
        Err(e) => return client_error(format!("not JSON: {e}")),
    };
    // Cheap: builds the state (no voxel read) and wakes the scheduler.
    match app.viewer.update(&patch) {
        Ok((scene, version)) => {
            let mut r = json_response(&scene);
            r.headers_mut().insert("x-raysplit-version", HeaderValue::from(version));
            r
        }
        Err(e) => client_error(e),
    }
}

async fn histogram(State(app): State<App>) -> Response {
    json_response(app.viewer.histogram())
}

async fn frame(State(app): State<App>, Query(q): Query<std::collections::HashMap<String, String>>) -> Response {
    let after = match q.get("after").map(|a| a.parse::<u64>()) {
        None => 0,
        Some(Ok(a)) => a,
        Some(Err(_)) => return client_error("after: expected a frame number"),
    };
    let Some(f) = app.viewer.next_frame(after, POLL).await else {
        return no_store(StatusCode::NO_CONTENT.into_response());
    };
    let mut r = Response::new(Body::from(f.png.clone()));
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static("image/png"));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    h.insert("x-raysplit-frame", HeaderValue::from(f.id));
    h.insert("x-raysplit-version", HeaderValue::from(f.version));
    h.insert("x-raysplit-state", HeaderValue::from_static(if f.exact { "exact" } else { "preview" }));
    // Status text is UTF-8 (ε, ×): percent-encoded for the header.
    if let Ok(v) = HeaderValue::from_str(&percent_encode(&f.status)) {
        h.insert("x-raysplit-status", v);
    }
    r
}

fn percent_encode(s: &str) -> String {
    s.bytes()
        .map(|b| {
            if b.is_ascii_alphanumeric() || b" .,:-_()".contains(&b) {
                (b as char).to_string()
            } else {
                format!("%{b:02X}")
            }
        })
        .collect()
}

/// The exact PNG of the state at the time of the request, from the save lane. One save per
/// client at a time (the page names itself with `client=`; other clients are told apart by
/// their address), at most `SAVE_QUEUE` in all; a client that hangs up cancels its save.
async fn save_png(State(app): State<App>, req: Request) -> Response {
    let client = req
        .uri()
        .query()
        .unwrap_or("")
        .split('&')
        .find_map(|kv| kv.strip_prefix("client="))
        .map(str::to_string)
        .or_else(|| req.extensions().get::<Peer>().map(|p| p.0.ip().to_string()))
        .unwrap_or_default();
    let ticket = match app.viewer.sched.submit(app.viewer.current(), Want::Png, Some(client)) {
        Ok(t) => t,
        Err(refused) => {
            let status = if refused == SaveRefused::Busy {
                StatusCode::TOO_MANY_REQUESTS
            } else {
                StatusCode::SERVICE_UNAVAILABLE
            };
            let mut r = error_response(status, refused);
            r.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from_static("2"));
            return r;
        }
    };
    match ticket.wait().await {
        Ok(Output::Png(png)) => {
            let mut r = Response::new(Body::from(png));
            let h = r.headers_mut();
            h.insert(header::CONTENT_TYPE, HeaderValue::from_static("image/png"));
            h.insert(header::CONTENT_DISPOSITION, HeaderValue::from_static("attachment; filename=\"raysplit.png\""));
            no_store(r)
        }
        Ok(Output::Image(_)) => error_response(StatusCode::INTERNAL_SERVER_ERROR, "internal: an image for a PNG"),
        Err(e) if app.viewer.is_closed() => error_response(StatusCode::SERVICE_UNAVAILABLE, e),
        Err(e) => client_error(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A viewer whose exact frames and saves take seconds (the reference at 2048²: 7 s on two
    /// cores).
    fn slow_viewer() -> Arc<Viewer> {
        let vol = raysplit::marschner_lobb(64, 6.0, 0.25).unwrap_or_else(|e| panic!("{e}"));
        let mut scene = raysplit_io::Scene::default_scene().normalized(&vol).unwrap_or_else(|e| panic!("{e}"));
        scene["camera"] = serde_json::json!({"type": "orbit", "yaw": 40, "pitch": 20, "width": 2048, "height": 2048});
        scene["render"] = serde_json::json!({"method": "reference"});
        Viewer::from_json(vol, scene, ".".into(), serde_json::json!({}), crate::Backend::Cpu)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn a_client_that_hangs_up_cancels_its_save() {
        use std::io::Write;
        let viewer = slow_viewer();
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build();
        let rt = rt.unwrap_or_else(|e| panic!("{e}"));
        let (tx, rx) = std::sync::mpsc::channel();
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let v = Arc::clone(&viewer);
        let server = rt.spawn(async move {
            let opts = ServeOptions { host: "127.0.0.1".into(), port: 0, token: Some("t".into()) };
            serve(v, opts, |s| tx.send(s.addr).unwrap_or(()), async move {
                let _ = stopped.await;
            })
            .await
        });
        let addr = rx.recv_timeout(Duration::from_secs(10)).unwrap_or_else(|e| panic!("{e}"));
        let running = || viewer.sched.save_running();
        let mut sock = std::net::TcpStream::connect(addr).unwrap_or_else(|e| panic!("{e}"));
        let req = format!("GET /api/save.png?token=t&client=c HTTP/1.1\r\nHost: {addr}\r\n\r\n");
        sock.write_all(req.as_bytes()).unwrap_or_else(|e| panic!("{e}"));
        let t = Instant::now();
        while !running() && t.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(running(), "the save never started");
        drop(sock);
        let t = Instant::now();
        while running() && t.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(10));
        }
        // The render stops at its next tile: well before the seconds it would take (with
        // margin for a machine busy with other tests).
        assert!(!running(), "the save went on after its client left");
        assert!(t.elapsed() < Duration::from_secs(3), "{:?}", t.elapsed());
        let _ = stop.send(());
        let r = rt.block_on(server).unwrap_or_else(|e| panic!("{e}"));
        assert!(r.is_ok() && viewer.is_closed());
    }

    #[test]
    fn hosts_and_origins_name_this_server_or_nothing() {
        let addr: SocketAddr = "127.0.0.1:8123".parse().unwrap_or_else(|e| panic!("{e}"));
        let g = Guard::new("t".into(), "127.0.0.1", addr);
        for ok in ["127.0.0.1:8123", "localhost:8123", "LOCALHOST:8123", "[::1]:8123", "127.0.0.1", "localhost"] {
            assert!(g.allows_authority(ok), "{ok}");
        }
        for bad in ["evil.example:8123", "evil.example", "127.0.0.1:8124", "10.0.0.1:8123", "localhost.evil:8123", ""] {
            assert!(!g.allows_authority(bad), "{bad}");
        }
        assert!(g.allows_origin("http://127.0.0.1:8123") && g.allows_origin("http://localhost:8123"));
        for bad in
            ["null", "http://evil.example:8123", "https://127.0.0.1:8123", "http://127.0.0.1:9999", "http://127.0.0.1"]
        {
            assert!(!g.allows_origin(bad), "{bad}");
        }
        assert!(g.csp.contains("frame-ancestors 'self' http://localhost:*"), "{}", g.csp);
        // Bound to every address: IP literals name it, other names only if given.
        let any: SocketAddr = "0.0.0.0:8123".parse().unwrap_or_else(|e| panic!("{e}"));
        let g = Guard::new("t".into(), "0.0.0.0", any);
        assert!(g.allows_authority("192.0.2.7:8123") && !g.allows_authority("evil.example:8123"));
        let g = Guard::new("t".into(), "viz.lab", any);
        assert!(g.allows_authority("viz.lab:8123") && g.csp.contains("http://viz.lab:*"));
    }
}
