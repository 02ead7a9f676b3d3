//! Live streams: `GET /api/v1/jobs/{id}/stream` (WebSocket, a job's points as they are
//! stored) and `GET /api/v1/events` (server-sent events, status changes of the caller's lab's jobs).
//!
//! WebSocket messages (server → client, JSON text frames):
//! - `{"type": "points", "points": [Point, ...]}`: consecutive points in `seq` order; each
//!   point has `seq`, `theta_deg`, `strain`, `eta12`, `eta32`, their parts, `xi`, `fabric`;
//! - `{"type": "lagged", "resume_after_seq": N}`: the client fell behind the live feed; the
//!   server continues from the store after N, so nothing is lost or repeated;
//! - `{"type": "status", "job": Job}`: the job finished (succeeded, failed, cancelled); the
//!   server then closes the socket.
//!
//! `?after_seq=N` replays the stored points after N first (reconnect and resume), then goes
//! live. Every point is delivered once, in order.

use std::convert::Infallible;
use std::time::Duration;

use axum::Extension;
use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path, State};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use futures_util::{Stream, StreamExt};
use serde_json::json;
use tokio::sync::broadcast::error::RecvError;
use tokio_stream::wrappers::BroadcastStream;
use tokio_stream::wrappers::errors::BroadcastStreamRecvError;

use super::AppState;
use super::error::ApiError;
use super::jobs::JobView;
use super::listener::Connection;
use super::query::{Int, NoParams, Query};
use super::slots::StreamSlot;
use crate::queue::{LiveEvent, points_message};
use crate::series::Point;
use crate::store::SeriesFilter;

/// Points per replayed message.
const REPLAY_BATCH: i64 = 1000;

/// The query of `GET /api/v1/jobs/{id}/stream`.
#[derive(Debug, serde::Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct StreamParams {
    /// Replay stored points after this sequence number first (-1: all).
    #[param(inline)]
    after_seq: Option<Int<-1, { i64::MAX }>>,
}

/// Stream a job's points over a WebSocket (message format in the module documentation).
#[utoipa::path(get, path = "/api/v1/jobs/{id}/stream", tag = "streams",
    params(StreamParams, ("id" = String, Path)),
    responses(
        (status = 101, description = "WebSocket: points, lagged and status messages"),
        (status = 400, body = super::error::Problem, content_type = "application/problem+json"),
        (status = 404, body = super::error::Problem, content_type = "application/problem+json"),
        (status = 429, description = "Too many streams open for the token or the lab", body = super::error::Problem, content_type = "application/problem+json"),
    ))]
pub async fn stream_job(
    State(state): State<AppState>,
    caller: super::auth::Caller,
    Path(id): Path<String>,
    Query(q): Query<StreamParams>,
    connection: Option<Extension<Connection>>,
    ws: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
) -> Result<Response, ApiError> {
    let after = q.after_seq.map_or(-1, |Int(n)| n);
    state.store.job(&id).await?;
    let ws = ws.map_err(|e| {
        ApiError::parameter("Upgrade", format!("{e}: connect with a WebSocket client"))
    })?;
    let slot = take_slot(&state, &caller)?;
    let token = caller.token_id().map(str::to_string);
    // The socket keeps its connection counted, and not closed to make room (api::listener).
    let busy = connection.map(|Extension(c)| c.busy());
    Ok(ws.on_upgrade(move |socket| async move {
        serve_socket(state, id, after, token, socket).await;
        drop((slot, busy));
    }))
}

/// A stream slot of the caller (its token's and its lab's caps, `api::slots`). The
/// single-user mode (loopback only, no tokens, one lab) has no one to starve: no cap.
fn take_slot(
    state: &AppState,
    caller: &super::auth::Caller,
) -> Result<Option<StreamSlot>, ApiError> {
    let Some(token) = caller.token_id() else {
        return Ok(None);
    };
    state
        .streams
        .take(
            &caller.lab,
            token,
            state.limits.streams_per_token,
            state.limits.streams_per_lab,
        )
        .map(Some)
}

/// A WebSocket with the server's side of its liveness: every send gives up after
/// `patience` (a peer that does not read is gone), and a peer that sends nothing, not even
/// the pong to a ping, for `patience` is dropped.
struct Socket {
    ws: WebSocket,
    patience: Duration,
    heard: tokio::time::Instant,
}

impl Socket {
    async fn send(&mut self, value: serde_json::Value) -> bool {
        self.send_text(value.to_string()).await
    }

