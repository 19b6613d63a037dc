//! `supervisor serve`: the web server (axum on tokio) of the browser view.
//!
//! Pages and assets are embedded in the binary; nothing is fetched from elsewhere. The
//! API (documented in docs/view.md) answers JSON; the live stream is server-sent events,
//! at most [`LIVE_FPS`] a second, each the newest tick's scene: a slow page skips ticks,
//! it never slows the run, which does not know the server exists (the server only reads
//! the run's files). Bad requests get a 4xx status and a message.

use super::runs::{csv_json, scene_of, Refusal, Runs};
use crate::usage::UsageError;
use anyhow::{Context, Result};
use axum::extract::{Path as UrlPath, Query, State};
use axum::http::{header, StatusCode};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use clap::Args;
use serde::Deserialize;
use std::convert::Infallible;
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Scenes a second the live stream sends at most.
pub const LIVE_FPS: u64 = 20;

const INDEX_HTML: &str = include_str!("assets/index.html");
const RUN_HTML: &str = include_str!("assets/run.html");
const VIEW_JS: &str = include_str!("assets/view.js");
const STYLE_CSS: &str = include_str!("assets/style.css");

/// `supervisor serve` flags.
#[derive(Args, Debug, Clone)]
pub struct ServeArgs {
    /// Address to listen on (port 0 picks a free one; the address is printed).
    #[arg(long, value_name = "ADDR", default_value = crate::scenario::SERVE_ADDR)]
    pub listen: SocketAddr,
    /// Folder of run folders to serve.
    #[arg(long, value_name = "DIR", default_value = "runs")]
    pub runs: PathBuf,
}

type Shared = Arc<Runs>;

impl IntoResponse for Refusal {
    fn into_response(self) -> Response {
        let status = StatusCode::from_u16(self.status).unwrap_or(StatusCode::BAD_REQUEST);
        (status, Json(serde_json::json!({"error": self.message}))).into_response()
    }
}

/// Runs blocking file work off the async threads.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, Refusal> + Send + 'static,
) -> Result<T, Refusal> {
    tokio::task::spawn_blocking(f).await.unwrap_or_else(|_| {
        Err(Refusal {
            status: 500,
            message: "request failed".into(),
        })
    })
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

/// The app: pages, assets and the API over the runs under `runs`.
pub fn router(runs: Shared) -> Router {
    let asset = |body: &'static str, kind: &'static str| {
        move || async move { ([(header::CONTENT_TYPE, kind)], body) }
    };
    Router::new()
        .route("/", get(|| async { Html(INDEX_HTML) }))
        .route("/runs/{id}", get(|| async { Html(RUN_HTML) }))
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
            get(
                |State(r): State<Shared>| async move { blocking(move || Ok(Json(r.list()))).await },
            ),
        )
        .route(
            "/api/runs/{id}",
            get(
                |State(r): State<Shared>, UrlPath(id): UrlPath<String>| async move {
                    blocking(move || r.meta(&id).map(Json)).await
                },
            ),
        )
        .route(
            "/api/runs/{id}/ticks",
            get(
                |State(r): State<Shared>,
                 UrlPath(id): UrlPath<String>,
                 Query(q): Query<TicksQuery>| async move {
                    let from = q.from.unwrap_or(0);
                    let to = q.to.unwrap_or(from);
                    blocking(move || r.ticks(&id, from, to).map(Json)).await
                },
            ),
        )
        .route(
            "/api/runs/{id}/scene",
            get(
                |State(r): State<Shared>,
                 UrlPath(id): UrlPath<String>,
                 Query(q): Query<SceneQuery>| async move {
                    blocking(move || r.scene(&id, q.tick, q.trail.unwrap_or(0)).map(Json)).await
                },
            ),
        )
        .route(
            "/api/runs/{id}/metrics",
            get(
                |State(r): State<Shared>, UrlPath(id): UrlPath<String>| async move {
                    blocking(move || csv_json(&r.dir(&id)?.join("metrics.csv")).map(Json)).await
                },
            ),
        )
        .route(
            "/api/runs/{id}/events",
            get(
                |State(r): State<Shared>, UrlPath(id): UrlPath<String>| async move {
                    blocking(move || csv_json(&r.dir(&id)?.join("events.csv")).map(Json)).await
                },
            ),
        )
        .route("/api/runs/{id}/live", get(live))
        .fallback(|| async {
            Refusal {
                status: 404,
                message: "no such page".into(),
            }
        })
        .with_state(runs)
}

/// Server-sent events: `scene` with the newest tick's scene whenever there is a newer
/// one (at most [`LIVE_FPS`] a second), then `end` when the recording is complete.
async fn live(
    State(r): State<Shared>,
    UrlPath(id): UrlPath<String>,
    Query(q): Query<SceneQuery>,
) -> Result<Sse<impl futures_util::Stream<Item = Result<SseEvent, Infallible>>>, Refusal> {
    let trail = q.trail.unwrap_or(0).min(super::runs::MAX_TRAIL);
    {
        let (r, id) = (r.clone(), id.clone());
        blocking(move || r.with_source(&id, |_| Ok(()))).await?;
    }
    let stream = futures_util::stream::unfold(
        (r, id, None::<u64>, false),
        move |(r, id, sent, done)| async move {
            if done {
                return None;
            }
            loop {
                // A fresh wait each time: an interval made here would fire at once.
                tokio::time::sleep(Duration::from_millis(1000 / LIVE_FPS)).await;
                let (r2, id2) = (r.clone(), id.clone());
                let next = blocking(move || {
                    r2.with_source(&id2, |src| {
                        let newest = src.last_tick();
                        if newest.is_some() && newest != sent {
                            scene_of(src, newest, trail).map(|s| (Some(s), src.finished()))
                        } else {
                            Ok((None, src.finished()))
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
                        return Some((Ok(ev), (r, id, Some(t), false)));
                    }
                    Ok((None, true)) | Err(_) => {
                        let ev = SseEvent::default().event("end").data("end");
                        return Some((Ok(ev), (r, id, sent, true)));
                    }
                    Ok((None, false)) => {}
                }
            }
        },
    );
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}

/// A server running on its own thread until dropped.
pub struct Server {
    /// The address it listens on.
    pub addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    /// Starts serving the runs under `root` on `listen`.
    pub fn start(root: &std::path::Path, listen: SocketAddr) -> Result<Self> {
        let runs = Arc::new(
            Runs::new(root).map_err(|e| UsageError(format!("--runs {}: {e}", root.display())))?,
        );
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .context("starting the web server's runtime")?;
        let listener = rt
            .block_on(tokio::net::TcpListener::bind(listen))
            .map_err(|e| UsageError(format!("--listen {listen}: {e}")))?;
        let addr = listener.local_addr()?;
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::Builder::new()
            .name("web-view".into())
            .spawn(move || {
                let served = rt.block_on(async move {
                    axum::serve(listener, router(runs))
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
    if !args.runs.is_dir() {
        return Err(UsageError(format!(
            "--runs {}: not a folder (run `supervisor run` first, or pass --runs DIR)",
            args.runs.display()
        ))
        .into());
    }
    let server = Server::start(&args.runs, args.listen)?;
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
