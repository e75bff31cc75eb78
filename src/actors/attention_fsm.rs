//! AttentionFsm: where to look. The shell around [`AttentionFsm`](crate::attention::fsm):
//! qualified DOAs, faces, speaking faces, headings and the remote attendee's commands in; turn
//! commands and the state tuple out, each transition a `state` event and each turn a
//! `turn_command` event that says whether autonomy or the remote asked for it.
//!
//! Faces from the detector are used as they are (no speaking flags) only while no lip detector
//! has spoken for a second; with one wired, its speaking faces decide.

use crate::attention::fsm::{AttentionFsm as Core, FsmConfig, Transition, ViewFace};
use crate::messages::events::EventKind;
use crate::messages::{Message, MessageKind};
use crate::pipeline::params::Params;
use crate::pipeline::spec::{ActorConfig, ActorSpec, KindSpec, ParseContext, PortSpec};
use crate::runtime::ActorKind;
use crate::runtime::behavior::{Behavior, Outbox};
use std::sync::Arc;

pub const KIND: ActorKind = ActorKind {
    spec: KindSpec {
        name: "attention_fsm",
        summary: "the state model S(θ1..f4): turn commands from qualified DOAs and faces",
        inputs: &[
            PortSpec {
                name: "qualified",
                kind: MessageKind::QualifiedDoa,
                required: true,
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
            PortSpec {
                name: "heading",
                kind: MessageKind::Heading,
                required: false,
            },
            PortSpec {
                name: "remote",
                kind: MessageKind::Remote,
                required: false,
            },
        ],
        outputs: &[
            PortSpec {
                name: "turn",
                kind: MessageKind::Turn,
                required: false,
            },
            PortSpec {
                name: "state",
                kind: MessageKind::State,
                required: false,
            },
        ],
        rate: None,
        parse,
        sample_rate: None,
    },
    build,
};

/// How long the lip detector's word outranks the bare face detector, seconds of capture time.
const SPEAKING_FRESH_S: f64 = 1.0;

fn parse(p: &mut Params<'_>, _ctx: &ParseContext<'_>) -> Option<ActorConfig> {
    let d = FsmConfig::default();
    Some(Arc::new(FsmConfig {
        deadband_deg: p.or("deadband_deg", d.deadband_deg),
        min_hold_s: p.or("min_hold_s", d.min_hold_s),
        stable_frames: p.or("stable_frames", d.stable_frames),
        stable_spread_deg: p.or("stable_spread_deg", d.stable_spread_deg),
        settle_rate_dps: p.or("settle_rate_dps", d.settle_rate_dps),
        max_visual_correction_deg: p.or("max_visual_correction_deg", d.max_visual_correction_deg),
        center_window_deg: p.or("center_window_deg", d.center_window_deg),
        fit_spread_deg: p.or("fit_spread_deg", d.fit_spread_deg),
        manual_hold_s: p.or("manual_hold_s", d.manual_hold_s),
        face_memory_s: p.or("face_memory_s", d.face_memory_s),
    }))
}

fn build(spec: &ActorSpec) -> Result<Box<dyn Behavior>, String> {
    Ok(Box::new(AttentionFsm {
        core: Core::new(*spec.config::<FsmConfig>()),
        last_speaking_t: f64::NEG_INFINITY,
    }))
}

pub struct AttentionFsm {
    core: Core,
    last_speaking_t: f64,
}

fn publish(tr: Transition, out: &mut Outbox<'_>) {
    let s = &tr.state;
    out.event(
        s.t,
        EventKind::State {
            theta: s.theta,
            f: s.f.map(u8::from),
            target_deg: s.target_room_deg,
            reason: s.reason.clone(),
        },
    );
    if let Some(c) = tr.command {
        out.event(
            c.t,
            EventKind::TurnCommand {
                target_deg: c.target_room_deg,
                reason: c.reason,
                source: c.source,
            },
        );
        out.send(Message::Turn(c));
    }
    out.send(Message::State(tr.state));
}

impl Behavior for AttentionFsm {
    fn handle(&mut self, msg: Message, out: &mut Outbox<'_>) -> Result<(), String> {
        let transition = match msg {
            Message::Heading(h) => {
                self.core.on_heading(&h);
                None
            }
            Message::QualifiedDoa(q) => Some(self.core.on_qualified(&q)),
            Message::Remote(r) => Some(self.core.on_remote(&r)),
            Message::SpeakingFaces(s) => {
                self.last_speaking_t = s.t;
                let view: Vec<ViewFace> = s
                    .faces
                    .iter()
                    .map(|f| ViewFace {
                        id: f.id,
                        bearing_deg: f.bearing_deg,
                        speaking: Some(f.speaking),
                    })
                    .collect();
                self.core.on_faces(s.t, &view)
            }
            Message::Faces(f) if f.t - self.last_speaking_t > SPEAKING_FRESH_S => {
                let view: Vec<ViewFace> = f
                    .faces
                    .iter()
                    .map(|x| ViewFace {
                        id: x.id,
                        bearing_deg: x.bearing_deg,
                        speaking: None,
                    })
                    .collect();
                self.core.on_faces(f.t, &view)
            }
            _ => None,
        };
        if let Some(tr) = transition {
            publish(tr, out);
        }
        Ok(())
    }
}
