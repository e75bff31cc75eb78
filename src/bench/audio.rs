//! `avatar bench audio`: DOA accuracy, VAD hit and false-alarm rates, CPU and latency of the
//! audio chain, on simulated rooms (`sim::room`) with the fixture voices and sounds.
//!
//! Scenes: a 6 × 5 × 3 m room, the array 0.5 m above the floor near the middle at a random
//! heading, talkers at 1-2 m with their mouths at 1.2 m (so 10-35° above the array plane),
//! diffuse room noise at the stated SNR (speech power over noise power at the mics). Every
//! 200 ms window in which the talker's clean signal is active is scored; the truth is the
//! geometric azimuth in the robot frame, never something the estimator produced.

use crate::angles::wrap_delta;
use crate::audio::doa::{DoaConfig, DoaMethod};
use crate::audio::geometry::ArrayGeometry;
use crate::audio::offline::{OfflineDoa, WindowDoa, voice_activity};
use crate::audio::tdoa::{TdoaConfig, TdoaCore};
use crate::audio::vad::{VadConfig, VadCore, VadEngine};
use crate::messages::{AudioFrame, VoiceActivity};
use crate::runtime::stats::thread_cpu_time;
use crate::sim::room::{Rng, Room};
use ndarray::Array2;
use std::fmt::Write as _;
use std::sync::Arc;

const FS: u32 = 16_000;
const WINDOW_S: f64 = 0.2;

pub struct Options {
    /// Talker placements per condition.
    pub placements: usize,
    pub seed: u64,
    /// Only this part of the bench.
    pub only: Option<AudioPart>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AudioPart {
    /// The hearing corpus (`bench::hearing`).
    Corpus,
    /// Two people talking at once.
    TwoTalkers,
    /// CPU of the audio chain and the latency of its first DOA.
    Cpu,
}

/// Where the robot's array sits in the room and which way it faces.
#[derive(Clone, Copy, Debug)]
pub struct ArrayPose {
    pub center: [f64; 3],
    pub heading_deg: f64,
}

impl ArrayPose {
    /// Mic positions in room coordinates.
    pub fn mics(&self, g: &ArrayGeometry) -> Vec<[f64; 3]> {
        let (s, c) = self.heading_deg.to_radians().sin_cos();
        g.mics
            .iter()
            .map(|m| {
                [
                    self.center[0] + c * m[0] - s * m[1],
                    self.center[1] + s * m[0] + c * m[1],
                    self.center[2] + m[2],
                ]
            })
            .collect()
    }

