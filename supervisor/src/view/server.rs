//! `supervisor serve`: the web server (axum on tokio) of the browser view.
//!
//! Pages and assets are embedded in the binary; nothing is fetched from elsewhere. The
//! API (documented in docs/view.md) answers JSON; the live stream is server-sent events,
//! at most [`LIVE_FPS`] a second, each the newest tick's scene: a slow page skips ticks,
//! it never slows the run, which does not know the server exists (the server only reads
//! the run's files, see [`super::runs`]).
//!
//! Who may ask: a request whose `Host` is a name must name `localhost` or a host given
//! with `--allow-host` (an address is fine), so a page elsewhere cannot reach the server
//! through DNS rebinding. What it costs: two worker threads and at most
//! [`FILE_THREADS`] threads reading files; at most [`IN_FLIGHT`] answers being computed
//! or sent at once (others wait) and [`MAX_LIVE`] live streams (others get 503), each
//! answer bounded by the readers' caps; connections bounded and idle ones closed
//! ([`super::listener`]). Every refusal is a 4xx (or 503) with
//! `{"error": "..."}`, axum's own rejections included.

use super::refusal::{refuse, Refusal};
use super::runs::{check_trail, scene_of, Runs};
use crate::observe::run_dir::RunDir;
use crate::usage::UsageError;
use anyhow::{Context, Result};
use axum::body::Body;
use axum::extract::{Path as UrlPath, Query, Request, State};
use axum::http::{header, StatusCode};
use axum::middleware::{self, Next};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use clap::Args;
use futures_util::StreamExt;
use serde::Deserialize;
use std::convert::Infallible;
use std::io::Write;
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::Semaphore;

/// Scenes a second the live stream sends at most.
pub const LIVE_FPS: u64 = 20;
/// Threads reading files at most.
pub const FILE_THREADS: usize = 4;
/// Answers (other than live streams) computed or being sent at once at most.
pub const IN_FLIGHT: usize = 16;
/// Live streams open at once at most.
pub const MAX_LIVE: usize = 32;

const INDEX_HTML: &str = include_str!("assets/index.html");
const RUN_HTML: &str = include_str!("assets/run.html");
const VIEW_JS: &str = include_str!("assets/view.js");
const STYLE_CSS: &str = include_str!("assets/style.css");

/// `supervisor serve` flags.
#[derive(Args, Debug, Clone)]
pub struct ServeArgs {
    /// Address to listen on (port 0 picks a free one; the address is printed); anything
    /// but a loopback address is reachable from the network.
    #[arg(long, value_name = "ADDR", default_value = crate::scenario::SERVE_ADDR)]
    pub listen: SocketAddr,
    /// Folder of run folders to serve.
    #[arg(long, value_name = "DIR", default_value = "runs")]
    pub runs: PathBuf,
    /// A host name the browser may use besides localhost and addresses, e.g. the
    /// machine's name when listening beyond loopback (repeat for several).
    #[arg(long, value_name = "NAME")]
    pub allow_host: Vec<String>,
}

struct App {
    runs: Runs,
    hosts: Vec<String>,
    in_flight: Arc<Semaphore>,
    live: Arc<Semaphore>,
}

type Shared = Arc<App>;

impl IntoResponse for Refusal {
    fn into_response(self) -> Response {
        let status = StatusCode::from_u16(self.status).unwrap_or(StatusCode::BAD_REQUEST);
        (status, Json(serde_json::json!({"error": self.message}))).into_response()
    }
}

/// Runs blocking file work on the (bounded) file threads.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, Refusal> + Send + 'static,
) -> Result<T, Refusal> {
    tokio::task::spawn_blocking(f)
        .await
        .unwrap_or_else(|_| Err(refuse(500, "request failed")))
}

#[derive(Deserialize)]
struct TicksQuery {
    from: Option<u64>,
    to: Option<u64>,
}

#[derive(Deserialize)]
struct SceneQuery {
    tick: Option<u64>,
    trail: Option<u64>,
}

#[derive(Deserialize)]
struct PageQuery {
    cursor: Option<u64>,
    limit: Option<usize>,
}

/// The host part of a `Host` header (`name`, `name:port`, `[v6]:port`), lower case.
fn host_name(host: &str) -> Option<String> {
    let host = host.trim();
    let name = if let Some(rest) = host.strip_prefix('[') {
        &rest[..rest.find(']')?]
    } else {
        match host.rsplit_once(':') {
            Some((n, port)) if port.chars().all(|c| c.is_ascii_digit()) => n,
            _ => host,
        }
    };
    let name = name.trim_end_matches('.').to_ascii_lowercase();
    (!name.is_empty()).then_some(name)
}

