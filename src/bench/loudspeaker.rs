//! `avatar bench loudspeaker`: the robot's own loudspeaker in simulated meetings
//! (docs/design.md section 11), through the whole meeting pipeline: the remote attendee talking
//! through it with nobody else speaking, and over a local talker (double talk); and what echo
//! cancellation costs beside the audio chain, in the same run. Beside the pipeline's verdicts,
//! which hang on where its VAD happened to start a segment, each canceller is measured on the
//! signals themselves: the simulator renders the room with and without the loudspeaker, so the
//! echo in every mic is known, and so is what is left of it.
//!
//! The scenarios are `fixtures/scenarios/loudspeaker/development` (what the gate's settings
//! were chosen on) and `held_out` (never tuned on); both are quoted. The truth is the
//! scenario: where each person sits and when they and the loudspeaker speak.

use crate::actors::mic_capture::MicConfig;
use crate::actors::tdoa::TdoaActorConfig;
use crate::angles::wrap_delta;
use crate::audio::doa::DoaEstimator;
use crate::audio::echo::{Canceller, CancellerKind};
use crate::audio::geometry::ArrayGeometry;
use crate::audio::tdoa::TdoaConfig;
use crate::eval::run::{RunConfig, run_scenario};
use crate::messages::events::{Event, EventKind};
use crate::runtime::simtime::Pace;
use crate::runtime::stats::thread_cpu_time;
use crate::sim::audio::AudioScene;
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

/// The DOA windows of the signal-level measure: as long as the pipeline's estimates look,
/// this far apart.
const WINDOW_S: f64 = 1.0;
const WINDOW_STEP_S: f64 = 0.25;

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

/// What a canceller left of the loudspeaker's echo in one scenario, the robot still.
struct Residue {
    /// Echo left over the echo the mics heard, dB, while the loudspeaker plays alone and while
    /// a person in the room speaks too.
    alone_db: f64,
    double_talk_db: f64,
    /// Share of the double talk's time-frequency bins (the DOA's frames and band, every mic)
    /// in which the echo left outweighs the room's own sound.
    echo_over_room: f64,
    /// DOA windows of local speech while the loudspeaker plays, and those whose estimate
    /// passes the pipeline's loudspeaker gate within [`FOUND_DEG`] of the talker.
    windows: usize,
    found: usize,
}

/// A scenario heard with the robot still, with and without the remote attendee, so that the
/// echo in every mic is known.
struct StillRecording {
    scenario: Scenario,
    heard: Vec<Vec<f32>>,
    room: Vec<Vec<f32>>,
    played: Vec<f32>,
}

impl StillRecording {
    fn render(scenario: Scenario, geometry: &ArrayGeometry) -> Result<Self, String> {
        let full = AudioScene::build(&scenario, geometry)?;
        let room_only = AudioScene::build(
            &Scenario {
                remote_utterances: Vec::new(),
                ..scenario.clone()
            },
            geometry,
        )?;
        let (n, h) = (full.len(), scenario.start_heading_deg);
        Ok(StillRecording {
            heard: full.render(0, n, h, h, 0.0),
            room: room_only.render(0, n, h, h, 0.0),
            played: full.played(0, n),
            scenario,
        })
    }
}

/// Runs `kind` over `rec` in the pipeline's blocks and measures what it left.
fn residue(
    rec: &StillRecording,
    kind: CancellerKind,
    mic: &MicConfig,
    tdoa: &TdoaActorConfig,
) -> Result<Residue, String> {
    let (s, heard, room) = (&rec.scenario, &rec.heard, &rec.room);
    let fs = f64::from(tdoa.tdoa.doa.sample_rate);
    let block = (fs * mic.block_s).round() as usize;
    let mics = heard.len();
    let out = Canceller::new(kind, mic.echo_filter_s, fs as u32, mics)?.process_recording(
        heard,
        &rec.played,
        block,
    )?;
    let len = out[0].len();
    let speaking = |t: f64| {
        s.utterances
            .iter()
            .any(|u| t >= u.start_s && t < u.start_s + u.duration_s)
    };
    let mut echo = [0.0f64; 2];
    let mut left = [0.0f64; 2];
    for i in 0..len {
        let t = i as f64 / fs;
        if !playing(s, t) {
            continue;
        }
        let part = usize::from(speaking(t));
        for m in 0..mics {
            let (e, l) = (heard[m][i] - room[m][i], out[m][i] - room[m][i]);
            echo[part] += f64::from(e * e);
            left[part] += f64::from(l * l);
        }
    }
    let db = |part: usize| 10.0 * (left[part] / echo[part].max(1e-30)).log10();
    let doa = &tdoa.tdoa.doa;
    let frame = doa.frame_len;
    let mut planner = realfft::RealFftPlanner::<f32>::new();
    let fft = planner.plan_fft_forward(frame);
    let (mut a, mut b) = (fft.make_input_vec(), fft.make_input_vec());
    let (mut sa, mut sb) = (fft.make_output_vec(), fft.make_output_vec());
    let bins = (doa.band_hz.0 * frame as f64 / fs).ceil() as usize
        ..=(doa.band_hz.1 * frame as f64 / fs) as usize;
    let (mut over, mut all) = (0usize, 0usize);
    let mut f = 0;
    while f + frame <= len {
        let t = (f + frame / 2) as f64 / fs;
        if playing(s, t) && speaking(t) {
            for m in 0..mics {
                for i in 0..frame {
                    a[i] = out[m][f + i] - room[m][f + i];
                    b[i] = room[m][f + i];
                }
                fft.process(&mut a, &mut sa).map_err(|e| e.to_string())?;
                fft.process(&mut b, &mut sb).map_err(|e| e.to_string())?;
                for k in bins.clone() {
                    all += 1;
                    over += usize::from(sa[k].norm_sqr() > sb[k].norm_sqr());
                }
            }
        }
        f += frame / 2;
    }
    let (windows, found) = talker_windows(s, &out, &tdoa.geometry, &tdoa.tdoa)?;
    Ok(Residue {
        alone_db: db(0),
        double_talk_db: db(1),
        echo_over_room: over as f64 / all.max(1) as f64,
        windows,
        found,
    })
}