    async fn send_points(&mut self, points: &[Point]) -> bool {
        self.send_text(points_message(points)).await
    }

    async fn send_text(&mut self, text: impl Into<String>) -> bool {
        self.send_message(Message::Text(text.into().into())).await
    }

    async fn send_message(&mut self, message: Message) -> bool {
        matches!(
            tokio::time::timeout(self.patience, self.ws.send(message)).await,
            Ok(Ok(()))
        )
    }

    async fn close(&mut self) {
        let _ = self.send_message(Message::Close(None)).await;
    }

    /// Tell the client its token no longer holds, and close.
    async fn unauthorized(&mut self) {
        let _ = self
            .send(json!({"type": "unauthorized", "detail": "the token was revoked or has expired"}))
            .await;
        self.close().await;
    }
}

/// How a replay of stored points ended.
#[derive(Debug, PartialEq)]
enum Replayed {
    /// Every stored point is sent.
    All,
    /// The client went away, or the store failed.
    Gone,
    /// The token was revoked or expired meanwhile (checked every [`REPLAY_RECHECK`]).
    Revoked,
}

/// How often a replay re-checks its token: a replay of a large job takes a while, and a
/// revoked token's stream ends within two seconds.
const REPLAY_RECHECK: Duration = Duration::from_secs(1);

/// Send the stored points after `*last`.
async fn replay(
    state: &AppState,
    id: &str,
    token: Option<&str>,
    last: &mut i64,
    socket: &mut Socket,
) -> Replayed {
    let mut checked = tokio::time::Instant::now();
    loop {
        if checked.elapsed() >= REPLAY_RECHECK {
            if !still_valid(state, token).await {
                return Replayed::Revoked;
            }
            checked = tokio::time::Instant::now();
        }
        let Ok(page) = state
            .store
            .points_page(id, *last, &SeriesFilter::default(), REPLAY_BATCH)
            .await
        else {
            return Replayed::Gone;
        };
        let Some(end) = page.last() else {
            return Replayed::All;
        };
        *last = end.seq as i64;
        if !socket.send_points(&page).await {
            return Replayed::Gone;
        }
    }
}

async fn serve_socket(
    state: AppState,
    id: String,
    after: i64,
    token: Option<String>,
    ws: WebSocket,
) {
    let ping = state.limits.connections.ws_ping;
    let socket = Socket {
        ws,
        patience: 2 * ping,
        heard: tokio::time::Instant::now(),
    };
    stream_points(&state, &id, after, token.as_deref(), socket).await;
    state.hub.prune(&id);
}

/// Whether the token a stream was opened with still holds (a revoked or expired token ends
/// its open streams too, within one re-check). A store error keeps the stream: it is not
/// the client's fault.
async fn still_valid(state: &AppState, token: Option<&str>) -> bool {
    match token {
        None => true,
        Some(id) => state.store.token_valid(id).await.unwrap_or(true),
    }
}

/// How often a live stream re-reads the store: points and status changes made by another
/// server process (or not announced here) still arrive.
const RECHECK: Duration = Duration::from_secs(2);

