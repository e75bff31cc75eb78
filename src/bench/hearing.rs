//! `avatar bench audio`, its corpus part: the pipeline's audio chain (VAD, voicing check, DOA
//! tracker, as `pipelines/meeting.toml` sets them) on the hearing corpus, development and
//! held-out parts side by side.
//!
//! Non-speech (real recordings and synthesised sounds) is played as sounds occur in meetings:
//! once; repeated for 20 s with short gaps; looped for 5 s, off, and on again; and repeated
//! under a person speaking from elsewhere at the same level. Each is rendered in a room
//! (RT60 0.3, 0.6 or 1.0 s by turn) at a random place with diffuse noise 30 dB down. What is
//! counted is what would reach the rules: DOA estimates, per minute of sound. Under speech, the
//! estimates that point at the noise (within 20° of it and not of the talker) are counted, and
//! the talker's speech windows (200 ms) with an estimate toward them, and the chain's CPU there
//! with the voice beams and without them.
//! Real voices (telephone prompts, five speakers) are scored as `bench audio` scores the
//! fixture voices: speech windows with a DOA, and its error, by room and SNR.

use super::audio::{ArrayPose, Errors, add_noise, power, scene, speech_windows};
use crate::angles::wrap_delta;
use crate::audio::doa::{DoaConfig, DoaMethod};
use crate::audio::geometry::ArrayGeometry;
use crate::audio::offline::{OfflineDoa, voice_activity};
use crate::audio::tdoa::{TdoaConfig, TdoaCore};
use crate::audio::vad::{VadConfig, VadCore};
use crate::fixtures::Part;
use crate::messages::{AudioFrame, DoaEstimate};
use crate::runtime::stats::thread_cpu_time;
use crate::sim::room::{Rng, Room, convolve_each};
use ndarray::Array2;
use std::fmt::Write as _;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

const FS: u32 = 16_000;
const ROOMS: [f64; 3] = [0.3, 0.6, 1.0];

/// Ways a non-speech sound is played.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Playing {
    Once,
    Repeated,
    OnOff,
    UnderSpeech,
}

impl Playing {
    const ALL: [Playing; 4] = [
        Playing::Once,
        Playing::Repeated,
        Playing::OnOff,
        Playing::UnderSpeech,
    ];

    fn label(self) -> &'static str {
        match self {
            Playing::Once => "once",
            Playing::Repeated => "repeated 20 s",
            Playing::OnOff => "on 5 s, off, on",
            Playing::UnderSpeech => "under speech",
        }
    }
}

/// What one sound played one way gave.
#[derive(Clone, Debug, Default)]
struct Outcome {
    minutes: f64,
    /// Estimates (under speech: those toward the noise).
    estimates: usize,
    /// Under speech: the talker's speech windows, and those with an estimate within 10° of them.
    talker_windows: usize,
    talker_found: usize,
    /// Under speech: the chain's CPU, seconds, with the voice beams and without them.
    cpu_s: (f64, f64),
}

/// The pipeline's VAD and DOA tracker (`pipelines/meeting.toml`).
pub fn pipeline_chain_configs() -> (VadConfig, TdoaConfig) {
    (
        VadConfig::meeting(),
        TdoaConfig::new(DoaConfig {
            band_hz: (300.0, 6000.0),
            ..DoaConfig::new(DoaMethod::Srp, FS)
        }),
    )
}

/// The DOA estimates the pipeline's VAD and tracker make on `mix`, block by block as the
/// actors see it.
pub fn chain_estimates(
    g: &ArrayGeometry,
    mix: &[Vec<f32>],
    vad: &VadConfig,
    tdoa: &TdoaConfig,
) -> Result<Vec<DoaEstimate>, String> {
    let mut vad = VadCore::new(vad.clone())?;
    let mut tdoa = TdoaCore::new(g, tdoa.clone())?;
    let block = 320;
    let mut out = Vec::new();
    let mut verdicts = Vec::new();
    for b in 0..mix[0].len() / block {
        let frame = AudioFrame {
            t: (b * block) as f64 / FS as f64,
            sample_rate: FS,
            samples: Arc::new(Array2::from_shape_fn((mix.len(), block), |(m, i)| {
                mix[m][b * block + i]
            })),
            reference: None,
        };
        out.extend(tdoa.on_audio(&frame)?);
        let rows: Vec<&[f32]> = mix.iter().map(|c| &c[b * block..(b + 1) * block]).collect();
        verdicts.clear();
        vad.push(frame.t, &rows, &mut verdicts);
        for v in &verdicts {
            out.extend(tdoa.on_voice(v));
        }
    }
    Ok(out)
}

