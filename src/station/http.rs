//! The station's HTTP shell: the page, the JSON API the page uses, the event stream, WHEP (the
//! robot's video and sound: an SDP offer POSTed to `/whep`, the answer back, DELETE to end) and
//! WHIP (the attendee's microphone, the same at `/whip`), on
//! actix-web in a thread of its own (its own actix system, one worker: a handful of viewers).
//! Every route asks for the access token first; control routes are rate-limited and their
//! bodies capped. It reaches the pipeline only through a [`StationLink`], whose commands go into
//! a bounded queue, so nothing here can block an actor.

use super::ice::{IceServer, PageIceServer};
use super::limit::TokenBucket;
use super::view::Snapshot;
use crate::messages::RemoteCommand;
use crate::messages::events::Event;
use actix_web::body::MessageBody;
use actix_web::dev::{ServerHandle, ServiceRequest, ServiceResponse};
use actix_web::error::JsonPayloadError;
use actix_web::http::StatusCode;
use actix_web::middleware::{Next, from_fn};
use actix_web::{App, HttpRequest, HttpResponse, HttpServer, web};
use serde::Deserialize;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The page, with its script and style: served from the binary, nothing from a CDN.
const PAGE: &str = include_str!("page.html");
/// Control bodies are a few bytes of JSON.
const MAX_BODY_BYTES: usize = 1024;
/// How often a WebSocket reader looks for new events; events wait at most this long.
const EVENT_POLL: Duration = Duration::from_millis(50);
/// Events a slow viewer may fall behind by before it misses some.
const EVENT_BACKLOG: usize = 1024;
/// An SDP offer is a few kilobytes.
const MAX_OFFER_BYTES: usize = 64 * 1024;

/// What the HTTP side may ask of the pipeline.
pub trait StationLink: Send + Sync + 'static {
    /// Hands a command to the station actor; false if its queue was full and it was dropped.
    fn command(&self, command: RemoteCommand) -> bool;
    /// The room as the page shows it now.
    fn snapshot(&self) -> Snapshot;
    /// Every event from now on, through a queue of `capacity` that drops when full.
    fn events(&self, capacity: usize) -> crossbeam_channel::Receiver<Event>;
    /// WHEP: a viewer's SDP offer; its session id and the SDP answer.
    fn watch(&self, offer_sdp: &str) -> Result<(String, String), String>;
    /// WHIP: the attendee's offer of their microphone; its session id and the SDP answer.
    fn talk(&self, offer_sdp: &str) -> Result<(String, String), String>;
    /// Ends a WHEP or WHIP session; false if there is none of that id.
    fn end_session(&self, id: &str) -> bool;
}

pub struct ServeConfig {
    pub bind: SocketAddr,
    pub token: String,
    pub tls: Option<rustls::ServerConfig>,
    pub control_rate_per_s: f64,
    pub control_burst: u32,
    pub ice_servers: Vec<IceServer>,
}

/// A running server; stopping (or dropping) it closes every connection and joins its thread.
pub struct Served {
    pub address: SocketAddr,
    handle: ServerHandle,
    thread: Option<JoinHandle<()>>,
}

impl Served {
    pub fn stop(mut self) {
        self.shut();
    }

    fn shut(&mut self) {
        if let Some(thread) = self.thread.take() {
            // Sends the stop at once; the server's future then ends and its thread with it.
            drop(self.handle.stop(false));
            let _ = thread.join();
        }
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        self.shut();
    }
}

struct Shared {
    link: Arc<dyn StationLink>,
    token: String,
    limiter: Mutex<TokenBucket>,
    started: Instant,
    ice_servers: Vec<IceServer>,
}

