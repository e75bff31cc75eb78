//! Vad: voice activity per frame, and voiced segments, from the array's audio.
//!
//! The shell around [`VadCore`]: each audio block yields the verdicts of the frames it
//! completes, sent on `voice`; segment starts and ends are `voice_segment` events.

use crate::audio::vad::{SileroConfig, VadConfig, VadCore, VadEngine};
use crate::messages::events::EventKind;
use crate::messages::{Message, MessageKind, SegmentEdge};
use crate::pipeline::params::Params;
use crate::pipeline::spec::{ActorConfig, ActorSpec, KindSpec, ParseContext, PortSpec, RateSpec};
use crate::runtime::ActorKind;
use crate::runtime::behavior::{Behavior, Outbox};
use std::sync::Arc;

pub const KIND: ActorKind = ActorKind {
    spec: KindSpec {
        name: "vad",
        summary: "voice activity and voiced segments (earshot or webrtc, with our voicing check)",
        inputs: &[PortSpec {
            name: "audio",
            kind: MessageKind::Audio,
            required: true,
        }],
        outputs: &[PortSpec {
            name: "voice",
            kind: MessageKind::Voice,
            required: false,
        }],
        rate: Some(RateSpec {
            default_hz: 62.5,
            min_hz: 33.3,
            max_hz: 100.0,
            meaning: "VAD frames per second (earshot: 62.5, webrtc: 100, 50 or 33.3)",
            bounded_by_input: None,
        }),
        parse,
        sample_rate: Some(|config, _| config.downcast_ref::<VadConfig>().map(|c| c.sample_rate)),
    },
    build,
};

fn parse(p: &mut Params<'_>, ctx: &ParseContext<'_>) -> Option<ActorConfig> {
    let engine = p.or("engine", VadEngine::Earshot);
    let d = VadConfig::new(engine);
    let threshold = p.or("threshold", d.threshold);
    let cfg = VadConfig {
        engine,
        sample_rate: p.or("sample_rate", d.sample_rate),
        frame_s: 1.0 / ctx.rate_hz,
        threshold,
        continue_threshold: p.or(
            "continue_threshold",
            VadConfig::continue_threshold_for(threshold),
        ),
        webrtc_mode: p.or("webrtc_mode", d.webrtc_mode),
        voicing_check: p.or("voicing_check", d.voicing_check),
        min_periodicity: p.or("min_periodicity", d.min_periodicity),
        min_harmonics: p.or("min_harmonics", d.min_harmonics),
        min_contrast_db: p.or("min_contrast_db", d.min_contrast_db),
        min_motion_db: p.or("min_motion_db", d.min_motion_db),
        hangover_s: p.or("hangover_s", d.hangover_s),
        min_segment_s: p.or("min_segment_s", d.min_segment_s),
        speech_activity_s: p.or("speech_activity_s", d.speech_activity_s),
        onset_rise_db: p.or("onset_rise_db", d.onset_rise_db),
        max_pre_roll_s: p.or("max_pre_roll_s", d.max_pre_roll_s),
        quiet_margin_db: p.or("quiet_margin_db", d.quiet_margin_db),
        input_gain_db: p.or("input_gain_db", d.input_gain_db),
        silero: p.or("silero", false).then(|| {
            let d = SileroConfig::default();
            SileroConfig {
                model_path: p
                    .optional::<String>("silero_model_path")
                    .map_or(d.model_path, |path| ctx.resolve(&path)),
                threshold: p.or("silero_threshold", d.threshold),
                min_heard_s: p.or("silero_min_heard_s", d.min_heard_s),
                alone_threshold: p.or("silero_alone_threshold", d.alone_threshold),
                sure_threshold: p.or("silero_sure_threshold", d.sure_threshold),
            }
        }),
    };
    if let Err(e) = cfg.validate() {
        p.reject_rate(e);
        return None;
    }
    Some(Arc::new(cfg))
}

fn build(spec: &ActorSpec) -> Result<Box<dyn Behavior>, String> {
    Ok(Box::new(Vad {
        core: VadCore::new(spec.config::<VadConfig>().clone())?,
        verdicts: Vec::new(),
    }))
}

pub struct Vad {
    core: VadCore,
    verdicts: Vec<crate::messages::VoiceActivity>,
}

impl Behavior for Vad {
    fn handle(&mut self, msg: Message, out: &mut Outbox<'_>) -> Result<(), String> {
        let Message::Audio(a) = msg else {
            return Ok(());
        };
        let rows: Vec<&[f32]> = a
            .samples
            .rows()
            .into_iter()
            .map(|r| r.to_slice().unwrap_or(&[]))
            .collect();
        self.verdicts.clear();
        self.core.push(a.t, &rows, &mut self.verdicts);
        for v in self.verdicts.drain(..) {
            if let (true, Some(seg)) = (v.edge != SegmentEdge::None, v.segment) {
                out.event(
                    v.t_end,
                    EventKind::VoiceSegment {
                        edge: v.edge,
                        segment: seg.id,
                        start: seg.start,
                        length_s: seg.length_s,
                        speech_activity: seg.speech_activity,
                    },
                );
            }
            out.send(Message::Voice(v));
        }
        Ok(())
    }
}