/// Whether a request naming `host` may be answered: an address (DNS rebinding needs a
/// name), `localhost`, or a name given with `--allow-host`.
fn host_allowed(host: &str, allowed: &[String]) -> bool {
    host.parse::<IpAddr>().is_ok()
        || host == "localhost"
        || host.ends_with(".localhost")
        || allowed.iter().any(|a| a == host)
}

async fn check_host(State(app): State<Shared>, req: Request, next: Next) -> Response {
    let host = req
        .headers()
        .get(header::HOST)
        .and_then(|h| h.to_str().ok())
        .or(req.uri().host())
        .and_then(host_name);
    match host {
        Some(h) if host_allowed(&h, &app.hosts) => next.run(req).await,
        Some(h) => refuse(
            403,
            format!(
                "host {h:?} is not served: use localhost or an address, or start the server \
                 with --allow-host {h}"
            ),
        )
        .into_response(),
        None => refuse(400, "the request names no host").into_response(),
    }
}

/// Every answer but a live stream holds one of [`IN_FLIGHT`] permits until its body is
/// sent, so slow readers cannot pile up answers in memory.
async fn limit_in_flight(State(app): State<Shared>, req: Request, next: Next) -> Response {
    if req.uri().path().ends_with("/live") {
        return next.run(req).await;
    }
    let Ok(permit) = app.in_flight.clone().acquire_owned().await else {
        return refuse(503, "shutting down").into_response();
    };
    let (parts, body) = next.run(req).await.into_parts();
    let body = Body::from_stream(body.into_data_stream().map(move |chunk| {
        let _held = &permit;
        chunk
    }));
    Response::from_parts(parts, body)
}

/// Any 4xx or 5xx that is not JSON yet (axum's rejections: a bad query string or path,
/// a method other than GET) becomes `{"error": "..."}` with its text.
async fn json_errors(req: Request, next: Next) -> Response {
    let res = next.run(req).await;
    let status = res.status();
    let is_json = res
        .headers()
        .get(header::CONTENT_TYPE)
        .is_some_and(|v| v.as_bytes().starts_with(b"application/json"));
    if !(status.is_client_error() || status.is_server_error()) || is_json {
        return res;
    }
    let text = axum::body::to_bytes(res.into_body(), 4096)
        .await
        .map(|b| String::from_utf8_lossy(&b).trim().to_string())
        .unwrap_or_default();
    let message = match (text.is_empty(), status) {
        (true, StatusCode::METHOD_NOT_ALLOWED) => {
            "method not allowed: the server answers GET only".to_string()
        }
        (true, s) => s.canonical_reason().unwrap_or("refused").to_lowercase(),
        (false, _) => text,
    };
    refuse(status.as_u16(), message).into_response()
}

