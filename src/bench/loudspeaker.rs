//! `avatar bench loudspeaker`: the robot's own loudspeaker in simulated meetings
//! (docs/design.md section 11), through the whole meeting pipeline: the remote attendee talking
//! through it with nobody else speaking, and over a local talker (double talk); and what echo
//! cancellation costs beside the audio chain, in the same run.
//!
//! The scenarios are `fixtures/scenarios/loudspeaker/development` (what the gate's settings
//! were chosen on) and `held_out` (never tuned on); both are quoted. The truth is the
//! scenario: where each person sits and when they and the loudspeaker speak.

use crate::actors::mic_capture::MicConfig;
use crate::actors::tdoa::TdoaActorConfig;
use crate::angles::wrap_delta;
use crate::audio::echo::{Canceller, CancellerKind};
use crate::eval::run::{RunConfig, run_scenario};
use crate::messages::events::{Event, EventKind};
use crate::runtime::simtime::Pace;
use crate::runtime::stats::thread_cpu_time;
use crate::sim::room::Rng;
use crate::sim::scenario::Scenario;
use ndarray::Array2;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A DOA this close to the loudspeaker's direction is toward it.
const TOWARD_DEG: f64 = 20.0;
/// A DOA this close to a talker found them.
const FOUND_DEG: f64 = 10.0;
/// The room's decay after the loudspeaker stops, counted as its time.
const TAIL_S: f64 = 0.5;

/// What one scenario came to.
struct Outcome {
    name: String,
    /// DOAs sent on while the loudspeaker played, and those of them toward it.
    doas_while_playing: usize,
    toward_loudspeaker: usize,
    held_back: usize,
    turns_while_playing: usize,
    /// One-second slots of local speech while the loudspeaker played, and those with a DOA of
    /// the talker.
    talker_slots: usize,
    talker_found: usize,
}

fn scenarios(part: &str) -> Result<Vec<PathBuf>, String> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/scenarios/loudspeaker")
        .join(part);
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    paths.sort();
    Ok(paths)
}

fn playing(s: &Scenario, t: f64) -> bool {
    s.remote_utterances
        .iter()
        .any(|u| t >= u.start_s && t <= u.start_s + u.duration_s + TAIL_S)
}

fn judge(s: &Scenario, events: &[Event]) -> Outcome {
    let [x, y, _] = s.speaker_offset_m;
    let loudspeaker_deg = y.atan2(x).to_degrees();
    let while_playing = |e: &&Event| playing(s, e.t);
    let doas: Vec<(f64, f64, f64)> = events
        .iter()
        .filter(while_playing)
        .filter_map(|e| match e.kind {
            EventKind::Doa {
                robot_deg,
                room_deg,
                ..
            } => Some((e.t, robot_deg, room_deg)),
            _ => None,
        })
        .collect();
    let count = |name: &str| {
        events
            .iter()
            .filter(while_playing)
            .filter(|e| e.kind.name() == name)
            .count()
    };
    let (mut talker_slots, mut talker_found) = (0, 0);
    for u in &s.utterances {
        let room_deg = s.room_azimuth(s.people[u.who].azimuth_deg);
        let mut slot = u.start_s;
        while slot + 1.0 <= u.start_s + u.duration_s + 1e-9 {
            if playing(s, slot) && playing(s, slot + 1.0) {
                talker_slots += 1;
                // An estimate covers the second before it; its middle places it in a slot.
                let found = doas.iter().any(|&(t, _, az)| {
                    (slot..slot + 1.0).contains(&(t - 0.5))
                        && wrap_delta(az, room_deg).abs() <= FOUND_DEG
                });
                talker_found += usize::from(found);
            }
            slot += 1.0;
        }
    }
    Outcome {
        name: s.name.clone(),
        doas_while_playing: doas.len(),
        toward_loudspeaker: doas
            .iter()
            .filter(|d| wrap_delta(d.1, loudspeaker_deg).abs() <= TOWARD_DEG)
            .count(),
        held_back: count("doa_from_loudspeaker"),
        turns_while_playing: count("turn_command"),
        talker_slots,
        talker_found,
    }
}

/// What the pipeline file sets against its loudspeaker: the echo canceller's filter length
/// (seconds) and the DOA gate, in the bench's header words.
fn settings(pipeline: &Path) -> Result<(f64, CancellerKind, String), String> {
    let spec = crate::actors::REGISTRY
        .load(pipeline)
        .map_err(|e| e.to_string())?;
    let of_kind = |kind: &str| {
        spec.actors
            .iter()
            .find(|a| a.kind.name == kind)
            .ok_or_else(|| format!("{}: no {kind} actor", pipeline.display()))
    };
    let mic = of_kind("mic_capture")?.config::<MicConfig>();
    let (filter_s, canceller) = (mic.echo_filter_s, mic.echo_canceller);
    let gate = match &of_kind("tdoa")?
        .config::<TdoaActorConfig>()
        .tdoa
        .loudspeaker
    {
        Some(g) => format!(
            "DOAs within {}° of the loudspeaker, or under {} confidence, held back while it plays and {} s after",
            g.half_width_deg, g.min_confidence, g.tail_s
        ),
        None => "no DOA gate".to_string(),
    };
    let cancel = if filter_s > 0.0 {
        format!(
            "echo cancellation ({}; nlms filters of {} ms)",
            canceller.name(),
            (filter_s * 1000.0).round()
        )
    } else {
        "no echo cancellation".to_string()
    };
    Ok((filter_s, canceller, format!("{cancel}, then {gate}")))
}