/// Windows of [`WINDOW_S`], [`WINDOW_STEP_S`] apart, inside a local utterance while the
/// loudspeaker plays, and those whose estimate on `out` the loudspeaker gate of `tdoa` lets
/// through within [`FOUND_DEG`] of the talker (robot frame at the starting heading).
fn talker_windows(
    s: &Scenario,
    out: &[Vec<f32>],
    geometry: &ArrayGeometry,
    tdoa: &TdoaConfig,
) -> Result<(usize, usize), String> {
    let mut estimator = DoaEstimator::new(geometry, tdoa.doa.clone())?;
    let fs = f64::from(tdoa.doa.sample_rate);
    let (mut windows, mut found) = (0, 0);
    for u in &s.utterances {
        let talker_deg = s.people[u.who].azimuth_deg;
        let mut start = u.start_s;
        while start + WINDOW_S <= u.start_s + u.duration_s + 1e-9 {
            if playing(s, start) && playing(s, start + WINDOW_S) {
                windows += 1;
                let span = ((start * fs) as usize, ((start + WINDOW_S) * fs) as usize);
                estimator.accumulate_span(out, span.0, span.1);
                let passed = estimator.estimate().filter(|r| {
                    !tdoa
                        .loudspeaker
                        .as_ref()
                        .is_some_and(|g| g.claims(r.azimuth_deg, r.confidence))
                });
                found += usize::from(
                    passed
                        .is_some_and(|r| wrap_delta(r.azimuth_deg, talker_deg).abs() <= FOUND_DEG),
                );
            }
            start += WINDOW_STEP_S;
        }
    }
    Ok((windows, found))
}

/// What the pipeline file sets against its loudspeaker: its microphones' echo cancellation,
/// its DOA stage and gate, and both in the bench's header words.
struct Settings {
    mic: MicConfig,
    tdoa: TdoaActorConfig,
    against_it: String,
}

