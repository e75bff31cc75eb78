//! The voicing check: a 70-400 Hz pitch with a harmonic series, which beeps, dual tones and
//! chimes (taken for voice by both VAD engines) lack.

use realfft::num_complex::Complex;
use realfft::{RealFftPlanner, RealToComplex};
use std::sync::Arc;

/// Our voicing check: is there a voice-like pitch with a voice-like harmonic series?
///
/// On a 32 ms window (zero-padded to 64 ms for 15.6 Hz bins): the normalised autocorrelation
/// (from the power spectrum) must peak at a lag of a 70-400 Hz pitch, with no as-strong peak at a
/// shorter lag (a tone above 400 Hz), and the spectrum must hold at least `min_harmonics`
/// harmonics of that pitch below 4 kHz within 30 dB of the strongest. The defaults (0.3, 5) were
/// chosen on the fixture sounds: every speech file but one keeps a segment of 0.3 s or more,
/// and no non-speech sound does (musical chimes with 2-3 partials were the last to go). Voiced speech passes; the
/// beeps, dual tones and chimes that neural and GMM VADs take for voice do not (figures in
/// README). Run only on frames the engine already calls voice, so it costs nothing in silence.
pub struct VoicingCheck {
    fft: Arc<dyn RealToComplex<f32>>,
    ifft: Arc<dyn realfft::ComplexToReal<f32>>,
    input: Vec<f32>,
    spectrum: Vec<Complex<f32>>,
    scratch: Vec<Complex<f32>>,
    scratch_inv: Vec<Complex<f32>>,
    power: Vec<f32>,
    /// Each harmonic's peak power, below 4 kHz (reused).
    peaks: Vec<f32>,
    autocorr: Vec<f32>,
    /// Per lag, `r_w(0) / r_w(lag)` of the window `w` itself: undoes its taper's bias.
    taper_gain: Vec<f32>,
    window: Vec<f32>,
    sample_rate: f32,
    min_periodicity: f32,
    min_harmonics: usize,
    min_contrast_db: f32,
}

/// What [`VoicingCheck::check`] found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Voicing {
    pub f0_hz: Option<f32>,
    pub periodicity: f32,
    pub harmonics: usize,
    /// Power at the harmonics below 3 kHz over power midway between them, dB.
    pub contrast_db: f32,
    pub voice: bool,
}

pub(super) const VOICING_WINDOW: usize = 512;

impl VoicingCheck {
    pub fn new(
        sample_rate: u32,
        min_periodicity: f32,
        min_harmonics: usize,
        min_contrast_db: f32,
    ) -> Self {
        let n = VOICING_WINDOW * 2;
        let mut planner = RealFftPlanner::<f32>::new();
        let fft = planner.plan_fft_forward(n);
        let ifft = planner.plan_fft_inverse(n);
        let window: Vec<f32> = (0..VOICING_WINDOW)
            .map(|i| {
                0.5 - 0.5 * (2.0 * std::f32::consts::PI * i as f32 / VOICING_WINDOW as f32).cos()
            })
            .collect();
        let window_ac: Vec<f32> = (0..VOICING_WINDOW)
            .map(|lag| {
                window
                    .iter()
                    .zip(&window[lag..])
                    .map(|(a, b)| a * b)
                    .sum::<f32>()
            })
            .collect();
        VoicingCheck {
            input: fft.make_input_vec(),
            spectrum: fft.make_output_vec(),
            scratch: fft.make_scratch_vec(),
            scratch_inv: ifft.make_scratch_vec(),
            power: vec![0.0; n / 2 + 1],
            // Harmonics of a 70 Hz pitch below 4 kHz: 57.
            peaks: Vec::with_capacity(64),
            autocorr: vec![0.0; n],
            taper_gain: window_ac
                .iter()
                .map(|&r| window_ac[0] / r.max(1e-6))
                .collect(),
            window,
            fft,
            ifft,
            sample_rate: sample_rate as f32,
            min_periodicity,
            min_harmonics,
            min_contrast_db,
        }
    }

