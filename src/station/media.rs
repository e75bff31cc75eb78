//! The station's video to the remote attendee (docs/design.md section 10): the camera's frames
//! encoded once as H.264 (openh264, Constrained Baseline, what every browser decodes) and sent
//! to each viewer over WebRTC, negotiated by WHEP (an SDP offer POSTed, the answer returned).
//!
//! WebRTC is str0m, which does no I/O of its own: each viewer gets a UDP socket on the
//! station's address (its one ICE host candidate) and a thread that moves datagrams, timeouts
//! and frames in and out of its `Rtc`. Frames reach viewers through one-frame queues that drop
//! when a viewer is slow, so encoding never waits for the network.

use crate::messages::Frame;
use openh264::OpenH264API;
use openh264::encoder::{BitRate, Encoder, EncoderConfig, FrameRate};
use openh264::formats::{BgrSliceU8, YUVBuffer};
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use str0m::change::SdpOffer;
use str0m::format::Codec;
use str0m::media::{Frequency, MediaKind, MediaTime, Mid};
use str0m::net::{Protocol, Receive};
use str0m::{Candidate, Event, IceConnectionState, Input, Output, Rtc, RtcConfig};

/// Longest a viewer's thread sleeps before it looks for a new frame.
const FRAME_POLL: Duration = Duration::from_millis(5);
/// Viewers at once: each costs a thread, a socket and its share of the uplink.
pub const MAX_VIEWERS: usize = 4;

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
    encoder: Option<(Encoder, u32, u32)>,
}

impl VideoEncoder {
    pub fn new(bitrate_bps: u32, fps: f32) -> Self {
        VideoEncoder {
            bitrate_bps,
            fps,
            encoder: None,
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
                .max_frame_rate(FrameRate::from_hz(self.fps));
            let encoder = Encoder::with_api_config(OpenH264API::from_source(), config)
                .map_err(|e| format!("cannot start the H.264 encoder: {e}"))?;
            self.encoder = Some((encoder, w, h));
        }
        let (encoder, _, _) = self.encoder.as_mut().expect("made above");
        if keyframe {
            encoder.force_intra_frame();
        }
        let yuv = YUVBuffer::from_rgb_source(BgrSliceU8::new(&frame.bgr, (w as usize, h as usize)));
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

struct Viewer {
    id: String,
    frames: crossbeam_channel::Sender<EncodedFrame>,
    done: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// Everyone watching, and the way in for a new viewer.
pub struct Viewers {
    host: IpAddr,
    viewers: Mutex<Vec<Viewer>>,
    /// A viewer connected or lost a picture: the next frame must be a keyframe.
    keyframe_wanted: Arc<AtomicBool>,
    next_id: AtomicU64,
}

impl Viewers {
    /// Viewers reach the station's media at `host` (the one host candidate it offers).
    pub fn new(host: IpAddr) -> Arc<Self> {
        Arc::new(Viewers {
            host,
            viewers: Mutex::new(Vec::new()),
            keyframe_wanted: Arc::new(AtomicBool::new(false)),
            next_id: AtomicU64::new(1),
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<Viewer>> {
        self.viewers.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Whether anyone is watching (viewers that went away are let go here).
    pub fn any(&self) -> bool {
        let mut all = self.lock();
        all.retain_mut(|v| {
            let alive = !v.done.load(Ordering::Acquire);
            if !alive && let Some(t) = v.thread.take() {
                let _ = t.join();
            }
            alive
        });
        !all.is_empty()
    }

    /// Whether the next frame must be a keyframe (asking clears it).
    pub fn take_keyframe_wanted(&self) -> bool {
        self.keyframe_wanted.swap(false, Ordering::AcqRel)
    }

    /// Hands a frame to every viewer; a viewer still busy with the last one misses it.
    pub fn send(&self, frame: &EncodedFrame) {
        for v in self.lock().iter() {
            let _ = v.frames.try_send(frame.clone());
        }
    }

    /// WHEP: answers a viewer's SDP offer and starts sending to it; the viewer's id names its
    /// session (`/whep/<id>`).
    pub fn offer(&self, offer_sdp: &str) -> Result<(String, String), String> {
        if self.any() && self.lock().len() >= MAX_VIEWERS {
            return Err(format!("{MAX_VIEWERS} viewers already watch"));
        }
        let offer = SdpOffer::from_sdp_string(offer_sdp)
            .map_err(|e| format!("the offer is not SDP: {e}"))?;
        let crypto = Arc::new(str0m::crypto::from_feature_flags());
        let mut rtc = RtcConfig::new()
            .set_crypto_provider(crypto)
            .clear_codecs()
            .enable_h264(true)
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
        let (tx, rx) = crossbeam_channel::bounded(1);
        let done = Arc::new(AtomicBool::new(false));
        let session = Session {
            rtc,
            socket,
            local,
            frames: rx,
            done: done.clone(),
            keyframe_wanted: self.keyframe_wanted.clone(),
            video: None,
        };
        let thread = std::thread::Builder::new()
            .name(format!("remote-viewer-{id}"))
            .spawn(move || session.run())
            .map_err(|e| format!("cannot start a viewer thread: {e}"))?;
        self.lock().push(Viewer {
            id: id.clone(),
            frames: tx,
            done,
            thread: Some(thread),
        });
        Ok((id, answer.to_sdp_string()))
    }

    /// Ends one viewer's session (WHEP's DELETE); false if there was none of that id.
    pub fn end(&self, id: &str) -> bool {
        let found = self
            .lock()
            .iter()
            .find(|v| v.id == id)
            .map(|v| v.done.store(true, Ordering::Release))
            .is_some();
        self.any();
        found
    }

    /// Ends every session and waits for their threads.
    pub fn end_all(&self) {
        for v in self.lock().iter() {
            v.done.store(true, Ordering::Release);
        }
        self.any();
    }
}

/// One viewer's WebRTC session, driven by its own thread.
struct Session {
    rtc: Rtc,
    socket: UdpSocket,
    local: SocketAddr,
    frames: crossbeam_channel::Receiver<EncodedFrame>,
    done: Arc<AtomicBool>,
    keyframe_wanted: Arc<AtomicBool>,
    video: Option<Mid>,
}

impl Session {
    fn run(mut self) {
        if let Err(e) = self.drive() {
            tracing::info!("a remote viewer left: {e}");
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
            while let Ok(frame) = self.frames.try_recv() {
                self.write(&frame)?;
            }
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
            Event::MediaAdded(m) if m.kind == MediaKind::Video => self.video = Some(m.mid),
            Event::Connected | Event::KeyframeRequest(_) => {
                self.keyframe_wanted.store(true, Ordering::Release)
            }
            Event::IceConnectionStateChange(IceConnectionState::Disconnected) => {
                return Err("the connection was lost".into());
            }
            _ => {}
        }
        Ok(())
    }

    fn write(&mut self, frame: &EncodedFrame) -> Result<(), String> {
        let Some(mid) = self.video else {
            return Ok(());
        };
        let Some(writer) = self.rtc.writer(mid) else {
            return Ok(());
        };
        let Some(pt) = writer
            .payload_params()
            .find(|p| p.spec().codec == Codec::H264)
            .map(|p| p.pt())
        else {
            return Err("the viewer's browser offered no H.264".into());
        };
        let rtp_time = MediaTime::new((frame.t.max(0.0) * 90_000.0) as u64, Frequency::NINETY_KHZ);
        writer
            .write(pt, Instant::now(), rtp_time, frame.data.clone())
            .map_err(|e| e.to_string())
    }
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
