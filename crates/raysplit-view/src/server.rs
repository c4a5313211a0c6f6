//! The HTTP side: token check, page and script, scene API, frames by long polling, Save PNG.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use axum::body::{Body, Bytes};
use axum::extract::{Query, Request, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;

use crate::Viewer;

const PAGE: &str = include_str!("../assets/index.html");
const SCRIPT: &str = include_str!("../assets/viewer.js");

/// How long a frame request waits for a new frame before answering 204.
const POLL: Duration = Duration::from_secs(20);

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

#[derive(Clone)]
struct App {
    viewer: Arc<Viewer>,
    token: Arc<str>,
}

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

/// Binds `opts.host:opts.port`, then serves `viewer` until `shutdown` resolves. `on_ready` is
/// called once the socket listens (the CLI prints the address then).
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
    let app = App { viewer, token: token.into() };
    let router = Router::new()
        .route("/", get(page))
        .route("/viewer.js", get(script))
        .route("/api/scene", get(get_scene).put(put_scene))
        .route("/api/histogram", get(histogram))
        .route("/api/frame", get(frame))
        .route("/api/save.png", get(save_png))
        .fallback(|| async { (StatusCode::NOT_FOUND, "not found") })
        .layer(middleware::from_fn_with_state(app.clone(), check_token))
        .with_state(app);
    axum::serve(listener, router).with_graceful_shutdown(shutdown).await
}

/// 401 without a token, 403 with a wrong one; nothing else is served then.
async fn check_token(State(app): State<App>, req: Request, next: Next) -> Response {
    let given = req
        .uri()
        .query()
        .unwrap_or("")
        .split('&')
        .find_map(|kv| kv.strip_prefix("token="))
        .map(str::to_string)
        .or_else(|| req.headers().get("x-raysplit-token").and_then(|v| v.to_str().ok()).map(str::to_string));
    match given {
        None => (StatusCode::UNAUTHORIZED, "missing token").into_response(),
        Some(t) if !same(t.as_bytes(), app.token.as_bytes()) => (StatusCode::FORBIDDEN, "wrong token").into_response(),
        Some(_) => next.run(req).await,
    }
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

fn client_error(msg: impl std::fmt::Display) -> Response {
    let body = serde_json::json!({ "error": msg.to_string() });
    (StatusCode::BAD_REQUEST, [(header::CONTENT_TYPE, "application/json")], body.to_string()).into_response()
}

async fn page(State(app): State<App>) -> Response {
    let html = PAGE.replace("{{TOKEN}}", &app.token);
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

async fn save_png(State(app): State<App>) -> Response {
    let viewer = Arc::clone(&app.viewer);
    match tokio::task::spawn_blocking(move || viewer.save_png()).await {
        Ok(Ok(png)) => {
            let mut r = Response::new(Body::from(png));
            let h = r.headers_mut();
            h.insert(header::CONTENT_TYPE, HeaderValue::from_static("image/png"));
            h.insert(header::CONTENT_DISPOSITION, HeaderValue::from_static("attachment; filename=\"raysplit.png\""));
            no_store(r)
        }
        Ok(Err(e)) => client_error(e),
        Err(e) => (StatusCode::INTERNAL_SERVER_ERROR, e.to_string()).into_response(),
    }
}
