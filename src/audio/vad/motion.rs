//! Spectral motion: how fast the shape of the spectrum changes. Speech moves its formants from
//! phone to phone every few tens of milliseconds; a held note, a chord, a ringtone's tone and a
//! fan keep theirs for as long as they sound, whatever their pitch and harmonics, which is what
//! the voicing check and the neural VAD see.

use realfft::num_complex::Complex;
use realfft::{RealFftPlanner, RealToComplex};
use std::collections::VecDeque;
use std::sync::Arc;

/// 32 ms at 16 kHz.
const WINDOW: usize = 512;
/// Mel-spaced bands from 150 Hz to 4 kHz: a telephone voice has nothing above.
const BANDS: usize = 16;
/// How far apart the two spectra compared are. 96 ms (about a phone) told voices from notes a
/// little better, but a segment cannot start before the lag has passed, and the later starts
/// lost DOAs of a recorded meeting (`tests/it/robot.rs`).
const LAG_S: f64 = 0.048;
/// How long the motion is averaged over.
const SPAN_S: f64 = 0.16;
/// Bands this far under the loudest read as its floor.
const FLOOR_DB: f32 = 25.0;

/// The spectral motion of the recent frames, one frame at a time.
pub struct SpectralMotion {
    fft: Arc<dyn RealToComplex<f32>>,
    input: Vec<f32>,
    spectrum: Vec<Complex<f32>>,
    scratch: Vec<Complex<f32>>,
    window: Vec<f32>,
    /// Per band: its first and one-past-last FFT bin.
    bands: Vec<(usize, usize)>,
    /// The last frames' band levels (dB, mean removed), newest last; `None` for a frame at the
    /// noise floor.
    history: VecDeque<Option<[f32; BANDS]>>,
    /// The motion of the last frames, newest last; `None` where either spectrum compared was
    /// the room's.
    motions: VecDeque<Option<f32>>,
    /// Frames between the two spectra compared, and frames averaged.
    lag: usize,
    span: usize,
}

impl SpectralMotion {
    /// For frames `frame_s` long.
    pub fn new(sample_rate: u32, frame_s: f64) -> Self {
        let lag = ((LAG_S / frame_s).round() as usize).max(1);
        let span = ((SPAN_S / frame_s).round() as usize).max(1);
        let mut planner = RealFftPlanner::<f32>::new();
        let fft = planner.plan_fft_forward(WINDOW);
        let bin_hz = sample_rate as f32 / WINDOW as f32;
        let mel = |f: f32| 2595.0 * (1.0 + f / 700.0).log10();
        let hz = |m: f32| 700.0 * (10f32.powf(m / 2595.0) - 1.0);
        let (lo, hi) = (mel(150.0), mel(4000.0));
        let edges: Vec<usize> = (0..=BANDS)
            .map(|k| (hz(lo + (hi - lo) * k as f32 / BANDS as f32) / bin_hz).round() as usize)
            .collect();
        SpectralMotion {
            input: fft.make_input_vec(),
            spectrum: fft.make_output_vec(),
            scratch: fft.make_scratch_vec(),
            window: (0..WINDOW)
                .map(|i| 0.5 - 0.5 * (std::f32::consts::TAU * i as f32 / WINDOW as f32).cos())
                .collect(),
            bands: edges
                .windows(2)
                .map(|e| (e[0], e[1].max(e[0] + 1)))
                .collect(),
            history: VecDeque::with_capacity(lag + 1),
            motions: VecDeque::with_capacity(span),
            lag,
            span,
            fft,
        }
    }

    /// Takes the newest frame: `recent` holds the last 32 ms of audio (or less), `quiet` says
    /// the frame is at the noise floor (its spectrum is the room's, not a sound's).
    pub fn push(&mut self, recent: &[f32], quiet: bool) {
        let levels = (!quiet).then(|| self.levels(recent));
        if self.history.len() > self.lag {
            self.history.pop_front();
        }
        let motion = match (self.history.front().copied().flatten(), levels) {
            (Some(then), Some(now)) if self.history.len() == self.lag => Some(
                then.iter()
                    .zip(&now)
                    .map(|(a, b)| (a - b).abs())
                    .sum::<f32>()
                    / BANDS as f32,
            ),
            _ => None,
        };
        self.history.push_back(levels);
        if self.motions.len() == self.span {
            self.motions.pop_front();
        }
        self.motions.push_back(motion);
    }