    /// A point at `azimuth_deg` (robot frame), `distance` m away horizontally, at `height`.
    pub fn point(&self, azimuth_deg: f64, distance: f64, height: f64) -> [f64; 3] {
        let a = (azimuth_deg + self.heading_deg).to_radians();
        [
            self.center[0] + distance * a.cos(),
            self.center[1] + distance * a.sin(),
            height,
        ]
    }
}

/// Per-frame (16 ms) activity of a clean signal: within 30 dB of its loudest frame.
pub fn active_frames(x: &[f32]) -> Vec<bool> {
    let e: Vec<f32> = x
        .chunks(256)
        .map(|f| f.iter().map(|v| v * v).sum::<f32>() / f.len() as f32)
        .collect();
    let max = e.iter().copied().fold(0.0, f32::max);
    e.iter().map(|&v| v > max * 1e-3).collect()
}

/// Windows of `WINDOW_S` whose clean signal is active at least half the time.
pub fn speech_windows(clean: &[f32], n_windows: usize) -> Vec<bool> {
    let act = active_frames(clean);
    let per = (WINDOW_S * FS as f64 / 256.0) as usize;
    (0..n_windows)
        .map(|w| {
            let slice = &act[(w * per).min(act.len())..((w + 1) * per).min(act.len())];
            !slice.is_empty() && slice.iter().filter(|&&a| a).count() * 2 >= per
        })
        .collect()
}

/// A talker's utterance: a few clips with short pauses.
fn utterance(clips: &[(String, Vec<f32>)], rng: &mut Rng, n: usize) -> Vec<f32> {
    let mut out = vec![0.0; (0.3 * FS as f64) as usize];
    for _ in 0..n {
        let c = &clips[(rng.next_u64() % clips.len() as u64) as usize].1;
        out.extend_from_slice(c);
        out.extend(std::iter::repeat_n(0.0, (0.25 * FS as f64) as usize));
    }
    out
}

/// Mean power of `x`, over the 16-ms frames `mask` marks active when given.
pub(crate) fn power(x: &[f32], mask: Option<&[bool]>) -> f64 {
    let mut s = 0.0;
    let mut n = 0usize;
    for (i, v) in x.iter().enumerate() {
        if mask.is_none_or(|m| m.get(i / 256).copied().unwrap_or(false)) {
            s += (*v as f64).powi(2);
            n += 1;
        }
    }
    s / n.max(1) as f64
}

/// Adds diffuse noise so that speech power / noise power = `snr_db`.
pub(super) fn add_noise(
    room: &Room,
    mix: &mut [Vec<f32>],
    mics: &[[f64; 3]],
    speech_power: f64,
    snr_db: f64,
    seed: u64,
) {
    let n = mix[0].len();
    let noise = room.diffuse_noise(n, mics, seed);
    let gain = (speech_power / 10f64.powf(snr_db / 10.0)).sqrt() as f32;
    for (m, ch) in mix.iter_mut().enumerate() {
        for (x, v) in ch.iter_mut().zip(&noise[m]) {
            *x += gain * v;
        }
    }
}

#[derive(Default, Clone)]
pub(super) struct Errors {
    errors: Vec<f64>,
    speech_windows: usize,
}

impl Errors {
    /// Scores the windows of one talker at `truth_deg`: those in which they speak count, and
    /// the error of each one's DOA.
    pub(super) fn add(&mut self, windows: &[WindowDoa], speaking: &[bool], truth_deg: f64) {
        for (w, &is_speech) in windows.iter().zip(speaking) {
            if !is_speech {
                continue;
            }
            self.speech_windows += 1;
            if let Some(az) = w.azimuth_deg {
                self.errors.push(wrap_delta(az, truth_deg).abs());
            }
        }
    }

    /// An estimate made of the talker at `truth_deg`, which counts as a window with a DOA.
    fn add_estimate(&mut self, azimuth_deg: f64, truth_deg: f64) {
        self.speech_windows += 1;
        self.errors.push(wrap_delta(azimuth_deg, truth_deg).abs());
    }

    pub(super) fn summary(&self) -> (f64, f64, f64, f64) {
        let mut e = self.errors.clone();
        e.sort_by(f64::total_cmp);
        let n = e.len().max(1) as f64;
        let mean = e.iter().sum::<f64>() / n;
        let median = e.get(e.len() / 2).copied().unwrap_or(f64::NAN);
        let within = e.iter().filter(|&&x| x <= 10.0).count() as f64 / n;
        let with_doa = e.len() as f64 / self.speech_windows.max(1) as f64;
        (mean, median, within, with_doa)
    }
}

pub struct Scene {
    pub mics: Vec<Vec<f32>>,
    /// Per talker: clean signal and true robot-frame azimuth.
    pub truth: Vec<(Vec<f32>, f64)>,
}

pub fn scene(
    room: &Room,
    g: &ArrayGeometry,
    clips: &[(String, Vec<f32>)],
    talkers: usize,
    snr_db: f64,
    rng: &mut Rng,
) -> Scene {
    let pose = ArrayPose {
        center: [2.6 + 0.8 * rng.uniform(), 2.1 + 0.8 * rng.uniform(), 0.5],
        heading_deg: 360.0 * rng.uniform(),
    };
    let mics = pose.mics(g);
    let mut truth = Vec::new();
    let first_az = 360.0 * rng.uniform();
    for k in 0..talkers {
        let az = (first_az + k as f64 * (40.0 + 140.0 * rng.uniform())).rem_euclid(360.0);
        let dist = 1.0 + rng.uniform();
        let mut clean = utterance(clips, rng, 2);
        clean.truncate((4.0 * FS as f64) as usize);
        truth.push((clean, az, pose.point(az, dist, 1.2)));
    }
    let len = truth.iter().map(|t| t.0.len()).max().unwrap_or(0);
    let mut mix = vec![vec![0.0f32; len]; mics.len()];
    let mut speech_power = 0.0;
    for (clean, _, pos) in &truth {
        let rendered = room.render(clean, *pos, &mics, rng.next_u64());
        let mask = active_frames(clean);
        speech_power += power(&rendered[0], Some(&mask));
        for (ch, r) in mix.iter_mut().zip(&rendered) {
            for (x, v) in ch.iter_mut().zip(r) {
                *x += v;
            }
        }
    }
    add_noise(
        room,
        &mut mix,
        &mics,
        speech_power / talkers as f64,
        snr_db,
        rng.next_u64(),
    );
    Scene {
        mics: mix,
        truth: truth.into_iter().map(|(c, az, _)| (c, az)).collect(),
    }
}

fn vad_config(engine: VadEngine, check: bool) -> VadConfig {
    VadConfig {
        voicing_check: check,
        ..VadConfig::new(engine)
    }
}

/// How often both, one, or a made-up second of two people talking at once are found.
#[derive(Default)]
struct TwoTalkerScore {
    /// Windows in which both speak; those whose strongest source is within 10° of one of
    /// them; those with some source within 10° of one; those with a source within 10° of each.
    windows: usize,
    strongest: usize,
    one: usize,
    both: usize,
    /// One talker alone: windows with a DOA, and those that also report a second source.
    alone_with_doa: usize,
    alone_second: usize,
}

impl TwoTalkerScore {
    /// A window in which both speak, with its sources' azimuths, strongest first.
    fn add_both(&mut self, sources: &[f64], truth: [f64; 2]) {
        self.windows += 1;
        let near = |az: f64, t: f64| wrap_delta(az, t).abs() <= 10.0;
        if let Some(&first) = sources.first() {
            self.strongest += usize::from(truth.iter().any(|&t| near(first, t)));
        }
        self.one += usize::from(sources.iter().any(|&s| truth.iter().any(|&t| near(s, t))));
        if let [a, b] = sources[..] {
            let paired = |p: f64, q: f64| near(a, p) && near(b, q);
            self.both += usize::from(paired(truth[0], truth[1]) || paired(truth[1], truth[0]));
        }
    }