/// The app: pages, assets and the API over `runs`, for requests naming a host allowed by
/// `allow_host` (see [`host_allowed`]).
pub fn router(runs: Runs, allow_host: &[String]) -> Router {
    let app: Shared = Arc::new(App {
        runs,
        hosts: allow_host.iter().filter_map(|h| host_name(h)).collect(),
        in_flight: Arc::new(Semaphore::new(IN_FLIGHT)),
        live: Arc::new(Semaphore::new(MAX_LIVE)),
    });
    let asset = |body: &'static str, kind: &'static str| {
        move || async move { ([(header::CONTENT_TYPE, kind)], body) }
    };
    Router::new()
        .route("/", get(|| async { Html(INDEX_HTML) }))
        .route(
            "/runs/{id}",
            get(
                |State(a): State<Shared>, UrlPath(id): UrlPath<String>| async move {
                    blocking(move || a.runs.dir(&id).map(|_| Html(RUN_HTML))).await
                },
            ),
        )
        .route(
            "/assets/view.js",
            get(asset(VIEW_JS, "text/javascript; charset=utf-8")),
        )
        .route(
            "/assets/style.css",
            get(asset(STYLE_CSS, "text/css; charset=utf-8")),
        )
        .route(
            "/api/runs",
            get(|State(a): State<Shared>| async move {
                blocking(move || Ok(Json(a.runs.list()))).await
            }),
        )
        .route(
            "/api/runs/{id}",
            get(
                |State(a): State<Shared>, UrlPath(id): UrlPath<String>| async move {
                    blocking(move || a.runs.meta(&id).map(Json)).await
                },
            ),
        )
        .route(
            "/api/runs/{id}/ticks",
            get(
                |State(a): State<Shared>,
                 UrlPath(id): UrlPath<String>,
                 Query(q): Query<TicksQuery>| async move {
                    let from = q.from.unwrap_or(0);
                    let to = q.to.unwrap_or(from);
                    blocking(move || a.runs.ticks(&id, from, to).map(Json)).await
                },
            ),
        )
        .route(
            "/api/runs/{id}/scene",
            get(
                |State(a): State<Shared>,
                 UrlPath(id): UrlPath<String>,
                 Query(q): Query<SceneQuery>| async move {
                    blocking(move || a.runs.scene(&id, q.tick, q.trail.unwrap_or(0)).map(Json))
                        .await
                },
            ),
        )
        .route(
            "/api/runs/{id}/metrics",
            get(
                |State(a): State<Shared>,
                 UrlPath(id): UrlPath<String>,
                 Query(q): Query<PageQuery>| { table(a, id, RunDir::METRICS, q) },
            ),
        )
        .route(
            "/api/runs/{id}/events",
            get(
                |State(a): State<Shared>,
                 UrlPath(id): UrlPath<String>,
                 Query(q): Query<PageQuery>| { table(a, id, RunDir::EVENTS, q) },
            ),
        )
        .route("/api/runs/{id}/live", get(live))
        .fallback(|| async { refuse(404, "no such page") })
        .layer(middleware::from_fn(json_errors))
        .layer(middleware::from_fn_with_state(app.clone(), limit_in_flight))
        .layer(middleware::from_fn_with_state(app.clone(), check_host))
        .with_state(app)
}

/// A page of a run's CSV file `name`.
async fn table(
    a: Shared,
    id: String,
    name: &'static str,
    q: PageQuery,
) -> Result<Json<serde_json::Value>, Refusal> {
    let limit = q.limit.unwrap_or(super::table::MAX_ROWS);
    blocking(move || a.runs.table(&id, name, q.cursor, limit).map(Json)).await
}

/// Server-sent events: `scene` with the newest tick's scene whenever there is a newer
/// one (at most [`LIVE_FPS`] a second), then `end` once the recording is complete or the
/// run is no longer live and nothing new was written.
async fn live(
    State(a): State<Shared>,
    UrlPath(id): UrlPath<String>,
    Query(q): Query<SceneQuery>,
) -> Result<Sse<impl futures_util::Stream<Item = Result<SseEvent, Infallible>>>, Refusal> {
    let trail = q.trail.unwrap_or(0);
    check_trail(trail)?;
    let permit = a.live.clone().try_acquire_owned().map_err(|_| {
        refuse(
            503,
            format!("{MAX_LIVE} live streams are open already; close one and retry"),
        )
    })?;
    {
        let (a, id) = (a.clone(), id.clone());
        blocking(move || a.runs.with_source(&id, |_, _| Ok(()))).await?;
    }
    let stream = futures_util::stream::unfold(
        (a, id, None::<u64>, false, permit),
        move |(a, id, sent, done, permit)| async move {
            if done {
                return None;
            }
            loop {
                // A fresh wait each time: an interval made here would fire at once.
                tokio::time::sleep(Duration::from_millis(1000 / LIVE_FPS)).await;
                let (a2, id2) = (a.clone(), id.clone());
                let next = blocking(move || {
                    a2.runs.with_source(&id2, |src, live| {
                        let newest = src.last_tick();
                        let over = src.finished() || !live;
                        if newest.is_some() && newest != sent {
                            scene_of(src, newest, trail).map(|s| (Some(s), over))
                        } else {
                            Ok((None, over))
                        }
                    })
                })
                .await;
                match next {
                    Ok((Some(scene), _)) => {
                        let t = scene.tick;
                        let ev = SseEvent::default()
                            .event("scene")
                            .json_data(&scene)
                            .unwrap_or_default();
                        return Some((Ok(ev), (a, id, Some(t), false, permit)));
                    }
                    Ok((None, true)) | Err(_) => {
                        let ev = SseEvent::default().event("end").data("end");
                        return Some((Ok(ev), (a, id, sent, true, permit)));
                    }
                    Ok((None, false)) => {}
                }
            }
        },
    );
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}

