//! RemoteStation: the remote attendee's way into the robot (docs/design.md section 10). It serves
//! a page, a JSON API and the event stream (`station::http`), keeps what the page shows of the
//! room from its inputs (`station::view`), sends the camera's frames as H.264 and the room's
//! sound, beamed from the mics toward the attention target, as Opus to viewers over WebRTC
//! (`station::media`; encoded only while someone watches, never during privacy), plays the
//! attendee's microphone out of its `speaker` port, and turns the attendee's looks, hold, auto
//! and privacy into `RemoteControl` messages for the state model, stamped on the pipeline's
//! clock.
//!
//! Commands and the attendee's voice come from the server's and the media's threads through
//! bounded source queues (commands full: refused, the page is told), and every input edge of the station may drop: a slow viewer never holds up
//! the pipeline. The access token is made once per run (or read from `token_file`) and outlives
//! restarts of the station, so an open page keeps working; the one line that gives it out goes
//! to standard error, never to the event log.

use crate::actors::tdoa::parse_geometry;
use crate::audio::beam::Beamformer;
use crate::audio::geometry::ArrayGeometry;
use crate::messages::events::{Event, EventKind};
use crate::messages::{Message, MessageKind, PlaybackAudio, RemoteCommand, RemoteControl};
use crate::pipeline::params::Params;
use crate::pipeline::schema::OverflowPolicy;
use crate::pipeline::spec::{ActorConfig, ActorSpec, KindSpec, ParseContext, PortSpec};
use crate::runtime::ActorKind;
use crate::runtime::Env;
use crate::runtime::behavior::{Behavior, Outbox, SourceSender, StartContext};
use crate::station::http::{ServeConfig, Served, StationLink, serve};
use crate::station::ice::IceServer;
use crate::station::media::{Peers, VideoEncoder, VoiceSink};
use crate::station::tls::{CertSource, server_config};
use crate::station::view::{RoomView, Snapshot};
use crate::station::voice::{VoiceEncoder, opus_rate};
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

pub const KIND: ActorKind = ActorKind {
    spec: KindSpec {
        name: "remote_station",
        summary: "the remote attendee's page, API and controls (HTTP, token, TLS off loopback)",
        inputs: &[
            PortSpec {
                name: "frame",
                kind: MessageKind::Frame,
                required: false,
            },
            PortSpec {
                name: "audio",
                kind: MessageKind::Audio,
                required: false,
            },
            PortSpec {
                name: "state",
                kind: MessageKind::State,
                required: false,
            },
            PortSpec {
                name: "heading",
                kind: MessageKind::Heading,
                required: false,
            },
            PortSpec {
                name: "clustered",
                kind: MessageKind::ClusteredDoa,
                required: false,
            },
            PortSpec {
                name: "faces",
                kind: MessageKind::Faces,
                required: false,
            },
            PortSpec {
                name: "speaking",
                kind: MessageKind::SpeakingFaces,
                required: false,
            },
        ],
        outputs: &[
            PortSpec {
                name: "control",
                kind: MessageKind::Remote,
                required: false,
            },
            PortSpec {
                name: "speaker",
                kind: MessageKind::Playback,
                required: false,
            },
        ],
        rate: None,
        parse,
        sample_rate: Some(|config, port| {
            let c = config.downcast_ref::<StationConfig>()?;
            (port == "speaker").then_some(c.speaker_rate_hz)
        }),
    },
    build,
};

/// Commands waiting for the actor; more than a person can click.
const COMMAND_QUEUE: usize = 16;
/// The attendee's voice waiting for the actor: a second of 20 ms packets.
const VOICE_QUEUE: usize = 50;
/// The encoder's rate control plans for at most the camera's top rate; frames come as they come.
const CAMERA_MAX_FPS: f32 = 30.0;
/// Shorter tokens are guessable.
const MIN_TOKEN_CHARS: usize = 16;

