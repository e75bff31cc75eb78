//! Tdoa: direction of arrival of each voiced segment, in the robot and the room frame.
//!
//! The shell around [`TdoaCore`]: audio, VAD verdicts and headings go in by capture time, and
//! every estimate the core completes is sent on `doa` and logged as a `doa` event; one the core
//! holds back as the robot's own loudspeaker's is logged as `doa_from_loudspeaker`.

use crate::audio::doa::{DoaConfig, DoaMethod, SecondSourceConfig, VoiceDirectionConfig};
use crate::audio::geometry::ArrayGeometry;
use crate::audio::tdoa::{LoudspeakerGate, TdoaConfig, TdoaCore};
use crate::audio::voice_beams::VoiceBeamsConfig;
use crate::messages::events::EventKind;
use crate::messages::{Message, MessageKind};
use crate::pipeline::params::Params;
use crate::pipeline::spec::{ActorConfig, ActorSpec, KindSpec, ParseContext, PortSpec, RateSpec};
use crate::runtime::ActorKind;
use crate::runtime::behavior::{Behavior, Outbox};
use std::sync::Arc;

pub const KIND: ActorKind = ActorKind {
    spec: KindSpec {
        name: "tdoa",
        summary: "direction of arrival of voiced segments (SRP-PHAT over all pairs, or the paper's gcc2pair)",
        inputs: &[
            PortSpec {
                name: "audio",
                kind: MessageKind::Audio,
                required: true,
            },
            PortSpec {
                name: "voice",
                kind: MessageKind::Voice,
                required: true,
            },
            PortSpec {
                name: "heading",
                kind: MessageKind::Heading,
                required: false,
            },
        ],
        outputs: &[PortSpec {
            name: "doa",
            kind: MessageKind::Doa,
            required: false,
        }],
        rate: Some(RateSpec {
            default_hz: 1.0,
            min_hz: 0.2,
            max_hz: 5.0,
            meaning: "estimates per second while a segment continues (windows of 200 ms or more)",
            bounded_by_input: None,
        }),
        parse,
        sample_rate: Some(|config, port| {
            let c = config.downcast_ref::<TdoaActorConfig>()?;
            (port == "audio").then_some(c.tdoa.doa.sample_rate)
        }),
    },
    build,
};

#[derive(Clone, Debug)]
pub struct TdoaActorConfig {
    pub geometry: ArrayGeometry,
    pub tdoa: TdoaConfig,
}

/// Reads `array = "respeaker4"` or `mics = [[x, y, z], ...]`.
pub fn parse_geometry(p: &mut Params<'_>) -> Option<ArrayGeometry> {
    let mics: Option<Vec<[f64; 3]>> = p.optional("mics");
    let array: Option<String> = p.optional("array");
    match (mics, array) {
        (Some(_), Some(_)) => {
            p.reject("mics", "give either array or mics, not both");
            None
        }
        (Some(m), None) => ArrayGeometry::new(m).map_err(|e| p.reject("mics", e)).ok(),
        (None, name) => {
            let name = name.unwrap_or_else(|| "respeaker4".into());
            let g = ArrayGeometry::preset(&name);
            if g.is_none() {
                p.reject(
                    "array",
                    format!(
                        "unknown array \"{name}\"; known: {}",
                        ArrayGeometry::PRESETS.join(", ")
                    ),
                );
            }
            g
        }
    }
}

/// A part of the estimator only SRP has, switched by the boolean parameter `name` (default
/// `on`): `part` when it is on.
fn srp_only<T>(
    p: &mut Params<'_>,
    method: DoaMethod,
    name: &'static str,
    on: bool,
    part: T,
) -> Option<T> {
    let on = p.or(name, on);
    if on && method != DoaMethod::Srp {
        p.reject(name, "only method = \"srp\" has it");
    }
    on.then_some(part)
}

