//! A delay-and-sum beamformer: the array's channels aligned on a direction and averaged, so the
//! remote attendee hears the person the robot attends above the room (docs/design.md section 10).
//!
//! Each channel goes through a windowed-sinc fractional delay: the mics of the ReSpeaker array
//! are under two samples apart at 16 kHz for any direction, so whole-sample delays would steer
//! nowhere. The filters keep their history across frames, so frames join without clicks; a new
//! direction only swaps the taps.

use crate::angles::wrap_delta;
use crate::audio::geometry::{ArrayGeometry, SPEED_OF_SOUND, unit};
use ndarray::Array2;
use std::f64::consts::PI;

/// Taps of each channel's delay filter: a group delay of half that, 1 ms at 16 kHz.
const TAPS: usize = 33;
/// Steering moves less than this are not worth new taps.
const RESTEER_DEG: f64 = 1.0;

pub struct Beamformer {
    geometry: ArrayGeometry,
    /// Per channel: taps, newest sample last.
    taps: Vec<[f32; TAPS]>,
    /// Per channel: the last `TAPS - 1` samples, then room for a frame.
    history: Vec<Vec<f32>>,
    steered: Option<(f64, u32)>,
}

impl Beamformer {
    pub fn new(geometry: ArrayGeometry) -> Self {
        let n = geometry.mics.len();
        Beamformer {
            geometry,
            taps: vec![[0.0; TAPS]; n],
            history: vec![vec![0.0; TAPS - 1]; n],
            steered: None,
        }
    }

    /// Points the beam at `azimuth_deg` (robot frame, counter-clockwise from ahead), in the
    /// horizontal plane.
    fn steer(&mut self, azimuth_deg: f64, sample_rate: u32) {
        let close = self.steered.is_some_and(|(a, r)| {
            r == sample_rate && wrap_delta(a, azimuth_deg).abs() < RESTEER_DEG
        });
        if close {
            return;
        }
        let toward = unit(azimuth_deg, 0.0);
        let n = self.geometry.mics.len() as f64;
        let centre = (TAPS / 2) as f64;
        for (taps, mic) in self.taps.iter_mut().zip(&self.geometry.mics) {
            // A mic further along `toward` hears the wave earlier by its projection / c: it
            // waits that much longer to line up with the others.
            let lead_s: f64 = (0..3).map(|k| mic[k] * toward[k]).sum::<f64>() / SPEED_OF_SOUND;
            let delay = centre + lead_s * sample_rate as f64;
            let mut h = [0.0f32; TAPS];
            for (k, tap) in h.iter_mut().enumerate() {
                let x = k as f64 - delay;
                let sinc = if x.abs() < 1e-9 {
                    1.0
                } else {
                    (PI * x).sin() / (PI * x)
                };
                let hann = 0.5 - 0.5 * (2.0 * PI * k as f64 / (TAPS - 1) as f64).cos();
                *tap = (sinc * hann / n) as f32;
            }
            // Kept in history order (newest sample last), so filtering is a plain dot product.
            h.reverse();
            *taps = h;
        }
        self.steered = Some((azimuth_deg, sample_rate));
    }

    /// One frame of `channels x samples` audio to one channel steered at `azimuth_deg`.
    pub fn process(
        &mut self,
        samples: &Array2<f32>,
        sample_rate: u32,
        azimuth_deg: f64,
    ) -> Result<Vec<f32>, String> {
        if samples.nrows() != self.geometry.mics.len() {
            return Err(format!(
                "the beamformer knows {} mics, the audio has {} channels",
                self.geometry.mics.len(),
                samples.nrows()
            ));
        }
        self.steer(azimuth_deg, sample_rate);
        let mut out = vec![0.0f32; samples.ncols()];
        for ((row, taps), buf) in samples
            .rows()
            .into_iter()
            .zip(&self.taps)
            .zip(&mut self.history)
        {
            buf.extend(row.iter());
            for (y, window) in out.iter_mut().zip(buf.windows(TAPS)) {
                *y += window.iter().zip(taps).map(|(h, t)| h * t).sum::<f32>();
            }
            buf.drain(..buf.len() - (TAPS - 1));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::audio::testing::{far_field_noise, white_noise};

    const FS: u32 = 16_000;
    const N: usize = 16_000;

    fn power(x: &[f32]) -> f64 {
        // The filters' first taps' worth of output is their start-up.
        let x = &x[TAPS..];
        x.iter().map(|&v| (v as f64).powi(2)).sum::<f64>() / x.len() as f64
    }

    fn beam(channels: &[Vec<f32>], azimuth_deg: f64) -> Vec<f32> {
        let geometry = ArrayGeometry::preset("respeaker4").unwrap();
        let samples = Array2::from_shape_fn((channels.len(), N), |(m, i)| channels[m][i]);
        let mut b = Beamformer::new(geometry);
        // In two frames, as the actor hands them over, to include the seam.
        let (first, second) = samples.view().split_at(ndarray::Axis(1), N / 3);
        let mut out = b.process(&first.to_owned(), FS, azimuth_deg).unwrap();
        out.extend(b.process(&second.to_owned(), FS, azimuth_deg).unwrap());
        out
    }

    /// Ground truth from outside the filter: the wave is delayed exactly in the frequency domain
    /// (`far_field_noise`), the sensor noise is independent per mic, so four mics can at best
    /// gain 10 log10(4) = 6.0 dB.
    #[test]
    fn a_beam_on_the_talker_gains_on_sensor_noise_what_four_mics_can() {
        let geometry = ArrayGeometry::preset("respeaker4").unwrap();
        let talker = far_field_noise(&geometry, 60.0, 0.0, FS, N, 7);
        let noise: Vec<Vec<f32>> = (0..4).map(|m| white_noise(N, 100 + m)).collect();
        let one_mic_snr = power(&talker[0]) / power(&noise[0]);
        let beam_snr = power(&beam(&talker, 60.0)) / power(&beam(&noise, 60.0));
        let gain_db = 10.0 * (beam_snr / one_mic_snr).log10();
        assert!((5.0..=6.5).contains(&gain_db), "gain {gain_db:.2} dB");
    }

    #[test]
    fn a_beam_keeps_the_talker_it_points_at_and_loses_one_behind_it() {
        let geometry = ArrayGeometry::preset("respeaker4").unwrap();
        let talker = far_field_noise(&geometry, 60.0, 0.0, FS, N, 9);
        let on = power(&beam(&talker, 60.0)) / power(&talker[0]);
        let off = power(&beam(&talker, 240.0)) / power(&talker[0]);
        assert!(10.0 * on.log10() > -1.0, "on the talker: {on:.3}");
        assert!(
            10.0 * (on / off).log10() > 2.0,
            "on {on:.3}, behind {off:.3}"
        );
    }

    #[test]
    fn audio_with_another_number_of_channels_is_refused() {
        let mut b = Beamformer::new(ArrayGeometry::preset("respeaker4").unwrap());
        assert!(b.process(&Array2::zeros((2, 10)), FS, 0.0).is_err());
    }
}