/// Adds `x` (per mic) into `mix` from sample `at`.
fn add_at(mix: &mut [Vec<f32>], x: &[Vec<f32>], at: usize) {
    for (ch, r) in mix.iter_mut().zip(x) {
        for (o, v) in ch.iter_mut().skip(at).zip(r) {
            *o += v;
        }
    }
}

/// `clip` looped (end to end) to `n` samples.
fn looped(clip: &[f32], n: usize) -> Vec<f32> {
    clip.iter().copied().cycle().take(n).collect()
}

/// A talker's few seconds of speech from the corpus: clips with short pauses.
fn talk(speech: &[(String, Vec<f32>)], rng: &mut Rng, seconds: f64) -> Vec<f32> {
    let mut out = vec![0.0; (0.3 * FS as f64) as usize];
    while (out.len() as f64) < seconds * FS as f64 {
        let c = &speech[(rng.next_u64() % speech.len() as u64) as usize].1;
        out.extend_from_slice(c);
        out.extend(std::iter::repeat_n(0.0, (0.2 * FS as f64) as usize));
    }
    out
}

struct Setting<'a> {
    g: &'a ArrayGeometry,
    vad: VadConfig,
    tdoa: TdoaConfig,
    speech: &'a [(String, Vec<f32>)],
}

/// Plays sound `index` of a part every way; one outcome per way.
fn play(
    s: &Setting,
    index: usize,
    clip: &[f32],
    seed: u64,
) -> Result<Vec<(Playing, Outcome)>, String> {
    let fs = FS as f64;
    let mut rng = Rng::new(seed);
    let room = Room::new([6.0, 5.0, 3.0], ROOMS[index % ROOMS.len()], FS);
    let pose = ArrayPose {
        center: [3.0, 2.5, 0.5],
        heading_deg: 360.0 * rng.uniform(),
    };
    let mics = pose.mics(s.g);
    let noise_az = 360.0 * rng.uniform();
    let pos = pose.point(
        noise_az,
        1.0 + 2.0 * rng.uniform(),
        0.3 + 1.5 * rng.uniform(),
    );
    // One set of impulse responses per place: computing them costs more than convolving.
    let rirs = room.rirs(pos, &mics, rng.next_u64());
    let render = |x: &[f32]| -> Vec<Vec<f32>> { convolve_each(x, &rirs) };
    let rendered_once = render(clip);
    let sound_power = power(&rendered_once[0], None).max(1e-12);
    // Repeats: at most 2 s of the sound each time, with gaps of 0.3-1.2 s.
    let burst_len = clip.len().min((2.0 * fs) as usize);
    let burst = render(&clip[..burst_len]);
    let mut out = Vec::new();
    for playing in Playing::ALL {
        let (len, mut mix, talker) = match playing {
            Playing::Once => {
                let len = clip.len() + (2.0 * fs) as usize;
                let mut mix = vec![vec![0.0f32; len]; mics.len()];
                add_at(&mut mix, &rendered_once, (0.5 * fs) as usize);
                (len, mix, None)
            }
            Playing::Repeated | Playing::UnderSpeech => {
                let len = (20.0 * fs) as usize;
                let mut mix = vec![vec![0.0f32; len]; mics.len()];
                let mut at = (0.5 * fs) as usize;
                while at < len {
                    add_at(&mut mix, &burst, at);
                    at += burst_len + ((0.3 + 0.9 * rng.uniform()) * fs) as usize;
                }
                let talker = (playing == Playing::UnderSpeech).then(|| {
                    let az = (noise_az + 60.0 + 240.0 * rng.uniform()).rem_euclid(360.0);
                    let voice = talk(s.speech, &mut rng, 19.0);
                    (az, voice)
                });
                (len, mix, talker)
            }
            Playing::OnOff => {
                let len = (16.0 * fs) as usize;
                let on = render(&looped(clip, (5.0 * fs) as usize));
                let mut mix = vec![vec![0.0f32; len]; mics.len()];
                add_at(&mut mix, &on, (1.0 * fs) as usize);
                add_at(&mut mix, &on, (9.0 * fs) as usize);
                (len, mix, None)
            }
        };
        let mut talker_truth = None;
        if let Some((az, voice)) = talker {
            let voice_pos = pose.point(az, 1.0 + rng.uniform(), 1.2);
            let mut rendered = room.render(&voice, voice_pos, &mics, rng.next_u64());
            // The talker as loud at the array as the sound is.
            let active = super::audio::active_frames(&voice);
            let gain = (sound_power / power(&rendered[0], Some(&active)).max(1e-12)).sqrt() as f32;
            rendered.iter_mut().flatten().for_each(|x| *x *= gain);
            add_at(&mut mix, &rendered, 0);
            talker_truth = Some((az, voice));
        }
        add_noise(&room, &mut mix, &mics, sound_power, 30.0, rng.next_u64());
        let cpu0 = thread_cpu_time();
        let estimates = chain_estimates(s.g, &mix, &s.vad, &s.tdoa)?;
        let mut o = Outcome {
            minutes: len as f64 / fs / 60.0,
            ..Outcome::default()
        };
        if talker_truth.is_some() {
            // What the voice beams cost where they are asked: the same chain without them.
            let cpu1 = thread_cpu_time();
            let without = TdoaConfig {
                voice_beams: None,
                ..s.tdoa.clone()
            };
            chain_estimates(s.g, &mix, &s.vad, &without)?;
            o.cpu_s = (
                (cpu1 - cpu0).as_secs_f64(),
                (thread_cpu_time() - cpu1).as_secs_f64(),
            );
        }
        match &talker_truth {
            None => o.estimates = estimates.len(),
            Some((az, voice)) => {
                o.estimates = estimates
                    .iter()
                    .filter(|d| {
                        wrap_delta(d.robot_azimuth_deg, noise_az).abs() <= 20.0
                            && wrap_delta(d.robot_azimuth_deg, *az).abs() > 20.0
                    })
                    .count();
                let windows = speech_windows(voice, len / (0.2 * fs) as usize);
                for (w, &speaking) in windows.iter().enumerate() {
                    if !speaking {
                        continue;
                    }
                    o.talker_windows += 1;
                    // An estimate covers the audio up to its time; one that ends in or within
                    // a second after the window speaks for it.
                    let (t0, t1) = (w as f64 * 0.2, (w + 1) as f64 * 0.2);
                    if estimates.iter().any(|d| {
                        d.t > t0
                            && d.window_start < t1
                            && wrap_delta(d.robot_azimuth_deg, *az).abs() <= 10.0
                    }) {
                        o.talker_found += 1;
                    }
                }
            }
        }
        out.push((playing, o));
    }
    Ok(out)
}

