//! A shoebox room's acoustics: room impulse responses by the image-source method, with a
//! diffuse late tail, and rendering of sources and noise at the array's microphones.
//!
//! Early reflections are exact images (Allen & Berkley) up to `ism_order` reflections, each a
//! windowed-sinc fractional delay with amplitude β^reflections / (4π·distance); the walls'
//! reflection coefficient β comes from the RT60 by Sabine's formula. Beyond the images the tail
//! is a diffuse field: many plane waves from random directions, each an independent noise,
//! reaching every mic with its own exact delay, under the RT60's decay; so the tail keeps the
//! inter-mic coherence of a real diffuse field (independent noise per mic would make DOA look
//! easier than it is). The tail's level continues the images' energy at the hand-over. The
//! room's noise is such a field too.
//! `tests` check the direct path against analytic delays and the decay against the RT60.

use crate::audio::geometry::SPEED_OF_SOUND;
use rustfft::FftPlanner;
use rustfft::num_complex::Complex;

/// A deterministic random source (xorshift64*), so a seed gives the same room every time.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Two independent standard normals (both of Box-Muller's).
    pub fn normal_pair(&mut self) -> (f64, f64) {
        let u = self.uniform().max(1e-300);
        let v = self.uniform();
        let r = (-2.0 * u.ln()).sqrt();
        let (sin, cos) = (2.0 * std::f64::consts::PI * v).sin_cos();
        (r * cos, r * sin)
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u = self.uniform().max(1e-300);
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Room {
    /// Length (x), width (y), height (z), metres.
    pub size: [f64; 3],
    pub rt60_s: f64,
    pub sample_rate: u32,
    /// Reflections rendered as exact images; the rest is the diffuse tail.
    pub ism_order: usize,
}

/// Half-length of the fractional-delay filters, in samples.
const SINC_HALF: i64 = 8;
/// Plane waves making up an impulse response's diffuse tail.
const TAIL_WAVES: usize = 48;
/// Plane waves making up the room's diffuse noise.
const NOISE_WAVES: usize = 32;

impl Room {
    pub fn new(size: [f64; 3], rt60_s: f64, sample_rate: u32) -> Self {
        Room {
            size,
            rt60_s,
            sample_rate,
            ism_order: 8,
        }
    }

    /// Wall reflection coefficient (pressure) from the RT60, by Sabine: α = 0.161·V / (S·RT60).
    pub fn beta(&self) -> f64 {
        let [x, y, z] = self.size;
        let volume = x * y * z;
        let surface = 2.0 * (x * y + x * z + y * z);
        let alpha = (0.161 * volume / (surface * self.rt60_s)).clamp(0.0, 1.0);
        (1.0 - alpha).sqrt()
    }

    fn rir_len(&self) -> usize {
        ((self.rt60_s * 1.1 + 0.05) * self.sample_rate as f64) as usize
    }

    /// Image sources of `source` up to `order` reflections: position and reflection count.
    pub fn images(&self, source: [f64; 3], order: usize) -> Vec<([f64; 3], i32)> {
        let order = order as i64;
        let mut images = Vec::new();
        for nx in -order..=order {
            for ny in -order..=order {
                for nz in -order..=order {
                    for q in 0..8u8 {
                        let (qx, qy, qz) =
                            ((q & 1) as i64, ((q >> 1) & 1) as i64, ((q >> 2) & 1) as i64);
                        let refl = (nx - qx).abs()
                            + nx.abs()
                            + (ny - qy).abs()
                            + ny.abs()
                            + (nz - qz).abs()
                            + nz.abs();
                        if refl > order {
                            continue;
                        }
                        let pos = [
                            (1 - 2 * qx) as f64 * source[0] + 2.0 * nx as f64 * self.size[0],
                            (1 - 2 * qy) as f64 * source[1] + 2.0 * ny as f64 * self.size[1],
                            (1 - 2 * qz) as f64 * source[2] + 2.0 * nz as f64 * self.size[2],
                        ];
                        images.push((pos, refl as i32));
                    }
                }
            }
        }
        images
    }

    /// Impulse responses from a source to each mic (positions in room coordinates, metres).
    pub fn rirs(&self, source: [f64; 3], mics: &[[f64; 3]], seed: u64) -> Vec<Vec<f32>> {
        self.rirs_beyond(source, mics, seed, None)
    }

    /// As [`Room::rirs`], without the images of at most `skip_order` reflections (the part a
    /// simulation renders itself, live, as the array turns).
    pub fn rirs_beyond(
        &self,
        source: [f64; 3],
        mics: &[[f64; 3]],
        seed: u64,
        skip_order: Option<usize>,
    ) -> Vec<Vec<f32>> {
        let fs = self.sample_rate as f64;
        let len = self.rir_len();
        let beta = self.beta();
        let mut out: Vec<Vec<f64>> = vec![vec![0.0; len]; mics.len()];
        let images = self.images(source, self.ism_order);
        let mut last_image_time = 0.0f64;
        for (m, mic) in mics.iter().enumerate() {
            for &(pos, refl) in &images {
                if skip_order.is_some_and(|k| refl as usize <= k) {
                    let d = crate::audio::geometry::distance(&pos, mic);
                    last_image_time = last_image_time.max(d / SPEED_OF_SOUND * fs);
                    continue;
                }
                let d = crate::audio::geometry::distance(&pos, mic);
                let delay = d / SPEED_OF_SOUND * fs;
                let gain = beta.powi(refl) / (4.0 * std::f64::consts::PI * d.max(0.05));
                add_fractional(&mut out[m], delay, gain);
                last_image_time = last_image_time.max(delay);
            }
        }
        // Images reach up to order·(smallest dimension) of path difference; past the shortest
        // complete shell, the image density thins out and the tail takes over.
        let shell = self.ism_order as f64 * self.size.iter().copied().fold(f64::MAX, f64::min);
        let direct = crate::audio::geometry::distance(&source, &mics[0]);
        let handover = ((direct + shell) / SPEED_OF_SOUND * fs).min(last_image_time) as usize;
        let level = skip_order.map(|_| {
            // The skipped images are part of the level the tail continues from.
            let full = self.rirs_beyond(source, &mics[..1], seed, None);
            let win = (0.02 * fs) as usize;
            let from = handover.saturating_sub(win);
            (full[0][from..handover]
                .iter()
                .map(|&x| (x as f64).powi(2))
                .sum::<f64>()
                / (handover - from).max(1) as f64)
                .sqrt()
        });
        self.add_tail(&mut out, mics, handover.min(len), seed, level);
        out.into_iter()
            .map(|r| r.into_iter().map(|x| x as f32).collect())
            .collect()
    }

    /// A diffuse tail from `start`: its level continues the images' energy there and decays by
    /// 60 dB per RT60.
    fn add_tail(
        &self,
        rirs: &mut [Vec<f64>],
        mics: &[[f64; 3]],
        start: usize,
        seed: u64,
        level: Option<f64>,
    ) {
        let fs = self.sample_rate as f64;
        let len = rirs[0].len();
        if start + 64 >= len {
            return;
        }
        // Energy of the images per sample just before the hand-over.
        let win = (0.02 * fs) as usize;
        let from = start.saturating_sub(win);
        let level = level.unwrap_or_else(|| {
            (rirs[0][from..start].iter().map(|x| x * x).sum::<f64>() / (start - from).max(1) as f64)
                .sqrt()
        });
        let decay = (-3.0 * std::f64::consts::LN_10 / (self.rt60_s * fs)).exp();
        let mut rng = Rng::new(seed ^ 0xD1FF_05E0);
        let tail = self.plane_wave_field(len - start, mics, &mut rng, TAIL_WAVES, |_| 1.0);
        for (rir, noise) in rirs.iter_mut().zip(tail) {
            let mut gain = level;
            for (x, s) in rir[start..].iter_mut().zip(noise) {
                *x += s * gain;
                gain *= decay;
            }
        }
    }

    /// What each mic hears of a source signal at `source` (FFT convolution with its RIR).
    pub fn render(
        &self,
        signal: &[f32],
        source: [f64; 3],
        mics: &[[f64; 3]],
        seed: u64,
    ) -> Vec<Vec<f32>> {
        let rirs = self.rirs(source, mics, seed);
        convolve_each(signal, &rirs)
    }

    /// A stationary diffuse noise field (pink-ish) of unit power at each mic, `n` samples long.
    pub fn diffuse_noise(&self, n: usize, mics: &[[f64; 3]], seed: u64) -> Vec<Vec<f32>> {
        let mut rng = Rng::new(seed ^ 0x0015_E000);
        // Pink-ish: the spectrum of white noise through the one-pole low-pass 1/(1 - 0.95/z).
        let pink = |omega: f64| 1.0 / (1.0 - 1.9 * omega.cos() + 0.95 * 0.95).sqrt();
        self.plane_wave_field(n, mics, &mut rng, NOISE_WAVES, pink)
            .into_iter()
            .map(|mic| mic.into_iter().map(|x| x as f32).collect())
            .collect()
    }

    /// A diffuse field made of `waves` plane waves from random directions, each an independent
    /// noise whose spectrum's magnitude is `shape` of the angular frequency (radians per
    /// sample): unit power at each mic, `n` samples long.
    ///
    /// Drawn in the frequency domain, which gives the field the same statistics as summing the
    /// waves in time (what an earlier version did, each wave a transform of the whole signal:
    /// about a quarter of a simulated meeting's CPU). With the directions fixed, each
    /// frequency's mic spectra are one complex Gaussian vector whose covariance is the sum of
    /// the waves' steering outer products, `Σ a aᴴ` with `a_m = e^{jω·lead_m}`; its Cholesky
    /// factor times independent draws gives them, and one inverse transform per mic makes them
    /// a (circularly) stationary signal. Over the directions' draws the coherence of two mics
    /// `d` apart averages to sinc(ωd/c), an isotropic field's; any one field has the random
    /// anisotropy of its few waves, as a real room's noise has some.
    fn plane_wave_field(
        &self,
        n: usize,
        mics: &[[f64; 3]],
        rng: &mut Rng,
        waves: usize,
        shape: impl Fn(f64) -> f64,
    ) -> Vec<Vec<f64>> {
        let fs = self.sample_rate as f64;
        let len = fft_friendly_length(n.max(2));
        let bins = len / 2 + 1;
        let count = mics.len();
        let center = mean_position(mics);
        // Per wave and mic pair (i > j), the rotation per bin of the pair's phasor e^{jω(lead_i
        // - lead_j)}, and the phasor itself, advanced bin by bin.
        let pairs: Vec<(usize, usize)> = (0..count)
            .flat_map(|i| (0..i).map(move |j| (i, j)))
            .collect();
        let mut rotations = Vec::with_capacity(waves * pairs.len());
        for _ in 0..waves {
            let z = rng.uniform() * 2.0 - 1.0;
            let phi = rng.uniform() * 2.0 * std::f64::consts::PI;
            let r = (1.0 - z * z).sqrt();
            let u = [r * phi.cos(), r * phi.sin(), z];
            // A wave from direction u reaches mic m earlier by (r_m - center) · u / c.
            let lead = |m: &[f64; 3]| {
                ((m[0] - center[0]) * u[0] + (m[1] - center[1]) * u[1] + (m[2] - center[2]) * u[2])
                    / SPEED_OF_SOUND
                    * fs
            };
            for &(i, j) in &pairs {
                let difference = lead(&mics[i]) - lead(&mics[j]);
                rotations.push(Complex::from_polar(
                    1.0,
                    2.0 * std::f64::consts::PI * difference / len as f64,
                ));
            }
        }
        let mut phasors = vec![Complex::new(1.0, 0.0); rotations.len()];
        let mut spectra = vec![vec![Complex::new(0.0, 0.0); bins]; count];
        let mut covariance = vec![Complex::new(0.0, 0.0); count * count];
        let mut factor = vec![Complex::new(0.0, 0.0); count * count];
        let mut draws = vec![Complex::new(0.0, 0.0); count];
        for k in 0..bins {
            covariance
                .iter_mut()
                .for_each(|c| *c = Complex::new(0.0, 0.0));
            // Wave after wave, each its pairs in order.
            for ((p, r), &(i, j)) in phasors.iter_mut().zip(&rotations).zip(pairs.iter().cycle()) {
                covariance[i * count + j] += *p;
                *p *= r;
            }
            for i in 0..count {
                covariance[i * count + i] = Complex::new(waves as f64 * (1.0 + FIELD_LOADING), 0.0);
            }
            // Bin 0 stays empty: no offset.
            if k == 0 {
                continue;
            }
            cholesky(&covariance, count, &mut factor);
            let gain = shape(2.0 * std::f64::consts::PI * k as f64 / len as f64);
            for d in draws.iter_mut() {
                let (re, im) = rng.normal_pair();
                *d = Complex::new(re, im);
            }
            for (i, spectrum) in spectra.iter_mut().enumerate() {
                let row = &factor[i * count..=i * count + i];
                spectrum[k] = row
                    .iter()
                    .zip(&draws)
                    .map(|(l, z)| l * z)
                    .sum::<Complex<f64>>()
                    * gain;
            }
        }
        let mut planner = realfft::RealFftPlanner::<f64>::new();
        let inverse = planner.plan_fft_inverse(len);
        spectra
            .into_iter()
            .map(|mut spectrum| {
                // A real signal's spectrum is real at the Nyquist frequency.
                spectrum[bins - 1].im = 0.0;
                let mut time = inverse.make_output_vec();
                inverse
                    .process(&mut spectrum, &mut time)
                    .expect("buffers sized by the plan");
                time.truncate(n);
                let rms = (time.iter().map(|x| x * x).sum::<f64>() / time.len().max(1) as f64)
                    .sqrt()
                    .max(1e-12);
                time.into_iter().map(|x| x / rms).collect()
            })
            .collect()
    }
}

/// Added to the diagonal of a field's covariance (as a share of its power): at low
/// frequencies the mics hear nearly the same sound and the matrix is nearly singular; this
/// leaves an independent part 60 dB down.
const FIELD_LOADING: f64 = 1e-6;

/// The lower-triangular `factor` (row-major, `size × size`) of the Hermitian positive-definite
/// `matrix`, of which only the lower triangle is read: `matrix = factor · factorᴴ`.
/// Hand-written: a 4 × 4 per frequency bin, where a linear-algebra crate's allocating
/// decomposition would cost more than the arithmetic.
fn cholesky(matrix: &[Complex<f64>], size: usize, factor: &mut [Complex<f64>]) {
    factor.iter_mut().for_each(|f| *f = Complex::new(0.0, 0.0));
    for i in 0..size {
        for j in 0..=i {
            let dot: Complex<f64> = (0..j)
                .map(|k| factor[i * size + k] * factor[j * size + k].conj())
                .sum();
            let rest = matrix[i * size + j] - dot;
            factor[i * size + j] = if i == j {
                Complex::new(rest.re.max(0.0).sqrt(), 0.0)
            } else {
                rest / factor[j * size + j].re.max(1e-300)
            };
        }
    }
}

fn mean_position(points: &[[f64; 3]]) -> [f64; 3] {
    let n = points.len().max(1) as f64;
    let mut c = [0.0; 3];
    for p in points {
        for k in 0..3 {
            c[k] += p[k] / n;
        }
    }
    c
}

/// The least length ≥ `n` whose only prime factors are 2, 3 and 5, where FFTs are fast, and
/// which rounds a signal up by a few percent at most (a power of two could double it).
fn fft_friendly_length(n: usize) -> usize {
    let mut best = n.next_power_of_two();
    let mut fives = 1;
    while fives < best {
        let mut threes = fives;
        while threes < best {
            let mut length = threes;
            while length < n {
                length *= 2;
            }
            best = best.min(length);
            threes *= 3;
        }
        fives *= 5;
    }
    best
}

/// Adds `gain` times a Hann-windowed sinc centred at `delay` samples.
fn add_fractional(out: &mut [f64], delay: f64, gain: f64) {
    let center = delay.floor() as i64;
    let frac = delay - center as f64;
    for k in -SINC_HALF + 1..=SINC_HALF {
        let i = center + k;
        if i < 0 || i as usize >= out.len() {
            continue;
        }
        let x = k as f64 - frac;
        let sinc = if x.abs() < 1e-12 {
            1.0
        } else {
            (std::f64::consts::PI * x).sin() / (std::f64::consts::PI * x)
        };
        let w = 0.5 + 0.5 * (std::f64::consts::PI * x / SINC_HALF as f64).cos();
        out[i as usize] += gain * sinc * w;
    }
}

/// Linear convolution of `signal` with each of `responses` (a source's paths to the mics, all
/// one length) by FFT; each output has the signal's length. The transforms are planned once and
/// the signal's spectrum taken once: planning a transform of a meeting's length computes its
/// twiddles, and was a tenth of a simulated meeting's CPU when each response planned its own.
pub fn convolve_each(signal: &[f32], responses: &[Vec<f32>]) -> Vec<Vec<f32>> {
    let longest = responses.iter().map(Vec::len).max().unwrap_or(0);
    let n = (signal.len() + longest).next_power_of_two();
    let mut planner = FftPlanner::<f32>::new();
    let (fwd, inv) = (planner.plan_fft_forward(n), planner.plan_fft_inverse(n));
    let padded = |x: &[f32]| -> Vec<Complex<f32>> {
        x.iter()
            .map(|&v| Complex::new(v, 0.0))
            .chain(std::iter::repeat(Complex::new(0.0, 0.0)))
            .take(n)
            .collect()
    };
    let mut spectrum = padded(signal);
    fwd.process(&mut spectrum);
    responses
        .iter()
        .map(|h| {
            let mut b = padded(h);
            fwd.process(&mut b);
            for (y, x) in b.iter_mut().zip(&spectrum) {
                *y = *x * *y;
            }
            inv.process(&mut b);
            b.iter()
                .take(signal.len())
                .map(|c| c.re / n as f32)
                .collect()
        })
        .collect()
}

/// RT60 of an impulse response from its Schroeder decay curve (T20: -5 to -25 dB, times 3).
pub fn measured_rt60(h: &[f32], sample_rate: u32) -> Option<f64> {
    let total: f64 = h.iter().map(|&x| (x as f64).powi(2)).sum();
    if total <= 0.0 {
        return None;
    }
    let mut remaining = total;
    let mut t5 = None;
    let mut t25 = None;
    for (i, &x) in h.iter().enumerate() {
        let db = 10.0 * (remaining / total).log10();
        if t5.is_none() && db <= -5.0 {
            t5 = Some(i);
        }
        if db <= -25.0 {
            t25 = Some(i);
            break;
        }
        remaining -= (x as f64).powi(2);
    }
    let (a, b) = (t5?, t25?);
    Some(3.0 * (b - a) as f64 / sample_rate as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room(rt60: f64) -> Room {
        Room::new([6.0, 5.0, 3.0], rt60, 16000)
    }

    #[test]
    fn the_direct_path_arrives_when_and_as_loud_as_geometry_says() {
        let r = room(0.3);
        let src = [4.0, 3.0, 1.2];
        let mics = [[2.0, 2.5, 0.5], [2.0406, 2.5, 0.5]];
        let h = r.rirs(src, &mics, 1);
        for (m, mic) in mics.iter().enumerate() {
            let d = crate::audio::geometry::distance(&src, mic);
            let expected = d / SPEED_OF_SOUND * 16000.0;
            // The first strong peak: the direct sound.
            let first = h[m]
                .iter()
                .position(|x| x.abs() > 0.5 * (1.0 / (4.0 * std::f64::consts::PI * d)) as f32)
                .unwrap();
            assert!(
                (first as f64 - expected).abs() <= 1.0,
                "mic {m}: peak at {first}, expected {expected:.2}"
            );
        }
        // Sub-sample: the delay whose band-limited pulse (a plain sinc) best matches the first
        // peak of each response; their difference is the analytic inter-mic delay.
        let fine_delay = |h: &[f32], near: f64| -> f64 {
            let score = |tau: f64| -> f64 {
                let c = near.round() as i64;
                (c - 6..=c + 6)
                    .map(|k| {
                        let x = k as f64 - tau;
                        let sinc = if x.abs() < 1e-12 {
                            1.0
                        } else {
                            (std::f64::consts::PI * x).sin() / (std::f64::consts::PI * x)
                        };
                        h[k as usize] as f64 * sinc
                    })
                    .sum()
            };
            (-100..=100)
                .map(|k| near + k as f64 * 0.01)
                .max_by(|a, b| score(*a).total_cmp(&score(*b)))
                .unwrap()
        };
        let d0 = crate::audio::geometry::distance(&src, &mics[0]) / SPEED_OF_SOUND * 16000.0;
        let d1 = crate::audio::geometry::distance(&src, &mics[1]) / SPEED_OF_SOUND * 16000.0;
        let got = fine_delay(&h[1], d1) - fine_delay(&h[0], d0);
        assert!(
            (got - (d1 - d0)).abs() < 0.05,
            "inter-mic delay {got:.3} vs analytic {:.3}",
            d1 - d0
        );
    }

    #[test]
    fn the_decay_matches_the_requested_rt60() {
        for rt60 in [0.3, 0.6, 1.0] {
            let h = room(rt60).rirs([4.0, 3.0, 1.2], &[[2.0, 2.5, 0.5]], 2);
            let got = measured_rt60(&h[0], 16000).unwrap();
            assert!(
                (got - rt60).abs() / rt60 < 0.2,
                "RT60 {rt60}: measured {got:.3}"
            );
        }
    }

    /// The coherence of an isotropic field between two points `d` apart is sinc(ωd/c). Any
    /// one field of a few plane waves has some anisotropy, so this estimates the coherence of
    /// 64 fields (Welch, 512-sample Hann frames), averages it over them and compares.
    #[test]
    fn diffuse_noise_has_on_average_the_coherence_of_sound_from_every_direction() {
        let r = room(0.5);
        let n = 1 << 14;
        let d = 0.0812;
        let mics = [[2.0, 2.5, 0.5], [2.0 + d, 2.5, 0.5]];
        let frame = 512;
        let fft = FftPlanner::<f64>::new().plan_fft_forward(frame);
        let window: Vec<f64> = (0..frame)
            .map(|i| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / frame as f64).cos())
            .collect();
        let fields = 64;
        let mut coherence = vec![Complex::new(0.0, 0.0); frame / 2];
        for seed in 0..fields {
            let x = r.diffuse_noise(n, &mics, seed);
            for m in &x {
                let power = m.iter().map(|s| (*s as f64).powi(2)).sum::<f64>() / n as f64;
                assert!((power - 1.0).abs() < 1e-6, "power {power}");
            }
            let mut cross = vec![Complex::new(0.0, 0.0); frame / 2];
            let mut power = [vec![0.0; frame / 2], vec![0.0; frame / 2]];
            for start in (0..n - frame).step_by(frame / 2) {
                let spectra: Vec<Vec<Complex<f64>>> = x
                    .iter()
                    .map(|m| {
                        let mut buf: Vec<Complex<f64>> = (0..frame)
                            .map(|i| Complex::new(m[start + i] as f64 * window[i], 0.0))
                            .collect();
                        fft.process(&mut buf);
                        buf
                    })
                    .collect();
                for k in 0..frame / 2 {
                    cross[k] += spectra[0][k] * spectra[1][k].conj();
                    power[0][k] += spectra[0][k].norm_sqr();
                    power[1][k] += spectra[1][k].norm_sqr();
                }
            }
            for k in 0..frame / 2 {
                coherence[k] += cross[k] / (power[0][k] * power[1][k]).sqrt() / fields as f64;
            }
        }
        let bin_hz = 16000.0 / frame as f64;
        for f_hz in [250.0, 1000.0, 2112.0, 3000.0, 5000.0] {
            let k = (f_hz / bin_hz).round() as usize;
            let measured = coherence[k].re;
            let x = 2.0 * std::f64::consts::PI * k as f64 * bin_hz * d / SPEED_OF_SOUND;
            let expected = x.sin() / x;
            assert!(
                (measured - expected).abs() < 0.08,
                "{f_hz} Hz: coherence {measured:.3}, an isotropic field's {expected:.3}"
            );
            let imaginary = coherence[k].im;
            assert!(
                imaginary.abs() < 0.08,
                "{f_hz} Hz: imaginary part {imaginary:.3}"
            );
        }
    }
}
