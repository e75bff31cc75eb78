//! What the robot's microphones hear in a simulated meeting, as the robot turns.
//!
//! Built once from a scenario: each person's voice and each noise is a dry signal on the
//! scenario's timeline. The room's response is split in two. The direct sound and the images of
//! up to [`LIVE_ORDER`] reflections are rendered live, block by block, for the mic positions at
//! the current heading: each is a plane wave from its image's direction, so the inter-mic delays
//! follow the robot's rotation exactly. The later reflections and the diffuse tail
//! (`Room::rirs_beyond`) are convolved ahead of time with the mics where the robot starts: a
//! diffuse field does not care which way the array faces. Diffuse room noise, sensor noise, and
//! motor noise while the base turns are added on top.
//!
//! The robot's loudspeaker is a source fixed in the robot frame, a hand's width from the array:
//! its direct sound reaches each mic along its own path (a near-field source is no plane wave),
//! the same at every heading; its reflections come from the images of where it stands at the
//! start. It plays the scenario's remote utterances and, live, whatever the pipeline's
//! loudspeaker actor plays; the live part has no precomputed late tail. Each block also carries
//! what the loudspeaker played (the array's playback loopback).

use super::room::{Rng, Room, convolve_each};
use super::scenario::Scenario;
use crate::audio::geometry::{ArrayGeometry, SPEED_OF_SOUND};
use std::sync::{Arc, Mutex};

pub const SAMPLE_RATE: u32 = 16_000;
/// Reflections rendered live as the array turns; later ones are precomputed.
pub const LIVE_ORDER: usize = 2;
pub const ARRAY_HEIGHT_M: f64 = 0.5;
pub const MOUTH_HEIGHT_M: f64 = 1.2;
const NOISE_HEIGHT_M: f64 = 0.8;
/// RMS of a voice at 1 m from the mouth, and of the sensor noise.
const VOICE_RMS: f32 = 0.1;
/// About how much of a voiced stretch's RMS lies below 1 kHz (most of a vowel's power).
const LOW_BAND_RMS_SHARE: f32 = 0.8;
const SENSOR_NOISE_RMS: f32 = 1e-4;
/// The loudspeaker's voice at 1 m over a person's: +6 dB, a telepresence robot's usual level.
const SPEAKER_OVER_VOICE: f32 = 2.0;
/// The digital level of speech the loudspeaker is given (-20 dBFS): played at the usual level.
const PLAYED_SPEECH_RMS: f32 = 0.1;
/// A played sample's level in the room: speech at the usual digital level plays at the usual
/// loudness.
const PLAYED_TO_ROOM: f32 = VOICE_RMS * 0.7 * SPEAKER_OVER_VOICE / PLAYED_SPEECH_RMS;
/// How much live loudspeaker signal is kept behind the newest sample.
const LIVE_KEEP_S: f64 = 2.0;
/// Motor noise at full spin speed, relative to a voice at the array.
const MOTOR_NOISE_DB: f64 = -25.0;
const MAX_SPIN_DPS: f64 = 110.0;

/// Fractional-delay interpolation: 8-tap windowed sincs at 64 sub-sample phases.
const TAPS: usize = 8;
const PHASES: usize = 64;

/// A mouth's shape from the voice: see [`AudioScene::articulation`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Articulation {
    pub open: f32,
    pub spread: f32,
}

impl Articulation {
    /// The shape for a stretch of dry voice at `SAMPLE_RATE`.
    fn of(voice: &[f32]) -> Articulation {
        // A one-pole low-pass at 1 kHz splits the bands: a mouth needs no sharper split.
        let alpha = 1.0 - (-2.0 * std::f32::consts::PI * 1000.0 / SAMPLE_RATE as f32).exp();
        let (mut low, mut high, mut state) = (0.0f32, 0.0f32, 0.0f32);
        for &x in voice {
            state += alpha * (x - state);
            low += state * state;
            high += (x - state) * (x - state);
        }
        let n = voice.len().max(1) as f32;
        Articulation {
            open: (low / n).sqrt() / (VOICE_RMS * 0.7 * LOW_BAND_RMS_SHARE),
            spread: if low + high > 0.0 {
                high / (low + high)
            } else {
                0.0
            },
        }
    }
}