/// Every way one sound was played, or why it could not be.
type Played = Result<Vec<(Playing, Outcome)>, String>;

/// The outcomes of every sound of `sounds`, played every way, on every core.
fn play_all(
    s: &Setting,
    sounds: &[(String, Vec<f32>)],
    seed: u64,
) -> Result<Vec<Vec<(Playing, Outcome)>>, String> {
    let next = AtomicUsize::new(0);
    let workers = std::thread::available_parallelism().map_or(2, |n| n.get());
    let results: Vec<Vec<(usize, Played)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some((_, clip)) = sounds.get(i) else {
                            break mine;
                        };
                        mine.push((i, play(s, i, clip, seed ^ (i as u64 * 0x9E37))));
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_default())
            .collect()
    });
    let mut ordered: Vec<(usize, Played)> = results.into_iter().flatten().collect();
    ordered.sort_by_key(|(i, _)| *i);
    if ordered.len() != sounds.len() {
        return Err("a worker of the corpus bench panicked".into());
    }
    ordered.into_iter().map(|(_, r)| r).collect()
}

/// The family of a corpus sound: the package (or `synth`) its name starts with.
fn family(name: &str) -> &str {
    name.split('-').next().unwrap_or(name)
}

pub fn run(seed: u64) -> Result<String, String> {
    let g = ArrayGeometry::preset("respeaker4").expect("preset exists");
    let (vad, tdoa) = pipeline_chain_configs();
    let mut report = String::new();
    let _ = writeln!(
        report,
        "Hearing corpus, the pipeline's chain (earshot + voicing check, SRP 300-6000 Hz, min_voiced_s 0.3): DOA estimates per minute of non-speech, by way of playing"
    );
    for part in [Part::Development, Part::HeldOut] {
        let mut sounds = crate::fixtures::corpus("corpus/nonspeech", part)?;
        sounds.extend(crate::sim::sounds::corpus(part));
        let speech = crate::fixtures::corpus("corpus/speech", part)?;
        let setting = Setting {
            g: &g,
            vad: vad.clone(),
            tdoa: tdoa.clone(),
            speech: &speech,
        };
        let outcomes = play_all(&setting, &sounds, seed)?;
        let _ = writeln!(
            report,
            "\n{} part: {} sounds ({} recordings, {} synthesised), talkers: {} prompts",
            part.label(),
            sounds.len(),
            sounds.iter().filter(|(n, _)| family(n) != "synth").count(),
            sounds.iter().filter(|(n, _)| family(n) == "synth").count(),
            speech.len()
        );
        let _ = writeln!(
            report,
            "  {:<17} {:>8} {:>10} {:>12} {:>14}",
            "played", "minutes", "estimates", "per minute", "sounds with any"
        );
        for playing in Playing::ALL {
            let of_way: Vec<&Outcome> = outcomes
                .iter()
                .flat_map(|o| o.iter().filter(|(p, _)| *p == playing).map(|(_, o)| o))
                .collect();
            let minutes: f64 = of_way.iter().map(|o| o.minutes).sum();
            let estimates: usize = of_way.iter().map(|o| o.estimates).sum();
            let _ = writeln!(
                report,
                "  {:<17} {minutes:>8.1} {estimates:>10} {:>12.2} {:>10}/{}",
                playing.label(),
                estimates as f64 / minutes.max(1e-9),
                of_way.iter().filter(|o| o.estimates > 0).count(),
                of_way.len()
            );
        }
        let talker: (usize, usize) = outcomes
            .iter()
            .flatten()
            .filter(|(p, _)| *p == Playing::UnderSpeech)
            .fold((0, 0), |(f, w), (_, o)| {
                (f + o.talker_found, w + o.talker_windows)
            });
        let _ = writeln!(
            report,
            "  under speech, the talker's speech windows with an estimate within 10° of them: {:.1}%",
            100.0 * talker.0 as f64 / talker.1.max(1) as f64
        );
        let (cpu, audio_s) = outcomes
            .iter()
            .flatten()
            .filter(|(p, _)| *p == Playing::UnderSpeech)
            .fold(((0.0, 0.0), 0.0), |((a, b), s), (_, o)| {
                ((a + o.cpu_s.0, b + o.cpu_s.1), s + 60.0 * o.minutes)
            });
        let _ = writeln!(
            report,
            "  under speech, the chain's CPU: {:.5} s per second of audio with the voice beams, {:.5} without (the same runs, one core each)",
            cpu.0 / audio_s.max(1e-9),
            cpu.1 / audio_s.max(1e-9)
        );
        let mut families: Vec<&str> = sounds.iter().map(|(n, _)| family(n)).collect();
        families.dedup();
        let by_family: Vec<String> = families
            .iter()
            .map(|f| {
                let (est, min) = sounds
                    .iter()
                    .zip(&outcomes)
                    .filter(|((n, _), _)| family(n) == *f)
                    .flat_map(|(_, o)| o.iter().filter(|(p, _)| *p != Playing::UnderSpeech))
                    .fold((0, 0.0), |(e, m), (_, o)| (e + o.estimates, m + o.minutes));
                format!("{f} {:.2}", est as f64 / min.max(1e-9))
            })
            .collect();
        let _ = writeln!(
            report,
            "  per minute by family (alone): {}",
            by_family.join(", ")
        );
        if part == Part::Development {
            // What to look at next: the development sounds that gave the most estimates.
            let mut worst: Vec<(usize, &str)> = sounds
                .iter()
                .zip(&outcomes)
                .map(|((n, _), o)| (o.iter().map(|(_, o)| o.estimates).sum(), n.as_str()))
                .filter(|(e, _)| *e > 0)
                .collect();
            worst.sort_by_key(|w| std::cmp::Reverse(w.0));
            let names: Vec<String> = worst
                .iter()
                .take(12)
                .map(|(e, n)| format!("{n} {e}"))
                .collect();
            let _ = writeln!(report, "  most estimates: {}", names.join(", "));
        }
    }
    let _ = writeln!(
        report,
        "\nReal voices (telephone prompts, 8 kHz): speech windows with a DOA and its error, 12 placements per condition"
    );
    let _ = writeln!(
        report,
        "{:>6} {:>5}  {:<12} {:>7} {:>7} {:>9} {:>9}",
        "RT60", "SNR", "part", "mean°", "median°", "≤10°", "with DOA"
    );
    let mut offline = OfflineDoa::with_config(&g, tdoa.doa.clone(), vad.clone())?;
    for rt60 in ROOMS {
        let room = Room::new([6.0, 5.0, 3.0], rt60, FS);
        for snr in [20.0, 10.0, 5.0] {
            for part in [Part::Development, Part::HeldOut] {
                let speech = crate::fixtures::corpus("corpus/speech", part)?;
                let mut rng = Rng::new(seed ^ (rt60 * 1000.0) as u64 ^ ((snr as u64) << 20));
                let mut e = Errors::default();
                for _ in 0..12 {
                    let sc = scene(&room, &g, &speech, 1, snr, &mut rng);
                    let voice = voice_activity(&vad, &sc.mics)?;
                    let windows = offline.analyse_with(&sc.mics, 0.2, &voice)?;
                    let truth = speech_windows(&sc.truth[0].0, windows.len());
                    e.add(&windows, &truth, sc.truth[0].1);
                }
                let (mean, median, within, with) = e.summary();
                let _ = writeln!(
                    report,
                    "{rt60:>6.1} {snr:>5.0}  {:<12} {mean:>7.2} {median:>7.2} {:>8.1}% {:>8.1}%",
                    part.label(),
                    100.0 * within,
                    100.0 * with
                );
            }
        }
    }
    Ok(report)
}