#[derive(Clone, Debug, PartialEq)]
pub struct StationConfig {
    pub bind: SocketAddr,
    pub token_file: Option<PathBuf>,
    pub tls: Option<CertSource>,
    pub hfov_deg: f64,
    pub control_rate_per_s: f64,
    pub control_burst: u32,
    pub video_bitrate_kbps: u32,
    pub audio_bitrate_kbps: u32,
    /// The mics, for the beam toward the attention target.
    pub geometry: ArrayGeometry,
    /// The rate the attendee's voice leaves the `speaker` port at.
    pub speaker_rate_hz: u32,
    /// Handed to the page for its peer connections (STUN, TURN).
    pub ice_servers: Vec<IceServer>,
}

/// Where a self-signed certificate is kept: the XDG state folder.
fn state_dir() -> PathBuf {
    std::env::var_os("XDG_STATE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".local/state")))
        .unwrap_or_else(|| PathBuf::from("."))
        .join("avatar")
}

fn host_name() -> Option<String> {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname writes at most that much.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return None;
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8(buf[..end].to_vec())
        .ok()
        .filter(|h| !h.is_empty())
}

fn parse(p: &mut Params<'_>, ctx: &ParseContext<'_>) -> Option<ActorConfig> {
    let bind_text: String = p.or("bind", "127.0.0.1:8640".to_string());
    let bind = match bind_text.parse::<SocketAddr>() {
        Ok(a) => a,
        Err(_) => {
            p.reject(
                "bind",
                format!(
                    "expected an address and port such as \"127.0.0.1:8640\", got {bind_text:?}"
                ),
            );
            return None;
        }
    };
    let token_file = p.optional::<String>("token_file").map(|f| ctx.resolve(&f));
    if let Some(f) = token_file.as_ref().filter(|f| !f.is_file()) {
        p.reject("token_file", format!("no such file: {}", f.display()));
    }
    let cert = p.optional::<String>("tls_cert").map(|f| ctx.resolve(&f));
    let key = p.optional::<String>("tls_key").map(|f| ctx.resolve(&f));
    for (name, file) in [("tls_cert", &cert), ("tls_key", &key)] {
        if let Some(f) = file.as_ref().filter(|f| !f.is_file()) {
            p.reject(name, format!("no such file: {}", f.display()));
        }
    }
    let loopback = bind.ip().is_loopback();
    let tls_wanted = p.optional::<bool>("tls");
    if tls_wanted == Some(false) && !loopback {
        p.reject(
            "tls",
            format!(
                "{bind} is not loopback: TLS is required there (browsers give a page the microphone only on https or localhost)"
            ),
        );
    }
    let tls = match (cert, key) {
        (Some(cert), Some(key)) => Some(CertSource::Files { cert, key }),
        (None, None) if tls_wanted.unwrap_or(!loopback) => {
            let mut names = vec!["localhost".to_string()];
            if !bind.ip().is_unspecified() {
                names.push(bind.ip().to_string());
            }
            names.extend(host_name());
            Some(CertSource::SelfSigned {
                dir: state_dir(),
                names,
            })
        }
        (None, None) => None,
        _ => {
            p.reject(
                "tls_cert",
                "tls_cert and tls_key go together: give both or neither",
            );
            None
        }
    };
    let control_rate_per_s: f64 = p.or("control_rate_per_s", 5.0);
    if !(control_rate_per_s > 0.0 && control_rate_per_s.is_finite()) {
        p.reject(
            "control_rate_per_s",
            "expected a positive number of requests a second",
        );
    }
    let geometry = parse_geometry(p);
    let speaker_rate_hz: u32 = p.or("speaker_rate_hz", 16_000);
    if let Err(why) = opus_rate(speaker_rate_hz) {
        p.reject("speaker_rate_hz", why);
    }
    let ice_servers: Vec<IceServer> = p.or("ice_servers", Vec::new());
    if let Some(problem) = ice_servers.iter().find_map(IceServer::problem) {
        p.reject("ice_servers", problem);
    }
    Some(Arc::new(StationConfig {
        bind,
        token_file,
        tls,
        hfov_deg: p.or("hfov_deg", 60.0),
        control_rate_per_s,
        control_burst: p.or("control_burst", 10),
        video_bitrate_kbps: p.or("video_bitrate_kbps", 1000),
        audio_bitrate_kbps: p.or("audio_bitrate_kbps", 32),
        geometry: geometry?,
        speaker_rate_hz,
        ice_servers,
    }))
}

fn build(spec: &ActorSpec) -> Result<Box<dyn Behavior>, String> {
    let config = spec.config::<StationConfig>().clone();
    Ok(Box::new(RemoteStation {
        view: Arc::new(Mutex::new(RoomView::new(config.hfov_deg))),
        encoder: VideoEncoder::new(config.video_bitrate_kbps * 1000, CAMERA_MAX_FPS),
        beam: Beamformer::new(config.geometry.clone()),
        voice: VoiceEncoder::new(config.audio_bitrate_kbps as i32 * 1000),
        peers: Peers::new(media_host(config.bind.ip()), config.speaker_rate_hz),
        config,
        served: None,
    }))
}

pub struct RemoteStation {
    config: StationConfig,
    view: Arc<Mutex<RoomView>>,
    encoder: VideoEncoder,
    beam: Beamformer,
    voice: VoiceEncoder,
    peers: Arc<Peers>,
    served: Option<Served>,
}

/// The address viewers reach the media at: the one the station listens on, or for a wildcard
/// bind the interface of the default route (found by connecting a UDP socket, which sends
/// nothing), else loopback.
fn media_host(bind: IpAddr) -> IpAddr {
    if !bind.is_unspecified() {
        return bind;
    }
    std::net::UdpSocket::bind("0.0.0.0:0")
        .and_then(|s| s.connect("192.0.2.1:9").and(s.local_addr()))
        .map(|a| a.ip())
        .unwrap_or(IpAddr::V4(std::net::Ipv4Addr::LOCALHOST))
}

/// The run's access token, made once: a restarted station keeps it.
struct AccessToken(String);

/// The address the start-up line last gave out: a restart listens there again and says nothing.
#[derive(Default)]
struct Announced(Mutex<Option<SocketAddr>>);

fn make_token(file: Option<&PathBuf>) -> Result<AccessToken, String> {
    let token = match file {
        Some(f) => {
            let text = std::fs::read_to_string(f).map_err(|e| format!("{}: {e}", f.display()))?;
            let token = text.lines().next().unwrap_or("").trim().to_string();
            let printable = token.chars().all(|c| c.is_ascii_graphic());
            if token.chars().count() < MIN_TOKEN_CHARS || !printable {
                return Err(format!(
                    "{}:1: expected a token of at least {MIN_TOKEN_CHARS} printable characters without spaces",
                    f.display()
                ));
            }
            token
        }
        None => {
            let mut bytes = [0u8; 16];
            getrandom::fill(&mut bytes).map_err(|e| format!("no randomness for a token: {e}"))?;
            bytes.iter().map(|b| format!("{b:02x}")).collect()
        }
    };
    Ok(AccessToken(token))
}

struct Link {
    view: Arc<Mutex<RoomView>>,
    peers: Arc<Peers>,
    commands: SourceSender,
    speaker: VoiceSink,
    env: Arc<Env>,
}

impl StationLink for Link {
    fn command(&self, command: RemoteCommand) -> bool {
        self.commands.send(Message::Remote(RemoteControl {
            t: self.env.now(),
            command,
        }))
    }

    fn snapshot(&self) -> Snapshot {
        self.view
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .snapshot(self.env.now())
    }

    fn events(&self, capacity: usize) -> crossbeam_channel::Receiver<Event> {
        self.env.events.subscribe(capacity)
    }

    fn watch(&self, offer_sdp: &str) -> Result<(String, String), String> {
        self.peers.watch(offer_sdp)
    }

    fn talk(&self, offer_sdp: &str) -> Result<(String, String), String> {
        self.peers.listen(offer_sdp, self.speaker.clone())
    }

    fn end_session(&self, id: &str) -> bool {
        self.peers.end(id)
    }
}

impl Behavior for RemoteStation {
    fn start(&mut self, ctx: &mut StartContext<'_>) -> Result<(), String> {
        let env = ctx.env().clone();
        let name = ctx.actor().to_string();
        let token = env
            .resources
            .get_or_try_insert(&name, || make_token(self.config.token_file.as_ref()))?;
        let tls = self.config.tls.as_ref().map(server_config).transpose()?;
        let secure = tls.is_some();
        let commands = ctx.source("commands", COMMAND_QUEUE, OverflowPolicy::DropNewest);
        // The oldest of the attendee's words go first when the pipeline lags: what plays stays
        // current.
        let voice = ctx.source("voice", VOICE_QUEUE, OverflowPolicy::DropOldest);
        let clock = env.clone();
        let speaker: VoiceSink = Arc::new(move |samples: Vec<f32>, sample_rate| {
            voice.send(Message::Playback(PlaybackAudio {
                t: clock.now(),
                sample_rate,
                samples: samples.into(),
            }));
        });
        let link = Arc::new(Link {
            view: self.view.clone(),
            peers: self.peers.clone(),
            commands,
            speaker,
            env: env.clone(),
        });
        let announced = env
            .resources
            .get_or_try_insert::<Announced, String>(&name, || Ok(Announced::default()))?;
        let mut last = announced.0.lock().unwrap_or_else(|e| e.into_inner());
        // A restarted station listens where the open pages know it: on the port it was given
        // the first time, when the file lets the system choose.
        let bind = match *last {
            Some(before)
                if self.config.bind.port() == 0 && before.ip() == self.config.bind.ip() =>
            {
                before
            }
            _ => self.config.bind,
        };
        let served = serve(
            ServeConfig {
                bind,
                token: token.0.clone(),
                tls,
                control_rate_per_s: self.config.control_rate_per_s,
                control_burst: self.config.control_burst,
                ice_servers: self.config.ice_servers.clone(),
            },
            link,
        )?;
        let address = served.address;
        if *last != Some(address) {
            let host = match address.ip() {
                ip if ip.is_unspecified() => host_name().unwrap_or_else(|| ip.to_string()),
                IpAddr::V6(ip) => format!("[{ip}]"),
                ip => ip.to_string(),
            };
            let scheme = if secure { "https" } else { "http" };
            eprintln!(
                "remote: {scheme}://{host}:{}/?token={}",
                address.port(),
                token.0
            );
            *last = Some(address);
        }
        env.events.emit(
            env.now(),
            &name,
            EventKind::RemoteListening {
                address: address.to_string(),
                tls: secure,
            },
        );
        self.served = Some(served);
        Ok(())
    }

    fn handle(&mut self, msg: Message, out: &mut Outbox<'_>) -> Result<(), String> {
        let (privacy, beam_deg) = {
            let mut view = self.view.lock().unwrap_or_else(|e| e.into_inner());
            view.on_message(&msg);
            (view.privacy(), view.beam_deg())
        };
        match msg {
            Message::Remote(_) | Message::Playback(_) => out.send(msg),
            Message::Frame(f) if !privacy && self.peers.any_viewer() => {
                let keyframe = self.peers.take_keyframe_wanted();
                if let Some(encoded) = self.encoder.encode(&f, keyframe)? {
                    self.peers.send_frame(&encoded);
                }
            }
            Message::Audio(a) if !privacy && self.peers.any_viewer() => {
                let beamed = self.beam.process(&a.samples, a.sample_rate, beam_deg)?;
                for packet in self.voice.push(&beamed, a.sample_rate)? {
                    self.peers.send_voice(&packet);
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn stop(&mut self) {
        if let Some(served) = self.served.take() {
            served.stop();
        }
        self.peers.end_all();
    }
}
