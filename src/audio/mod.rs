//! Audio cores: WAV decoding, array geometry, echo cancellation, voice activity, direction of
//! arrival. Pure: no devices, no clock.

pub mod aec3;
pub mod beam;
pub mod doa;
pub mod echo;
pub mod geometry;
pub mod offline;
pub mod tdoa;
#[cfg(test)]
pub mod testing;
pub mod vad;
pub mod voice_beams;
pub mod wav;

/// The periodic Hann window of `n` samples (as `torch.hann_window` makes it), computed in f64.
pub fn hann(n: usize) -> Vec<f32> {
    (0..n)
        .map(|i| (0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / n as f64).cos()) as f32)
        .collect()
}
