//! LipDetector: which of the tracked faces is speaking. The shell around `vision::lips`: it
//! pairs each `faces` message with its frame (by capture time), feeds VAD verdicts in when
//! `voice` is wired, and sends a speaking flag and score per face.

use crate::messages::events::{EventKind, FaceJudged};
use crate::messages::{Frame, Message, MessageKind, SpeakingFace, SpeakingFaces};
use crate::pipeline::params::Params;
use crate::pipeline::spec::{ActorConfig, ActorSpec, KindSpec, ParseContext, PortSpec, RateSpec};
use crate::runtime::ActorKind;
use crate::runtime::behavior::{Behavior, Outbox};
use crate::vision::lips::{Gray, LipConfig, LipCore};
use std::collections::VecDeque;
use std::sync::Arc;

pub const KIND: ActorKind = ActorKind {
    spec: KindSpec {
        name: "lip_detector",
        summary: "speaking score per face: mouth motion in time with the voice",
        inputs: &[
            PortSpec {
                name: "faces",
                kind: MessageKind::Faces,
                required: true,
            },
            PortSpec {
                name: "frame",
                kind: MessageKind::Frame,
                required: true,
            },
            PortSpec {
                name: "voice",
                kind: MessageKind::Voice,
                required: false,
            },
        ],
        outputs: &[PortSpec {
            name: "speaking",
            kind: MessageKind::SpeakingFaces,
            required: false,
        }],
        rate: Some(RateSpec {
            default_hz: 10.0,
            min_hz: 1.0,
            max_hz: 30.0,
            meaning: "face sets judged per second",
            bounded_by_input: Some("faces"),
        }),
        parse,
        sample_rate: None,
    },
    build,
};

fn parse(p: &mut Params<'_>, _ctx: &ParseContext<'_>) -> Option<ActorConfig> {
    let d = LipConfig::default();
    Some(Arc::new(LipConfig {
        window_s: p.or("window_s", d.window_s),
        threshold: p.or("threshold", d.threshold),
        share_of_top: p.or("share_of_top", d.share_of_top),
        min_voiced_share: p.or("min_voiced_share", d.min_voiced_share),
        min_growth: p.or("min_growth", d.min_growth),
    }))
}

fn build(spec: &ActorSpec) -> Result<Box<dyn Behavior>, String> {
    Ok(Box::new(LipDetector {
        core: LipCore::new(*spec.config::<LipConfig>()),
        frames: VecDeque::new(),
        waiting: VecDeque::new(),
    }))
}

/// Frames and face sets kept while waiting for their partner.
const KEEP: usize = 8;

pub struct LipDetector {
    core: LipCore,
    frames: VecDeque<Frame>,
    waiting: VecDeque<crate::messages::Faces>,
}

impl LipDetector {
    fn judge(&mut self, out: &mut Outbox<'_>) {
        while let Some(faces) = self.waiting.front() {
            let Some(frame) = self.frames.iter().find(|f| f.t == faces.t) else {
                break;
            };
            let gray = crate::vision::detect::gray_pixels(frame);
            let image = Gray {
                width: frame.width as usize,
                height: frame.height as usize,
                pixels: &gray,
            };
            let verdicts = self.core.on_frame(faces.t, &image, &faces.faces);
            let speaking: Vec<SpeakingFace> = faces
                .faces
                .iter()
                .filter_map(|f| {
                    let v = verdicts.iter().find(|v| v.id == f.id)?;
                    Some(SpeakingFace {
                        id: f.id,
                        bearing_deg: f.bearing_deg,
                        speaking: v.speaking,
                        score: v.score,
                    })
                })
                .collect();
            let judged = speaking
                .iter()
                .map(|f| FaceJudged {
                    id: f.id,
                    bearing_deg: f.bearing_deg,
                    speaking: f.speaking,
                    score: f.score,
                })
                .collect();
            out.event(faces.t, EventKind::Speaking { faces: judged });
            out.send(Message::SpeakingFaces(SpeakingFaces {
                t: faces.t,
                faces: speaking,
            }));
            self.waiting.pop_front();
        }
    }
}

impl Behavior for LipDetector {
    fn handle(&mut self, msg: Message, out: &mut Outbox<'_>) -> Result<(), String> {
        match msg {
            Message::Voice(v) => self.core.on_voice(v.t, v.t_end, v.voiced),
            Message::Frame(f) => {
                self.frames.push_back(f);
                if self.frames.len() > KEEP {
                    self.frames.pop_front();
                }
                self.judge(out);
            }
            Message::Faces(f) => {
                self.waiting.push_back(f);
                if self.waiting.len() > KEEP {
                    self.waiting.pop_front();
                }
                self.judge(out);
            }
            _ => {}
        }
        Ok(())
    }
}
