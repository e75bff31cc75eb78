//! The beam the remote attendee hears (docs/design.md section 10): the array's channels
//! combined toward one direction so the person the robot attends stands out from the room.
//!
//! A superdirective beam (MVDR against a diffuse noise field), in the short-time frequency
//! domain: the ReSpeaker's mics are 8 cm across, so a delay-and-sum beam is nearly
//! omnidirectional below 2 kHz, where speech and room noise have most of their power (a
//! fraction of a dB over one mic in simulated rooms, `avatar bench remote`). Per frequency the
//! weights pass the steered direction unchanged and minimise what a diffuse field (sound from
//! every direction at once, as reverberation and room noise are) leaves, with diagonal loading
//! so the mics' own noise is not blown up at low frequencies. Frames of 32 ms overlap by half
//! under a square-root Hann window at both ends, which sums back exactly; the beam delays the
//! sound by one frame.
//!
//! The same weights, with a soft null toward a second direction, beam a stored stretch of audio
//! for the DOA tracker's voice beams ([`BeamBank`], docs/design.md section 3).

use crate::angles::wrap_delta;
use crate::audio::geometry::{ArrayGeometry, SPEED_OF_SOUND, distance, unit};
use ndarray::Array2;
use realfft::num_complex::Complex;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use std::f64::consts::PI;
use std::sync::Arc;

/// Samples per frame at 16 kHz: 32 ms.
pub const FRAME: usize = 512;
pub const HOP: usize = FRAME / 2;
/// Added to the diffuse field's coherence on the diagonal: how much of the mics' own
/// (uncorrelated) noise the weights must also keep down.
const LOADING: f64 = 0.01;
/// How much more than the diffuse field a nulled direction is held down
/// ([`BeamBank::weights`]). 2 and 50 did as well as 10 on the hearing corpus's development part
/// (docs/benchmarks.md).
const NULL_WEIGHT: f64 = 10.0;
/// Steering moves less than this are not worth new weights.
const RESTEER_DEG: f64 = 1.0;

pub struct Beamformer {
    geometry: ArrayGeometry,
    /// Built for the rate of the audio last beamed.
    bank: Option<BeamBank>,
    weights: Option<BeamWeights>,
    /// Per channel: samples not yet past a whole hop.
    pending: Vec<Vec<f32>>,
    /// The second half of the last frame out, to add to the next.
    overlap: Vec<f32>,
    steered: Option<f64>,
}

impl Beamformer {
    pub fn new(geometry: ArrayGeometry) -> Self {
        let n = geometry.mics.len();
        Beamformer {
            geometry,
            bank: None,
            weights: None,
            // A hop's worth of silence ahead, so every frame out is whole from the start.
            pending: vec![vec![0.0; FRAME - HOP]; n],
            overlap: vec![0.0; HOP],
            steered: None,
        }
    }

    /// Points the beam at `azimuth_deg` (robot frame, counter-clockwise from ahead), in the
    /// horizontal plane.
    fn steer(&mut self, azimuth_deg: f64, sample_rate: u32) {
        if self
            .bank
            .as_ref()
            .is_none_or(|b| b.sample_rate != sample_rate)
        {
            self.bank = Some(BeamBank::new(&self.geometry, sample_rate));
            self.steered = None;
        }
        let close = self
            .steered
            .is_some_and(|a| wrap_delta(a, azimuth_deg).abs() < RESTEER_DEG);
        if let (false, Some(bank)) = (close, &self.bank) {
            self.weights = Some(bank.weights(Aim {
                toward_deg: azimuth_deg,
                null_deg: None,
            }));
            self.steered = Some(azimuth_deg);
        }
    }

    /// One frame of `channels x samples` audio to one channel steered at `azimuth_deg`; what
    /// comes back is the beam's output so far (whole hops), one frame behind the input.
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
        let Beamformer {
            bank: Some(bank),
            weights: Some(weights),
            pending,
            overlap,
            ..
        } = self
        else {
            unreachable!("steered above");
        };
        for (pending, row) in pending.iter_mut().zip(samples.rows()) {
            pending.extend(row.iter());
        }
        let mut out = Vec::new();
        while pending[0].len() >= FRAME {
            bank.analyse(pending.iter().map(|p| &p[..FRAME]));
            let time = bank.synthesise(weights);
            out.extend(overlap.iter().zip(&time[..HOP]).map(|(a, b)| a + b));
            overlap.copy_from_slice(&time[HOP..]);
            pending.iter_mut().for_each(|p| {
                p.drain(..HOP);
            });
        }
        Ok(out)
    }
}

