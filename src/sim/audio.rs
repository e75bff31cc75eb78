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

use super::room::{Rng, Room, convolve};
use super::scenario::Scenario;
use crate::audio::geometry::{ArrayGeometry, SPEED_OF_SOUND};

pub const SAMPLE_RATE: u32 = 16_000;
/// Reflections rendered live as the array turns; later ones are precomputed.
pub const LIVE_ORDER: usize = 2;
pub const ARRAY_HEIGHT_M: f64 = 0.5;
pub const MOUTH_HEIGHT_M: f64 = 1.2;
const NOISE_HEIGHT_M: f64 = 0.8;
/// RMS of a voice at 1 m from the mouth, and of the sensor noise.
const VOICE_RMS: f32 = 0.1;
const SENSOR_NOISE_RMS: f32 = 1e-4;
/// Motor noise at full spin speed, relative to a voice at the array.
const MOTOR_NOISE_DB: f64 = -25.0;
const MAX_SPIN_DPS: f64 = 110.0;

/// Fractional-delay interpolation: 8-tap windowed sincs at 64 sub-sample phases.
const TAPS: usize = 8;
const PHASES: usize = 64;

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

pub struct AudioScene {
    geometry: ArrayGeometry,
    tracks: Vec<Track>,
    /// Per mic: the precomputed late reverberation of every source, plus diffuse and sensor noise.
    background: Vec<Vec<f32>>,
    table: Vec<[f32; TAPS]>,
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
                *o += x * (VOICE_RMS / rms) * 0.7 * fade;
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
            let clips = crate::fixtures::voice_clips(&p.voice)?;
            let mut dry = vec![0.0f32; len];
            for (ui, u) in s.utterances.iter().enumerate().filter(|(_, u)| u.who == pi) {
                place_speech(&mut dry, &clips, u.start_s, u.duration_s, ui * 3 + pi);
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
            let mut start_s = n.start_s;
            while start_s < n.until_s {
                let start = (start_s * fs) as usize;
                for (i, &x) in clip.iter().enumerate() {
                    if let Some(o) = dry.get_mut(start + i) {
                        // Non-speech sounds are loud: their peak is twice a voice's.
                        *o += x / peak * 2.0 * VOICE_RMS * 3.0 * gain;
                    }
                }
                match n.repeat_s {
                    Some(r) => start_s += r,
                    None => break,
                }
            }
            sources.push((
                dry,
                point(center, n.azimuth_deg, n.distance_m, NOISE_HEIGHT_M),
            ));
        }
        let mut background = vec![vec![0.0f32; len]; geometry.mics.len()];
        let mut tracks = Vec::new();
        for (dry, pos) in sources {
            let images = room
                .images(pos, LIVE_ORDER)
                .into_iter()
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
                .collect();
            let span = span_of(&dry);
            if span.0 < span.1 {
                let late = room.rirs_beyond(pos, &start_mics, rng.next_u64(), Some(LIVE_ORDER));
                let segment = &dry[span.0..span.1];
                for (m, h) in late.iter().enumerate() {
                    let y = convolve(&[segment, &vec![0.0; h.len()]].concat(), h);
                    for (i, v) in y.into_iter().enumerate() {
                        if let Some(b) = background[m].get_mut(span.0 + i) {
                            *b += v;
                        }
                    }
                }
            }
            tracks.push(Track { dry, span, images });
        }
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
        let table = (0..PHASES)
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
            tracks,
            background,
            table,
            motor_rms: (voice_at_array * 10f64.powf(MOTOR_NOISE_DB / 20.0)) as f32,
            seed: s.seed,
        })
    }

    /// How loud person `track` speaks around simulated time `t`: the RMS of their dry voice over
    /// ±50 ms, relative to a voice's usual level (0 in silence, about 1 while talking).
    pub fn envelope(&self, track: usize, t: f64) -> f32 {
        let Some(tr) = self.tracks.get(track) else {
            return 0.0;
        };
        let fs = SAMPLE_RATE as f64;
        let (a, b) = (
            ((t - 0.05) * fs).max(0.0) as usize,
            ((t + 0.05) * fs) as usize,
        );
        let slice = &tr.dry[a.min(tr.dry.len())..b.min(tr.dry.len())];
        let rms = (slice.iter().map(|x| x * x).sum::<f32>() / slice.len().max(1) as f32).sqrt();
        rms / (VOICE_RMS * 0.7)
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
        let fs = SAMPLE_RATE as f64;
        // Mic offsets at the block's two ends; within 20 ms the rotation is small enough for
        // each delay to move linearly.
        let offsets = |h: f64| -> Vec<[f64; 3]> {
            let (s, c) = h.to_radians().sin_cos();
            self.geometry
                .mics
                .iter()
                .map(|r| [c * r[0] - s * r[1], s * r[0] + c * r[1], r[2]])
                .collect()
        };
        let (o0, o1) = (
            offsets(heading0),
            offsets(heading0 + crate::angles::wrap_delta(heading1, heading0)),
        );
        for track in &self.tracks {
            let max_delay =
                track.images.iter().map(|i| i.delay).fold(0.0, f64::max) as usize + TAPS;
            if n0 + n < track.span.0 || n0 > track.span.1 + max_delay {
                continue;
            }
            for img in &track.images {
                for m in 0..mics {
                    // A mic further along the image's direction hears it earlier.
                    let lead = |o: &[f64; 3]| {
                        (o[0] * img.toward[0] + o[1] * img.toward[1] + o[2] * img.toward[2])
                            / SPEED_OF_SOUND
                            * fs
                    };
                    let (l0, l1) = (lead(&o0[m]), lead(&o1[m]));
                    for (k, y) in out[m].iter_mut().enumerate() {
                        let l = l0 + (l1 - l0) * k as f64 / n as f64;
                        let x = (n0 + k) as f64 - (img.delay - l);
                        *y += img.gain * self.sample(&track.dry, x);
                    }
                }
            }
        }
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

    fn sample(&self, dry: &[f32], x: f64) -> f32 {
        let i = x.floor();
        let phase = (((x - i) * PHASES as f64) as usize).min(PHASES - 1);
        let base = i as i64 - (TAPS / 2 - 1) as i64;
        let taps = &self.table[phase];
        let mut acc = 0.0;
        for (k, t) in taps.iter().enumerate() {
            let j = base + k as i64;
            if j >= 0 && (j as usize) < dry.len() {
                acc += t * dry[j as usize];
            }
        }
        acc
    }
}

/// Mic positions in the room for an array at `center` facing `heading_deg` (scenario frame).
pub fn mic_positions(g: &ArrayGeometry, center: [f64; 3], heading_deg: f64) -> Vec<[f64; 3]> {
    let (s, c) = heading_deg.to_radians().sin_cos();
    g.mics
        .iter()
        .map(|m| {
            [
                center[0] + c * m[0] - s * m[1],
                center[1] + s * m[0] + c * m[1],
                center[2] + m[2],
            ]
        })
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