    /// A window with a DOA in which one talker speaks alone, with its number of sources.
    fn add_alone(&mut self, sources: usize) {
        self.alone_with_doa += 1;
        self.alone_second += usize::from(sources > 1);
    }

    fn row(&self, label: &str) -> String {
        let share = |k: usize, n: usize| 100.0 * k as f64 / n.max(1) as f64;
        format!(
            "{label:<30} {:>8} {:>9.1}% {:>9.1}% {:>9.1}% {:>21.1}%",
            self.windows,
            share(self.strongest, self.windows),
            share(self.one, self.windows),
            share(self.both, self.windows),
            share(self.alone_second, self.alone_with_doa)
        )
    }
}

/// Whether a clean signal is active over at least half of `[t0, t1]`.
fn active_over(clean: &[f32], t0: f64, t1: f64) -> bool {
    let act = active_frames(clean);
    let frame = |t: f64| ((t * FS as f64 / 256.0).max(0.0) as usize).min(act.len());
    let span = &act[frame(t0)..frame(t1)];
    !span.is_empty() && 2 * span.iter().filter(|&&a| a).count() >= span.len()
}

/// Two people talking at once, 40-180° apart, in a room at RT60 0.6 s and SNR 20 dB, with the
/// pipeline's VAD and DOA settings, scored over the windows in which both speak: 200 ms
/// windows of `avatar doa`, and the estimates the pipeline's tracker makes (up to 1 s each);
/// and one of them alone in the same rooms, for how often a second source is made up. On the
/// fixture voices and on both parts of the hearing corpus's real voices.
fn two_talkers(
    g: &ArrayGeometry,
    fixture_voices: &[(String, Vec<f32>)],
    placements: usize,
    seed: u64,
    report: &mut String,
) -> Result<(), String> {
    let (vad, tdoa) = super::hearing::pipeline_chain_configs();
    let mut offline = OfflineDoa::with_config(g, tdoa.doa.clone(), vad.clone())?;
    let room = Room::new([6.0, 5.0, 3.0], 0.6, FS);
    let _ = writeln!(
        report,
        "\nDOA, two people talking at once, 40-180° apart (RT60 0.6 s, SNR 20 dB, SRP 300-6000 Hz), {placements} placements; windows in which both speak; alone: one of them alone, windows with a DOA"
    );
    let _ = writeln!(
        report,
        "{:<30} {:>8} {:>10} {:>10} {:>10} {:>22}",
        "voices, windows", "windows", "strongest", "≥ 1 found", "both", "alone: second source"
    );
    let corpus = |part| crate::fixtures::corpus("corpus/speech", part);
    let sets = [
        ("fixture", fixture_voices.to_vec()),
        (
            "corpus development",
            corpus(crate::fixtures::Part::Development)?,
        ),
        ("corpus held-out", corpus(crate::fixtures::Part::HeldOut)?),
    ];
    for (label, voices) in &sets {
        let mut rng = Rng::new(seed ^ 0x2_7a1c);
        let (mut short, mut chain) = (TwoTalkerScore::default(), TwoTalkerScore::default());
        for _ in 0..placements {
            let sc = scene(&room, g, voices, 2, 20.0, &mut rng);
            let truth = [sc.truth[0].1, sc.truth[1].1];
            let windows = offline.analyse(&sc.mics, WINDOW_S)?;
            let a = speech_windows(&sc.truth[0].0, windows.len());
            let b = speech_windows(&sc.truth[1].0, windows.len());
            for (i, w) in windows.iter().enumerate() {
                if a[i] && b[i] {
                    let sources: Vec<f64> = w.sources.iter().map(|s| s.azimuth_deg).collect();
                    short.add_both(&sources, truth);
                }
            }
            for d in super::hearing::chain_estimates(g, &sc.mics, &vad, &tdoa)? {
                let both = sc
                    .truth
                    .iter()
                    .all(|t| active_over(&t.0, d.window_start, d.t));
                if both {
                    let second = d.second.map(|s| s.robot_azimuth_deg);
                    let sources: Vec<f64> =
                        std::iter::once(d.robot_azimuth_deg).chain(second).collect();
                    chain.add_both(&sources, truth);
                }
            }
            let alone = scene(&room, g, voices, 1, 20.0, &mut rng);
            let windows = offline.analyse(&alone.mics, WINDOW_S)?;
            let spoken = speech_windows(&alone.truth[0].0, windows.len());
            for (w, _) in windows
                .iter()
                .zip(&spoken)
                .filter(|(w, s)| **s && !w.sources.is_empty())
            {
                short.add_alone(w.sources.len());
            }
            for d in super::hearing::chain_estimates(g, &alone.mics, &vad, &tdoa)? {
                chain.add_alone(1 + usize::from(d.second.is_some()));
            }
        }
        let _ = writeln!(report, "{}", short.row(&format!("{label}, 200 ms")));
        let _ = writeln!(report, "{}", chain.row(&format!("{label}, pipeline's")));
    }
    Ok(())
}

pub fn run(opts: &Options) -> Result<String, String> {
    match opts.only {
        Some(AudioPart::Corpus) => return super::hearing::run(opts.seed),
        Some(AudioPart::TwoTalkers) => {
            let g = ArrayGeometry::preset("respeaker4").expect("preset exists");
            let mut report = String::new();
            let speech = crate::fixtures::clips("speech")?;
            two_talkers(&g, &speech, opts.placements, opts.seed, &mut report)?;
            return Ok(report);
        }
        Some(AudioPart::Cpu) => {
            let g = ArrayGeometry::preset("respeaker4").expect("preset exists");
            let mut report = String::new();
            let speech = crate::fixtures::clips("speech")?;
            chain_cost(&g, &speech, opts.seed, &mut report)?;
            return Ok(report);
        }
        None => {}
    }
    let speech = crate::fixtures::clips("speech")?;
    let noises = crate::fixtures::clips("noise")?;
    let g = ArrayGeometry::preset("respeaker4").expect("preset exists");
    let mut report = String::new();
    let mut rng = Rng::new(opts.seed);
    let vad_engines = [
        ("earshot + check + silero", VadConfig::meeting()),
        (
            "earshot + voicing check",
            vad_config(VadEngine::Earshot, true),
        ),
        ("earshot", vad_config(VadEngine::Earshot, false)),
        (
            "webrtc + voicing check",
            vad_config(VadEngine::Webrtc, true),
        ),
        ("webrtc", vad_config(VadEngine::Webrtc, false)),
    ];
    let vad_configs: Vec<VadConfig> = vad_engines.iter().map(|(_, c)| c.clone()).collect();
    let mut vad_hits: Vec<(usize, usize)> = vec![(0, 0); vad_engines.len()];

    let _ = writeln!(
        report,
        "DOA, single talker at 1-2 m, 6x5x3 m room, {} placements per condition, 200 ms windows",
        opts.placements
    );
    let _ = writeln!(
        report,
        "srp: 300-3500 Hz (the default band); srp-6k: 300-6000 Hz with the VAD of pipelines/meeting.toml (Silero's opinion included; the others without it); srp-6k-own: the same, each window on its own (look_back_s 0); srp-6k-all: on its own and with no evidence gate (min_evidence 0); gcc2pair: the paper's method; pipeline: the estimates the pipeline's VAD and tracker make (up to 1 s each; with DOA: all of them)"
    );
    let _ = writeln!(
        report,
        "{:>6} {:>5}  {:<10} {:>7} {:>7} {:>9} {:>9}",
        "RT60", "SNR", "method", "mean°", "median°", "≤10°", "with DOA"
    );
    let mut srp_offline =
        OfflineDoa::new(&g, DoaMethod::Srp, FS, vad_config(VadEngine::Earshot, true))?;
    // The pipeline's band, then the same each window on its own, then also with no gate.
    let wide = srp_in_band((300.0, 6000.0));
    let own = DoaConfig {
        look_back_s: 0.0,
        ..wide.clone()
    };
    let ungated = DoaConfig {
        min_evidence: 0.0,
        ..own.clone()
    };
    let offline = |doa| OfflineDoa::with_config(&g, doa, VadConfig::meeting());
    let mut wide_offline = offline(wide)?;
    let mut own_offline = offline(own)?;
    let mut ungated_offline = offline(ungated)?;
    let mut gcc_offline = OfflineDoa::new(
        &g,
        DoaMethod::Gcc2pair,
        FS,
        vad_config(VadEngine::Earshot, true),
    )?;
    let chain = super::hearing::pipeline_chain_configs();
    for rt60 in [0.3, 0.6, 1.0] {
        let room = Room::new([6.0, 5.0, 3.0], rt60, FS);
        for snr in [20.0, 10.0, 5.0] {
            let mut srp = Errors::default();
            let mut wide = Errors::default();
            let mut own = Errors::default();
            let mut ungated = Errors::default();
            let mut gcc = Errors::default();
            let mut pipeline = Errors::default();
            for _ in 0..opts.placements {
                let sc = scene(&room, &g, &speech, 1, snr, &mut rng);
                let voices = vad_configs
                    .iter()
                    .map(|vad| voice_activity(vad, &sc.mics))
                    .collect::<Result<Vec<_>, _>>()?;
                // The pipeline's VAD (the first) gates every DOA row.
                let voice = &voices[0];
                let srp_w = srp_offline.analyse_with(&sc.mics, WINDOW_S, voice)?;
                let wide_w = wide_offline.analyse_with(&sc.mics, WINDOW_S, voice)?;
                let own_w = own_offline.analyse_with(&sc.mics, WINDOW_S, voice)?;
                let ungated_w = ungated_offline.analyse_with(&sc.mics, WINDOW_S, voice)?;
                let gcc_w = gcc_offline.analyse_with(&sc.mics, WINDOW_S, voice)?;
                let truth = speech_windows(&sc.truth[0].0, srp_w.len());
                for (acc, windows) in [
                    (&mut srp, &srp_w),
                    (&mut wide, &wide_w),
                    (&mut own, &own_w),
                    (&mut ungated, &ungated_w),
                    (&mut gcc, &gcc_w),
                ] {
                    acc.add(windows, &truth, sc.truth[0].1);
                }
                for d in super::hearing::chain_estimates(&g, &sc.mics, &chain.0, &chain.1)? {
                    pipeline.add_estimate(d.robot_azimuth_deg, sc.truth[0].1);
                }
                // VAD hit rate per engine on the same scene's speech windows.
                for (k, v) in voices.iter().enumerate() {
                    for (w, &is_speech) in truth.iter().enumerate() {
                        if !is_speech {
                            continue;
                        }
                        let (t0, t1) = (w as f64 * WINDOW_S, (w + 1) as f64 * WINDOW_S);
                        vad_hits[k].1 += 1;
                        if v.iter()
                            .filter(|a| a.voiced && a.t >= t0 && a.t_end <= t1 + 1e-9)
                            .count()
                            >= 2
                        {
                            vad_hits[k].0 += 1;
                        }
                    }
                }
            }
            for (name, e) in [
                ("srp", &srp),
                ("srp-6k", &wide),
                ("srp-6k-own", &own),
                ("srp-6k-all", &ungated),
                ("pipeline", &pipeline),
                ("gcc2pair", &gcc),
            ] {
                let (mean, median, within, with) = e.summary();
                let _ = writeln!(
                    report,
                    "{rt60:>6.1} {snr:>5.0}  {name:<10} {mean:>7.2} {median:>7.2} {:>8.1}% {:>8.1}%",
                    100.0 * within,
                    100.0 * with
                );
            }
        }
    }

    two_talkers(&g, &speech, opts.placements, opts.seed, &mut report)?;

    let _ = writeln!(
        report,
        "\nVAD: hit rate on speech windows (all conditions above) and DOA estimates on non-speech sounds"
    );
    // Each part draws from its own generator, so that more placements leave the others' scenes
    // as they were.
    let noise_eval = noise_false_alarms(&g, &noises, &vad_configs, &mut Rng::new(opts.seed + 1))?;
    let _ = writeln!(
        report,
        "{:<24} {:>10} {:>14} {:>16}",
        "engine", "hit rate", "FA windows", "DOAs per minute"
    );
    for (k, (name, _)) in vad_engines.iter().enumerate() {
        let (fa, windows, doas, minutes) = noise_eval[k];
        let _ = writeln!(
            report,
            "{name:<24} {:>9.1}% {:>13.1}% {:>16.2}",
            100.0 * vad_hits[k].0 as f64 / vad_hits[k].1.max(1) as f64,
            100.0 * fa as f64 / windows.max(1) as f64,
            doas as f64 / minutes
        );
    }

    chain_cost(&g, &speech, opts.seed, &mut report)?;
    let _ = writeln!(report);
    report.push_str(&super::hearing::run(opts.seed)?);
    Ok(report)
}

/// The audio chain's CPU per second of audio, as shipped and without parts of it, all in one
/// run; and the latency of its first DOA.
fn chain_cost(
    g: &ArrayGeometry,
    speech: &[(String, Vec<f32>)],
    seed: u64,
    report: &mut String,
) -> Result<(), String> {
    let without_silero = VadConfig::new(VadEngine::Earshot);
    let chains = [
        (
            "Silero, DOA band 300-6000 Hz (shipped)",
            (VadConfig::meeting(), srp_in_band((300.0, 6000.0))),
        ),
        (
            "no Silero, DOA band 300-6000 Hz",
            (without_silero.clone(), srp_in_band((300.0, 6000.0))),
        ),
        (
            "no Silero, DOA band 300-3500 Hz",
            (without_silero.clone(), srp_in_band((300.0, 3500.0))),
        ),
        (
            "no Silero, 300-6000 Hz, no voice map",
            (
                without_silero,
                DoaConfig {
                    voice_direction: None,
                    ..srp_in_band((300.0, 6000.0))
                },
            ),
        ),
    ];
    let configs: Vec<(VadConfig, DoaConfig)> = chains.iter().map(|(_, c)| c.clone()).collect();
    let (cpu, latency) = cpu_and_latency(g, speech, &configs, 5, &mut Rng::new(seed + 2))?;
    let _ = writeln!(
        report,
        "\nCPU, VAD (earshot + check, and Silero where said) + DOA + clustering + rules, one core, median of 5 runs over a minute of turn-taking:"
    );
    for ((label, _), cpu) in chains.iter().zip(&cpu) {
        let _ = writeln!(
            report,
            "  {label}: {cpu:.5} s per second of 4-channel 16 kHz audio"
        );
    }
    let _ = writeln!(
        report,
        "latency from speech onset to the first DOA (capture time, RT60 0.6 s, SNR 20 dB): median {:.3} s, max {:.3} s (min_voiced_s = 0.3)",
        latency.0, latency.1
    );
    Ok(())
}

/// Each non-speech sound at a random place in a room with faint diffuse noise: the share of its
/// sounding windows the VAD calls voice, and how many DOA estimates the Tdoa tracker makes.
fn noise_false_alarms(
    g: &ArrayGeometry,
    noises: &[(String, Vec<f32>)],
    engines: &[VadConfig],
    rng: &mut Rng,
) -> Result<Vec<(usize, usize, usize, f64)>, String> {
    let mut out = vec![(0usize, 0usize, 0usize, 0.0f64); engines.len()];
    for rt60 in [0.3, 0.6] {
        let room = Room::new([6.0, 5.0, 3.0], rt60, FS);
        for (_, clip) in noises {
            let pose = ArrayPose {
                center: [3.0, 2.5, 0.5],
                heading_deg: 360.0 * rng.uniform(),
            };
            let mics = pose.mics(g);
            let mut padded = vec![0.0; (0.5 * FS as f64) as usize];
            padded.extend_from_slice(clip);
            padded.extend(std::iter::repeat_n(0.0, FS as usize));
            let pos = pose.point(
                360.0 * rng.uniform(),
                1.0 + 2.0 * rng.uniform(),
                0.3 + 1.5 * rng.uniform(),
            );
            let mut mix = room.render(&padded, pos, &mics, rng.next_u64());
            let p = power(&mix[0], Some(&active_frames(&padded)));
            add_noise(&room, &mut mix, &mics, p, 30.0, rng.next_u64());
            let windows = (mix[0].len() as f64 / (WINDOW_S * FS as f64)) as usize;
            let sounding = speech_windows(&padded, windows);
            for (k, engine) in engines.iter().enumerate() {
                let voice = voice_activity(engine, &mix)?;
                for (w, &s) in sounding.iter().enumerate() {
                    if !s {
                        continue;
                    }
                    out[k].1 += 1;
                    let (t0, t1) = (w as f64 * WINDOW_S, (w + 1) as f64 * WINDOW_S);
                    if voice.iter().any(|a| {
                        a.voiced && a.segment.is_some() && a.t >= t0 && a.t_end <= t1 + 1e-9
                    }) {
                        out[k].0 += 1;
                    }
                }
                out[k].2 += count_estimates(g, &mix, &voice)?;
                out[k].3 += mix[0].len() as f64 / FS as f64 / 60.0;
            }
        }
    }
    Ok(out)
}

fn blocks(mix: &[Vec<f32>]) -> impl Iterator<Item = AudioFrame> + '_ {
    let block = 320;
    (0..mix[0].len() / block).map(move |b| AudioFrame {
        t: (b * block) as f64 / FS as f64,
        sample_rate: FS,
        samples: Arc::new(Array2::from_shape_fn((mix.len(), block), |(m, i)| {
            mix[m][b * block + i]
        })),
        reference: None,
    })
}