/// How much earlier than the array's centre each mic hears a plane wave from `azimuth_deg`
/// (horizontal plane), seconds: a mic further along the wave's direction hears it first.
fn leads_s(geometry: &ArrayGeometry, azimuth_deg: f64) -> Vec<f64> {
    let toward = unit(azimuth_deg, 0.0);
    geometry
        .mics
        .iter()
        .map(|m| (0..3).map(|k| m[k] * toward[k]).sum::<f64>() / SPEED_OF_SOUND)
        .collect()
}

/// Where a beam points: toward `toward_deg` (robot frame, horizontal plane), with a soft null
/// at `null_deg` if there is one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aim {
    pub toward_deg: f64,
    pub null_deg: Option<f64>,
}

/// One beam's weights: per bin, per mic, conjugated, with the inverse transform's 1/N folded
/// in, so output = Σ w·x.
pub struct BeamWeights(Vec<Vec<Complex<f32>>>);

/// What every beam of one array at one rate shares: the diffuse field the weights hold down,
/// and one frame's transforms. Each channel's frame is windowed into a spectrum once
/// ([`BeamBank::analyse`]), then summed back to time through as many beams' weights as wanted
/// ([`BeamBank::synthesise`]); the caller adds the frames out at half-frame hops.
pub struct BeamBank {
    geometry: ArrayGeometry,
    sample_rate: u32,
    /// Per bin, the mics x mics coherence of a diffuse field (sound from every direction at
    /// once), with the mics' own noise on the diagonal. It depends on the array and the rate
    /// only, so it is built once for every direction.
    diffuse: Vec<Vec<Vec<Complex<f64>>>>,
    forward: Arc<dyn RealToComplex<f32>>,
    inverse: Arc<dyn ComplexToReal<f32>>,
    window: Vec<f32>,
    time: Vec<f32>,
    /// Per channel, the spectrum of the frame analysed last.
    spectra: Vec<Vec<Complex<f32>>>,
    sum: Vec<Complex<f32>>,
}