struct Image {
    /// Unit vector from the array center toward the image.
    toward: [f64; 3],
    /// Arrival delay at the array center, samples.
    delay: f64,
    gain: f32,
}

struct Track {
    dry: Vec<f32>,
    /// First and last+1 sample where the dry signal is not silent.
    span: (usize, usize),
    images: Vec<Image>,
}

/// What the pipeline's loudspeaker actor has played, from sample `first` of the scene on.
#[derive(Default)]
struct LivePlayback {
    first: usize,
    samples: Vec<f32>,
}

struct Loudspeaker {
    /// The scenario's remote utterances, on the scene's timeline (room level).
    scripted: Arc<[f32]>,
    live: Mutex<LivePlayback>,
    /// Per mic: the direct path's delay (samples) and gain.
    direct: Vec<(f64, f32)>,
    /// Reflections up to [`LIVE_ORDER`].
    images: Arc<[Image]>,
}

impl Loudspeaker {
    /// What it plays over samples `[a, b)`, at room level.
    fn signal(&self, a: usize, b: usize) -> Vec<f32> {
        let mut out: Vec<f32> = (a..b)
            .map(|i| self.scripted.get(i).copied().unwrap_or(0.0))
            .collect();
        let live = self.live.lock().unwrap_or_else(|e| e.into_inner());
        for (i, o) in (a..b).zip(out.iter_mut()) {
            if let Some(x) = i.checked_sub(live.first).and_then(|k| live.samples.get(k)) {
                *o += x * PLAYED_TO_ROOM;
            }
        }
        out
    }
}

/// The scene's built parts are shared ([`AudioScene::for_another_run`]); what the loudspeaker
/// actor plays live is each run's own.
pub struct AudioScene {
    geometry: ArrayGeometry,
    tracks: Arc<[Track]>,
    speaker: Loudspeaker,
    /// Per mic: the precomputed late reverberation of every source, plus diffuse and sensor noise.
    background: Arc<[Vec<f32>]>,
    table: Arc<[[f32; TAPS]]>,
    motor_rms: f32,
    seed: u64,
}

/// Places `duration_s` of a voice's clips (with short pauses, cycling) into `out` at `start_s`.
fn place_speech(
    out: &mut [f32],
    clips: &[Vec<f32>],
    start_s: f64,
    duration_s: f64,
    first_clip: usize,
    gain: f32,
) {
    let fs = SAMPLE_RATE as f64;
    let (start, len) = ((start_s * fs) as usize, (duration_s * fs) as usize);
    let mut k = 0;
    let mut i = 0;
    while k < len {
        let clip = &clips[(first_clip + i) % clips.len()];
        let rms = (clip.iter().map(|x| x * x).sum::<f32>() / clip.len().max(1) as f32)
            .sqrt()
            .max(1e-6);
        for &x in clip.iter() {
            if k >= len {
                break;
            }
            // 20 ms fade at a cut end, so the utterance does not stop on a click.
            let fade = ((len - k) as f32 / (0.02 * fs) as f32).min(1.0);
            if let Some(o) = out.get_mut(start + k) {
                *o += x * (VOICE_RMS / rms) * 0.7 * gain * fade;
            }
            k += 1;
        }
        k += (0.15 * fs) as usize;
        i += 1;
    }
}

fn span_of(x: &[f32]) -> (usize, usize) {
    let first = x.iter().position(|v| *v != 0.0).unwrap_or(x.len());
    let last = x.iter().rposition(|v| *v != 0.0).map_or(first, |i| i + 1);
    (first, last)
}

