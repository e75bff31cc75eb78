//! The station's media (docs/design.md section 10): the camera's frames encoded once as H.264
//! (openh264, Constrained Baseline, what every browser decodes) and the room's beamed sound as
//! Opus, sent to each viewer over WebRTC negotiated by WHEP (an SDP offer POSTed, the answer
//! returned); and the remote attendee's microphone, received over WebRTC negotiated by WHIP,
//! decoded for the robot's loudspeaker.
//!
//! WebRTC is str0m, which does no I/O of its own: each peer gets a UDP socket on the station's
//! address (its one ICE host candidate, plus any STUN or TURN servers the browser is given) and
//! a thread that moves datagrams, timeouts and media in and out of its `Rtc`. Media reaches
//! viewers through short queues that drop when a viewer is slow (a frame at a time, a few
//! packets of sound), so encoding never waits for the network.

use super::voice::{VoiceDecoder, VoicePacket};
use crate::messages::Frame;
use opencv::core::Mat;
use opencv::imgproc;
use opencv::prelude::*;
use openh264::OpenH264API;
use openh264::encoder::{BitRate, Complexity, Encoder, EncoderConfig, FrameRate};
use openh264::formats::YUVSlices;
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use str0m::change::SdpOffer;
use str0m::format::Codec;
use str0m::media::{Frequency, MediaKind, MediaTime, Mid, Pt};
use str0m::net::{Protocol, Receive};
use str0m::{Candidate, Event, IceConnectionState, Input, Output, Rtc, RtcConfig};

/// Longest a viewer's thread sleeps before it looks for a new frame.
const FRAME_POLL: Duration = Duration::from_millis(5);
/// Viewers at once: each costs a thread, a socket and its share of the uplink.
pub const MAX_VIEWERS: usize = 4;
/// Packets of sound a viewer may fall behind by: 200 ms.
const VOICE_BACKLOG: usize = 10;

/// One encoded frame: H.264 Annex B, with its capture time.
#[derive(Clone)]
pub struct EncodedFrame {
    pub t: f64,
    pub data: Arc<[u8]>,
}

/// H.264 from BGR frames; made again when the frame size changes.
pub struct VideoEncoder {
    bitrate_bps: u32,
    fps: f32,
    complexity: Complexity,
    encoder: Option<(Encoder, u32, u32)>,
    /// The frame in I420 (Y, then U, then V, planes one under the other), reused.
    i420: Mat,
}

impl VideoEncoder {
    /// The station's encoder: openh264's fastest mode (`avatar bench remote` compares it with
    /// the default, medium one).
    pub fn new(bitrate_bps: u32, fps: f32) -> Self {
        Self::with_complexity(bitrate_bps, fps, Complexity::Low)
    }

    pub fn with_complexity(bitrate_bps: u32, fps: f32, complexity: Complexity) -> Self {
        // The conversion to I420 then runs on the caller's thread, where its CPU is counted,
        // not on OpenCV's pool competing with the pipeline (the face detector asks the same).
        let _ = opencv::core::set_num_threads(1);
        VideoEncoder {
            bitrate_bps,
            fps,
            complexity,
            encoder: None,
            i420: Mat::default(),
        }
    }

    /// Encodes one frame (a keyframe when asked); `None` when the encoder skipped it.
    pub fn encode(
        &mut self,
        frame: &Frame,
        keyframe: bool,
    ) -> Result<Option<EncodedFrame>, String> {
        let (w, h) = (frame.width, frame.height);
        if w % 2 != 0 || h % 2 != 0 {
            return Err(format!(
                "cannot encode a {w}x{h} frame: H.264 4:2:0 needs even sides"
            ));
        }
        if !matches!(&self.encoder, Some((_, ew, eh)) if (*ew, *eh) == (w, h)) {
            let config = EncoderConfig::new()
                .bitrate(BitRate::from_bps(self.bitrate_bps))
                .max_frame_rate(FrameRate::from_hz(self.fps))
                .complexity(self.complexity);
            let encoder = Encoder::with_api_config(OpenH264API::from_source(), config)
                .map_err(|e| format!("cannot start the H.264 encoder: {e}"))?;
            self.encoder = Some((encoder, w, h));
        }
        // OpenCV's conversion (BT.601, limited range, as openh264's own) is vectorised; the
        // crate's for BGR goes pixel by pixel in floats, which cost as much as the encoding.
        let cv = |e: opencv::Error| format!("cannot convert a {w}x{h} frame to I420: {e}");
        let flat = Mat::new_rows_cols_with_data(h as i32, (w * 3) as i32, frame.bgr.as_slice())
            .map_err(cv)?;
        let bgr = flat.reshape(3, h as i32).map_err(cv)?;
        imgproc::cvt_color(&bgr, &mut self.i420, imgproc::COLOR_BGR2YUV_I420, 0).map_err(cv)?;
        let planes = self.i420.data_bytes().map_err(cv)?;
        let (w, h) = (w as usize, h as usize);
        let (y, chroma) = planes.split_at(w * h);
        let (u, v) = chroma.split_at(w * h / 4);
        let yuv = YUVSlices::new((y, u, v), (w, h), (w, w / 2, w / 2));
        let (encoder, _, _) = self.encoder.as_mut().expect("made above");
        if keyframe {
            encoder.force_intra_frame();
        }
        let bitstream = encoder
            .encode(&yuv)
            .map_err(|e| format!("H.264 encoding failed: {e}"))?;
        let data = bitstream.to_vec();
        Ok((!data.is_empty()).then(|| EncodedFrame {
            t: frame.t,
            data: data.into(),
        }))
    }
}

