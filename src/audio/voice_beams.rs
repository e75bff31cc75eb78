//! Which of an estimate's two directions carries the voice (docs/design.md section 3): Silero's
//! VAD on a beam toward each, with the other nulled.
//!
//! Under a person speaking, a harmonic sound from elsewhere (a chord, an organ, strings) has a
//! pitch of its own, so the voice map and the voiced bins' votes can follow it instead of the
//! person. The estimator then reports the sound first and the person second. A beam toward one
//! of the two that holds the other down does not separate them cleanly across an 8-cm array,
//! but it shifts their balance by several dB, and Silero, which knows a voice from a note,
//! hears more speech in the beam toward the person.
//!
//! Silero needs a few seconds of context before its word settles. A beam is therefore a
//! stream: it starts `warm_up_s` before the first window that asks for its directions and goes
//! on, from where it stopped, for every later window that asks for about the same ones, so
//! consecutive windows of one exchange beam and hear each sample once. A beam is scored over
//! the window's chunks and, where it went on, the chunks of up to two seconds before.

use super::beam::{Aim, BeamBank, BeamWeights, FRAME, HOP};
use super::geometry::ArrayGeometry;
use super::vad::SileroVad;
use crate::angles::wrap_delta;
use std::collections::VecDeque;
use std::ops::Range;
use std::path::PathBuf;

/// Silero's chunk at 16 kHz.
const CHUNK: usize = 512;
/// The only rate Silero's model takes.
const SAMPLE_RATE: u32 = 16_000;
/// A stream goes on for a window whose directions are within this of its own, each: the two
/// sources' estimates wander from one window to the next, and the 8-cm array's beams are
/// broad. On the hearing corpus's development part, under speech, 10°, 20° and 30° left 98,
/// 93 and 96 estimates toward the sound, at 1.59, 1.54 and 1.53 times the chain's CPU without
/// the beams (docs/benchmarks.md).
const SAME_AIM_DEG: f64 = 20.0;
/// How long a stream keeps its chunks' probabilities, for windows asked late.
const KEPT_S: f64 = 10.0;
/// A beam that goes on is scored over the window and up to this much before it, since it
/// settled: more of the same exchange's evidence. On the hearing corpus's development part,
/// under speech, 0 / 1 / 2 / 3 s left 93 / 88 / 82 / 81 estimates toward the sound, the
/// talker's windows found 81.7-81.8 % (docs/benchmarks.md).
const SCORED_BEFORE_S: f64 = 2.0;

#[derive(Clone, Debug, PartialEq)]
pub struct VoiceBeamsConfig {
    pub model_path: PathBuf,
    /// How much more speech (Silero's mean probability over the chunks scored) the second's
    /// beam must hold than the first's for the two to change places. 0.1 on the hearing
    /// corpus's development part: 0 swapped talkers for sounds as often as the reverse, 0.2
    /// left more sounds first (docs/benchmarks.md).
    pub margin: f64,
    /// A first whose beam Silero scores at least this (its mean over the chunks scored) is a
    /// talker, whatever the second's. Without it, a lone talker's estimate moved to a reflection's
    /// direction in a few windows of reverberant rooms; 0.8, the one value tried, kept every
    /// swap on the hearing corpus's development part and mended one of those rooms
    /// (docs/benchmarks.md).
    pub sure: f64,
    /// Audio a new beam is heard from before its first window, so that Silero's state has
    /// settled.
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
    bank: BeamBank,
    gain: f32,
    /// Two beams: an estimate asks for one toward each of its sources.
    streams: [Stream; 2],
}