impl AudioScene {
    pub fn build(s: &Scenario, geometry: &ArrayGeometry) -> Result<AudioScene, String> {
        let fs = SAMPLE_RATE as f64;
        let len = (s.duration_s * fs) as usize + SAMPLE_RATE as usize;
        let room = Room::new(s.room_size_m, s.rt60_s, SAMPLE_RATE);
        let beta = room.beta();
        let center = [s.robot_position_m[0], s.robot_position_m[1], ARRAY_HEIGHT_M];
        let start_mics = mic_positions(geometry, center, s.start_heading_deg);
        let mut rng = Rng::new(s.seed ^ 0xA0D1_0000);
        let mut sources: Vec<(Vec<f32>, [f64; 3])> = Vec::new();
        for (pi, p) in s.people.iter().enumerate() {
            let clips = crate::fixtures::speaker_clips(&p.voice)?;
            let mut dry = vec![0.0f32; len];
            for (ui, u) in s.utterances.iter().enumerate().filter(|(_, u)| u.who == pi) {
                place_speech(&mut dry, &clips, u.start_s, u.duration_s, ui * 3 + pi, 1.0);
            }
            sources.push((
                dry,
                point(center, p.azimuth_deg, p.distance_m, MOUTH_HEIGHT_M),
            ));
        }
        for n in &s.noises {
            let clip = crate::sim::sounds::load(&n.sound)?;
            let mut dry = vec![0.0f32; len];
            let gain = 10f32.powf(n.gain_db as f32 / 20.0);
            let peak = clip.iter().fold(0.0f32, |m, x| m.max(x.abs())).max(1e-6);
            for start_s in n.starts() {
                let start = (start_s * fs) as usize;
                for (i, &x) in clip.iter().enumerate() {
                    if let Some(o) = dry.get_mut(start + i) {
                        // Non-speech sounds are loud: their peak is twice a voice's.
                        *o += x / peak * 2.0 * VOICE_RMS * 3.0 * gain;
                    }
                }
            }
            sources.push((
                dry,
                point(center, n.azimuth_deg, n.distance_m, NOISE_HEIGHT_M),
            ));
        }
        let mut background = vec![vec![0.0f32; len]; geometry.mics.len()];
        let mut late_tail = |dry: &[f32], pos: [f64; 3]| {
            let span = span_of(dry);
            if span.0 < span.1 {
                let late = room.rirs_beyond(pos, &start_mics, rng.next_u64(), Some(LIVE_ORDER));
                let tail = late.iter().map(Vec::len).max().unwrap_or(0);
                let segment = [&dry[span.0..span.1], &vec![0.0; tail]].concat();
                for (m, y) in convolve_each(&segment, &late).into_iter().enumerate() {
                    for (i, v) in y.into_iter().enumerate() {
                        if let Some(b) = background[m].get_mut(span.0 + i) {
                            *b += v;
                        }
                    }
                }
            }
            span
        };
        let images_of = |pos: [f64; 3], direct: bool| -> Vec<Image> {
            room.images(pos, LIVE_ORDER)
                .into_iter()
                .filter(|(_, refl)| direct || *refl > 0)
                .map(|(img, refl)| {
                    let d = crate::audio::geometry::distance(&img, &center);
                    Image {
                        toward: [
                            (img[0] - center[0]) / d,
                            (img[1] - center[1]) / d,
                            (img[2] - center[2]) / d,
                        ],
                        delay: d / SPEED_OF_SOUND * fs,
                        gain: (beta.powi(refl) / (4.0 * std::f64::consts::PI * d)) as f32,
                    }
                })
                .collect()
        };
        let mut tracks = Vec::new();
        for (dry, pos) in sources {
            let span = late_tail(&dry, pos);
            let images = images_of(pos, true);
            tracks.push(Track { dry, span, images });
        }
        // Each of the remote attendee's voices read once, however many utterances it speaks.
        let mut remote_clips = std::collections::HashMap::new();
        for u in &s.remote_utterances {
            if !remote_clips.contains_key(u.voice.as_str()) {
                remote_clips.insert(u.voice.as_str(), crate::fixtures::speaker_clips(&u.voice)?);
            }
        }
        let mut scripted = vec![0.0f32; len];
        for (i, u) in s.remote_utterances.iter().enumerate() {
            let clips = &remote_clips[u.voice.as_str()];
            let gain = SPEAKER_OVER_VOICE * 10f32.powf(u.gain_db as f32 / 20.0);
            place_speech(&mut scripted, clips, u.start_s, u.duration_s, i * 3, gain);
        }
        let speaker_pos = robot_point(center, s.speaker_offset_m, s.start_heading_deg);
        late_tail(&scripted, speaker_pos);
        let speaker = Loudspeaker {
            scripted: scripted.into(),
            live: Mutex::default(),
            direct: geometry
                .mics
                .iter()
                .map(|m| {
                    let d = crate::audio::geometry::distance(m, &s.speaker_offset_m);
                    (
                        d / SPEED_OF_SOUND * fs,
                        (1.0 / (4.0 * std::f64::consts::PI * d)) as f32,
                    )
                })
                .collect(),
            images: images_of(speaker_pos, false).into(),
        };
        // Room noise relative to a voice heard directly from the people's mean distance.
        let mean_d =
            s.people.iter().map(|p| p.distance_m).sum::<f64>() / s.people.len().max(1) as f64;
        let voice_at_array =
            VOICE_RMS as f64 * 0.7 / (4.0 * std::f64::consts::PI * mean_d.max(0.5));
        let noise_rms = voice_at_array / 10f64.powf(s.snr_db / 20.0);
        let diffuse = room.diffuse_noise(len, &start_mics, rng.next_u64());
        for (m, b) in background.iter_mut().enumerate() {
            for (x, d) in b.iter_mut().zip(&diffuse[m]) {
                *x += (noise_rms as f32) * d + SENSOR_NOISE_RMS * rng.normal() as f32;
            }
        }
        let table: Arc<[[f32; TAPS]]> = (0..PHASES)
            .map(|p| {
                let frac = p as f64 / PHASES as f64;
                let mut taps = [0.0f32; TAPS];
                for (k, t) in taps.iter_mut().enumerate() {
                    let x = k as f64 - (TAPS / 2 - 1) as f64 - frac;
                    let sinc = if x.abs() < 1e-12 {
                        1.0
                    } else {
                        (std::f64::consts::PI * x).sin() / (std::f64::consts::PI * x)
                    };
                    let w = 0.5 + 0.5 * (std::f64::consts::PI * x / (TAPS / 2) as f64).cos();
                    *t = (sinc * w) as f32;
                }
                taps
            })
            .collect();
        Ok(AudioScene {
            geometry: geometry.clone(),
            tracks: tracks.into(),
            speaker,
            background: background.into(),
            table,
            motor_rms: (voice_at_array * 10f64.powf(MOTOR_NOISE_DB / 20.0)) as f32,
            seed: s.seed,
        })
    }