/// Where the remote attendee's decoded voice goes: mono samples and their rate.
pub type VoiceSink = Arc<dyn Fn(Vec<f32>, u32) + Send + Sync>;

/// What a peer's session is for.
enum Role {
    /// WHEP: receives the robot's video and sound.
    Viewer {
        frames: crossbeam_channel::Sender<EncodedFrame>,
        voice: crossbeam_channel::Sender<VoicePacket>,
    },
    /// WHIP: sends the remote attendee's microphone to the robot.
    Talker,
}

struct Peer {
    id: String,
    role: Role,
    done: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Peer {
    fn is_viewer(&self) -> bool {
        matches!(self.role, Role::Viewer { .. })
    }
}

/// Everyone watching and the one talking, and the way in for a new one.
pub struct Peers {
    host: IpAddr,
    crypto: Arc<str0m::crypto::CryptoProvider>,
    peers: Mutex<Vec<Peer>>,
    /// A viewer connected or lost a picture: the next frame must be a keyframe.
    keyframe_wanted: Arc<AtomicBool>,
    next_id: AtomicU64,
    /// The remote attendee's voice sample rate, what the loudspeaker takes.
    voice_rate: u32,
}

impl Peers {
    /// Peers reach the station's media at `host` (the one host candidate it offers); the
    /// attendee's voice is decoded at `voice_rate`.
    pub fn new(host: IpAddr, voice_rate: u32) -> Arc<Self> {
        Arc::new(Peers {
            host,
            crypto: Arc::new(str0m::crypto::from_feature_flags()),
            peers: Mutex::new(Vec::new()),
            keyframe_wanted: Arc::new(AtomicBool::new(false)),
            next_id: AtomicU64::new(1),
            voice_rate,
        })
    }

    /// Every live peer, those that went away let go of.
    fn live(&self) -> std::sync::MutexGuard<'_, Vec<Peer>> {
        let mut all = self.peers.lock().unwrap_or_else(|e| e.into_inner());
        all.retain_mut(|p| {
            let alive = !p.done.load(Ordering::Acquire);
            if !alive && let Some(t) = p.thread.take() {
                let _ = t.join();
            }
            alive
        });
        all
    }

    /// Whether anyone is watching.
    pub fn any_viewer(&self) -> bool {
        self.live().iter().any(Peer::is_viewer)
    }

    /// Whether the next frame must be a keyframe (asking clears it).
    pub fn take_keyframe_wanted(&self) -> bool {
        self.keyframe_wanted.swap(false, Ordering::AcqRel)
    }

    /// Hands a frame to every viewer; a viewer still busy with the last one misses it.
    pub fn send_frame(&self, frame: &EncodedFrame) {
        for p in self.live().iter() {
            if let Role::Viewer { frames, .. } = &p.role {
                let _ = frames.try_send(frame.clone());
            }
        }
    }

    /// Hands a packet of the room's sound to every viewer.
    pub fn send_voice(&self, packet: &VoicePacket) {
        for p in self.live().iter() {
            if let Role::Viewer { voice, .. } = &p.role {
                let _ = voice.try_send(packet.clone());
            }
        }
    }

    /// WHEP: answers a viewer's SDP offer and starts sending to it; the id names its session
    /// (`/whep/<id>`).
    pub fn watch(&self, offer_sdp: &str) -> Result<(String, String), String> {
        let viewers = self.live().iter().filter(|p| p.is_viewer()).count();
        if viewers >= MAX_VIEWERS {
            return Err(format!("{MAX_VIEWERS} viewers already watch"));
        }
        let (frames_tx, frames) = crossbeam_channel::bounded(1);
        let (voice_tx, voice) = crossbeam_channel::bounded(VOICE_BACKLOG);
        let sends = Sends {
            frames,
            voice,
            keyframe_wanted: self.keyframe_wanted.clone(),
            video: None,
            audio: None,
        };
        self.start(
            offer_sdp,
            Role::Viewer {
                frames: frames_tx,
                voice: voice_tx,
            },
            Some(sends),
            None,
        )
    }