/// DOA estimates the pipeline's tracker would make on this audio with these VAD verdicts.
fn count_estimates(
    g: &ArrayGeometry,
    mix: &[Vec<f32>],
    voice: &[VoiceActivity],
) -> Result<usize, String> {
    let mut tdoa = TdoaCore::new(g, TdoaConfig::new(DoaConfig::new(DoaMethod::Srp, FS)))?;
    let mut n = 0;
    for b in blocks(mix) {
        n += tdoa.on_audio(&b)?.len();
    }
    for v in voice {
        n += tdoa.on_voice(v).len();
    }
    Ok(n)
}

/// A minute of talkers taking turns from random directions, 1.5 m away, with each utterance's
/// onset (capture time).
fn turn_taking_minute(
    g: &ArrayGeometry,
    speech: &[(String, Vec<f32>)],
    rng: &mut Rng,
) -> (Vec<Vec<f32>>, Vec<f64>) {
    let room = Room::new([6.0, 5.0, 3.0], 0.6, FS);
    let pose = ArrayPose {
        center: [3.0, 2.5, 0.5],
        heading_deg: 0.0,
    };
    let mics = pose.mics(g);
    let mut mix = vec![Vec::new(); mics.len()];
    let mut onsets = Vec::new();
    while mix[0].len() < 60 * FS as usize {
        let clean = utterance(speech, rng, 2);
        let act = active_frames(&clean);
        let first = act.iter().position(|&a| a).unwrap_or(0) as f64 * 256.0 / FS as f64;
        onsets.push(mix[0].len() as f64 / FS as f64 + first);
        let r = room.render(
            &clean,
            pose.point(360.0 * rng.uniform(), 1.5, 1.2),
            &mics,
            rng.next_u64(),
        );
        for (ch, x) in mix.iter_mut().zip(r) {
            ch.extend(x);
            ch.extend(std::iter::repeat_n(0.0, FS as usize));
        }
    }
    let p = power(&mix[0], None);
    add_noise(&room, &mut mix, &mics, p, 20.0, rng.next_u64());
    (mix, onsets)
}