    /// The same room for another run of its scenario: what was built is shared, and nothing
    /// has been played live yet.
    pub fn for_another_run(&self) -> AudioScene {
        AudioScene {
            geometry: self.geometry.clone(),
            tracks: self.tracks.clone(),
            speaker: Loudspeaker {
                scripted: self.speaker.scripted.clone(),
                live: Mutex::default(),
                direct: self.speaker.direct.clone(),
                images: self.speaker.images.clone(),
            },
            background: self.background.clone(),
            table: self.table.clone(),
            motor_rms: self.motor_rms,
            seed: self.seed,
        }
    }

    /// How person `track`'s mouth is shaped around simulated time `t`, from their dry voice over
    /// ±50 ms split at 1 kHz: vowels carry their power below it and open the jaw, so `open` is
    /// the low band's RMS relative to a voice's usual level (0 in silence, about 1 in a vowel);
    /// fricatives and front vowels (/s/, /i/) carry it above, with the lips spread, so `spread`
    /// is the high band's share of the power (0 to 1).
    pub fn articulation(&self, track: usize, t: f64) -> Articulation {
        let Some(tr) = self.tracks.get(track) else {
            return Articulation::default();
        };
        let fs = SAMPLE_RATE as f64;
        let (a, b) = (
            ((t - 0.05) * fs).max(0.0) as usize,
            ((t + 0.05) * fs) as usize,
        );
        Articulation::of(&tr.dry[a.min(tr.dry.len())..b.min(tr.dry.len())])
    }