fn parse(p: &mut Params<'_>, ctx: &ParseContext<'_>) -> Option<ActorConfig> {
    let geometry = parse_geometry(p);
    let method = p.or("method", DoaMethod::Srp);
    let mut doa = DoaConfig::new(method, p.or("sample_rate", 16_000));
    doa.band_hz = p.or("band_hz", doa.band_hz);
    doa.az_step_deg = p.or("az_step_deg", doa.az_step_deg);
    doa.elevations_deg = p.or("elevations_deg", doa.elevations_deg.clone());
    doa.onset_weighting = p.or("onset_weighting", doa.onset_weighting);
    doa.broadband_onset_share = p.or_within(
        "broadband_onset_share",
        doa.broadband_onset_share,
        0.0..=1.0,
        "expected 0 (off) to 1",
    );
    doa.broadband_onset_falloff = p.or_within(
        "broadband_onset_falloff",
        doa.broadband_onset_falloff,
        1..=16,
        "expected a whole number from 1 to 16",
    );
    doa.cdr_sharpness = p.or_within(
        "cdr_sharpness",
        doa.cdr_sharpness,
        0..=64,
        "expected a whole number from 0 (off) to 64",
    );
    doa.cdr_smoothing = p.or("cdr_smoothing", doa.cdr_smoothing);
    doa.min_evidence = p.or("min_evidence", doa.min_evidence);
    doa.look_back_s = p.or_within(
        "look_back_s",
        doa.look_back_s,
        0.0..=4.0,
        "expected 0 (off) to 4 seconds",
    );
    let second = doa.second_source.unwrap_or_default();
    let second = SecondSourceConfig {
        min_share: p.or_within(
            "second_source_min_share",
            second.min_share,
            0.0..=1.0,
            "expected 0 to 1",
        ),
        min_separation_deg: p.or_within(
            "second_source_min_separation_deg",
            second.min_separation_deg,
            5.0..=180.0,
            "expected 5 to 180 degrees",
        ),
        split_min_s: p.or_within(
            "second_source_split_min_s",
            second.split_min_s,
            0.0..=10.0,
            "expected 0 to 10 seconds",
        ),
        split_min_response: p.or_within(
            "second_source_split_min_response",
            second.split_min_response,
            0.0..=1.0,
            "expected 0 to 1",
        ),
    };
    let on = doa.second_source.is_some();
    doa.second_source = srp_only(p, method, "second_source", on, second);
    let voice = doa.voice_direction.unwrap_or_default();
    let voice = VoiceDirectionConfig {
        min_share: p.or_within(
            "voice_direction_min_share",
            voice.min_share,
            0.0..=1.0,
            "expected 0 to 1",
        ),
        ..voice
    };
    let on = doa.voice_direction.is_some();
    doa.voice_direction = srp_only(p, method, "voice_direction", on, voice);
    let mut tdoa = TdoaConfig::new(doa);
    let on = tdoa.voice_beams.is_some();
    tdoa.voice_beams = srp_only(p, method, "voice_beams", on, VoiceBeamsConfig::default());
    if tdoa.voice_beams.is_some() && method == DoaMethod::Srp && tdoa.doa.second_source.is_none() {
        p.reject(
            "voice_beams",
            "it weighs a second source: needs second_source = true",
        );
    }
    tdoa.update_s = 1.0 / ctx.rate_hz;
    tdoa.min_voiced_s = p.or("min_voiced_s", tdoa.min_voiced_s);
    tdoa.max_window_s = p.or("max_window_s", tdoa.max_window_s);
    tdoa.max_listen_rate_dps = p.or("max_listen_rate_dps", tdoa.max_listen_rate_dps);
    tdoa.estimate_after_turn = p.or("estimate_after_turn", tdoa.estimate_after_turn);
    let pause = p.or_within(
        "estimate_after_pause_s",
        tdoa.estimate_after_pause_s.unwrap_or(0.0),
        0.0..=2.0,
        "expected 0 (off) to 2 seconds",
    );
    tdoa.estimate_after_pause_s = (pause > 0.0).then_some(pause);
    tdoa.min_voiced_fraction = p.or("min_voiced_fraction", tdoa.min_voiced_fraction);
    tdoa.loudspeaker = p
        .optional::<f64>("loudspeaker_azimuth_deg")
        .map(|azimuth_deg| LoudspeakerGate {
            azimuth_deg,
            half_width_deg: p.or_within(
                "loudspeaker_gate_deg",
                20.0,
                0.0..=90.0,
                "expected 0 to 90 degrees",
            ),
            tail_s: p.or_within(
                "loudspeaker_tail_s",
                0.5,
                0.0..=3.0,
                "expected 0 to 3 seconds",
            ),
            min_confidence: p.or_within(
                "loudspeaker_min_confidence",
                0.6,
                0.0..=1.0,
                "expected 0 to 1",
            ),
        });
    if tdoa.doa.band_hz.0 >= tdoa.doa.band_hz.1 || tdoa.doa.band_hz.0.is_nan() {
        p.reject("band_hz", "expected [low, high] with low < high");
    }
    if !(tdoa.doa.az_step_deg > 0.0 && tdoa.doa.az_step_deg <= 10.0) {
        p.reject("az_step_deg", "expected more than 0 and at most 10 degrees");
    }
    if !(0.0..1.0).contains(&tdoa.doa.cdr_smoothing) {
        p.reject(
            "cdr_smoothing",
            "expected a forgetting factor from 0 up to (not) 1",
        );
    }
    Some(Arc::new(TdoaActorConfig {
        geometry: geometry?,
        tdoa,
    }))
}

fn build(spec: &ActorSpec) -> Result<Box<dyn Behavior>, String> {
    let cfg = spec.config::<TdoaActorConfig>();
    Ok(Box::new(Tdoa {
        core: TdoaCore::new(&cfg.geometry, cfg.tdoa.clone())?,
    }))
}

pub struct Tdoa {
    core: TdoaCore,
}

impl Behavior for Tdoa {
    fn handle(&mut self, msg: Message, out: &mut Outbox<'_>) -> Result<(), String> {
        let estimates = match msg {
            Message::Audio(a) => self.core.on_audio(&a)?,
            Message::Voice(v) => self.core.on_voice(&v),
            Message::Heading(h) => {
                self.core.on_heading(&h);
                Vec::new()
            }
            _ => Vec::new(),
        };
        for d in self.core.take_from_loudspeaker() {
            out.event(
                d.t,
                EventKind::DoaFromLoudspeaker {
                    robot_deg: d.robot_azimuth_deg,
                    room_deg: d.room_azimuth_deg,
                    segment: d.segment_id,
                },
            );
        }
        for d in estimates {
            out.event(
                d.t,
                EventKind::Doa {
                    robot_deg: d.robot_azimuth_deg,
                    room_deg: d.room_azimuth_deg,
                    confidence: d.confidence,
                    segment: d.segment_id,
                    window_start: d.window_start,
                    speech_activity: d.speech_activity,
                    while_turning: d.while_turning,
                    heading_deg: d.heading_deg,
                    second: d.second,
                },
            );
            out.send(Message::Doa(d));
        }
        Ok(())
    }
}
