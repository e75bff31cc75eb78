//! CameraCapture: frames from a V4L2 camera (OpenCV `VideoCapture`), a video file or folder of
//! images, or the simulated meeting's view.
//!
//! The capture thread hands frames over a one-frame channel that keeps only the newest, so a
//! busy detector always gets the latest view; what it skipped is counted as drops. A camera
//! that stops delivering is reported (`camera_lost`) and reopened every second, never a crash.

use crate::messages::events::EventKind;
use crate::messages::{Message, MessageKind};
use crate::pipeline::params::Params;
use crate::pipeline::schema::OverflowPolicy;
use crate::pipeline::spec::{
    ActorConfig, ActorSpec, KindSpec, ParseContext, PortSpec, RateSpec, SimulatedDevice,
};
use crate::runtime::ActorKind;
use crate::runtime::Env;
use crate::runtime::behavior::{Behavior, CaptureThread, Outbox, SourceSender, StartContext};
use crate::station::stamp;
use opencv::prelude::*;
use opencv::videoio;
use serde::Deserialize;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub const KIND: ActorKind = ActorKind {
    spec: KindSpec {
        name: "camera_capture",
        summary: "frames from a V4L2 camera, a video file or folder, or the simulated view",
        inputs: &[],
        outputs: &[PortSpec {
            name: "frame",
            kind: MessageKind::Frame,
            required: false,
        }],
        rate: Some(RateSpec {
            default_hz: 10.0,
            min_hz: 1.0,
            max_hz: 30.0,
            meaning: "frames per second",
            bounded_by_input: None,
        }),
        parse,
        sample_rate: None,
    },
    build,
};

#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
enum SourceKind {
    V4l2,
    File,
    Sim,
}

#[derive(Clone, Debug, PartialEq)]
pub enum CameraSource {
    V4l2 {
        device: String,
        width: u32,
        height: u32,
    },
    File {
        path: PathBuf,
        pace: crate::actors::mic_capture::Pace,
    },
    Sim,
}

#[derive(Clone, Debug, PartialEq)]
pub struct CameraConfig {
    pub source: CameraSource,
    pub fps: f64,
    /// Draw the wall clock into each frame as it is handed on (`station::stamp`), to measure
    /// the remote attendee's latency.
    pub stamp_wall_clock: bool,
}

fn parse(p: &mut Params<'_>, ctx: &ParseContext<'_>) -> Option<ActorConfig> {
    let source = p.required::<SourceKind>("source", "\"v4l2\", \"file\" or \"sim\"")?;
    let source = match source {
        SourceKind::V4l2 => CameraSource::V4l2 {
            device: p.or("device", "/dev/video0".to_string()),
            width: p.or("width", 640),
            height: p.or("height", 480),
        },
        SourceKind::File => {
            let path =
                ctx.resolve(&p.required::<String>("path", "a video file or a folder of images")?);
            if !path.exists() {
                p.reject(
                    "path",
                    format!("no such file or folder: {}", path.display()),
                );
            }
            CameraSource::File {
                path,
                pace: p.or("pace", crate::actors::mic_capture::Pace::Realtime),
            }
        }
        SourceKind::Sim => {
            ctx.uses_simulated(SimulatedDevice::Capture);
            CameraSource::Sim
        }
    };
    Some(Arc::new(CameraConfig {
        source,
        fps: ctx.rate_hz,
        stamp_wall_clock: p.or("stamp_wall_clock", false),
    }))
}

fn build(spec: &ActorSpec) -> Result<Box<dyn Behavior>, String> {
    Ok(Box::new(CameraCapture {
        config: spec.config::<CameraConfig>().clone(),
        capture: None,
        lost: Arc::new(AtomicU64::new(0)),
        lost_reported: 0,
    }))
}

pub struct CameraCapture {
    config: CameraConfig,
    capture: Option<CaptureThread>,
    lost: Arc<AtomicU64>,
    lost_reported: u64,
}

impl Behavior for CameraCapture {
    fn start(&mut self, ctx: &mut StartContext<'_>) -> Result<(), String> {
        let policy = match &self.config.source {
            CameraSource::File {
                pace: crate::actors::mic_capture::Pace::Fast,
                ..
            } => OverflowPolicy::Block,
            _ => OverflowPolicy::DropOldest,
        };
        let sender = ctx.source("capture", 1, policy);
        let thread = match &self.config.source {
            CameraSource::V4l2 {
                device,
                width,
                height,
            } => spawn_v4l2(
                device.clone(),
                *width,
                *height,
                self.config.fps,
                sender.clone(),
                ctx.env().clone(),
                self.lost.clone(),
            )?,
            CameraSource::File { path, pace } => spawn_file(path.clone(), *pace, sender.clone())?,
            CameraSource::Sim => ctx
                .env()
                .devices("source")
                .and_then(|d| d.spawn_camera(self.config.fps, sender.clone()))
                .map_err(|e| e.to_string())?,
        };
        self.capture = Some(CaptureThread::new(sender, thread));
        Ok(())
    }