    pub fn len(&self) -> usize {
        self.background.first().map_or(0, Vec::len)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The block of `n` samples from sample `n0`, planar, as heard with the robot's heading
    /// moving from `heading0` to `heading1` (scenario frame) across the block and turning at
    /// `rate_dps`.
    pub fn render(
        &self,
        n0: usize,
        n: usize,
        heading0: f64,
        heading1: f64,
        rate_dps: f64,
    ) -> Vec<Vec<f32>> {
        let mics = self.geometry.mics.len();
        let mut out: Vec<Vec<f32>> = (0..mics)
            .map(|m| {
                (0..n)
                    .map(|k| self.background[m].get(n0 + k).copied().unwrap_or(0.0))
                    .collect()
            })
            .collect();
        // Mic offsets at the block's two ends; within 20 ms the rotation is small enough for
        // each delay to move linearly.
        let offsets = |h: f64| mic_positions(&self.geometry, [0.0; 3], h);
        let (o0, o1) = (
            offsets(heading0),
            offsets(heading0 + crate::angles::wrap_delta(heading1, heading0)),
        );
        for track in self.tracks.iter() {
            let max_delay = longest_delay(&track.images);
            if n0 + n < track.span.0 || n0 > track.span.1 + max_delay {
                continue;
            }
            self.add_images(&mut out, &track.images, (&track.dry, 0), n0, (&o0, &o1));
        }
        self.add_loudspeaker(&mut out, n0, (&o0, &o1));
        let share = (rate_dps.abs() / MAX_SPIN_DPS).min(1.0) as f32;
        if share > 0.01 {
            let mut rng = Rng::new(self.seed ^ (n0 as u64).wrapping_mul(0x9E37));
            for ch in &mut out {
                let mut y = 0.0f32;
                for x in ch.iter_mut() {
                    // A low rumble: white noise through a one-pole low-pass.
                    y = 0.9 * y + 0.1 * rng.normal() as f32 * 4.4;
                    *x += self.motor_rms * share * y;
                }
            }
        }
        out
    }

    /// Adds the plane waves of `images` of a dry signal (`dry.0`, which starts at sample
    /// `dry.1` of the scene) to the block from sample `n0`, the mics moving from `offsets.0` to
    /// `offsets.1` across it.
    fn add_images(
        &self,
        out: &mut [Vec<f32>],
        images: &[Image],
        dry: (&[f32], usize),
        n0: usize,
        offsets: (&[[f64; 3]], &[[f64; 3]]),
    ) {
        let fs = SAMPLE_RATE as f64;
        for img in images {
            for (m, ch) in out.iter_mut().enumerate() {
                let n = ch.len();
                // A mic further along the image's direction hears it earlier.
                let lead = |o: &[f64; 3]| {
                    (o[0] * img.toward[0] + o[1] * img.toward[1] + o[2] * img.toward[2])
                        / SPEED_OF_SOUND
                        * fs
                };
                let (l0, l1) = (lead(&offsets.0[m]), lead(&offsets.1[m]));
                self.add_delayed(ch, dry.0, img.gain, l0 == l1, |k| {
                    let l = l0 + (l1 - l0) * k as f64 / n as f64;
                    (n0 + k) as f64 - (img.delay - l) - dry.1 as f64
                });
            }
        }
    }

    /// Adds what reaches the mics from the loudspeaker during the block from sample `n0`.
    fn add_loudspeaker(
        &self,
        out: &mut [Vec<f32>],
        n0: usize,
        offsets: (&[[f64; 3]], &[[f64; 3]]),
    ) {
        let n = out.first().map_or(0, Vec::len);
        let reach = longest_delay(&self.speaker.images);
        let from = n0.saturating_sub(reach);
        let signal = self.speaker.signal(from, n0 + n);
        if signal.iter().all(|x| *x == 0.0) {
            return;
        }
        for (ch, &(delay, gain)) in out.iter_mut().zip(&self.speaker.direct) {
            self.add_delayed(ch, &signal, gain, true, |k| {
                (n0 + k) as f64 - delay - from as f64
            });
        }
        self.add_images(out, &self.speaker.images, (&signal, from), n0, offsets);
    }

    /// What the loudspeaker played over the block of `n` samples from `n0`, at the digital
    /// level it was given: the array's playback loopback.
    pub fn played(&self, n0: usize, n: usize) -> Vec<f32> {
        self.speaker
            .signal(n0, n0 + n)
            .into_iter()
            .map(|x| x / PLAYED_TO_ROOM)
            .collect()
    }

    /// The loudspeaker actor plays `samples` from sample `at` on (or after what it played
    /// last, if that runs later).
    pub fn play_live(&self, at: usize, samples: &[f32]) {
        let mut live = self.speaker.live.lock().unwrap_or_else(|e| e.into_inner());
        let end = live.first + live.samples.len();
        if live.samples.is_empty() {
            live.first = at;
        } else if at > end {
            let gap_filled = at - live.first;
            live.samples.resize(gap_filled, 0.0);
        }
        live.samples.extend_from_slice(samples);
        let keep = (LIVE_KEEP_S * SAMPLE_RATE as f64) as usize;
        let excess = live.samples.len().saturating_sub(keep);
        if excess > keep {
            live.samples.drain(..excess);
            live.first += excess;
        }
    }

    /// Adds `gain` times `dry` at fractional position `at(k)` to each `out[k]`.
    ///
    /// Sample by sample, the interpolator's eight products summed one after the other are a
    /// chain each addition waits on. Where consecutive samples read consecutive stretches of
    /// the signal at one phase (all of a block while the robot stands still, long runs while it
    /// turns), the run is summed tap by tap across its samples instead: the same additions in
    /// the same order for each sample, so the same bits, without the wait.
    ///
    /// `steady` says that `at(k)` is `k` plus a constant (the robot stands still). The block's
    /// first and last samples then tell whether it is one run: within a binade of `at`'s values
    /// its fraction is the same for every `k`, and a run's phase, once broken where the values
    /// cross a power of two, stays broken to the block's end. Finding runs sample by sample was
    /// most of the simulated room's time.
    fn add_delayed(
        &self,
        out: &mut [f32],
        dry: &[f32],
        gain: f32,
        steady: bool,
        at: impl Fn(usize) -> f64,
    ) {
        let last = out.len().saturating_sub(1);
        let mut k = 0;
        while k < out.len() {
            let (base, phase) = tap_position(at(k));
            let mut end = k + 1;
            if steady && k == 0 && tap_position(at(last)) == (base + last as i64, phase) {
                end = out.len();
            }
            while end < out.len() && tap_position(at(end)) == (base + (end - k) as i64, phase) {
                end += 1;
            }
            let run = &mut out[k..end];
            let window = usize::try_from(base)
                .ok()
                .and_then(|b| dry.get(b..b + run.len() + TAPS - 1));
            match window {
                Some(window) => {
                    let taps = &self.table[phase];
                    let mut sums = [0.0f32; RUN];
                    for (c, run) in run.chunks_mut(RUN).enumerate() {
                        let window = &window[c * RUN..];
                        let sums = &mut sums[..run.len()];
                        sums.iter_mut().for_each(|s| *s = 0.0);
                        for (t, &h) in taps.iter().enumerate() {
                            for (s, &x) in sums.iter_mut().zip(&window[t..]) {
                                *s += h * x;
                            }
                        }
                        for (y, s) in run.iter_mut().zip(sums.iter()) {
                            *y += gain * s;
                        }
                    }
                }
                None => {
                    for (j, y) in run.iter_mut().enumerate() {
                        *y += gain * self.sample_at(dry, base + j as i64, phase);
                    }
                }
            }
            k = end;
        }
    }

    /// The interpolated signal whose taps start at sample `base`, at `phase`; taps outside the
    /// signal read silence.
    fn sample_at(&self, dry: &[f32], base: i64, phase: usize) -> f32 {
        let mut acc = 0.0;
        for (k, t) in self.table[phase].iter().enumerate() {
            let j = base + k as i64;
            if j >= 0 && (j as usize) < dry.len() {
                acc += t * dry[j as usize];
            }
        }
        acc
    }
}

/// Samples a run of [`AudioScene::add_delayed`] sums at once.
const RUN: usize = 64;

/// Where fractional position `x` falls in a signal: the first sample under the interpolator's
/// taps, and its phase.
fn tap_position(x: f64) -> (i64, usize) {
    let i = x.floor();
    let phase = (((x - i) * PHASES as f64) as usize).min(PHASES - 1);
    (i as i64 - (TAPS / 2 - 1) as i64, phase)
}

/// The reflections' longest path, samples, with the interpolator's reach.
fn longest_delay(images: &[Image]) -> usize {
    images.iter().map(|i| i.delay).fold(0.0, f64::max) as usize + TAPS
}

/// A point given in the robot frame (`offset` from the array's center), in the room, for a
/// robot facing `heading_deg` (scenario frame).
fn robot_point(center: [f64; 3], offset: [f64; 3], heading_deg: f64) -> [f64; 3] {
    let (s, c) = heading_deg.to_radians().sin_cos();
    [
        center[0] + c * offset[0] - s * offset[1],
        center[1] + s * offset[0] + c * offset[1],
        center[2] + offset[2],
    ]
}

/// Mic positions in the room for an array at `center` facing `heading_deg` (scenario frame).
pub fn mic_positions(g: &ArrayGeometry, center: [f64; 3], heading_deg: f64) -> Vec<[f64; 3]> {
    g.mics
        .iter()
        .map(|m| robot_point(center, *m, heading_deg))
        .collect()
}

fn point(center: [f64; 3], azimuth_deg: f64, distance: f64, height: f64) -> [f64; 3] {
    let a = azimuth_deg.to_radians();
    [
        center[0] + distance * a.cos(),
        center[1] + distance * a.sin(),
        height,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::diag::SourceText;

    /// 100 ms of a tone at `hz` with the RMS of a voice at its usual level.
    fn tone(hz: f32) -> Vec<f32> {
        let amplitude = VOICE_RMS * 0.7 * std::f32::consts::SQRT_2;
        (0..SAMPLE_RATE as usize / 10)
            .map(|n| {
                let t = n as f32 / SAMPLE_RATE as f32;
                amplitude * (2.0 * std::f32::consts::PI * hz * t).sin()
            })
            .collect()
    }

    #[test]
    fn a_low_voice_opens_the_mouth_a_high_one_spreads_it_and_silence_closes_it() {
        let vowel = Articulation::of(&tone(300.0));
        let hiss = Articulation::of(&tone(4000.0));
        assert!(vowel.open > 0.9 && vowel.spread < 0.15, "{vowel:?}");
        assert!(hiss.open < 0.4 && hiss.spread > 0.85, "{hiss:?}");
        assert_eq!(Articulation::of(&[0.0; 1600]), Articulation::default());
    }

    fn scene(remote: &str) -> AudioScene {
        let text = format!(
            "duration_s = 4.0\nseed = 3\n[room]\nsize_m = [6.0, 5.0, 3.0]\nrt60_s = 0.3\nsnr_db = 40.0\n[robot]\nposition_m = [3.0, 2.5]\nheading_deg = 90.0\n{remote}"
        );
        let s = Scenario::parse(&SourceText::new("s.toml", text)).unwrap_or_else(|e| panic!("{e}"));
        AudioScene::build(&s, &ArrayGeometry::preset("respeaker4").unwrap()).unwrap()
    }

    fn energy(block: &[Vec<f32>]) -> Vec<f32> {
        block
            .iter()
            .map(|ch| ch.iter().map(|x| x * x).sum())
            .collect()
    }

    #[test]
    fn what_the_loudspeaker_actor_plays_is_heard_and_looped_back_as_given() {
        let s = scene("");
        let quiet = energy(&s.render(16_000, 320, 90.0, 90.0, 0.0));
        let burst: Vec<f32> = (0..3200)
            .map(|i| 0.1 * ((i * 7919 % 200) as f32 / 100.0 - 1.0))
            .collect();
        s.play_live(16_000, &burst);
        let looped = s.played(16_000, 320);
        assert!(looped.iter().zip(&burst).all(|(a, b)| (a - b).abs() < 1e-6));
        assert_eq!(
            s.played(15_680, 320),
            vec![0.0; 320],
            "nothing before it played"
        );
        let heard = energy(&s.render(16_000, 320, 90.0, 90.0, 0.0));
        for (h, q) in heard.iter().zip(&quiet) {
            assert!(h > &(100.0 * q), "the mics heard {h} over a quiet {q}");
        }
    }

    #[test]
    fn the_mic_nearest_the_loudspeaker_hears_it_loudest_at_any_heading() {
        // The loudspeaker sits behind the array (-x, robot frame): the mics with the smallest x
        // are nearest to it whichever way the robot faces.
        let s =
            scene("[[remote_utterance]]\nvoice = \"espeak_v2\"\nstart_s = 0.5\nduration_s = 3.0\n");
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        let nearest = (0..4)
            .min_by(|&a, &b| g.mics[a][0].total_cmp(&g.mics[b][0]))
            .unwrap();
        let farthest = (0..4)
            .max_by(|&a, &b| g.mics[a][0].total_cmp(&g.mics[b][0]))
            .unwrap();
        for heading in [0.0, 90.0, 225.0] {
            let e = energy(&s.render(16_000, 16_000, heading, heading, 0.0));
            assert!(e[nearest] > 1.2 * e[farthest], "heading {heading}: {e:?}");
        }
        assert!(s.played(16_000, 16_000).iter().any(|x| *x != 0.0));
    }

    /// A still array's positions are a sample apart; where they cross a power of two inside a
    /// block (here 2^20, at the 200th sample) their rounding changes, and the block read as one
    /// run must still give what each sample gives on its own.
    #[test]
    fn a_still_arrays_block_read_as_one_run_gives_the_per_sample_bits() {
        let s = scene("");
        let dry = crate::audio::testing::white_noise(1 << 21, 3);
        let n0 = (1 << 20) - 200 + 100;
        for delay in [99.63, 99.0 + 1.0 / 64.0, 99.0 + 1e-10, 100.0 - 1e-10] {
            let at = |k: usize| (n0 + k) as f64 - delay;
            let mut out = vec![0.5f32; 320];
            s.add_delayed(&mut out, &dry, 0.25, true, at);
            for (k, y) in out.iter().enumerate() {
                let (base, phase) = tap_position(at(k));
                let alone = 0.5 + 0.25 * s.sample_at(&dry, base, phase);
                assert_eq!(y.to_bits(), alone.to_bits(), "delay {delay}, sample {k}");
            }
        }
    }

    /// A slow tone read at fractional positions that drift as a turning array's delays do
    /// (runs of one phase, then the next): each sample is the tone at that position (the
    /// interpolator's error aside), and exactly what summing each sample on its own gives.
    #[test]
    fn reading_a_signal_run_by_run_gives_it_at_each_position_and_the_per_sample_bits() {
        let s = scene("");
        let hz = 200.0;
        let omega = 2.0 * std::f64::consts::PI * hz / SAMPLE_RATE as f64;
        let dry: Vec<f32> = (0..4000).map(|n| (omega * n as f64).sin() as f32).collect();
        let at = |k: usize| 100.0 + k as f64 + 0.37 + 0.9 * k as f64 / 1000.0;
        let mut out = vec![0.5f32; 1000];
        s.add_delayed(&mut out, &dry, 0.25, false, at);
        for (k, y) in out.iter().enumerate() {
            let (base, phase) = tap_position(at(k));
            let alone = 0.5 + 0.25 * s.sample_at(&dry, base, phase);
            assert_eq!(
                y.to_bits(),
                alone.to_bits(),
                "sample {k}: {y} against {alone}"
            );
            let exact = 0.5 + 0.25 * (omega * at(k)).sin();
            assert!(
                (*y as f64 - exact).abs() < 0.01,
                "sample {k}: {y}, the tone {exact}"
            );
        }
    }
}