/// The audio chain (VAD, DOA, clustering, rules) over `frames` on this thread: its DOA
/// estimates and the thread's CPU seconds.
fn audio_chain(
    g: &ArrayGeometry,
    frames: &[AudioFrame],
    (vad, doa): &(VadConfig, DoaConfig),
) -> Result<(Vec<crate::messages::DoaEstimate>, f64), String> {
    use crate::attention::cluster::{ClusterConfig, Clusterer};
    use crate::attention::rules::{RuleConfig, RuleGate};
    let mut vad = VadCore::new(vad.clone())?;
    let mut tdoa = TdoaCore::new(g, TdoaConfig::new(doa.clone()))?;
    let mut clusterer = Clusterer::new(ClusterConfig::default());
    let mut rules = RuleGate::new(RuleConfig::default());
    // Per second of audio: the set-up (FFT plans, lag tables) happens once, before.
    let cpu0 = thread_cpu_time();
    let mut verdicts = Vec::new();
    let mut estimates = Vec::new();
    for f in frames {
        estimates.extend(tdoa.on_audio(f)?);
        let rows: Vec<&[f32]> = f
            .samples
            .rows()
            .into_iter()
            .map(|r| r.to_slice().unwrap_or(&[]))
            .collect();
        verdicts.clear();
        vad.push(f.t, &rows, &mut verdicts);
        for v in &verdicts {
            estimates.extend(tdoa.on_voice(v));
        }
    }
    for d in &estimates {
        rules.handle_doa(&clusterer.cluster(d));
    }
    Ok((estimates, (thread_cpu_time() - cpu0).as_secs_f64()))
}