/// One beam heard by its own Silero, on the grid of hops that every stream shares (absolute
/// sample indices that are multiples of [`HOP`]), so that both beams take each frame's spectra
/// from one analysis.
struct Stream {
    aim: Aim,
    weights: BeamWeights,
    /// Absolute index of the next frame to beam; `None` before the first window.
    next: Option<i64>,
    /// Absolute index from which Silero's word has settled: a warm-up after the start.
    settled: i64,
    /// The second half of the last frame out, to add to the next.
    overlap: Vec<f32>,
    /// Beam samples not yet a whole chunk.
    pending: Vec<f32>,
    vad: SileroVad,
    /// Each whole chunk's absolute end and Silero's probability after it.
    chunks: VecDeque<(i64, f32)>,
}

impl VoiceBeams {
    /// Beams for `geometry`'s audio at `sample_rate`, which must be Silero's.
    pub fn new(
        cfg: VoiceBeamsConfig,
        geometry: &ArrayGeometry,
        sample_rate: u32,
    ) -> Result<Self, String> {
        if sample_rate != SAMPLE_RATE {
            return Err(format!(
                "voice_beams needs audio at {SAMPLE_RATE} Hz (Silero's rate), not {sample_rate} Hz"
            ));
        }
        let bank = BeamBank::new(geometry, SAMPLE_RATE);
        let vad = SileroVad::load(&cfg.model_path)?;
        let stream = || {
            let aim = Aim {
                toward_deg: 0.0,
                null_deg: None,
            };
            Stream {
                weights: bank.weights(aim),
                aim,
                next: None,
                settled: 0,
                overlap: vec![0.0; HOP],
                pending: Vec::with_capacity(CHUNK),
                vad: vad.clone(),
                chunks: VecDeque::new(),
            }
        };
        Ok(VoiceBeams {
            streams: [stream(), stream()],
            gain: 10f32.powf(cfg.input_gain_db / 20.0),
            bank,
            cfg,
        })
    }

    /// Whether the beam toward `second_deg` (robot frame) holds more speech than the one
    /// toward `first_deg`, by the margin, and the first's is not sure to hold speech, over
    /// samples `window` of `audio` (one vector per mic, 16 kHz, its first sample the
    /// `origin`-th since capture began).
    pub fn second_carries_voice(
        &mut self,
        audio: &[Vec<f32>],
        origin: i64,
        window: Range<usize>,
        first_deg: f64,
        second_deg: f64,
    ) -> bool {
        let aims = [(first_deg, second_deg), (second_deg, first_deg)].map(|(toward, null)| Aim {
            toward_deg: toward,
            null_deg: Some(null),
        });
        let warm_up = (self.cfg.warm_up_s * SAMPLE_RATE as f64) as i64;
        let start = origin + window.start as i64;
        let end = origin + window.end.min(audio.first().map_or(0, Vec::len)) as i64;
        // A new stream starts on the grid, past the history's start.
        let fresh = (start - warm_up).max(origin);
        let fresh = fresh + (-fresh).rem_euclid(HOP as i64);
        self.aim_streams(aims, fresh, start);
        self.beam_until(audio, origin, end);
        let scored = start - (SCORED_BEFORE_S * SAMPLE_RATE as f64) as i64;
        let [first, second] = self
            .streams
            .each_ref()
            .map(|s| s.speech(scored.max(s.settled).min(start), end));
        first < self.cfg.sure && second > first + self.cfg.margin
    }

    /// Puts stream `i` on `aims[i]`: the streams change places if that keeps both going, and a
    /// stream whose directions are not about the same, or which stopped before `fresh`, starts
    /// again there.
    fn aim_streams(&mut self, aims: [Aim; 2], fresh: i64, start: i64) {
        let goes_on = |s: &Stream, aim: &Aim| {
            s.next.is_some_and(|n| n >= fresh)
                && wrap_delta(s.aim.toward_deg, aim.toward_deg).abs() <= SAME_AIM_DEG
                && match (s.aim.null_deg, aim.null_deg) {
                    (Some(a), Some(b)) => wrap_delta(a, b).abs() <= SAME_AIM_DEG,
                    (a, b) => a == b,
                }
        };
        let kept = |order: [usize; 2]| {
            order
                .iter()
                .zip(&aims)
                .filter(|&(&i, aim)| goes_on(&self.streams[i], aim))
                .count()
        };
        if kept([1, 0]) > kept([0, 1]) {
            self.streams.swap(0, 1);
        }
        for (s, aim) in self.streams.iter_mut().zip(aims) {
            if !goes_on(s, &aim) {
                s.restart(fresh, start);
            }
            s.aim = aim;
            s.weights = self.bank.weights(aim);
        }
    }

