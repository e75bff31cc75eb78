//! FaceDetector: faces in each frame (YuNet, or the paper's Haar cascade), with stable track
//! ids and the bearing of each face's center. Each processed frame is a `faces` event.

use crate::messages::events::{EventKind, FaceSeen};
use crate::messages::{Faces, Message, MessageKind};
use crate::pipeline::params::Params;
use crate::pipeline::spec::{ActorConfig, ActorSpec, KindSpec, ParseContext, PortSpec, RateSpec};
use crate::runtime::ActorKind;
use crate::runtime::behavior::{Behavior, Outbox, StartContext};
use crate::vision::detect::{FaceDetector as Detector, FaceModel, TrackedFaces};
use std::path::PathBuf;
use std::sync::Arc;

pub const KIND: ActorKind = ActorKind {
    spec: KindSpec {
        name: "face_detector",
        summary: "faces per frame (YuNet or Haar), tracked, with bearings",
        inputs: &[PortSpec {
            name: "frame",
            kind: MessageKind::Frame,
            required: true,
        }],
        outputs: &[PortSpec {
            name: "faces",
            kind: MessageKind::Faces,
            required: false,
        }],
        rate: Some(RateSpec {
            default_hz: 10.0,
            min_hz: 1.0,
            max_hz: 30.0,
            meaning: "frames processed per second (frames coming faster are skipped)",
            bounded_by_input: Some("frame"),
        }),
        parse,
        sample_rate: None,
    },
    build,
};

/// How much a frame is shrunk before detection unless the file says otherwise (`avatar faces`
/// uses the same by default).
pub const DEFAULT_INPUT_SCALE: f32 = 0.5;

/// The least YuNet score taken as a face unless the file says otherwise (`avatar faces` and
/// `avatar bench vision` use the same). At the half size a portrait 150 rows tall scores
/// about 0.79, and the first box on a face-free fixture photo comes at 0.6
/// (docs/benchmarks.md, the vision section).
pub const DEFAULT_SCORE_THRESHOLD: f32 = 0.7;

#[derive(Clone, Debug)]
pub struct DetectorConfig {
    pub model: FaceModel,
    pub model_path: PathBuf,
    pub hfov_deg: f64,
    pub score_threshold: f32,
    /// YuNet sees the frame shrunk by this.
    pub input_scale: f32,
    pub period_s: f64,
}

fn default_model_file(model: FaceModel) -> &'static str {
    match model {
        FaceModel::Yunet => "models/face_detection_yunet_2023mar.onnx",
        FaceModel::Haar => "models/haarcascade_frontalface_default.xml",
    }
}

fn parse(p: &mut Params<'_>, ctx: &ParseContext<'_>) -> Option<ActorConfig> {
    let model = p.or("model", FaceModel::Yunet);
    let model_path = match p.optional::<String>("model_path") {
        Some(path) => ctx.resolve(&path),
        None => crate::fixtures::cache_dir().join(default_model_file(model)),
    };
    let hfov_deg = p.or("hfov_deg", 60.0);
    if !(hfov_deg > 1.0 && hfov_deg < 179.0) {
        p.reject(
            "hfov_deg",
            "expected a field of view between 1 and 179 degrees",
        );
    }
    Some(Arc::new(DetectorConfig {
        model,
        model_path,
        hfov_deg,
        score_threshold: p.or("score_threshold", DEFAULT_SCORE_THRESHOLD),
        input_scale: p.or("input_scale", DEFAULT_INPUT_SCALE),
        period_s: 1.0 / ctx.rate_hz,
    }))
}

fn build(spec: &ActorSpec) -> Result<Box<dyn Behavior>, String> {
    Ok(Box::new(FaceDetectorActor {
        cfg: spec.config::<DetectorConfig>().clone(),
        faces: None,
        last_t: f64::NEG_INFINITY,
    }))
}

pub struct FaceDetectorActor {
    cfg: DetectorConfig,
    faces: Option<TrackedFaces>,
    last_t: f64,
}

impl Behavior for FaceDetectorActor {
    fn start(&mut self, _ctx: &mut StartContext<'_>) -> Result<(), String> {
        let detector = Detector::open(
            self.cfg.model,
            &self.cfg.model_path,
            self.cfg.score_threshold,
            self.cfg.input_scale,
        )?;
        self.faces = Some(TrackedFaces::new(detector, self.cfg.hfov_deg));
        Ok(())
    }

    fn handle(&mut self, msg: Message, out: &mut Outbox<'_>) -> Result<(), String> {
        let Message::Frame(frame) = msg else {
            return Ok(());
        };
        // Honour the rate: a frame closer than one period to the last processed one waits out.
        if frame.t - self.last_t < self.cfg.period_s * 0.9 {
            return Ok(());
        }
        self.last_t = frame.t;
        let faces = self
            .faces
            .as_mut()
            .ok_or("the detector is not open")?
            .faces(&frame)?;
        let seen = faces
            .iter()
            .map(|f| FaceSeen {
                id: f.id,
                bearing_deg: f.bearing_deg,
                score: f.score,
            })
            .collect();
        out.event(
            frame.t,
            EventKind::Faces {
                count: faces.len(),
                faces: seen,
            },
        );
        out.send(Message::Faces(Faces {
            t: frame.t,
            width: frame.width,
            height: frame.height,
            faces,
        }));
        Ok(())
    }
}