/// A run of the audio chain over a minute of turn-taking, set up once: each call gives its CPU
/// per second of audio.
pub(super) fn chain_cpu(
    band_hz: (f64, f64),
) -> Result<impl FnMut() -> Result<f64, String>, String> {
    let g = ArrayGeometry::preset("respeaker4").expect("preset exists");
    let speech = crate::fixtures::clips("speech")?;
    let chain = (VadConfig::meeting(), srp_in_band(band_hz));
    let (mix, _) = turn_taking_minute(&g, &speech, &mut Rng::new(3));
    let seconds = mix[0].len() as f64 / FS as f64;
    let frames: Vec<AudioFrame> = blocks(&mix).collect();
    Ok(move || Ok(audio_chain(&g, &frames, &chain)?.1 / seconds))
}

/// The shipped SRP estimator, on another band.
fn srp_in_band(band_hz: (f64, f64)) -> DoaConfig {
    DoaConfig {
        band_hz,
        ..DoaConfig::new(DoaMethod::Srp, FS)
    }
}

/// CPU of the audio chain per second of audio (median of `runs`), for each VAD and DOA
/// configuration; and latency from speech onset to the first DOA (median, max) with the first.
fn cpu_and_latency(
    g: &ArrayGeometry,
    speech: &[(String, Vec<f32>)],
    configs: &[(VadConfig, DoaConfig)],
    runs: usize,
    rng: &mut Rng,
) -> Result<(Vec<f64>, (f64, f64)), String> {
    let (mix, onsets) = turn_taking_minute(g, speech, rng);
    let seconds = mix[0].len() as f64 / FS as f64;
    let frames: Vec<AudioFrame> = blocks(&mix).collect();
    let mut cpu = Vec::new();
    let mut first_estimates = Vec::new();
    for (b, chain) in configs.iter().enumerate() {
        let mut per_run = Vec::new();
        for _ in 0..runs {
            let (estimates, seconds_cpu) = audio_chain(g, &frames, chain)?;
            per_run.push(seconds_cpu / seconds);
            if b == 0 {
                first_estimates = estimates;
            }
        }
        per_run.sort_by(f64::total_cmp);
        cpu.push(per_run[per_run.len() / 2]);
    }
    let mut latencies: Vec<f64> = onsets
        .iter()
        .filter_map(|&on| {
            first_estimates
                .iter()
                .find(|d| d.t >= on && d.segment_start >= on - 0.1)
                .map(|d| d.t - on)
        })
        .filter(|&l| l < 2.0)
        .collect();
    latencies.sort_by(f64::total_cmp);
    let median = latencies
        .get(latencies.len() / 2)
        .copied()
        .unwrap_or(f64::NAN);
    let max = latencies.last().copied().unwrap_or(f64::NAN);
    Ok((cpu, (median, max)))
}