    fn handle(&mut self, msg: Message, out: &mut Outbox<'_>) -> Result<(), String> {
        let t = msg.t();
        if let Message::Frame(mut f) = msg {
            if self.config.stamp_wall_clock {
                let (w, h) = (f.width as usize, f.height as usize);
                stamp::draw(
                    Arc::make_mut(&mut f.bgr).as_mut_slice(),
                    w,
                    h,
                    stamp::now_ms(),
                );
            }
            out.send(Message::Frame(f));
        }
        let lost = self.lost.load(Ordering::Relaxed);
        if lost > self.lost_reported {
            out.event(t, EventKind::CameraLost { times: lost });
            self.lost_reported = lost;
        }
        Ok(())
    }

    fn stop(&mut self) {
        if let Some(c) = self.capture.take() {
            c.stop();
        }
    }
}

fn open_v4l2(
    device: &str,
    width: u32,
    height: u32,
    fps: f64,
) -> Result<videoio::VideoCapture, String> {
    let err = |e: opencv::Error| format!("camera {device}: {}", e.message);
    let mut cap = match device.parse::<i32>() {
        Ok(index) => videoio::VideoCapture::new(index, videoio::CAP_V4L2).map_err(err)?,
        Err(_) => videoio::VideoCapture::from_file(device, videoio::CAP_V4L2).map_err(err)?,
    };
    if !cap.is_opened().unwrap_or(false) {
        return Err(format!(
            "camera {device}: cannot open it (is it plugged in, and is this its device?)"
        ));
    }
    let _ = cap.set(videoio::CAP_PROP_FRAME_WIDTH, width as f64);
    let _ = cap.set(videoio::CAP_PROP_FRAME_HEIGHT, height as f64);
    let _ = cap.set(videoio::CAP_PROP_FPS, fps);
    Ok(cap)
}

fn spawn_v4l2(
    device: String,
    width: u32,
    height: u32,
    fps: f64,
    sender: SourceSender,
    env: Arc<Env>,
    lost: Arc<AtomicU64>,
) -> Result<JoinHandle<()>, String> {
    // The first open must work: a wrong device is the user's mistake, reported at start.
    let mut cap = Some(open_v4l2(&device, width, height, fps)?);
    std::thread::Builder::new()
        .name("camera-v4l2".into())
        .spawn(move || {
            let period = Duration::from_secs_f64(1.0 / fps);
            let mut next = Instant::now();
            while !sender.is_closed() {
                let Some(c) = cap.as_mut() else {
                    std::thread::sleep(Duration::from_secs(1));
                    cap = open_v4l2(&device, width, height, fps).ok();
                    continue;
                };
                let mut m = opencv::core::Mat::default();
                match c.read(&mut m) {
                    Ok(true) if !m.empty() => {
                        if let Ok(f) = crate::vision::detect::from_mat(&m, env.now()) {
                            sender.send(Message::Frame(f));
                        }
                    }
                    _ => {
                        // Unplugged or failing: say so, and try again in a second.
                        lost.fetch_add(1, Ordering::Relaxed);
                        cap = None;
                    }
                }
                next += period;
                if let Some(wait) = next.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                } else {
                    next = Instant::now();
                }
            }
        })
        .map_err(|e| format!("cannot start the camera thread: {e}"))
}

fn spawn_file(
    path: PathBuf,
    pace: crate::actors::mic_capture::Pace,
    sender: SourceSender,
) -> Result<JoinHandle<()>, String> {
    // Opened once here so a bad file is an error at start; the reader itself is not Send, so
    // the thread opens its own.
    drop(crate::vision::offline::frames(&path)?);
    std::thread::Builder::new()
        .name("camera-file".into())
        .spawn(move || {
            let started = Instant::now();
            let frames = match crate::vision::offline::frames(&path) {
                Ok(f) => f,
                Err(e) => return sender.fail(e),
            };
            for f in frames {
                if sender.is_closed() {
                    return;
                }
                match f {
                    Ok(frame) => {
                        let due = Duration::from_secs_f64(frame.t);
                        let wait = due
                            .checked_sub(started.elapsed())
                            .filter(|_| pace == crate::actors::mic_capture::Pace::Realtime);
                        if let Some(wait) = wait {
                            std::thread::sleep(wait);
                        }
                        sender.send(Message::Frame(frame));
                    }
                    Err(e) => {
                        sender.fail(format!("{}: {e}", path.display()));
                        return;
                    }
                }
            }
            sender.finish();
        })
        .map_err(|e| format!("cannot start the camera thread: {e}"))
}