async fn stream_points(
    state: &AppState,
    id: &str,
    after: i64,
    token: Option<&str>,
    mut socket: Socket,
) {
    let mut last = after;
    let mut closing = state.closing.clone();
    let ping = state.limits.connections.ws_ping;
    let mut pings = tokio::time::interval_at(tokio::time::Instant::now() + ping, ping);
    loop {
        if !still_valid(state, token).await {
            socket.unauthorized().await;
            return;
        }
        // Subscribe before replaying, so no point falls between the store and the feed.
        let mut live = state.hub.subscribe(id);
        match replay(state, id, token, &mut last, &mut socket).await {
            Replayed::All => {}
            Replayed::Gone => return,
            Replayed::Revoked => {
                socket.unauthorized().await;
                return;
            }
        }
        let Ok(job) = state.store.job(id).await else {
            return;
        };
        if job.status.is_terminal() {
            match replay(state, id, token, &mut last, &mut socket).await {
                Replayed::All => {
                    let _ = socket
                        .send(json!({"type": "status", "job": JobView::new(job)}))
                        .await;
                }
                Replayed::Gone => {}
                Replayed::Revoked => {
                    socket.unauthorized().await;
                    return;
                }
            }
            socket.close().await;
            return;
        }
        let mut recheck = tokio::time::interval_at(tokio::time::Instant::now() + RECHECK, RECHECK);
        loop {
            // Biased: the live feed first (so a client that fell behind is told so), the
            // periodic re-check of the store last.
            tokio::select! {
                biased;
                msg = live.recv() => match msg {
                    Ok(LiveEvent::Points(batch)) => {
                        let points = &batch.points;
                        let Some(end) = points.last() else { continue };
                        if points[0].seq as i64 > last + 1 {
                            // A gap (sequence numbers are contiguous): fill it from the store.
                            break;
                        }
                        if points[0].seq as i64 == last + 1 {
                            // The usual case: the whole batch is new; share its message.
                            last = end.seq as i64;
                            if !socket.send_text(&*batch.message()).await {
                                return;
                            }
                        } else {
                            let fresh: Vec<Point> =
                                points.iter().filter(|p| p.seq as i64 > last).copied().collect();
                            if let Some(end) = fresh.last() {
                                last = end.seq as i64;
                                if !socket.send_points(&fresh).await {
                                    return;
                                }
                            }
                        }
                    }
                    // A status (final, or re-queued): re-check from the store.
                    Ok(LiveEvent::Status(_)) | Err(RecvError::Closed) => break,
                    Err(RecvError::Lagged(_)) => {
                        if !socket.send(json!({"type": "lagged", "resume_after_seq": last})).await {
                            return;
                        }
                        break;
                    }
                },
                incoming = socket.ws.recv() => match incoming {
                    None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return,
                    // Anything, a pong included, shows the peer is there.
                    Some(Ok(_)) => socket.heard = tokio::time::Instant::now(),
                },
                _ = crate::queue::raised(&mut closing) => {
                    // Server shutting down: the client resumes with after_seq elsewhere.
                    socket.close().await;
                    return;
                }
                _ = pings.tick() => {
                    if socket.heard.elapsed() >= socket.patience {
                        tracing::debug!(job = id, "dropping a WebSocket whose peer does not answer pings");
                        return;
                    }
                    if !socket.send_message(Message::Ping(Default::default())).await {
                        return;
                    }
                }
                _ = recheck.tick() => break,
            }
        }
    }
}

/// Status changes of the lab's jobs, as server-sent events (`event: job`, data a JobEvent).
#[utoipa::path(get, path = "/api/v1/events", tag = "streams",
    responses(
        (status = 200, description = "text/event-stream of JobEvent", body = crate::queue::JobEvent, content_type = "text/event-stream"),
        (status = 400, description = "A query parameter (the route takes none)", body = super::error::Problem, content_type = "application/problem+json"),
        (status = 429, description = "Too many streams open for the token or the lab", body = super::error::Problem, content_type = "application/problem+json"),
    ))]
pub async fn events(
    State(state): State<AppState>,
    caller: super::auth::Caller,
    Query(NoParams {}): Query<NoParams>,
) -> Result<Response, ApiError> {
    // Held by the stream below: freed when the stream ends or the client leaves.
    let slot = take_slot(&state, &caller)?;
    let token = caller.token_id().map(str::to_string);
    let lab = caller.lab;
    let stream: std::pin::Pin<Box<dyn Stream<Item = Result<Event, Infallible>> + Send>> = Box::pin(
        BroadcastStream::new(state.hub.subscribe_events(&lab)).filter_map(move |msg| {
            let event = match msg {
                // The channel is the lab's own; the check stays as a second wall.
                Ok(event) if event.lab != lab => None,
                Ok(event) => Some(
                    Event::default()
                        .event("job")
                        .data(serde_json::to_string(&event).unwrap_or_default()),
                ),
                Err(BroadcastStreamRecvError::Lagged(n)) => Some(
                    Event::default()
                        .event("lagged")
                        .data(json!({"missed": n}).to_string()),
                ),
            };
            let _held = &slot;
            std::future::ready(event.map(Ok))
        }),
    );
    let mut closing = state.closing.clone();
    let checker = state.clone();
    let until_closing = async move {
        let revoked = async {
            loop {
                tokio::time::sleep(RECHECK).await;
                if !still_valid(&checker, token.as_deref()).await {
                    break;
                }
            }
        };
        tokio::select! {
            _ = crate::queue::raised(&mut closing) => {}
            _ = revoked => {}
        }
    };
    Ok(Sse::new(stream.take_until(until_closing))
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(15)))
        .into_response())
}
