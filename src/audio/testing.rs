//! Test signals with known ground truth, built independently of the code under test.

use super::geometry::{ArrayGeometry, SPEED_OF_SOUND};
use rustfft::FftPlanner;
use rustfft::num_complex::Complex;

/// Deterministic white noise in [-1, 1] (xorshift64*).
pub fn white_noise(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s >> 12;
            s ^= s << 25;
            s ^= s >> 27;
            let r = s.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11;
            (r as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) as f32
        })
        .collect()
}

/// A sung vowel: a 20-harmonic series falling off as 1/k, its pitch gliding from `pitch_hz.0`
/// to `pitch_hz.1`.
pub fn vowel(n: usize, fs: u32, pitch_hz: (f64, f64)) -> Vec<f32> {
    let mut phase = 0.0f64;
    (0..n)
        .map(|i| {
            let f0 = pitch_hz.0 + (pitch_hz.1 - pitch_hz.0) * i as f64 / n as f64;
            phase += 2.0 * std::f64::consts::PI * f0 / fs as f64;
            (1..=20)
                .map(|k| (k as f64 * phase).sin() / k as f64)
                .sum::<f64>() as f32
                * 0.3
        })
        .collect()
}

/// One plane wave of white noise from (azimuth, elevation) as each mic hears it.
pub fn far_field_noise(
    g: &ArrayGeometry,
    az_deg: f64,
    el_deg: f64,
    fs: u32,
    n: usize,
    seed: u64,
) -> Vec<Vec<f32>> {
    far_field(g, az_deg, el_deg, fs, &white_noise(n, seed))
}

/// One plane wave of `signal` from (azimuth, elevation) as each mic hears it: mic k gets the
/// signal delayed by its arrival time t_k = -(r_k · u) / c, applied exactly in the frequency
/// domain (a circular delay of the whole buffer).
pub fn far_field(
    g: &ArrayGeometry,
    az_deg: f64,
    el_deg: f64,
    fs: u32,
    signal: &[f32],
) -> Vec<Vec<f32>> {
    let n = signal.len();
    let (az, el) = (az_deg.to_radians(), el_deg.to_radians());
    let u = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
    let mut planner = FftPlanner::<f64>::new();
    let fwd = planner.plan_fft_forward(n);
    let inv = planner.plan_fft_inverse(n);
    let mut spec: Vec<Complex<f64>> = signal
        .iter()
        .map(|&x| Complex::new(x as f64, 0.0))
        .collect();
    fwd.process(&mut spec);
    g.mics
        .iter()
        .map(|r| {
            let t = -(r[0] * u[0] + r[1] * u[1] + r[2] * u[2]) / SPEED_OF_SOUND;
            let mut s: Vec<Complex<f64>> = spec
                .iter()
                .enumerate()
                .map(|(k, x)| {
                    // Signed frequency of bin k, so the delayed signal stays real.
                    let kk = if k <= n / 2 {
                        k as f64
                    } else {
                        k as f64 - n as f64
                    };
                    let w = 2.0 * std::f64::consts::PI * kk * fs as f64 / n as f64;
                    x * Complex::from_polar(1.0, -w * t)
                })
                .collect();
            inv.process(&mut s);
            s.iter().map(|c| (c.re / n as f64) as f32).collect()
        })
        .collect()
}

/// Absolute wrapped difference of two angles, degrees.
pub fn wrap_error(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}
