//! earshot's neural VAD model behind our own realfft front end (see [`EarshotModel`]).

use realfft::num_complex::Complex;
use realfft::{RealFftPlanner, RealToComplex};
use std::sync::Arc;

const EARSHOT_WINDOW: usize = 768;
const EARSHOT_FFT: usize = 1024;
const EARSHOT_BANDS: usize = 40;
/// earshot's model takes samples at 16-bit scale, as its own front end makes them.
const EARSHOT_SCALE: f32 = 32768.0;

/// earshot's neural model behind our own front end.
///
/// earshot's `Detector` computes its features (log power in 40 mel bands of a 48 ms window,
/// every 16 ms) with a recursive FFT of its own, which took more of the VAD's instructions
/// than the model itself (callgrind over a minute of speech: 164 M of 574 M). This computes
/// the same features with realfft and hands them to earshot's model (`DefaultPredictor`,
/// through its `Predictor` trait, hidden from its docs, hence the pinned version). A test
/// checks the scores against earshot's own `Detector` on the fixture voices and sounds.
/// Ours because the crate offers no way to bring a front end.
pub(super) struct EarshotModel {
    model: earshot::DefaultPredictor,
    fft: Arc<dyn RealToComplex<f32>>,
    input: Vec<f32>,
    spectrum: Vec<Complex<f32>>,
    scratch: Vec<Complex<f32>>,
    window: Vec<f32>,
    /// The last 48 ms, pre-emphasised, at 16-bit scale.
    recent: Vec<f32>,
    previous_sample: f32,
    /// Per mel band: its first bin and its weights, which also undo the 16-bit scale.
    bands: Vec<(usize, Vec<f32>)>,
    /// Log-mel features of the last three frames, oldest first: the model's input.
    features: [f32; 3 * EARSHOT_BANDS],
    /// The model's working memory.
    model_scratch: [f32; EARSHOT_FFT + 2],
}

impl EarshotModel {
    pub(super) fn new() -> Self {
        let mut planner = RealFftPlanner::<f32>::new();
        let fft = planner.plan_fft_forward(EARSHOT_FFT);
        // Periodic Hann, as earshot's table.
        let window = (0..EARSHOT_WINDOW)
            .map(|i| {
                (std::f64::consts::PI * i as f64 / EARSHOT_WINDOW as f64)
                    .sin()
                    .powi(2) as f32
            })
            .collect();
        EarshotModel {
            model: earshot::DefaultPredictor::new(),
            input: fft.make_input_vec(),
            spectrum: fft.make_output_vec(),
            scratch: fft.make_scratch_vec(),
            fft,
            window,
            recent: vec![0.0; EARSHOT_WINDOW],
            previous_sample: 0.0,
            bands: Self::mel_bands(),
            features: [0.0; 3 * EARSHOT_BANDS],
            model_scratch: [0.0; EARSHOT_FFT + 2],
        }
    }

    /// earshot's filterbank, which its source holds as a table: triangles between whole bins
    /// `floor(1025 f / 16000)` at 42 points evenly spaced on the HTK mel scale from 72 to
    /// 7600 Hz; scaled so that they take power at 16-bit scale to power at [-1, 1] scale.
    fn mel_bands() -> Vec<(usize, Vec<f32>)> {
        let power_scale = 1.0 / (EARSHOT_SCALE * EARSHOT_SCALE);
        let mel = |f: f64| 2595.0 * (1.0 + f / 700.0).log10();
        let hz = |m: f64| 700.0 * (10f64.powf(m / 2595.0) - 1.0);
        let (low, high) = (mel(72.0), mel(7600.0));
        let points: Vec<usize> = (0..EARSHOT_BANDS + 2)
            .map(|i| {
                let f = hz(low + (high - low) * i as f64 / (EARSHOT_BANDS + 1) as f64);
                ((EARSHOT_FFT + 1) as f64 * f / 16_000.0).floor() as usize
            })
            .collect();
        points
            .windows(3)
            .map(|p| {
                let (a, b, c) = (p[0], p[1], p[2]);
                let weights = (a..c)
                    .map(|k| {
                        power_scale
                            * if k <= b {
                                (k - a) as f32 / (b - a) as f32
                            } else {
                                (c - k) as f32 / (c - b) as f32
                            }
                    })
                    .collect();
                (a, weights)
            })
            .collect()
    }

    /// The voice score, 0 to 1, of the next 16 ms frame (256 samples).
    pub(super) fn predict(&mut self, frame: &[f32]) -> f32 {
        use earshot::Predictor as _;
        let new = frame.len().min(EARSHOT_WINDOW);
        self.recent.copy_within(new.., 0);
        for (dst, &x) in self.recent[EARSHOT_WINDOW - new..].iter_mut().zip(frame) {
            let sample = x * EARSHOT_SCALE;
            *dst = sample - 0.97 * self.previous_sample;
            self.previous_sample = sample;
        }
        for ((dst, &x), &w) in self.input.iter_mut().zip(&self.recent).zip(&self.window) {
            *dst = x * w;
        }
        self.input[EARSHOT_WINDOW..].fill(0.0);
        // Lengths come from the plan, so this cannot fail.
        let _ =
            self.fft
                .process_with_scratch(&mut self.input, &mut self.spectrum, &mut self.scratch);
        self.features.copy_within(EARSHOT_BANDS.., 0);
        let current = &mut self.features[2 * EARSHOT_BANDS..];
        for (feature, (first, weights)) in current.iter_mut().zip(&self.bands) {
            let energy: f32 = weights
                .iter()
                .zip(&self.spectrum[*first..])
                .map(|(w, c)| c.norm_sqr() * w)
                .sum();
            *feature = (energy + 1e-20).ln();
        }
        self.model.normalize(current);
        self.model.predict(&self.features, &mut self.model_scratch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn our_front_end_gives_earshots_own_scores_on_voices_and_sounds() {
        // The truth is earshot's own detector, front end and all.
        let speech = crate::fixtures::clips("speech").expect("speech fixtures");
        let noise = crate::fixtures::clips("noise").expect("noise fixtures");
        let (mut frames, mut voiced) = (0, 0);
        for (name, clip) in speech.iter().take(6).chain(noise.iter().take(6)) {
            let mut theirs = earshot::Detector::default_boxed();
            let mut ours = EarshotModel::new();
            for frame in clip.chunks_exact(256) {
                let frame: Vec<f32> = frame.iter().map(|x| x.clamp(-1.0, 1.0)).collect();
                let (want, got) = (theirs.predict_f32(&frame), ours.predict(&frame));
                assert!(
                    (want - got).abs() < 1e-3,
                    "{name}: earshot {want}, ours {got}"
                );
                frames += 1;
                voiced += usize::from(want >= 0.5);
            }
        }
        // Both verdicts are covered.
        assert!(
            voiced > 200 && voiced + 200 < frames,
            "{voiced} of {frames}"
        );
    }
}