/// `pipeline` with its microphones' `echo_canceller` set to `name`, written into `dir` (the
/// pipeline file names no relative path, so it runs from there as it is).
fn with_canceller(pipeline: &Path, name: &str, dir: &Path) -> Result<PathBuf, String> {
    let text =
        std::fs::read_to_string(pipeline).map_err(|e| format!("{}: {e}", pipeline.display()))?;
    let mut file: toml::Table =
        toml::from_str(&text).map_err(|e| format!("{}: {e}", pipeline.display()))?;
    let params = file
        .get_mut("actor")
        .and_then(|a| a.get_mut("mic"))
        .and_then(|m| m.get_mut("params"))
        .and_then(toml::Value::as_table_mut)
        .ok_or_else(|| format!("{}: no [actor.mic.params]", pipeline.display()))?;
    params.insert("echo_canceller".into(), toml::Value::String(name.into()));
    let path = dir.join(format!("meeting_{name}.toml"));
    let text = toml::to_string(&file).map_err(|e| e.to_string())?;
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(path)
}

/// A canceller's CPU per second of 4-channel audio with our filters of `filter_s`, the
/// loudspeaker playing throughout (median of `runs`).
fn echo_cpu(kind: CancellerKind, filter_s: f64, runs: usize) -> Result<f64, String> {
    let voice = crate::fixtures::voice_clips("espeak_v2")?.concat();
    let seconds = 60.0;
    let len = (seconds * 16_000.0) as usize;
    let played: Vec<f32> = (0..len).map(|i| voice[i % voice.len()] * 0.3).collect();
    let mut rng = Rng::new(4);
    let mics: Vec<Vec<f32>> = (0..4)
        .map(|_| (0..len).map(|_| 0.01 * rng.normal() as f32).collect())
        .collect();
    let mut per_run = Vec::new();
    for _ in 0..runs {
        let mut aec = Canceller::new(kind, filter_s, 16_000, 4)?;
        let cpu0 = thread_cpu_time();
        for (b, reference) in played.chunks(320).enumerate() {
            let mut block =
                Array2::from_shape_fn((4, reference.len()), |(m, i)| mics[m][b * 320 + i]);
            aec.process(&mut block, reference)?;
        }
        per_run.push((thread_cpu_time() - cpu0).as_secs_f64() / seconds);
    }
    per_run.sort_by(f64::total_cmp);
    Ok(per_run[per_run.len() / 2])
}

pub fn run() -> Result<String, String> {
    let pipeline = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/meeting.toml");
    let (filter_s, shipped, against_it) = settings(&pipeline)?;
    let variants_dir =
        std::env::temp_dir().join(format!("avatar-bench-loudspeaker-{}", std::process::id()));
    std::fs::create_dir_all(&variants_dir)
        .map_err(|e| format!("{}: {e}", variants_dir.display()))?;
    let mut report = String::new();
    let _ = writeln!(
        report,
        "The remote attendee through the robot's loudspeaker (pipelines/meeting.toml: {against_it}; each canceller in turn in its place, {} as it ships)",
        shipped.name()
    );
    let _ = writeln!(
        report,
        "{:<12} {:<10} {:<34} {:>11} {:>14} {:>10} {:>6} {:>18}",
        "canceller",
        "part",
        "scenario",
        "DOAs sent",
        "toward it",
        "held back",
        "turns",
        "talker found"
    );
    for kind in CancellerKind::ALL {
        let name = kind.name();
        let cfg = RunConfig {
            pipeline: with_canceller(&pipeline, name, &variants_dir)?,
            pace: Pace::Max,
            faults: Vec::new(),
        };
        for part in ["development", "held_out"] {
            for path in scenarios(part)? {
                let scenario = Scenario::load(&path).map_err(|e| e.to_string())?;
                let run = run_scenario(scenario.clone(), &cfg, &mut |_| {})?;
                let o = judge(&scenario, &run.events);
                let found = if o.talker_slots == 0 {
                    "-".to_string()
                } else {
                    format!(
                        "{}/{} ({:.0} %)",
                        o.talker_found,
                        o.talker_slots,
                        100.0 * o.talker_found as f64 / o.talker_slots as f64
                    )
                };
                let _ = writeln!(
                    report,
                    "{:<12} {:<10} {:<34} {:>11} {:>14} {:>10} {:>6} {:>18}",
                    name,
                    part,
                    o.name,
                    o.doas_while_playing,
                    o.toward_loudspeaker,
                    o.held_back,
                    o.turns_while_playing,
                    found
                );
            }
        }
    }
    let _ = std::fs::remove_dir_all(&variants_dir);
    let _ = writeln!(
        report,
        "(while the loudspeaker plays: DOAs that reached the rules, those within {TOWARD_DEG}° of it, DOAs held back as its own, turns; talker found: one-second slots of local speech with a DOA within {FOUND_DEG}° of the talker)"
    );
    let chain = super::audio::chain_cpu((300.0, 6000.0), 5)?;
    let _ = writeln!(
        report,
        "\nCPU, one core, per second of 4-channel 16 kHz audio, medians of 5 runs in this run: the audio chain (VAD + DOA 300-6000 Hz + clustering + rules) {chain:.5} s"
    );
    for kind in CancellerKind::ALL {
        let echo = echo_cpu(kind, filter_s, 5)?;
        let _ = writeln!(
            report,
            "echo cancellation ({}), the loudspeaker playing throughout, {echo:.5} s; with the chain {:.5} s",
            kind.name(),
            chain + echo
        );
    }
    Ok(report)
}