    /// Beams every stream on to the last whole frame before absolute sample `end`.
    fn beam_until(&mut self, audio: &[Vec<f32>], origin: i64, end: i64) {
        let Some(mut f) = self.streams.iter().filter_map(|s| s.next).min() else {
            return;
        };
        while f + FRAME as i64 <= end {
            let at = (f - origin) as usize;
            self.bank.analyse(audio.iter().map(|c| &c[at..at + FRAME]));
            for s in self.streams.iter_mut().filter(|s| s.next == Some(f)) {
                let time = self.bank.synthesise(&s.weights);
                s.hear(time, f, self.gain);
            }
            f += HOP as i64;
        }
        let kept_from = end - (KEPT_S * SAMPLE_RATE as f64) as i64;
        for s in &mut self.streams {
            while s.chunks.front().is_some_and(|c| c.0 < kept_from) {
                s.chunks.pop_front();
            }
        }
    }
}

impl Stream {
    fn restart(&mut self, at: i64, settled: i64) {
        self.next = Some(at);
        self.settled = settled;
        self.overlap.iter_mut().for_each(|x| *x = 0.0);
        self.pending.clear();
        self.vad.reset();
        self.chunks.clear();
    }

    /// Adds the frame out at absolute sample `frame` to the beam; its first hop is then whole
    /// and goes to Silero, raised by `gain`.
    fn hear(&mut self, time: &[f32], frame: i64, gain: f32) {
        self.pending.extend(
            self.overlap
                .iter()
                .zip(&time[..HOP])
                .map(|(a, b)| gain * (a + b)),
        );
        self.overlap.copy_from_slice(&time[HOP..]);
        let next = frame + HOP as i64;
        self.next = Some(next);
        if self.pending.len() == CHUNK {
            let p = self.vad.push(&self.pending);
            self.chunks.push_back((next, p));
            self.pending.clear();
        }
    }

    /// Silero's mean probability over the chunks that end in (`start`, `end`].
    fn speech(&self, start: i64, end: i64) -> f64 {
        let (sum, n) = self
            .chunks
            .iter()
            .filter(|c| c.0 > start && c.0 <= end)
            .fold((0.0, 0usize), |(sum, n), c| (sum + c.1 as f64, n + 1));
        sum / n.max(1) as f64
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
    /// put the person first where the notes were first in at least two thirds of them (83 of
    /// 96 with the beams as streams, 84 each from a fresh state), and the notes first where the
    /// person was in at most a twentieth (0).
    #[test]
    fn the_beam_toward_a_person_holds_more_speech_than_the_one_toward_a_chord() {
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        let voices = crate::fixtures::clips("speech").expect("speech fixtures");
        let room = Room::new([6.0, 5.0, 3.0], 0.6, SAMPLE_RATE);
        let mut beams = VoiceBeams::new(VoiceBeamsConfig::default(), &g, SAMPLE_RATE)
            .expect("model fetched by setup");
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
            // Each seed's audio as if captured a minute after the last.
            let origin = seed as i64 * 60 * SAMPLE_RATE as i64;
            for start in (second..clip.len().saturating_sub(second)).step_by(second / 2) {
                let window = start..start + second;
                windows += 1;
                person_won += usize::from(beams.second_carries_voice(
                    &both,
                    origin,
                    window.clone(),
                    notes_az,
                    voice_az,
                ));
                notes_won += usize::from(
                    beams.second_carries_voice(&both, origin, window, voice_az, notes_az),
                );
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