    /// WHIP: answers the remote attendee's offer of their microphone and hands what it says to
    /// `sink`. One attendee talks at a time: a new microphone replaces the one before (a page
    /// that reloads must not wait for its old session to time out).
    pub fn listen(&self, offer_sdp: &str, sink: VoiceSink) -> Result<(String, String), String> {
        for p in self.live().iter().filter(|p| !p.is_viewer()) {
            p.done.store(true, Ordering::Release);
        }
        let hears = Hears {
            decoder: VoiceDecoder::new(self.voice_rate)?,
            sink,
        };
        self.start(offer_sdp, Role::Talker, None, Some(hears))
    }

    fn start(
        &self,
        offer_sdp: &str,
        role: Role,
        sends: Option<Sends>,
        hears: Option<Hears>,
    ) -> Result<(String, String), String> {
        let offer = SdpOffer::from_sdp_string(offer_sdp)
            .map_err(|e| format!("the offer is not SDP: {e}"))?;
        let mut rtc = RtcConfig::new()
            .set_crypto_provider(self.crypto.clone())
            .clear_codecs()
            .enable_h264(true)
            .enable_opus(true, false)
            .build(Instant::now());
        let socket = UdpSocket::bind(SocketAddr::new(self.host, 0))
            .map_err(|e| format!("cannot open a media socket on {}: {e}", self.host))?;
        let local = socket.local_addr().map_err(|e| e.to_string())?;
        let candidate = Candidate::host(local, "udp").map_err(|e| e.to_string())?;
        rtc.add_local_candidate(candidate);
        let answer = rtc
            .sdp_api()
            .accept_offer(offer)
            .map_err(|e| format!("cannot accept the offer: {e}"))?;
        let id = format!("{:x}", self.next_id.fetch_add(1, Ordering::Relaxed));
        let done = Arc::new(AtomicBool::new(false));
        let session = Session {
            rtc,
            socket,
            local,
            done: done.clone(),
            sends,
            hears,
        };
        let thread = std::thread::Builder::new()
            .name(format!("remote-peer-{id}"))
            .spawn(move || session.run())
            .map_err(|e| format!("cannot start a media thread: {e}"))?;
        self.live().push(Peer {
            id: id.clone(),
            role,
            done,
            thread: Some(thread),
        });
        Ok((id, answer.to_sdp_string()))
    }

    /// Ends one session (WHEP's or WHIP's DELETE); false if there was none of that id.
    pub fn end(&self, id: &str) -> bool {
        self.live()
            .iter()
            .find(|p| p.id == id)
            .map(|p| p.done.store(true, Ordering::Release))
            .is_some()
    }

    /// Ends every session and waits for their threads.
    pub fn end_all(&self) {
        for p in self.live().iter() {
            p.done.store(true, Ordering::Release);
        }
        // Wait for each thread to see it, so nothing outlives the station.
        while !self.live().is_empty() {
            std::thread::sleep(FRAME_POLL);
        }
    }
}

/// A media line the session writes to, and its payload type once known.
type Track = Option<(Mid, Option<Pt>)>;

/// What a viewer's session sends.
struct Sends {
    frames: crossbeam_channel::Receiver<EncodedFrame>,
    voice: crossbeam_channel::Receiver<VoicePacket>,
    keyframe_wanted: Arc<AtomicBool>,
    video: Track,
    audio: Track,
}

/// What a talker's session receives.
struct Hears {
    decoder: VoiceDecoder,
    sink: VoiceSink,
}

/// One peer's WebRTC session, driven by its own thread.
struct Session {
    rtc: Rtc,
    socket: UdpSocket,
    local: SocketAddr,
    done: Arc<AtomicBool>,
    sends: Option<Sends>,
    hears: Option<Hears>,
}

impl Session {
    fn run(mut self) {
        if let Err(e) = self.drive() {
            tracing::info!("a remote peer left: {e}");
        }
        self.rtc.disconnect();
        self.done.store(true, Ordering::Release);
    }