fn settings(pipeline: &Path) -> Result<Settings, String> {
    let spec = crate::actors::REGISTRY
        .load(pipeline)
        .map_err(|e| e.to_string())?;
    let of_kind = |kind: &str| {
        spec.actors
            .iter()
            .find(|a| a.kind.name == kind)
            .ok_or_else(|| format!("{}: no {kind} actor", pipeline.display()))
    };
    let mic = of_kind("mic_capture")?.config::<MicConfig>().clone();
    let tdoa = of_kind("tdoa")?.config::<TdoaActorConfig>().clone();
    let gate = match &tdoa.tdoa.loudspeaker {
        Some(g) => format!(
            "DOAs within {}° of the loudspeaker, or under {} confidence, held back while it plays and {} s after",
            g.half_width_deg, g.min_confidence, g.tail_s
        ),
        None => "no DOA gate".to_string(),
    };
    let cancel = if mic.echo_filter_s > 0.0 {
        format!(
            "echo cancellation ({}; nlms filters of {} ms)",
            mic.echo_canceller.name(),
            (mic.echo_filter_s * 1000.0).round()
        )
    } else {
        "no echo cancellation".to_string()
    };
    let against_it = format!("{cancel}, then {gate}");
    Ok(Settings {
        mic,
        tdoa,
        against_it,
    })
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

/// A run of a canceller over a minute of 4-channel audio with our filters of `filter_s`, the
/// loudspeaker playing throughout or silent throughout, set up once: each call gives its CPU
/// per second of audio.
fn echo_cpu(
    kind: CancellerKind,
    filter_s: f64,
    playing: bool,
) -> Result<impl FnMut() -> Result<f64, String>, String> {
    let voice = crate::fixtures::voice_clips("espeak_v2")?.concat();
    let seconds = 60.0;
    let len = (seconds * 16_000.0) as usize;
    let gain = if playing { 0.3 } else { 0.0 };
    let played: Vec<f32> = (0..len).map(|i| voice[i % voice.len()] * gain).collect();
    let mut rng = Rng::new(4);
    let mics: Vec<Vec<f32>> = (0..4)
        .map(|_| (0..len).map(|_| 0.01 * rng.normal() as f32).collect())
        .collect();
    Ok(move || {
        let mut aec = Canceller::new(kind, filter_s, 16_000, 4)?;
        let cpu0 = thread_cpu_time();
        for (b, reference) in played.chunks(320).enumerate() {
            let mut block =
                Array2::from_shape_fn((4, reference.len()), |(m, i)| mics[m][b * 320 + i]);
            aec.process(&mut block, reference)?;
        }
        Ok((thread_cpu_time() - cpu0).as_secs_f64() / seconds)
    })
}

/// `found` of `of` and its percentage, or "-" when there was nothing to find.
fn share(found: usize, of: usize) -> String {
    if of == 0 {
        return "-".to_string();
    }
    format!("{found}/{of} ({:.0} %)", 100.0 * found as f64 / of as f64)
}

pub fn run() -> Result<String, String> {
    let pipeline = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/meeting.toml");
    let Settings {
        mic,
        tdoa,
        against_it,
    } = settings(&pipeline)?;
    let (filter_s, shipped) = (mic.echo_filter_s, mic.echo_canceller);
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
                let found = share(o.talker_found, o.talker_slots);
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
    let _ = writeln!(
        report,
        "\nWhat each canceller leaves, on the signals (the same scenarios rendered with the robot still, with and without the loudspeaker, so the echo is known)"
    );
    let _ = writeln!(
        report,
        "{:<12} {:<10} {:<34} {:>11} {:>12} {:>13} {:>18}",
        "canceller", "part", "scenario", "alone dB", "double dB", "echo > room", "talker windows"
    );
    let mut recordings = Vec::new();
    for part in ["development", "held_out"] {
        for path in scenarios(part)? {
            let scenario = Scenario::load(&path).map_err(|e| e.to_string())?;
            recordings.push((part, StillRecording::render(scenario, &tdoa.geometry)?));
        }
    }
    for kind in CancellerKind::ALL {
        for (part, rec) in &recordings {
            let r = residue(rec, kind, &mic, &tdoa)?;
            let (double, over) = if r.windows == 0 {
                ("-".to_string(), "-".to_string())
            } else {
                (
                    format!("{:.1}", r.double_talk_db),
                    format!("{:.1} %", 100.0 * r.echo_over_room),
                )
            };
            let windows = share(r.found, r.windows);
            let _ = writeln!(
                report,
                "{:<12} {:<10} {:<34} {:>11.1} {:>12} {:>13} {:>18}",
                kind.name(),
                part,
                rec.scenario.name,
                r.alone_db,
                double,
                over,
                windows
            );
        }
    }
    let _ = writeln!(
        report,
        "(echo left over the echo heard, all mics, while the loudspeaker plays alone and under local speech; echo > room: time-frequency bins of the double talk, the DOA's frames and band, in which the echo left outweighs the room's own sound; talker windows: {WINDOW_S}-s windows {WINDOW_STEP_S} s apart of local speech whose DOA passes the gate within {FOUND_DEG}° of the talker)"
    );
    // The runs of every measurement take turns, a round at a time, so that a slower spell
    // of a shared machine slows them all alike and the sums and ratios below hold.
    const ROUNDS: usize = 5;
    let mut chain_run = super::audio::chain_cpu((300.0, 6000.0))?;
    let mut echo_runs = CancellerKind::ALL
        .iter()
        .map(|&kind| {
            Ok([
                echo_cpu(kind, filter_s, true)?,
                echo_cpu(kind, filter_s, false)?,
            ])
        })
        .collect::<Result<Vec<_>, String>>()?;
    let mut chain = Vec::new();
    let mut echo = vec![[Vec::new(), Vec::new()]; echo_runs.len()];
    for _ in 0..ROUNDS {
        chain.push(chain_run()?);
        for (runs, cpu) in echo_runs.iter_mut().zip(&mut echo) {
            for (run, cpu) in runs.iter_mut().zip(cpu) {
                cpu.push(run()?);
            }
        }
    }
    let chain = super::median(&mut chain);
    let _ = writeln!(
        report,
        "\nCPU, one core, per second of 4-channel 16 kHz audio, medians of {ROUNDS} runs in this run, the measurements taking turns: the audio chain (VAD + DOA 300-6000 Hz + clustering + rules) {chain:.5} s"
    );
    for (kind, [playing, silent]) in CancellerKind::ALL.iter().zip(&mut echo) {
        let (echo, idle) = (super::median(playing), super::median(silent));
        let _ = writeln!(
            report,
            "echo cancellation ({}), the loudspeaker playing throughout, {echo:.5} s; with the chain {:.5} s; the loudspeaker silent, {idle:.5} s",
            kind.name(),
            chain + echo
        );
    }
    Ok(report)
}