/// Starts serving; an address that cannot be bound is an error naming it.
pub fn serve(cfg: ServeConfig, link: Arc<dyn StationLink>) -> Result<Served, String> {
    let shared = web::Data::new(Shared {
        link,
        token: cfg.token,
        limiter: Mutex::new(TokenBucket::new(cfg.control_rate_per_s, cfg.control_burst)),
        started: Instant::now(),
        ice_servers: cfg.ice_servers,
    });
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let bind = cfg.bind;
    let tls = cfg.tls;
    let thread = std::thread::Builder::new()
        .name("remote-http".into())
        .spawn(move || {
            actix_web::rt::System::new().block_on(async move {
                let server = HttpServer::new(move || {
                    App::new()
                        .app_data(shared.clone())
                        .app_data(web::PayloadConfig::new(MAX_BODY_BYTES))
                        .app_data(
                            web::JsonConfig::default()
                                .limit(MAX_BODY_BYTES)
                                .error_handler(json_refused),
                        )
                        .wrap(from_fn(authorize))
                        .route("/", web::get().to(page))
                        .route("/api/state", web::get().to(state))
                        .route("/api/look", web::post().to(look))
                        .route("/api/hold", web::post().to(hold))
                        .route("/api/auto", web::post().to(auto))
                        .route("/api/privacy", web::post().to(privacy))
                        .route("/api/events", web::get().to(events))
                        .route("/api/ice", web::get().to(ice))
                        .service(
                            web::resource("/whep")
                                .app_data(web::PayloadConfig::new(MAX_OFFER_BYTES))
                                .route(web::post().to(whep_offer)),
                        )
                        .route("/whep/{id}", web::delete().to(session_end))
                        .service(
                            web::resource("/whip")
                                .app_data(web::PayloadConfig::new(MAX_OFFER_BYTES))
                                .route(web::post().to(whip_offer)),
                        )
                        .route("/whip/{id}", web::delete().to(session_end))
                })
                .workers(1)
                .disable_signals();
                let bound = match tls {
                    Some(tls) => server.bind_rustls_0_23(bind, tls),
                    None => server.bind(bind),
                };
                let server = match bound {
                    Ok(s) => s,
                    Err(e) => {
                        let _ = ready_tx.send(Err(format!("cannot listen on {bind}: {e}")));
                        return;
                    }
                };
                let address = server.addrs().first().copied().unwrap_or(bind);
                let server = server.run();
                let _ = ready_tx.send(Ok((address, server.handle())));
                if let Err(e) = server.await {
                    tracing::error!("the remote station's server ended: {e}");
                }
            })
        })
        .map_err(|e| format!("cannot start the remote station's server thread: {e}"))?;
    match ready_rx.recv() {
        Ok(Ok((address, handle))) => Ok(Served {
            address,
            handle,
            thread: Some(thread),
        }),
        Ok(Err(e)) => {
            let _ = thread.join();
            Err(e)
        }
        Err(_) => {
            let _ = thread.join();
            Err("the remote station's server thread ended before listening".into())
        }
    }
}

/// A control body that is not what the route expects: 413 when too long, else 400 with serde's
/// reason (which names the field and the position).
fn json_refused(err: JsonPayloadError, _: &HttpRequest) -> actix_web::Error {
    let status = match err {
        JsonPayloadError::Overflow { .. } | JsonPayloadError::OverflowKnownLength { .. } => {
            StatusCode::PAYLOAD_TOO_LARGE
        }
        _ => StatusCode::BAD_REQUEST,
    };
    let reason = err.to_string();
    let response = HttpResponse::build(status)
        .content_type("text/plain")
        .body(reason);
    actix_web::error::InternalError::from_response(err, response).into()
}

