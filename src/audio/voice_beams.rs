//! Which of an estimate's two directions carries the voice (docs/design.md section 3): Silero's
//! VAD on a beam toward each, with the other nulled.
//!
//! Under a person speaking, a harmonic sound from elsewhere (a chord, an organ, strings) has a
//! pitch of its own, so the voice map and the voiced bins' votes can follow it instead of the
//! person. The estimator then reports the sound first and the person second. A beam toward one
//! of the two that holds the other down does not separate them cleanly across an 8-cm array,
//! but it shifts their balance by several dB, and Silero, which knows a voice from a note,
//! hears more speech in the beam toward the person. Silero needs a few seconds of context
//! before its word settles, so each beam starts `warm_up_s` before the window and only the
//! window's chunks are scored.

use super::beam::{Aim, StoredBeams};
use super::geometry::ArrayGeometry;
use super::vad::SileroVad;
use std::ops::Range;
use std::path::PathBuf;

/// Silero's chunk at 16 kHz.
const CHUNK: usize = 512;
/// The only rate Silero's model takes.
pub const SAMPLE_RATE: u32 = 16_000;

#[derive(Clone, Debug, PartialEq)]
pub struct VoiceBeamsConfig {
    pub model_path: PathBuf,
    /// How much more speech (Silero's mean probability over the window) the second's beam must
    /// hold than the first's for the two to change places. 0.1 on the hearing corpus's
    /// development part: 0 swapped talkers for sounds as often as the reverse, 0.2 left more
    /// sounds first (docs/benchmarks.md).
    pub margin: f64,
    /// A first whose beam Silero scores at least this (its mean over the window) is a talker,
    /// whatever the second's. Without it, a lone talker's estimate moved to a reflection's
    /// direction in a few windows of reverberant rooms; 0.8, the one value tried, kept every
    /// swap on the hearing corpus's development part and mended one of those rooms
    /// (docs/benchmarks.md).
    pub sure: f64,
    /// Audio fed to Silero before the window, so that its state has settled.
    pub warm_up_s: f64,
    /// Gain before Silero, dB: the VAD's `input_gain_db`, the level its threshold was set at.
    pub input_gain_db: f32,
}

impl Default for VoiceBeamsConfig {
    fn default() -> Self {
        VoiceBeamsConfig {
            model_path: super::vad::default_silero_model(),
            margin: 0.1,
            sure: 0.8,
            warm_up_s: 2.5,
            input_gain_db: super::vad::VadConfig::meeting().input_gain_db,
        }
    }
}

pub struct VoiceBeams {
    cfg: VoiceBeamsConfig,
    beams: StoredBeams,
    silero: Silero,
}

impl VoiceBeams {
    pub fn new(cfg: VoiceBeamsConfig, geometry: &ArrayGeometry) -> Result<Self, String> {
        Ok(VoiceBeams {
            beams: StoredBeams::new(geometry, SAMPLE_RATE),
            silero: Silero {
                vad: SileroVad::load(&cfg.model_path)?,
                gain: 10f32.powf(cfg.input_gain_db / 20.0),
                chunk: Vec::with_capacity(CHUNK),
            },
            cfg,
        })
    }

    /// Whether the beam toward `second_deg` (robot frame) holds more speech than the one
    /// toward `first_deg`, by the margin, and the first's is not sure to hold speech, over
    /// samples `window` of `audio` (one vector per mic, 16 kHz), each beam heard from up to
    /// `warm_up_s` earlier.
    pub fn second_carries_voice(
        &mut self,
        audio: &[Vec<f32>],
        window: Range<usize>,
        first_deg: f64,
        second_deg: f64,
    ) -> bool {
        let warm_up = (self.cfg.warm_up_s * SAMPLE_RATE as f64) as usize;
        let from = window.start.saturating_sub(warm_up);
        let beams = self.beams.over(
            audio,
            from..window.end,
            &[
                Aim {
                    toward_deg: first_deg,
                    null_deg: second_deg,
                },
                Aim {
                    toward_deg: second_deg,
                    null_deg: first_deg,
                },
            ],
        );
        let scored_from = window.start - from;
        let [first, second] = [0, 1].map(|b| self.silero.speech(&beams[b], scored_from));
        first < self.cfg.sure && second > first + self.cfg.margin
    }
}

/// Silero with its input gain, scoring one beam at a time.
struct Silero {
    vad: SileroVad,
    gain: f32,
    chunk: Vec<f32>,
}