impl BeamBank {
    pub fn new(geometry: &ArrayGeometry, sample_rate: u32) -> Self {
        let mics = &geometry.mics;
        let diffuse = (0..FRAME / 2 + 1)
            .map(|k| {
                let omega = bin_omega(k, sample_rate);
                mics.iter()
                    .enumerate()
                    .map(|(i, a)| {
                        mics.iter()
                            .enumerate()
                            .map(|(j, b)| {
                                let x = omega * distance(a, b) / SPEED_OF_SOUND;
                                let sinc = if x.abs() < 1e-9 { 1.0 } else { x.sin() / x };
                                Complex::new(sinc + if i == j { LOADING } else { 0.0 }, 0.0)
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect();
        let mut planner = RealFftPlanner::<f32>::new();
        let forward = planner.plan_fft_forward(FRAME);
        let inverse = planner.plan_fft_inverse(FRAME);
        let sum = forward.make_output_vec();
        BeamBank {
            geometry: geometry.clone(),
            sample_rate,
            diffuse,
            spectra: vec![sum.clone(); mics.len()],
            sum,
            time: vec![0.0; FRAME],
            window: sqrt_hann(),
            forward,
            inverse,
        }
    }

    /// The superdirective weights of every bin for a plane wave from the aim (passed
    /// unchanged), and, with a null, a wave from there held down as much as the diffuse field
    /// is times its weight (a soft null: a hard one would blow up the weights at low
    /// frequencies, where every direction's wave looks alike across 8 cm).
    pub fn weights(&self, aim: Aim) -> BeamWeights {
        let toward = leads_s(&self.geometry, aim.toward_deg);
        let null = aim.null_deg.map(|d| leads_s(&self.geometry, d));
        let bins = self.diffuse.iter().enumerate().map(|(k, diffuse)| {
            let omega = bin_omega(k, self.sample_rate);
            let wave = |leads: &[f64]| -> Vec<Complex<f64>> {
                leads
                    .iter()
                    .map(|&lead| Complex::from_polar(1.0, omega * lead))
                    .collect()
            };
            let steering = wave(&toward);
            let mut covariance = diffuse.clone();
            if let Some(z) = null.as_deref().map(wave) {
                for (i, row) in covariance.iter_mut().enumerate() {
                    for (j, c) in row.iter_mut().enumerate() {
                        *c += z[i] * z[j].conj() * NULL_WEIGHT;
                    }
                }
            }
            let g = solve(covariance, steering.clone());
            let norm: Complex<f64> = steering.iter().zip(&g).map(|(d, x)| d.conj() * x).sum();
            // Output = w^H x with w = g / (d^H g).
            g.iter()
                .map(|x| {
                    let w = x / norm;
                    Complex::new(w.re as f32, -w.im as f32) / FRAME as f32
                })
                .collect()
        });
        BeamWeights(bins.collect())
    }

    /// Takes one frame ([`FRAME`] samples) of each channel.
    pub fn analyse<'a>(&mut self, frames: impl Iterator<Item = &'a [f32]>) {
        for (frame, spectrum) in frames.zip(self.spectra.iter_mut()) {
            for ((t, x), w) in self.time.iter_mut().zip(frame).zip(&self.window) {
                *t = x * w;
            }
            self.forward
                .process(&mut self.time, spectrum)
                .expect("lengths come from the plan");
        }
    }

    /// The frame taken last through `weights`, back in time under the synthesis window, to be
    /// added to its neighbours at half-frame hops ([`HOP`]).
    pub fn synthesise(&mut self, weights: &BeamWeights) -> &[f32] {
        for (k, (s, w)) in self.sum.iter_mut().zip(&weights.0).enumerate() {
            *s = w.iter().zip(&self.spectra).map(|(w, x)| w * x[k]).sum();
        }
        // A real signal's spectrum has no imaginary part at 0 Hz and at half the rate.
        self.sum[0].im = 0.0;
        self.sum[FRAME / 2].im = 0.0;
        self.inverse
            .process(&mut self.sum, &mut self.time)
            .expect("lengths come from the plan");
        for (t, w) in self.time.iter_mut().zip(&self.window) {
            *t *= w;
        }
        &self.time
    }
}

/// Angular frequency of bin `k`, rad/s.
fn bin_omega(k: usize, sample_rate: u32) -> f64 {
    2.0 * PI * k as f64 * sample_rate as f64 / FRAME as f64
}

/// The square-root Hann window, at analysis and synthesis: at half-frame hops the two sum back
/// to 1.
fn sqrt_hann() -> Vec<f32> {
    (0..FRAME)
        .map(|i| (PI * i as f64 / FRAME as f64).sin() as f32)
        .collect()
}

/// Solves `a x = b` for a small complex matrix (Gaussian elimination with partial pivoting):
/// four mics make a 4x4 system, not worth a linear algebra crate.
fn solve(mut a: Vec<Vec<Complex<f64>>>, mut b: Vec<Complex<f64>>) -> Vec<Complex<f64>> {
    let n = b.len();
    for col in 0..n {
        let pivot = (col..n)
            .max_by(|&i, &j| a[i][col].norm().total_cmp(&a[j][col].norm()))
            .expect("rows remain");
        a.swap(col, pivot);
        b.swap(col, pivot);
        let (upper, lower) = a.split_at_mut(col + 1);
        let top = &upper[col];
        for (offset, row) in lower.iter_mut().enumerate() {
            let f = row[col] / top[col];
            for (x, t) in row[col..].iter_mut().zip(&top[col..]) {
                *x -= f * t;
            }
            let above = b[col];
            b[col + 1 + offset] -= above * f;
        }
    }
    let mut x = vec![Complex::new(0.0, 0.0); n];
    for row in (0..n).rev() {
        let known: Complex<f64> = (row + 1..n).map(|k| x[k] * a[row][k]).sum();
        x[row] = (b[row] - known) / a[row][row];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::audio::testing::{far_field_noise, white_noise};

    const FS: u32 = 16_000;
    const N: usize = 16_000;

    fn power(x: &[f32]) -> f64 {
        // The first frame out is the beam's start-up.
        let x = &x[FRAME..];
        x.iter().map(|&v| (v as f64).powi(2)).sum::<f64>() / x.len() as f64
    }

    fn geometry() -> ArrayGeometry {
        ArrayGeometry::preset("respeaker4").unwrap()
    }

    fn beam(channels: &[Vec<f32>], azimuth_deg: f64) -> Vec<f32> {
        let samples = Array2::from_shape_fn((channels.len(), N), |(m, i)| channels[m][i]);
        let mut b = Beamformer::new(geometry());
        // In frames of 20 ms, as the actor hands them over: the seams must not show.
        let mut out = Vec::new();
        for block in samples.axis_chunks_iter(ndarray::Axis(1), 320) {
            out.extend(b.process(&block.to_owned(), FS, azimuth_deg).unwrap());
        }
        out
    }

    fn db(x: f64) -> f64 {
        10.0 * x.log10()
    }

    /// Ground truth from outside the beam: the wave is delayed exactly in the frequency domain
    /// (`far_field_noise`) from the source signal as the array's centre would hear it, and the
    /// beam must give that signal back, a frame late.
    #[test]
    fn the_steered_direction_passes_unchanged_a_frame_late() {
        let talker = far_field_noise(&geometry(), 60.0, 0.0, FS, N, 7);
        let source = white_noise(N, 7);
        let out = beam(&talker, 60.0);
        let delay = FRAME - HOP;
        let range = FRAME..N - FRAME;
        let err: f64 = range
            .clone()
            .map(|i| ((out[i] - source[i - delay]) as f64).powi(2))
            .sum();
        let sig: f64 = range.map(|i| (source[i - delay] as f64).powi(2)).sum();
        assert!(
            db(sig / err) > 20.0,
            "reconstruction SNR {:.1} dB",
            db(sig / err)
        );
    }

    /// Sound from every direction at once: independent noises from 64 directions spread
    /// evenly over the sphere (a Fibonacci lattice), built from plane waves and not from the
    /// coherence the beam assumes.
    fn noise_from_every_direction(g: &ArrayGeometry) -> Vec<Vec<f32>> {
        let waves = 64;
        let golden_angle_deg = 180.0 * (3.0 - 5f64.sqrt());
        let mut field = vec![vec![0.0f32; N]; g.mics.len()];
        for w in 0..waves {
            let z = 1.0 - (2 * w + 1) as f64 / waves as f64;
            let wave = far_field_noise(
                g,
                w as f64 * golden_angle_deg,
                z.asin().to_degrees(),
                FS,
                N,
                100 + w as u64,
            );
            for (sum, mic) in field.iter_mut().zip(&wave) {
                sum.iter_mut().zip(mic).for_each(|(s, x)| *s += x);
            }
        }
        field
    }

    #[test]
    fn a_beam_on_the_talker_gains_on_diffuse_room_noise() {
        let g = geometry();
        let talker = far_field_noise(&g, 60.0, 0.0, FS, N, 9);
        let noise = noise_from_every_direction(&g);
        let one = power(&talker[0]) / power(&noise[0]);
        let gain = db(power(&beam(&talker, 60.0)) / power(&beam(&noise, 60.0)) / one);
        assert!(gain > 3.0, "gain {gain:.2} dB");
    }

    #[test]
    fn the_mics_own_noise_is_not_blown_up() {
        let talker = far_field_noise(&geometry(), 60.0, 0.0, FS, N, 7);
        let noise: Vec<Vec<f32>> = (0..4).map(|m| white_noise(N, 100 + m)).collect();
        let one = power(&talker[0]) / power(&noise[0]);
        let gain = db(power(&beam(&talker, 60.0)) / power(&beam(&noise, 60.0)) / one);
        assert!(gain > -3.0, "white noise gain {gain:.2} dB");
    }

    #[test]
    fn a_beam_keeps_the_talker_it_points_at_and_loses_one_behind_it() {
        let talker = far_field_noise(&geometry(), 60.0, 0.0, FS, N, 9);
        let on = power(&beam(&talker, 60.0));
        let off = power(&beam(&talker, 240.0));
        assert!(db(on / off) > 3.0, "on {on:.4}, behind {off:.4}");
    }

    #[test]
    fn audio_with_another_number_of_channels_is_refused() {
        let mut b = Beamformer::new(geometry());
        assert!(b.process(&Array2::zeros((2, 10)), FS, 0.0).is_err());
    }
}