    fn drive(&mut self) -> Result<(), String> {
        let mut buf = vec![0u8; 2000];
        while !self.done.load(Ordering::Acquire) {
            let deadline = loop {
                match self.rtc.poll_output().map_err(|e| e.to_string())? {
                    Output::Timeout(t) => break t,
                    Output::Transmit(t) => {
                        let _ = self.socket.send_to(&t.contents, t.destination);
                    }
                    Output::Event(e) => self.on_event(e)?,
                }
            };
            self.write_pending()?;
            let now = Instant::now();
            let wait = deadline
                .saturating_duration_since(now)
                .clamp(Duration::from_millis(1), FRAME_POLL);
            self.socket
                .set_read_timeout(Some(wait))
                .map_err(|e| e.to_string())?;
            let input = match self.socket.recv_from(&mut buf) {
                Ok((n, source)) => match buf[..n].try_into() {
                    Ok(contents) => Input::Receive(
                        Instant::now(),
                        Receive {
                            proto: Protocol::Udp,
                            source,
                            destination: self.local,
                            contents,
                        },
                    ),
                    // Not STUN, DTLS, RTP or RTCP: someone else's datagram.
                    Err(_) => continue,
                },
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    Input::Timeout(Instant::now())
                }
                Err(e) => return Err(e.to_string()),
            };
            self.rtc.handle_input(input).map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    fn on_event(&mut self, e: Event) -> Result<(), String> {
        match e {
            Event::MediaAdded(m) => {
                if let Some(sends) = &mut self.sends {
                    match m.kind {
                        MediaKind::Video => sends.video = Some((m.mid, None)),
                        MediaKind::Audio => sends.audio = Some((m.mid, None)),
                    }
                }
            }
            Event::Connected | Event::KeyframeRequest(_) => {
                if let Some(sends) = &self.sends {
                    sends.keyframe_wanted.store(true, Ordering::Release)
                }
            }
            Event::MediaData(data) => {
                if let Some(hears) = &mut self.hears
                    && data.params.spec().codec == Codec::Opus
                {
                    let samples = hears.decoder.decode(data.time.numer(), &data.data)?;
                    (hears.sink)(samples, hears.decoder.sample_rate());
                }
            }
            Event::IceConnectionStateChange(IceConnectionState::Disconnected) => {
                return Err("the connection was lost".into());
            }
            _ => {}
        }
        Ok(())
    }

    /// Writes every frame and packet waiting for this viewer.
    fn write_pending(&mut self) -> Result<(), String> {
        let Some(sends) = &mut self.sends else {
            return Ok(());
        };
        while let Ok(frame) = sends.frames.try_recv() {
            let rtp_time =
                MediaTime::new((frame.t.max(0.0) * 90_000.0) as u64, Frequency::NINETY_KHZ);
            write(
                &mut self.rtc,
                &mut sends.video,
                Codec::H264,
                rtp_time,
                frame.data,
            )?;
        }
        while let Ok(packet) = sends.voice.try_recv() {
            let rtp_time = MediaTime::new(packet.rtp_time, Frequency::FORTY_EIGHT_KHZ);
            write(
                &mut self.rtc,
                &mut sends.audio,
                Codec::Opus,
                rtp_time,
                packet.data,
            )?;
        }
        Ok(())
    }
}

/// Writes one unit of media on a track, finding the codec's payload type the first time; media
/// before the track is negotiated is dropped.
fn write(
    rtc: &mut Rtc,
    track: &mut Track,
    codec: Codec,
    rtp_time: MediaTime,
    data: Arc<[u8]>,
) -> Result<(), String> {
    let Some((mid, pt)) = track else {
        return Ok(());
    };
    let Some(writer) = rtc.writer(*mid) else {
        return Ok(());
    };
    let pt = match pt {
        Some(pt) => *pt,
        None => {
            let found = writer
                .payload_params()
                .find(|p| p.spec().codec == codec)
                .map(|p| p.pt())
                .ok_or_else(|| format!("the viewer's browser offered no {codec}"))?;
            *pt = Some(found);
            found
        }
    };
    writer
        .write(pt, Instant::now(), rtp_time, data)
        .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_encode_to_an_h264_keyframe_with_its_parameter_sets() {
        let (w, h) = (64u32, 48u32);
        let bgr: Vec<u8> = (0..w * h * 3).map(|i| (i % 251) as u8).collect();
        let frame = Frame {
            t: 0.5,
            width: w,
            height: h,
            bgr: Arc::new(bgr),
        };
        let mut enc = VideoEncoder::new(500_000, 10.0);
        let out = enc
            .encode(&frame, true)
            .unwrap()
            .expect("a keyframe is never skipped");
        assert_eq!(out.t, 0.5);
        // Annex B: NAL units after start codes; a keyframe carries SPS (7), PPS (8), IDR (5).
        let types: Vec<u8> = out
            .data
            .windows(4)
            .filter(|w| w[..3] == [0, 0, 1])
            .map(|w| w[3] & 0x1f)
            .collect();
        for t in [7, 8, 5] {
            assert!(types.contains(&t), "NAL types {types:?} lack {t}");
        }
        let odd = Frame { width: 63, ..frame };
        assert!(enc.encode(&odd, false).is_err());
    }
}