    /// Mean spectral motion over the frames of the last 160 ms that have one, dB per band;
    /// `None` until a quarter of them do (just after a sound began).
    pub fn recent_db(&self) -> Option<f32> {
        // Every frame asks: sum and count in one pass, no allocation.
        let (sum, n) = self
            .motions
            .iter()
            .flatten()
            .fold((0.0f32, 0usize), |(s, n), m| (s + m, n + 1));
        (n * 4 >= self.span).then(|| sum / n as f32)
    }

    fn levels(&mut self, recent: &[f32]) -> [f32; BANDS] {
        self.input.iter_mut().for_each(|x| *x = 0.0);
        let start = recent.len().saturating_sub(WINDOW);
        let n = recent.len() - start;
        for ((dst, &s), &w) in self.input[WINDOW - n..]
            .iter_mut()
            .zip(&recent[start..])
            .zip(&self.window[WINDOW - n..])
        {
            *dst = s * w;
        }
        let _ =
            self.fft
                .process_with_scratch(&mut self.input, &mut self.spectrum, &mut self.scratch);
        let mut out = [0.0f32; BANDS];
        for (o, &(a, b)) in out.iter_mut().zip(&self.bands) {
            let p: f32 = self.spectrum[a..b.min(self.spectrum.len())]
                .iter()
                .map(|c| c.norm_sqr())
                .sum();
            *o = 10.0 * (p + 1e-12).log10();
        }
        // Bands far below the loudest hold the room's noise, whose level jitters from frame to
        // frame: they read as the floor, so that only the sound's own shape can move.
        let top = out.iter().copied().fold(f32::MIN, f32::max);
        out.iter_mut().for_each(|x| *x = x.max(top - FLOOR_DB));
        let mean = out.iter().sum::<f32>() / BANDS as f32;
        out.iter_mut().for_each(|x| *x -= mean);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Harmonics of `f0` up to 4 kHz, each weighted by `shape(frequency)`.
    fn tone(f0: f32, shape: impl Fn(f32) -> f32, n: usize, from: usize) -> Vec<f32> {
        let partials: Vec<(f32, f32)> = (1..)
            .map(|k| k as f32 * f0)
            .take_while(|&f| f < 4000.0)
            .map(|f| (f, shape(f)))
            .collect();
        (from..from + n)
            .map(|i| {
                let t = i as f32 / 16000.0;
                partials
                    .iter()
                    .map(|&(f, a)| a * (std::f32::consts::TAU * f * t).sin())
                    .sum()
            })
            .collect()
    }

    /// A vowel's spectral envelope: resonances at its two formants.
    fn formants(f1: f32, f2: f32) -> impl Fn(f32) -> f32 {
        move |f| 1.0 / (1.0 + ((f - f1) / 100.0).powi(2)) + 0.5 / (1.0 + ((f - f2) / 150.0).powi(2))
    }

    /// Motion after `frames` frames of 16 ms of `signal(frame index)`.
    fn motion_of(frames: usize, signal: impl Fn(usize) -> Vec<f32>) -> f32 {
        let mut m = SpectralMotion::new(16000, 0.016);
        for k in 0..frames {
            m.push(&signal(k), false);
        }
        m.recent_db().expect("frames enough")
    }

    #[test]
    fn a_held_note_does_not_move_and_alternating_vowels_do() {
        let held = motion_of(30, |k| tone(220.0, formants(700.0, 1200.0), 512, k * 256));
        // The same pitch, its envelope moving between /a/ and /i/ every 96 ms.
        let vowels = motion_of(30, |k| {
            if (k / 6) % 2 == 0 {
                tone(220.0, formants(700.0, 1200.0), 512, k * 256)
            } else {
                tone(220.0, formants(300.0, 2300.0), 512, k * 256)
            }
        });
        assert!(held < 0.5, "held note moved {held} dB");
        assert!(
            vowels > 2.0 * held + 2.0,
            "vowels {vowels} dB, held note {held} dB"
        );
    }

    #[test]
    fn frames_at_the_noise_floor_carry_no_motion() {
        let mut m = SpectralMotion::new(16000, 0.016);
        for k in 0..20 {
            m.push(&tone(300.0 + 100.0 * k as f32, |_| 1.0, 512, 0), true);
        }
        assert_eq!(m.recent_db(), None);
    }
}