    /// `window` holds the last 32 ms of audio (shorter is zero-padded).
    pub fn check(&mut self, window: &[f32]) -> Voicing {
        let none = Voicing {
            f0_hz: None,
            periodicity: 0.0,
            harmonics: 0,
            contrast_db: 0.0,
            voice: false,
        };
        self.input.iter_mut().for_each(|x| *x = 0.0);
        let start = window.len().saturating_sub(VOICING_WINDOW);
        for ((dst, &s), &w) in self
            .input
            .iter_mut()
            .zip(&window[start..])
            .zip(&self.window)
        {
            *dst = s * w;
        }
        let _ =
            self.fft
                .process_with_scratch(&mut self.input, &mut self.spectrum, &mut self.scratch);
        for (p, c) in self.power.iter_mut().zip(self.spectrum.iter_mut()) {
            *p = c.norm_sqr();
            *c = Complex::new(*p, 0.0);
        }
        let _ = self.ifft.process_with_scratch(
            &mut self.spectrum,
            &mut self.autocorr,
            &mut self.scratch_inv,
        );
        let r0 = self.autocorr[0];
        if r0 <= 1e-12 {
            return none;
        }
        let fs = self.sample_rate;
        let (lo, hi) = ((fs / 400.0) as usize, (fs / 70.0) as usize);
        let hi = hi.min(VOICING_WINDOW / 2);
        // Normalised in place, once: multiplications in one pass rather than two divisions
        // per look-up.
        let scale = 1.0 / r0;
        for (a, &g) in self.autocorr[..=hi + 1].iter_mut().zip(&self.taper_gain) {
            *a *= scale * g;
        }
        let norm = &self.autocorr;
        let (mut best, mut best_lag) = (f32::MIN, lo);
        for (lag, &v) in norm.iter().enumerate().take(hi + 1).skip(lo) {
            if v > best {
                (best, best_lag) = (v, lag);
            }
        }
        // A repeat at a shorter lag means the fundamental is above the voice range.
        let higher = ((fs / 1000.0) as usize..lo).any(|lag| norm[lag] >= 0.9 * best);
        if best < self.min_periodicity || higher {
            return Voicing {
                periodicity: best.max(0.0),
                ..none
            };
        }
        // Prefer the shortest lag that repeats about as well: the true period, not a multiple
        // (a multiple halves the pitch and doubles the harmonics counted).
        let period = (lo..best_lag)
            .find(|&lag| {
                let v = norm[lag];
                v >= 0.85 * best && v >= norm[lag.saturating_sub(1).max(lo)] && v >= norm[lag + 1]
            })
            .unwrap_or(best_lag);
        // The peak between lags (a parabola through three), so that a held note's pitch reads
        // the same from frame to frame and a voice's drift shows.
        let (a, b, c) = (norm[period - 1], norm[period], norm[period + 1]);
        let curve = a - 2.0 * b + c;
        let shift = if curve < 0.0 {
            (0.5 * (a - c) / curve).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        let f0 = fs / (period as f32 + shift);
        let bin_hz = fs / (VOICING_WINDOW * 2) as f32;
        let power = &self.power;
        self.peaks.clear();
        self.peaks.extend(
            (1..)
                .map(|k| k as f32 * f0)
                .take_while(|&f| f < 4000.0)
                .map(|f| {
                    let b = (f / bin_hz).round() as usize;
                    let lo_b = b.saturating_sub(1).max(1);
                    let hi_b = (b + 1).min(power.len() - 1);
                    power[lo_b..=hi_b].iter().copied().fold(0.0, f32::max)
                }),
        );
        let strongest = self.peaks.iter().copied().fold(0.0, f32::max);
        let harmonics = self.peaks.iter().filter(|&&p| p > strongest * 1e-3).count();
        let contrast_db = harmonic_contrast_db(power, f0, bin_hz);
        Voicing {
            f0_hz: Some(f0),
            periodicity: best,
            harmonics,
            contrast_db,
            voice: harmonics >= self.min_harmonics && contrast_db >= self.min_contrast_db,
        }
    }
}

/// How far a harmonic series stands out of the spectrum between its partials: the summed power
/// at the harmonics of `f0` below 3 kHz over the summed power midway between them, in dB. Noise
/// has as much between as on them (0 dB), whatever its colour, which the autocorrelation alone
/// does not tell: pink and brown noise correlate strongly at pitch lags.
fn harmonic_contrast_db(power: &[f32], f0: f32, bin_hz: f32) -> f32 {
    let at = |f: f32| {
        let b = (f / bin_hz).round() as usize;
        let lo = b.saturating_sub(1).max(1);
        let hi = (b + 1).min(power.len() - 1);
        power[lo..=hi].iter().copied().fold(0.0, f32::max)
    };
    let between = |f: f32| power[((f / bin_hz).round() as usize).min(power.len() - 1)];
    let (mut on, mut off) = (0.0f32, 0.0f32);
    let mut k = 1.0;
    while (k + 0.5) * f0 < 3000.0 {
        on += at(k * f0);
        off += between((k + 0.5) * f0);
        k += 1.0;
    }
    10.0 * (on.max(1e-20) / off.max(1e-20)).log10()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tone(partials: &[(f32, f32)]) -> Vec<f32> {
        (0..512)
            .map(|i| {
                partials
                    .iter()
                    .map(|&(f, a)| a * (2.0 * std::f32::consts::PI * f * i as f32 / 16000.0).sin())
                    .sum()
            })
            .collect()
    }

    #[test]
    fn the_voicing_check_passes_a_harmonic_series_in_the_voice_range() {
        let mut c = VoicingCheck::new(16000, 0.3, 5, 3.0);
        // 150 Hz with 12 harmonics falling off like a vowel.
        let vowel: Vec<(f32, f32)> = (1..=12)
            .map(|k| (150.0 * k as f32, 1.0 / k as f32))
            .collect();
        let v = c.check(&tone(&vowel));
        assert!(v.voice, "{v:?}");
        assert!(
            (v.f0_hz.unwrap() - 150.0).abs() < 5.0 || (v.f0_hz.unwrap() - 75.0).abs() < 3.0,
            "{v:?}"
        );
    }

    #[test]
    fn the_voicing_check_rejects_tones_chimes_and_noise() {
        let mut c = VoicingCheck::new(16000, 0.3, 5, 3.0);
        // A 1 kHz beep, a 480 + 620 Hz busy tone, a 200 Hz note with one overtone, white noise.
        for (name, x) in [
            ("beep", tone(&[(1000.0, 1.0)])),
            ("busy tone", tone(&[(480.0, 1.0), (620.0, 1.0)])),
            ("chime", tone(&[(200.0, 1.0), (800.0, 0.3)])),
            ("noise", crate::audio::testing::white_noise(512, 5)),
        ] {
            let v = c.check(&x);
            assert!(!v.voice, "{name}: {v:?}");
        }
    }
}