/// The token of a request: `Authorization: Bearer T`, or `?token=T` (what a link or a
/// WebSocket can carry).
fn token_of(req: &ServiceRequest) -> Option<String> {
    let header = req
        .headers()
        .get(actix_web::http::header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .map(str::to_string);
    header.or_else(|| {
        req.query_string()
            .split('&')
            .find_map(|kv| kv.strip_prefix("token="))
            .map(str::to_string)
    })
}

/// Compares in time independent of where the strings differ, so the token cannot be guessed a
/// character at a time.
fn same_secret(a: &str, b: &str) -> bool {
    a.len() == b.len()
        && a.bytes()
            .zip(b.bytes())
            .fold(0u8, |acc, (x, y)| acc | (x ^ y))
            == 0
}

async fn authorize(
    req: ServiceRequest,
    next: Next<impl MessageBody + 'static>,
) -> Result<ServiceResponse<impl MessageBody>, actix_web::Error> {
    let allowed = match (req.app_data::<web::Data<Shared>>(), token_of(&req)) {
        (Some(shared), Some(given)) => same_secret(&given, &shared.token),
        _ => false,
    };
    if !allowed {
        return Ok(req
            .into_response(HttpResponse::Unauthorized().finish())
            .map_into_right_body());
    }
    Ok(next.call(req).await?.map_into_left_body())
}

async fn page() -> HttpResponse {
    HttpResponse::Ok()
        .content_type("text/html; charset=utf-8")
        .insert_header(("Cache-Control", "no-store"))
        .body(PAGE)
}

async fn state(shared: web::Data<Shared>) -> HttpResponse {
    HttpResponse::Ok().json(shared.link.snapshot())
}

/// 429 when the control routes' token bucket is empty.
fn over_limit(shared: &Shared) -> Option<HttpResponse> {
    let now = shared.started.elapsed().as_secs_f64();
    let allowed = shared
        .limiter
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .allow(now);
    (!allowed).then(|| {
        HttpResponse::TooManyRequests()
            .content_type("text/plain")
            .body("too many control requests: wait a moment")
    })
}

/// Passes a command on, within the rate limit and the pipeline's queue.
fn control(shared: &Shared, command: RemoteCommand) -> HttpResponse {
    if let Some(refused) = over_limit(shared) {
        return refused;
    }
    if shared.link.command(command) {
        HttpResponse::Accepted().json(command)
    } else {
        HttpResponse::ServiceUnavailable()
            .content_type("text/plain")
            .body("the robot is busy: the command was dropped, try again")
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Look {
    /// Room frame, counter-clockwise from the heading at start.
    azimuth_deg: f64,
}

async fn look(shared: web::Data<Shared>, body: web::Json<Look>) -> HttpResponse {
    if !body.azimuth_deg.is_finite() {
        return HttpResponse::BadRequest()
            .content_type("text/plain")
            .body("azimuth_deg: expected a finite number of degrees");
    }
    control(
        &shared,
        RemoteCommand::Look {
            target_room_deg: body.azimuth_deg,
        },
    )
}

async fn hold(shared: web::Data<Shared>) -> HttpResponse {
    control(&shared, RemoteCommand::Hold)
}

async fn auto(shared: web::Data<Shared>) -> HttpResponse {
    control(&shared, RemoteCommand::Auto)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Privacy {
    on: bool,
}

async fn privacy(shared: web::Data<Shared>, body: web::Json<Privacy>) -> HttpResponse {
    control(&shared, RemoteCommand::Privacy { on: body.on })
}

/// The STUN and TURN servers the pipeline file names, for the page's peer connections, with
/// credentials made now for those set with a shared secret.
async fn ice(shared: web::Data<Shared>) -> HttpResponse {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let servers: Vec<PageIceServer> = shared.ice_servers.iter().map(|s| s.for_page(now)).collect();
    HttpResponse::Ok().json(&servers)
}

/// WHEP (the IETF draft that mirrors WHIP), the robot's video and sound to a viewer.
async fn whep_offer(shared: web::Data<Shared>, req: HttpRequest, offer: String) -> HttpResponse {
    negotiate(&shared, &req, &offer, "whep", |o| shared.link.watch(o))
}

/// WHIP (RFC 9725), the attendee's microphone to the robot.
async fn whip_offer(shared: web::Data<Shared>, req: HttpRequest, offer: String) -> HttpResponse {
    negotiate(&shared, &req, &offer, "whip", |o| shared.link.talk(o))
}

/// Both protocols alike: `application/sdp` in, 201 with the answer and the session's address
/// out.
fn negotiate(
    shared: &Shared,
    req: &HttpRequest,
    offer: &str,
    route: &str,
    start: impl FnOnce(&str) -> Result<(String, String), String>,
) -> HttpResponse {
    let is_sdp = req
        .headers()
        .get(actix_web::http::header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/sdp"));
    if !is_sdp {
        return HttpResponse::UnsupportedMediaType()
            .content_type("text/plain")
            .body("expected an SDP offer (Content-Type: application/sdp)");
    }
    if let Some(refused) = over_limit(shared) {
        return refused;
    }
    match start(offer) {
        Ok((id, answer)) => HttpResponse::Created()
            .content_type("application/sdp")
            .insert_header(("Location", format!("/{route}/{id}")))
            .body(answer),
        Err(why) => HttpResponse::BadRequest()
            .content_type("text/plain")
            .body(why),
    }
}

async fn session_end(shared: web::Data<Shared>, id: web::Path<String>) -> HttpResponse {
    if shared.link.end_session(&id) {
        HttpResponse::Ok().finish()
    } else {
        HttpResponse::NotFound().finish()
    }
}

/// The event log as it happens, one JSON line per WebSocket text message.
async fn events(
    shared: web::Data<Shared>,
    req: HttpRequest,
    body: web::Payload,
) -> Result<HttpResponse, actix_web::Error> {
    let (response, mut session, mut incoming) = actix_ws::handle(&req, body)?;
    let rx = shared.link.events(EVENT_BACKLOG);
    let mut closer = session.clone();
    actix_web::rt::spawn(async move {
        use futures_util::StreamExt;
        while let Some(Ok(msg)) = incoming.next().await {
            match msg {
                actix_ws::Message::Ping(p) if closer.pong(&p).await.is_err() => return,
                actix_ws::Message::Close(reason) => {
                    let _ = closer.close(reason).await;
                    return;
                }
                _ => {}
            }
        }
    });
    actix_web::rt::spawn(async move {
        loop {
            while let Ok(e) = rx.try_recv() {
                let line = serde_json::to_string(&e).expect("events are plain data");
                if session.text(line).await.is_err() {
                    return;
                }
            }
            actix_web::rt::time::sleep(EVENT_POLL).await;
        }
    });
    Ok(response)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn secrets_compare_equal_only_when_identical() {
        assert!(same_secret("abc123", "abc123"));
        assert!(!same_secret("abc123", "abc124"));
        assert!(!same_secret("abc123", "abc12"));
        assert!(!same_secret("", "x"));
    }
}