/// A listening socket, bound before anything else is done so that a busy port is bad
/// input with nothing written.
pub struct Bound {
    listener: std::net::TcpListener,
    /// The address bound (port 0 resolved).
    pub addr: SocketAddr,
}

/// Binds `addr` for the server; errors name `flag` (`--listen`, or `--serve` for `run`).
pub fn bind(addr: SocketAddr, flag: &str) -> Result<Bound, UsageError> {
    let listener = std::net::TcpListener::bind(addr)
        .map_err(|e| UsageError(format!("{flag} {addr}: {e}; nothing was written")))?;
    let addr = listener
        .local_addr()
        .map_err(|e| UsageError(format!("{flag} {addr}: {e}")))?;
    listener
        .set_nonblocking(true)
        .map_err(|e| UsageError(format!("{flag} {addr}: {e}")))?;
    Ok(Bound { listener, addr })
}

/// The warning for an address beyond loopback, if it is one.
pub fn exposure_warning(addr: SocketAddr, what: &str) -> Option<String> {
    (!addr.ip().is_loopback()).then(|| {
        format!(
            "warning: serving {what} on {addr}, which is not a loopback address: anyone who can \
             reach it can read them (host names other than localhost need --allow-host)"
        )
    })
}

/// A server running on its own thread until dropped.
pub struct Server {
    /// The address it listens on.
    pub addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    /// Serves `runs` on `bound` to requests naming an allowed host.
    pub fn start(runs: Runs, bound: Bound, allow_host: &[String]) -> Result<Self> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .max_blocking_threads(FILE_THREADS)
            .thread_name("web-view")
            .enable_all()
            .build()
            .context("starting the web server's runtime")?;
        let addr = bound.addr;
        let listener = {
            let _in = rt.enter();
            tokio::net::TcpListener::from_std(bound.listener)
                .context("handing the socket to the web server")?
        };
        let app = router(runs, allow_host);
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::Builder::new()
            .name("web-view".into())
            .spawn(move || {
                let served = rt.block_on(async move {
                    axum::serve(super::listener::Bounded::new(listener), app)
                        .with_graceful_shutdown(async {
                            let _ = rx.await;
                        })
                        .await
                });
                if let Err(e) = served {
                    tracing::error!("web server: {e}");
                }
                rt.shutdown_timeout(Duration::from_secs(1));
            })?;
        Ok(Self {
            addr,
            stop: Some(tx),
            thread: Some(thread),
        })
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// `supervisor serve`: serves until SIGINT/SIGTERM; exit 0.
pub fn main(args: &ServeArgs, stop: &AtomicBool) -> Result<u8> {
    let runs = Runs::new(&args.runs).map_err(|e| {
        UsageError(format!(
            "--runs {}: {e} (run `supervisor run` first, or pass --runs DIR)",
            args.runs.display()
        ))
    })?;
    for h in &args.allow_host {
        if host_name(h).is_none_or(|n| n.contains(['/', ' ', '@'])) {
            return Err(UsageError(format!("--allow-host {h:?}: not a host name")).into());
        }
    }
    let bound = bind(args.listen, "--listen")?;
    let server = Server::start(runs, bound, &args.allow_host)?;
    if let Some(w) = exposure_warning(
        server.addr,
        &format!("the runs under {}", args.runs.display()),
    ) {
        eprintln!("{w}");
    }
    let mut out = std::io::stdout();
    writeln!(
        out,
        "serving {} on http://{}/ (Ctrl-C stops)",
        args.runs.display(),
        server.addr
    )?;
    out.flush()?;
    while !stop.load(Ordering::Relaxed) {
        std::thread::park_timeout(Duration::from_millis(100));
    }
    drop(server);
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_need_allowing_addresses_do_not() {
        assert_eq!(host_name("127.0.0.1:8080").as_deref(), Some("127.0.0.1"));
        assert_eq!(host_name("[::1]:80").as_deref(), Some("::1"));
        assert_eq!(
            host_name("Attacker.Example.:80").as_deref(),
            Some("attacker.example")
        );
        assert_eq!(host_name(""), None);
        let allowed = vec!["box.lan".to_string()];
        for ok in ["127.0.0.1", "::1", "10.1.2.3", "localhost", "box.lan"] {
            assert!(host_allowed(ok, &allowed), "{ok}");
        }
        for bad in ["attacker.example", "127.0.0.1.nip.io", "lan"] {
            assert!(!host_allowed(bad, &allowed), "{bad}");
        }
    }
}