impl Silero {
    /// The mean probability over the chunks of `beam` that end past `scored_from`, from a
    /// fresh state.
    fn speech(&mut self, beam: &[f32], scored_from: usize) -> f64 {
        self.vad.reset();
        let (mut sum, mut chunks) = (0.0, 0usize);
        for (c, samples) in beam.chunks_exact(CHUNK).enumerate() {
            self.chunk.clear();
            self.chunk.extend(samples.iter().map(|x| x * self.gain));
            let p = self.vad.push(&self.chunk);
            if (c + 1) * CHUNK > scored_from {
                sum += p as f64;
                chunks += 1;
            }
        }
        sum / chunks.max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::audio::{ArrayPose, active_frames, power};
    use crate::sim::room::{Rng, Room};

    /// Organ-like notes: a harmonic series on a pitch of 150-600 Hz, a new one every second,
    /// each fading in and out over 0.1 s, so no attack stands out.
    fn held_notes(len: usize, seed: u64) -> Vec<f32> {
        let mut rng = Rng::new(seed);
        let mut out = vec![0.0f32; len];
        for note in out.chunks_mut(SAMPLE_RATE as usize) {
            let f0 = 150.0 * 4f64.powf(rng.uniform());
            let harmonics = (4000.0 / f0) as usize;
            let n = note.len() as f64;
            for (i, y) in note.iter_mut().enumerate() {
                let t = i as f64 / SAMPLE_RATE as f64;
                let fade = (i as f64 / 1600.0).min((n - i as f64) / 1600.0).min(1.0);
                let tone: f64 = (1..=harmonics)
                    .map(|h| (2.0 * std::f64::consts::PI * f0 * h as f64 * t).sin() / h as f64)
                    .sum();
                *y = (fade * tone) as f32;
            }
        }
        out
    }

    /// A person speaking in a reverberant room (RT60 0.6 s) with held notes from 60-300°
    /// away, as loud at the array: asked about the two directions in 1-s windows, the beams
    /// put the person first where the notes were first in at least two thirds of them (84 of
    /// 96 when written), and the notes first where the person was in at most a twentieth (0).
    #[test]
    fn the_beam_toward_a_person_holds_more_speech_than_the_one_toward_a_chord() {
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        let voices = crate::fixtures::clips("speech").expect("speech fixtures");
        let room = Room::new([6.0, 5.0, 3.0], 0.6, SAMPLE_RATE);
        let mut beams =
            VoiceBeams::new(VoiceBeamsConfig::default(), &g).expect("model fetched by setup");
        let (mut windows, mut person_won, mut notes_won) = (0, 0, 0);
        for seed in 0..8u64 {
            let mut rng = Rng::new(seed);
            let pose = ArrayPose {
                center: [3.0, 2.5, 0.5],
                heading_deg: 360.0 * rng.uniform(),
            };
            let mics = pose.mics(&g);
            let voice_az = 360.0 * rng.uniform();
            let notes_az = (voice_az + 60.0 + 240.0 * rng.uniform()).rem_euclid(360.0);
            // The fixture clips one after another, a different one first each time, with
            // short pauses: 8 s of speech.
            let clip: Vec<f32> = (0..voices.len())
                .flat_map(|i| {
                    let c = &voices[(i + seed as usize) % voices.len()].1;
                    c.iter().copied().chain(std::iter::repeat_n(0.0, 3200))
                })
                .take(8 * SAMPLE_RATE as usize)
                .collect();
            let voice = room.render(&clip, pose.point(voice_az, 1.5, 1.2), &mics, seed);
            let played = held_notes(clip.len(), seed + 100);
            let notes = room.render(&played, pose.point(notes_az, 2.0, 1.0), &mics, seed + 7);
            let gain = (power(&voice[0], Some(&active_frames(&clip))) / power(&notes[0], None))
                .sqrt() as f32;
            let both: Vec<Vec<f32>> = voice
                .iter()
                .zip(&notes)
                .map(|(v, n)| v.iter().zip(n).map(|(a, b)| a + gain * b).collect())
                .collect();
            let second = SAMPLE_RATE as usize;
            for start in (second..clip.len().saturating_sub(second)).step_by(second / 2) {
                let window = start..start + second;
                windows += 1;
                person_won += usize::from(beams.second_carries_voice(
                    &both,
                    window.clone(),
                    notes_az,
                    voice_az,
                ));
                notes_won +=
                    usize::from(beams.second_carries_voice(&both, window, voice_az, notes_az));
            }
        }
        assert!(windows >= 20, "only {windows} windows");
        assert!(
            3 * person_won >= 2 * windows,
            "the person's beam won in {person_won} of {windows} windows"
        );
        assert!(
            20 * notes_won <= windows,
            "the notes' beam won in {notes_won} of {windows} windows"
        );
    }
}
