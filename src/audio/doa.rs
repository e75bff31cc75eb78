//! Direction of arrival from an array, by SRP-PHAT over all mic pairs (our method) or by the
//! paper's integer-lag GCC-PHAT on the two diagonals (`gcc2pair`, the baseline to beat).
//!
//! [`DoaEstimator`] is planned once: the FFT, the window, the band's bins, a table of
//! `cos/sin(ω·τ)` over a fine lag grid (0.1 samples), and, for every (azimuth, elevation) of
//! the search grid, each pair's position on that lag grid. Frames fed by
//! [`DoaEstimator::accumulate_span`] only accumulate PHAT-weighted cross-spectra (no allocation);
//! each time-frequency bin of each pair is weighted by its onset (power rising over the past
//! frames; a frame rising across much of the band at once, a sound's attack, is damped:
//! [`DoaConfig::broadband_onset_share`]) and by its estimated share of direct sound, from the
//! coherent-to-diffuse ratio of smoothed spectra ([`coherent_to_diffuse_ratio`]), raised to a
//! sharpness power so that only bins the direct wave dominates count: in a room at RT60 1 s
//! this took the mean error of 200 ms windows from 18° to 6° (`bench audio`). The smoothed
//! spectra are warmed up on the frames before a window ([`DoaEstimator::accumulate_span`]).
//! [`DoaEstimator::estimate`] turns them into each pair's GCC on the fine lag grid (an exact,
//! band-limited evaluation, so there is no integer-sample quantisation), sums the GCCs along
//! each direction's delays, and refines the best azimuth by a parabola. Searching elevations
//! too keeps the azimuth right for voices above the array plane, whose delays shrink by
//! cos(elevation). Confidence is the steered response at the peak over the number of pairs:
//! about 1 for one coherent source, near 0 for diffuse noise.
//!
//! Two people talking at once: speech is sparse in time and frequency, so most bins of a frame
//! hold one talker. Every weighted bin below 3 kHz votes for the direction its own steered
//! response points to, and two peaks of the votes are two talkers; the one away from the
//! strongest source is the second ([`Votes`], [`SecondSourceConfig`]).
//!
//! A noise louder than the voice the VAD heard: beside the window's map, a voice map of the
//! voiced frames' harmonic bins points to the person, and a source must lie where it does
//! ([`VoiceDirectionConfig`]). The same harmonic bins also vote apart: where the voice map's
//! lobe still takes in the noise, their votes place the person ([`VOICE_VOTE_AWAY_DEG`]).

use super::geometry::{ArrayGeometry, SPEED_OF_SOUND};
use realfft::num_complex::Complex;
use realfft::{RealFftPlanner, RealToComplex};
use std::sync::Arc;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DoaMethod {
    /// SRP-PHAT over every pair, fine lag grid, azimuth × elevation search.
    Srp,
    /// The paper's method: integer-sample GCC-PHAT on the two longest pairs, full band.
    Gcc2pair,
}

#[derive(Clone, Debug, PartialEq)]
pub struct DoaConfig {
    pub method: DoaMethod,
    pub sample_rate: u32,
    pub frame_len: usize,
    pub band_hz: (f64, f64),
    pub az_step_deg: f64,
    pub elevations_deg: Vec<f64>,
    /// Weight each time-frequency bin by how much its power rose over the previous frames
    /// (0 when it fell): onsets carry the direct sound, the decay carries the room.
    pub onset_weighting: bool,
    /// A frame whose power rises in more than `broadband_onset_share` of the band at once (the
    /// onset weights' mean) is a struck, plucked or switched-on sound, not a voice, whose
    /// onsets rise in its harmonics and formants: its weights are scaled by
    /// `(share / mean)^broadband_onset_falloff`. Without it, a sound's attack, every bin
    /// rising and the direct wave alone, outweighs a second of a voice beside it. 0: off.
    /// 0.3 and 4 were chosen on the development part of the hearing corpus (docs/benchmarks.md,
    /// "A sound's attack").
    pub broadband_onset_share: f32,
    /// How steeply a broadband onset's weights fall ([`DoaConfig::broadband_onset_share`]).
    pub broadband_onset_falloff: i32,
    /// Weight each pair's bin by `(CDR / (1 + CDR))^cdr_sharpness`, its estimated share of
    /// coherent (direct) sound; 0 leaves it out. See [`coherent_to_diffuse_ratio`].
    pub cdr_sharpness: i32,
    /// Per-frame forgetting factor of the smoothed spectra the CDR is estimated from.
    pub cdr_smoothing: f32,
    /// No estimate from less evidence than this ([`DoaResult::evidence`]): a window of room
    /// reverberation and noise points nowhere in particular (`bench audio`: at RT60 1 s every
    /// 200 ms window under 0.01 was more than 10° off, and no window over it).
    pub min_evidence: f64,
    /// A window with less evidence than `min_evidence` is extended back, a window's length at
    /// a time, up to this many seconds (and never before its voice segment; see
    /// [`DoaEstimator::accumulate_back_to`]). Late in an utterance the room's tail can bury a
    /// short window's direct sound; the same talker's frames just before carry it
    /// (`bench audio`, RT60 0.6 s, SNR 20: 99.1 % of 200 ms speech windows get a DOA either
    /// way; ungated 94.3 % of them are within 10°, gated with the look-back 99.4 %).
    pub look_back_s: f64,
    /// Look for a second talker once the strongest is found (SRP only; `None`: never).
    pub second_source: Option<SecondSourceConfig>,
    /// The strongest source must come from a direction that itself carries voice (SRP only;
    /// `None`: any direction).
    pub voice_direction: Option<VoiceDirectionConfig>,
}

/// When a source's direction carries voice: the steered response of the voice map (the
/// window's voiced frames, each bin weighted by how near it lies to a harmonic of the frame's
/// pitch) at the source, against that map's own peak. A voice puts its power on its
/// harmonics, and broadband noise spreads its power evenly; so where a person speaks while a
/// noise sounds from elsewhere, the harmonic bins point to the person and the bins between to
/// the noise, whichever is louder overall. A strongest source without voice gives way to the
/// voice map's peak. A second is not judged: where two people talk at once the voice map
/// follows the louder one's pitch, and judged, the other was lost in most windows. The defaults
/// were chosen on the development part of the hearing corpus (docs/benchmarks.md, "A voice's
/// direction").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VoiceDirectionConfig {
    /// Least harmonic contrast of a frame (power on the harmonics of its pitch over power
    /// midway between, dB) for it to enter the voice map.
    pub min_contrast_db: f32,
    /// Least evidence ([`DoaResult::evidence`]) of the voice map for it to judge: with less,
    /// it cannot tell, and every source is kept.
    pub min_evidence: f64,
    /// Least response of the voice map at a source, over the map's peak.
    pub min_share: f64,
}

impl Default for VoiceDirectionConfig {
    fn default() -> Self {
        VoiceDirectionConfig {
            min_contrast_db: 8.0,
            min_evidence: 0.003,
            min_share: 0.8,
        }
    }
}

/// When a second peak of the single bins' votes for a direction ([`Votes`]) counts as a second
/// talker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SecondSourceConfig {
    /// Least height of the second peak over the first's (0-1).
    pub min_share: f64,
    /// Least azimuth between the two: closer, they are one peak of the votes' spread.
    pub min_separation_deg: f64,
    /// Least length of a window (seconds of frames) for its strongest source, lying between
    /// the two peaks, to be taken for one lobe of two talkers ([`DoaEstimator::talkers`]):
    /// a shorter window's votes are too few to tell two talkers from one talker's reflections.
    pub split_min_s: f64,
    /// Least steered response of the window at each peak, over the strongest's, for that.
    pub split_min_response: f64,
}

impl Default for SecondSourceConfig {
    /// Chosen on the development voices (`bench audio`, two talkers, 32 placements): at 0.1
    /// the pipeline's estimates find both talkers in 75 % of windows and report a second for
    /// one talker alone in 0.9 %; at 0.08, 77 % and 1.7 %; at 0.15, 66 % and 0.9 %. (200 ms
    /// windows of one talker alone: 24.5 %, 30.2 %, 17.6 %.) The split of one lobe, on the
    /// same voices and the fixture voices alone (docs/benchmarks.md): 0.6 s and 0.5.
    fn default() -> Self {
        SecondSourceConfig {
            min_share: 0.1,
            min_separation_deg: 25.0,
            split_min_s: 0.6,
            split_min_response: 0.5,
        }
    }
}

impl DoaConfig {
    pub fn new(method: DoaMethod, sample_rate: u32) -> Self {
        let band_hz = match method {
            DoaMethod::Srp => (300.0, 3500.0),
            DoaMethod::Gcc2pair => (0.0, sample_rate as f64 / 2.0),
        };
        DoaConfig {
            method,
            sample_rate,
            frame_len: 512,
            band_hz,
            az_step_deg: 1.0,
            elevations_deg: vec![0.0, 10.0, 20.0, 30.0, 40.0, 50.0],
            onset_weighting: method == DoaMethod::Srp,
            broadband_onset_share: if method == DoaMethod::Srp { 0.3 } else { 0.0 },
            broadband_onset_falloff: 4,
            cdr_sharpness: if method == DoaMethod::Srp { 12 } else { 0 },
            cdr_smoothing: 0.68,
            min_evidence: if method == DoaMethod::Srp { 0.01 } else { 0.0 },
            look_back_s: 1.0,
            second_source: (method == DoaMethod::Srp).then(SecondSourceConfig::default),
            voice_direction: (method == DoaMethod::Srp).then(VoiceDirectionConfig::default),
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct DoaResult {
    /// Robot frame, [0, 360).
    pub azimuth_deg: f64,
    pub elevation_deg: f64,
    pub confidence: f64,
    /// Frames the estimate is made of.
    pub frames: usize,
    /// Frames' worth of evidence behind it: the weights of every pair's bins summed, over
    /// pairs × bins. A frame of one clean plane wave onset counts about 1; a window of
    /// reverberant tail or diffuse noise counts near 0 however long it is.
    pub evidence: f64,
    /// A second talker heard in the same window, weaker than this one.
    pub second: Option<Source>,
}

impl DoaResult {
    /// The same window with its second source named first and its first second, where other
    /// evidence (the voice beams) says the weaker one is the talker.
    pub fn second_first(self) -> Self {
        let Some(second) = self.second else {
            return self;
        };
        DoaResult {
            azimuth_deg: second.azimuth_deg,
            elevation_deg: second.elevation_deg,
            confidence: second.confidence,
            second: Some(Source {
                azimuth_deg: self.azimuth_deg,
                elevation_deg: self.elevation_deg,
                confidence: self.confidence,
            }),
            ..self
        }
    }
}

/// One source of a window: where, and its steered response (0-1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Source {
    /// Robot frame, [0, 360).
    pub azimuth_deg: f64,
    pub elevation_deg: f64,
    pub confidence: f64,
}

/// Lag grid resolution, in samples. Over a 300-6000 Hz band a GCC's main lobe is about three
/// samples wide, so linear interpolation between points a tenth of a sample apart moves no peak
/// measurably (`bench audio`: errors within ±0.1° of a 0.02-sample grid) at a fifth of the cost.
const LAG_STEP_SAMPLES: f64 = 0.1;

/// Azimuth step of the first, coarse pass of the peak search.
const COARSE_STEP_DEG: f64 = 4.0;

/// Directions of the single bins' votes: every 5°.
const VOTE_AZIMUTHS: usize = 72;
/// Azimuths of a bin's response summed at once in [`Votes::cast`]; it divides
/// [`VOTE_AZIMUTHS`].
const VOTE_RUN: usize = 24;
const _: () = assert!(VOTE_AZIMUTHS.is_multiple_of(VOTE_RUN));

/// Top of the band whose bins vote. Above it the array's 5.7 cm sides are more than half a
/// wavelength, a single bin's response has lobes as high as its main one, and votes from
/// higher bins made up a second source for one talker alone (development voices, the
/// pipeline's estimates of one talker alone with a second at a share of 0.2: 0 % with bins up
/// to 3 kHz, 8 % to 3.5 kHz, 19 % to 4.5 kHz, for as many windows with both found).
const VOTE_TOP_HZ: f64 = 3000.0;

/// How far from a peak of the votes the window's steered response may place its source.
const VOTE_REFINE_DEG: f64 = 8.0;

/// A strongest source within this of a peak of the votes is that peak's talker (the accuracy
/// the benchmarks score).
const LOBE_BETWEEN_DEG: f64 = 10.0;

/// How far the voice's votes must peak from the strongest source to move it there
/// ([`DoaEstimator::voice_votes_talker`]). Chosen on the development part of the hearing
/// corpus (docs/benchmarks.md, "The voice's own votes"): with no least distance, a lone
/// talker's estimates in reverberant rooms moved off them onto their voice's votes, which
/// the harmonics' low frequencies place less sharply than the window does; in windows
/// shorter than `split_min_s` they moved at any distance.
const VOICE_VOTE_AWAY_DEG: f64 = 25.0;

/// Each time-frequency bin's own direction, voted into a histogram over azimuth. Speech is
/// sparse in time and frequency: where two people talk at once, most bins hold one of them,
/// so the histogram has a peak at each, where the window's steered response (summed over
/// bins) has one lobe between them when they are less than a lobe apart.
struct Votes {
    pairs: usize,
    bins: usize,
    /// `cos/sin(ω_b τ_p(a))`, `(bin · pairs + pair) · azimuths + azimuth`: a bin's table in
    /// one run, as only the bins with weight are computed.
    cos: Vec<f32>,
    sin: Vec<f32>,
    /// This frame's weighted PHAT cross-spectra (`pairs × bins`) and each bin's weight.
    frame_re: Vec<f32>,
    frame_im: Vec<f32>,
    weight: Vec<f32>,
    /// One bin's steered response at each azimuth (reused).
    response: Vec<f32>,
    histogram: Vec<f64>,
    /// The votes of voiced frames' harmonic bins alone, each weighted by its harmonic mask.
    voice_histogram: Vec<f64>,
}

impl Votes {
    fn new(
        geometry: &ArrayGeometry,
        pairs: &[(usize, usize)],
        first_bin: usize,
        band_bins: usize,
        n: usize,
        fs: f64,
    ) -> Self {
        let last = ((VOTE_TOP_HZ * n as f64 / fs).floor() as usize).min(first_bin + band_bins - 1);
        let bins = (last + 1).saturating_sub(first_bin);
        let mut cos = Vec::with_capacity(VOTE_AZIMUTHS * pairs.len() * bins);
        let mut sin = Vec::with_capacity(cos.capacity());
        for k in first_bin..=last {
            let w = 2.0 * std::f64::consts::PI * k as f64 * fs / n as f64;
            for &(i, j) in pairs {
                for a in 0..VOTE_AZIMUTHS {
                    let az = a as f64 * 360.0 / VOTE_AZIMUTHS as f64;
                    let tau = geometry.pair_delay(i, j, az, 0.0);
                    cos.push((w * tau).cos() as f32);
                    sin.push((w * tau).sin() as f32);
                }
            }
        }
        Votes {
            pairs: pairs.len(),
            bins,
            cos,
            sin,
            frame_re: vec![0.0; pairs.len() * bins],
            frame_im: vec![0.0; pairs.len() * bins],
            weight: vec![0.0; bins],
            response: vec![0.0; VOTE_AZIMUTHS],
            histogram: vec![0.0; VOTE_AZIMUTHS],
            voice_histogram: vec![0.0; VOTE_AZIMUTHS],
        }
    }

    fn clear(&mut self) {
        self.histogram.iter_mut().for_each(|h| *h = 0.0);
        self.voice_histogram.iter_mut().for_each(|h| *h = 0.0);
        self.weight.iter_mut().for_each(|w| *w = 0.0);
    }

    /// One pair's weighted PHAT cross-spectrum of this frame (the band's, of which the votes
    /// take the bins below [`VOTE_TOP_HZ`]) and its bins' weights.
    fn set_pair(&mut self, p: usize, re: &[f32], im: &[f32], weights: &[f32]) {
        let range = p * self.bins..(p + 1) * self.bins;
        self.frame_re[range.clone()].copy_from_slice(&re[..self.bins]);
        self.frame_im[range].copy_from_slice(&im[..self.bins]);
        for (w, &x) in self.weight.iter_mut().zip(&weights[..self.bins]) {
            *w += x;
        }
    }

    /// Every bin of the frame set by [`Votes::set_pair`] votes for its best azimuth, with its
    /// weight, and in a voiced frame (`harmonic_mask`, per bin of the band) into the voice's
    /// votes too, with its weight times its mask; the weights then start over for the next
    /// frame.
    fn cast(&mut self, harmonic_mask: Option<&[f32]>) {
        let n = VOTE_AZIMUTHS;
        let Votes {
            voice_histogram,
            pairs,
            bins,
            cos,
            sin,
            frame_re,
            frame_im,
            weight,
            response,
            histogram,
        } = self;
        // Most bins of a frame carry no weight (the decay after an onset, the room's diffuse
        // sound): only the others are computed.
        for (b, &w) in weight.iter().enumerate().filter(|(_, w)| **w > 0.0) {
            let table = b * *pairs * n..(b + 1) * *pairs * n;
            let (cos, sin) = (&cos[table.clone()], &sin[table]);
            // A run of azimuths at a time, its sums held in registers over the pairs (the sums
            // in memory were read and written back once per pair).
            for (chunk, r) in response.chunks_exact_mut(VOTE_RUN).enumerate() {
                let mut sum = [0.0f32; VOTE_RUN];
                for p in 0..*pairs {
                    let (re, im) = (frame_re[p * *bins + b], frame_im[p * *bins + b]);
                    let at = p * n + chunk * VOTE_RUN;
                    for (s, (&c, &si)) in sum
                        .iter_mut()
                        .zip(cos[at..at + VOTE_RUN].iter().zip(&sin[at..at + VOTE_RUN]))
                    {
                        *s += re * c - im * si;
                    }
                }
                r.copy_from_slice(&sum);
            }
            let best = (0..n)
                .max_by(|&x, &y| response[x].total_cmp(&response[y]))
                .unwrap_or(0);
            // Between grid directions, a parabola through the best and its neighbours; the
            // vote is split between the two directions it falls between, so that peaks of
            // the histogram are not held to the grid.
            let (l, c, r) = (
                response[(best + n - 1) % n],
                response[best],
                response[(best + 1) % n],
            );
            let offset = peak_offset(l as f64, c as f64, r as f64) as f32;
            let position = best as f32 + offset + n as f32;
            let low = position.floor();
            let high_share = position - low;
            let low = low as usize % n;
            histogram[low] += (w * (1.0 - high_share)) as f64;
            histogram[(low + 1) % n] += (w * high_share) as f64;
            if let Some(mask) = harmonic_mask {
                let w = w * mask[b];
                voice_histogram[low] += (w * (1.0 - high_share)) as f64;
                voice_histogram[(low + 1) % n] += (w * high_share) as f64;
            }
        }
        weight.iter_mut().for_each(|w| *w = 0.0);
    }

    /// The azimuths of the histogram's highest peak and of the highest other peak at least
    /// `min_separation_deg` from it, when that one is at least `min_share` of the first's
    /// height; smoothed over ±10° (a triangle), refined by a parabola.
    fn two_peaks(&self, c: SecondSourceConfig) -> Option<[f64; 2]> {
        let n = VOTE_AZIMUTHS;
        let smooth = smoothed(&self.histogram);
        let step = 360.0 / n as f64;
        let first = highest(&smooth)?;
        let away = (c.min_separation_deg / step).ceil() as usize;
        let second = (0..n)
            .filter(|&a| {
                let d = (a + n - first) % n;
                d.min(n - d) >= away
                    && smooth[a] >= smooth[(a + n - 1) % n]
                    && smooth[a] >= smooth[(a + 1) % n]
            })
            .max_by(|&a, &b| smooth[a].total_cmp(&smooth[b]))
            .filter(|&a| smooth[a] >= c.min_share * smooth[first])?;
        Some([
            refined_azimuth(&smooth, first),
            refined_azimuth(&smooth, second),
        ])
    }

    /// The azimuth of the voice's votes' highest peak (smoothed as in [`Votes::two_peaks`]),
    /// when any voiced bin voted.
    fn voice_peak(&self) -> Option<f64> {
        let smooth = smoothed(&self.voice_histogram);
        highest(&smooth).map(|a| refined_azimuth(&smooth, a))
    }
}

/// A vote histogram smoothed over ±10° (a triangle).
fn smoothed(histogram: &[f64]) -> Vec<f64> {
    let n = histogram.len();
    let kernel = [1.0, 2.0, 3.0, 2.0, 1.0];
    (0..n)
        .map(|a| {
            kernel
                .iter()
                .enumerate()
                .map(|(k, w)| w * histogram[(a + n + k - 2) % n])
                .sum()
        })
        .collect()
}

/// The index of a smoothed histogram's highest bin, when it holds any vote.
fn highest(smooth: &[f64]) -> Option<usize> {
    let (a, &top) = smooth
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    (top > 0.0).then_some(a)
}

/// The azimuth of a smoothed histogram's peak at bin `a`, refined by a parabola.
fn refined_azimuth(smooth: &[f64], a: usize) -> f64 {
    let n = smooth.len();
    let offset = peak_offset(smooth[(a + n - 1) % n], smooth[a], smooth[(a + 1) % n]);
    ((a as f64 + offset) * 360.0 / n as f64).rem_euclid(360.0)
}

/// Pitch range of the voice map's sieve, and the top of the band its harmonics are sought in:
/// above 3 kHz, a 32 ms frame's bins cannot place a low voice's harmonics.
const PITCH_HZ: (f32, f32) = (70.0, 400.0);
const HARMONICS_TOP_HZ: f32 = 3000.0;

/// Which steered-response map: the window's, or the voice map (harmonic bins of voiced
/// frames, [`VoiceDirectionConfig`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Map {
    Window,
    Voice,
}

pub struct DoaEstimator {
    cfg: DoaConfig,
    fft: Arc<dyn RealToComplex<f32>>,
    window: Vec<f32>,
    input: Vec<f32>,
    scratch: Vec<Complex<f32>>,
    spectra: Vec<Vec<Complex<f32>>>,
    pairs: Vec<(usize, usize)>,
    /// Pair separations r_j - r_i, for the gcc2pair solve.
    baselines: Vec<[f64; 3]>,
    first_bin: usize,
    bins: usize,
    /// Sum over frames of the PHAT cross-spectrum, `pairs × bins`, real and imaginary parts
    /// apart so that the GCC's dot products vectorise.
    acc_re: Vec<f32>,
    acc_im: Vec<f32>,
    /// Sum of the magnitudes that went into `acc`, per pair: its GCC's scale.
    acc_weight: Vec<f64>,
    /// The voice map's accumulated cross-spectra (`pairs × bins`) and weights (per pair), and
    /// this frame's mic-averaged power and harmonic mask (per bin).
    voice_re: Vec<f32>,
    voice_im: Vec<f32>,
    voice_weight: Vec<f64>,
    frame_power: Vec<f32>,
    harmonic_mask: Vec<f32>,
    frames: usize,
    /// Smoothed mic-averaged power per bin of the previous frames, and this frame's weights.
    background: Vec<f32>,
    weights: Vec<f32>,
    /// Frames seen since [`DoaEstimator::clear`], warm-up included.
    observed: usize,
    /// Smoothed power per mic and bin (`mics × bins`), cross-power per pair and bin
    /// (`pairs × bins`), and the coherence a diffuse field has across each pair at each bin.
    psd: Vec<f32>,
    cross_re: Vec<f32>,
    cross_im: Vec<f32>,
    diffuse_coherence: Vec<f32>,
    /// The least direct share that keeps a weight: its `cdr_sharpness` power is 1e-12.
    direct_floor: f32,
    /// This frame's cross-spectrum of one pair, its magnitude (floored, for PHAT), its bins'
    /// share of direct sound and their weights (reused).
    frame_re: Vec<f32>,
    frame_im: Vec<f32>,
    frame_mag: Vec<f32>,
    direct_share: Vec<f32>,
    pair_weights: Vec<f32>,
    /// Lag grid: lag `l` is `lag0 + l·lag_step` seconds.
    lag0: f64,
    lag_step: f64,
    lags: usize,
    /// `cos(ω_k τ_l)` and `sin(ω_k τ_l)`, `lags × bins`.
    cos: Vec<f32>,
    sin: Vec<f32>,
    /// GCC per pair on the lag grid, `pairs × lags`, of the window and of the voice map (both
    /// reused).
    gcc: Vec<f64>,
    voice_gcc: Vec<f64>,
    /// For each elevation row and azimuth column, each pair's fractional lag index.
    grid: Vec<f32>,
    azimuths: usize,
    /// Single bins' votes for a direction, when a second talker is looked for.
    votes: Option<Votes>,
}

impl DoaEstimator {
    pub fn new(geometry: &ArrayGeometry, cfg: DoaConfig) -> Result<Self, String> {
        let n = cfg.frame_len;
        if n < 64 || !n.is_power_of_two() {
            return Err(format!(
                "frame length {n} must be a power of two of at least 64"
            ));
        }
        let fs = cfg.sample_rate as f64;
        let first_bin = ((cfg.band_hz.0 * n as f64 / fs).ceil() as usize).max(1);
        let last_bin = ((cfg.band_hz.1 * n as f64 / fs).floor() as usize).min(n / 2 - 1);
        if last_bin <= first_bin {
            return Err(format!("band {:?} Hz holds no frequency bins", cfg.band_hz));
        }
        let bins = last_bin - first_bin + 1;
        let pairs = match cfg.method {
            DoaMethod::Srp => geometry.pairs(),
            DoaMethod::Gcc2pair => two_longest_pairs(geometry)?,
        };
        let baselines = pairs
            .iter()
            .map(|&(i, j)| {
                let (a, b) = (geometry.mics[i], geometry.mics[j]);
                [b[0] - a[0], b[1] - a[1], b[2] - a[2]]
            })
            .collect();
        let max_lag = geometry.aperture() / SPEED_OF_SOUND + 2.0 / fs;
        let lag_step = LAG_STEP_SAMPLES / fs;
        // Symmetric about 0, so that whole-sample lags (gcc2pair's) fall on grid points.
        let half = (max_lag / lag_step).ceil() as usize;
        let lags = 2 * half + 1;
        let lag0 = -(half as f64) * lag_step;
        let mut cos = Vec::with_capacity(lags * bins);
        let mut sin = Vec::with_capacity(lags * bins);
        for l in 0..lags {
            let tau = lag0 + l as f64 * lag_step;
            for k in first_bin..=last_bin {
                let w = 2.0 * std::f64::consts::PI * k as f64 * fs / n as f64;
                cos.push((w * tau).cos() as f32);
                sin.push((w * tau).sin() as f32);
            }
        }
        let azimuths = (360.0 / cfg.az_step_deg).round() as usize;
        let mut grid = Vec::with_capacity(cfg.elevations_deg.len() * azimuths * pairs.len());
        for &el in &cfg.elevations_deg {
            for a in 0..azimuths {
                let az = a as f64 * cfg.az_step_deg;
                for &(i, j) in &pairs {
                    let tau = geometry.pair_delay(i, j, az, el);
                    grid.push(((tau - lag0) / lag_step) as f32);
                }
            }
        }
        let mut diffuse_coherence = Vec::with_capacity(pairs.len() * bins);
        for &(i, j) in &pairs {
            let d = super::geometry::distance(&geometry.mics[i], &geometry.mics[j]);
            for k in first_bin..=last_bin {
                // sinc(ωd/c): the coherence of a spherically isotropic field.
                let x = 2.0 * std::f64::consts::PI * k as f64 * fs / n as f64 * d / SPEED_OF_SOUND;
                diffuse_coherence.push((x.sin() / x) as f32);
            }
        }
        let votes = (cfg.method == DoaMethod::Srp && cfg.second_source.is_some())
            .then(|| Votes::new(geometry, &pairs, first_bin, bins, n, fs));
        let mut planner = RealFftPlanner::<f32>::new();
        let fft = planner.plan_fft_forward(n);
        let window = super::hann(n);
        Ok(DoaEstimator {
            input: fft.make_input_vec(),
            scratch: fft.make_scratch_vec(),
            spectra: (0..geometry.mics.len())
                .map(|_| fft.make_output_vec())
                .collect(),
            fft,
            window,
            acc_re: vec![0.0; pairs.len() * bins],
            acc_im: vec![0.0; pairs.len() * bins],
            acc_weight: vec![0.0; pairs.len()],
            voice_re: vec![0.0; pairs.len() * bins],
            voice_im: vec![0.0; pairs.len() * bins],
            voice_weight: vec![0.0; pairs.len()],
            frame_power: vec![0.0; bins],
            harmonic_mask: vec![0.0; bins],
            background: vec![0.0; bins],
            weights: vec![1.0; bins],
            observed: 0,
            psd: vec![0.0; geometry.mics.len() * bins],
            cross_re: vec![0.0; pairs.len() * bins],
            cross_im: vec![0.0; pairs.len() * bins],
            diffuse_coherence,
            direct_floor: 1e-12f32.powf(1.0 / cfg.cdr_sharpness.max(1) as f32),
            frame_re: vec![0.0; bins],
            frame_im: vec![0.0; bins],
            frame_mag: vec![0.0; bins],
            direct_share: vec![1.0; bins],
            pair_weights: vec![1.0; bins],
            gcc: vec![0.0; pairs.len() * lags],
            voice_gcc: vec![0.0; pairs.len() * lags],
            pairs,
            baselines,
            first_bin,
            bins,
            frames: 0,
            lag0,
            lag_step,
            lags,
            cos,
            sin,
            votes,
            grid,
            azimuths,
            cfg,
        })
    }

    pub fn config(&self) -> &DoaConfig {
        &self.cfg
    }

    pub fn frames(&self) -> usize {
        self.frames
    }

    pub fn clear(&mut self) {
        self.acc_re.iter_mut().for_each(|c| *c = 0.0);
        self.acc_im.iter_mut().for_each(|c| *c = 0.0);
        self.acc_weight.iter_mut().for_each(|w| *w = 0.0);
        self.voice_re.iter_mut().for_each(|c| *c = 0.0);
        self.voice_im.iter_mut().for_each(|c| *c = 0.0);
        self.voice_weight.iter_mut().for_each(|w| *w = 0.0);
        if let Some(votes) = &mut self.votes {
            votes.clear();
        }
        self.background.iter_mut().for_each(|b| *b = 0.0);
        self.frames = 0;
        self.observed = 0;
    }

    /// Frames shown to the estimator before a span's first: the CDR's smoothed spectra need
    /// them to settle (0.68⁸ ≈ 5 % of the start left), and without them the span's first
    /// frames look perfectly coherent.
    const WARM_UP_FRAMES: usize = 8;

    /// Starts over on samples `[start, end)` of `channels` (one per mic): after warming up on
    /// the frames before `start` (as many as there are), adds every frame, half a frame apart,
    /// that fits in the span. The one way callers feed a window, so none forgets the warm-up.
    pub fn accumulate_span<C: AsRef<[f32]>>(&mut self, channels: &[C], start: usize, end: usize) {
        let n = self.cfg.frame_len;
        let hop = n / 2;
        let len = channels.iter().map(|c| c.as_ref().len()).min().unwrap_or(0);
        let end = end.min(len);
        self.clear();
        let frame = |f: usize| channels.iter().map(move |c| &c.as_ref()[f..f + n]);
        let mut f = start.saturating_sub(Self::WARM_UP_FRAMES * hop);
        while f < start && f + n <= len {
            self.process(frame(f), false);
            f += hop;
        }
        let mut f = start;
        while f + n <= end {
            self.process(frame(f), true);
            f += hop;
        }
    }

    /// As [`DoaEstimator::accumulate_span`], and while the span holds less than `min_evidence`,
    /// starts it a span's length earlier, never before `earliest` (the caller's voice segment)
    /// nor more than `look_back_s` before `start`.
    pub fn accumulate_back_to<C: AsRef<[f32]>>(
        &mut self,
        channels: &[C],
        earliest: usize,
        start: usize,
        end: usize,
    ) {
        let step = end.saturating_sub(start).max(1);
        let look_back = (self.cfg.look_back_s * self.cfg.sample_rate as f64) as usize;
        let earliest = earliest.max(start.saturating_sub(look_back)).min(start);
        let mut from = start;
        loop {
            self.accumulate_span(channels, from, end);
            if from == earliest || self.evidence() >= self.cfg.min_evidence {
                return;
            }
            from = from.saturating_sub(step).max(earliest);
        }
    }

    /// One frame (the `m`-th slice holds `frame_len` samples of mic m, straight out of the
    /// caller's audio): FFTs and smoothed spectra always; the weighted cross-spectra only when
    /// `accumulate` (not during a warm-up).
    fn process<'a>(&mut self, channels: impl IntoIterator<Item = &'a [f32]>, accumulate: bool) {
        for (m, x) in channels.into_iter().enumerate().take(self.spectra.len()) {
            for ((dst, &s), &w) in self.input.iter_mut().zip(x.iter()).zip(&self.window) {
                *dst = s * w;
            }
            // Lengths come from the plan, so this cannot fail.
            let _ = self.fft.process_with_scratch(
                &mut self.input,
                &mut self.spectra[m],
                &mut self.scratch,
            );
        }
        if self.cfg.onset_weighting || self.cfg.voice_direction.is_some() {
            let mics = self.spectra.len() as f32;
            for (b, p) in self.frame_power.iter_mut().enumerate() {
                let k = self.first_bin + b;
                *p = self.spectra.iter().map(|s| s[k].norm_sqr()).sum::<f32>() / mics;
            }
        }
        if self.cfg.onset_weighting {
            let mut rising = 0.0f32;
            for b in 0..self.bins {
                let p = self.frame_power[b];
                let bg = self.background[b];
                self.weights[b] = if self.observed == 0 || p <= 0.0 {
                    1.0
                } else {
                    ((p - bg) / p).clamp(0.0, 1.0)
                };
                rising += self.weights[b];
                // The room's decay: about 20 dB over ten frames (160 ms) forgets the past.
                self.background[b] = (0.63 * bg).max(p);
            }
            // A warm-up frame's weights are not used, and the first frame's are all 1 for want
            // of a past.
            if accumulate && self.observed > 0 {
                self.damp_broadband_onset(rising / self.bins as f32);
            }
        }
        let cdr = self.cfg.cdr_sharpness > 0;
        // The first frame starts the smoothed spectra; later ones are blended in.
        let keep = if self.observed == 0 {
            0.0
        } else {
            self.cfg.cdr_smoothing
        };
        if cdr {
            for (m, spectrum) in self.spectra.iter().enumerate() {
                let psd = &mut self.psd[m * self.bins..(m + 1) * self.bins];
                for (v, x) in psd.iter_mut().zip(&spectrum[self.first_bin..]) {
                    *v = keep * *v + (1.0 - keep) * x.norm_sqr();
                }
            }
        }
        self.observed += 1;
        if !accumulate && !cdr {
            // A warm-up frame only feeds the smoothed spectra the pairs would not use.
            return;
        }
        let voiced = accumulate && self.mask_harmonics();
        let bins = self.first_bin..self.first_bin + self.bins;
        // Plain slices of f32 walked by iterators, one pass per step, so each loop vectorises.
        let (frame_re, frame_im) = (&mut self.frame_re, &mut self.frame_im);
        let frame_mag = &mut self.frame_mag;
        let (share, pair_weights) = (&mut self.direct_share, &mut self.pair_weights);
        for (p, &(i, j)) in self.pairs.iter().enumerate() {
            let (xi, xj) = (
                &self.spectra[i][bins.clone()],
                &self.spectra[j][bins.clone()],
            );
            for ((re, im), (a, c)) in frame_re
                .iter_mut()
                .zip(frame_im.iter_mut())
                .zip(xi.iter().zip(xj))
            {
                let x = a * c.conj();
                (*re, *im) = (x.re, x.im);
            }
            let range = p * self.bins..(p + 1) * self.bins;
            let (cross_re, cross_im) = (
                &mut self.cross_re[range.clone()],
                &mut self.cross_im[range.clone()],
            );
            if cdr {
                for ((cr, ci), (&fr, &fi)) in cross_re
                    .iter_mut()
                    .zip(cross_im.iter_mut())
                    .zip(frame_re.iter().zip(frame_im.iter()))
                {
                    *cr = keep * *cr + (1.0 - keep) * fr;
                    *ci = keep * *ci + (1.0 - keep) * fi;
                }
            }
            if !accumulate {
                continue;
            }
            pair_weights.copy_from_slice(&self.weights);
            if cdr {
                let (psd_i, psd_j) = (
                    &self.psd[i * self.bins..(i + 1) * self.bins],
                    &self.psd[j * self.bins..(j + 1) * self.bins],
                );
                let diffuse = &self.diffuse_coherence[range.clone()];
                for ((d, (&pi, &pj)), ((&cr, &ci), &n)) in share
                    .iter_mut()
                    .zip(psd_i.iter().zip(psd_j))
                    .zip(cross_re.iter().zip(cross_im.iter()).zip(diffuse))
                {
                    let scale = 1.0 / (pi * pj).sqrt().max(1e-30);
                    let ratio = coherent_to_diffuse_ratio(cr * scale, ci * scale, n);
                    let direct = ratio / (1.0 + ratio);
                    // Below the floor the weight would be under 1e-12 anyway; powers of it
                    // would sink into subnormal floats, which cost far more per operation.
                    *d = if direct < self.direct_floor {
                        0.0
                    } else {
                        direct
                    };
                }
                // The power by squaring, a pass over the slice per step, so each vectorises
                // (`powi` with a run-time exponent is a call per bin).
                let mut exponent = self.cfg.cdr_sharpness;
                loop {
                    if exponent & 1 == 1 {
                        for (w, d) in pair_weights.iter_mut().zip(share.iter()) {
                            *w *= d;
                        }
                    }
                    exponent >>= 1;
                    if exponent == 0 {
                        break;
                    }
                    share.iter_mut().for_each(|d| *d *= *d);
                }
            }
            // PHAT's magnitude, once for both maps. Not `norm()`: its overflow-safe `hypot`
            // costs more than this loop.
            for (mag, (&re, &im)) in frame_mag
                .iter_mut()
                .zip(frame_re.iter().zip(frame_im.iter()))
            {
                *mag = (re * re + im * im).sqrt().max(1e-20);
            }
            if voiced {
                let (voice_re, voice_im) = (
                    &mut self.voice_re[range.clone()],
                    &mut self.voice_im[range.clone()],
                );
                let mut total = 0.0f32;
                for ((vr, vi), ((&re, &im), (&mag, (&w, &m)))) in
                    voice_re.iter_mut().zip(voice_im.iter_mut()).zip(
                        frame_re.iter().zip(frame_im.iter()).zip(
                            frame_mag
                                .iter()
                                .zip(pair_weights.iter().zip(&self.harmonic_mask)),
                        ),
                    )
                {
                    let phat = w * m / mag;
                    *vr += re * phat;
                    *vi += im * phat;
                    total += w * m;
                }
                self.voice_weight[p] += total as f64;
            }
            // The weighted PHAT cross-spectrum, once for the window's map and the votes.
            for ((re, im), (&mag, &w)) in frame_re
                .iter_mut()
                .zip(frame_im.iter_mut())
                .zip(frame_mag.iter().zip(pair_weights.iter()))
            {
                let phat = w / mag;
                *re *= phat;
                *im *= phat;
            }
            let (acc_re, acc_im) = (&mut self.acc_re[range.clone()], &mut self.acc_im[range]);
            for ((ar, ai), (&re, &im)) in acc_re
                .iter_mut()
                .zip(acc_im.iter_mut())
                .zip(frame_re.iter().zip(frame_im.iter()))
            {
                *ar += re;
                *ai += im;
            }
            if let Some(votes) = &mut self.votes {
                votes.set_pair(p, frame_re, frame_im, pair_weights);
            }
            self.acc_weight[p] += pair_weights.iter().sum::<f32>() as f64;
        }
        if accumulate {
            if let Some(votes) = &mut self.votes {
                votes.cast(voiced.then_some(&self.harmonic_mask[..]));
            }
            self.frames += 1;
        }
    }

    /// Scales this frame's onset weights down where they rise across more of the band than a
    /// voice's do (their `mean` over the band above [`DoaConfig::broadband_onset_share`]).
    fn damp_broadband_onset(&mut self, mean: f32) {
        let share = self.cfg.broadband_onset_share;
        if share > 0.0 && mean > share {
            let scale = (share / mean).powi(self.cfg.broadband_onset_falloff);
            self.weights.iter_mut().for_each(|w| *w *= scale);
        }
    }

    fn evidence(&self) -> f64 {
        self.acc_weight.iter().sum::<f64>() / (self.pairs.len() * self.bins) as f64
    }

    fn voice_evidence(&self) -> f64 {
        self.voice_weight.iter().sum::<f64>() / (self.pairs.len() * self.bins) as f64
    }

    /// This frame's harmonic mask from its pitch, `max(0, cos(2π f / f0))` below
    /// [`HARMONICS_TOP_HZ`] (1 on a harmonic, 0 from a quarter of the way to the next); false
    /// when the frame has no harmonic series that stands out ([`harmonic_sieve`]).
    fn mask_harmonics(&mut self) -> bool {
        let Some(v) = self.cfg.voice_direction else {
            return false;
        };
        let bin_hz = self.cfg.sample_rate as f32 / self.cfg.frame_len as f32;
        let (f0, contrast_db) = harmonic_sieve(&self.frame_power, self.first_bin, bin_hz);
        if contrast_db < v.min_contrast_db {
            return false;
        }
        for (b, m) in self.harmonic_mask.iter_mut().enumerate() {
            let f = (self.first_bin + b) as f32 * bin_hz;
            *m = if f > HARMONICS_TOP_HZ {
                0.0
            } else {
                (2.0 * std::f32::consts::PI * f / f0).cos().max(0.0)
            };
        }
        true
    }

    /// Each pair's GCC on the lag grid, normalised to [-1, 1], from the window's or the voice
    /// map's accumulated cross-spectra.
    fn compute_gcc(&mut self, map: Map) {
        let (re, im, weight, gcc) = match map {
            Map::Window => (&self.acc_re, &self.acc_im, &self.acc_weight, &mut self.gcc),
            Map::Voice => (
                &self.voice_re,
                &self.voice_im,
                &self.voice_weight,
                &mut self.voice_gcc,
            ),
        };
        for p in 0..self.pairs.len() {
            let norm = 1.0 / weight[p].max(1e-30);
            let range = p * self.bins..(p + 1) * self.bins;
            let (re, im) = (&re[range.clone()], &im[range]);
            for l in 0..self.lags {
                let lag = l * self.bins..(l + 1) * self.bins;
                let s = real_part_of_product(re, im, &self.cos[lag.clone()], &self.sin[lag]);
                gcc[p * self.lags + l] = s as f64 * norm;
            }
        }
    }

    fn gcc_at(&self, map: Map, p: usize, index: f32) -> f64 {
        let i = (index.max(0.0) as usize).min(self.lags - 2);
        let f = (index as f64 - i as f64).clamp(0.0, 1.0);
        let gcc = match map {
            Map::Window => &self.gcc,
            Map::Voice => &self.voice_gcc,
        };
        let g = &gcc[p * self.lags..(p + 1) * self.lags];
        g[i] * (1.0 - f) + g[i + 1] * f
    }

    /// Steered response of grid point (elevation row, azimuth column), averaged over pairs.
    fn response(&self, map: Map, row: usize, col: usize) -> f64 {
        let n = self.pairs.len();
        let base = (row * self.azimuths + col) * n;
        (0..n)
            .map(|p| self.gcc_at(map, p, self.grid[base + p]))
            .sum::<f64>()
            / n as f64
    }

    /// The direction the accumulated frames point to, or `None` before any frame or on too
    /// little evidence; with [`DoaConfig::second_source`], a second talker's too.
    pub fn estimate(&mut self) -> Option<DoaResult> {
        if self.frames == 0 || self.evidence() < self.cfg.min_evidence {
            return None;
        }
        self.compute_gcc(Map::Window);
        match self.cfg.method {
            DoaMethod::Srp => {
                let (mut first, row, col) = self.srp_peak(Map::Window);
                let peaks = self
                    .cfg
                    .second_source
                    .and_then(|c| self.votes.as_ref()?.two_peaks(c));
                let share = self.cfg.voice_direction.map_or(0.0, |v| v.min_share);
                let voice = self.voice_peak();
                if let Some((voice, r, c)) = voice
                    && self.response(Map::Voice, row, col) < share * voice.confidence
                {
                    // A noise louder than the voice: the voice is where the voice map points.
                    first = Source {
                        confidence: self.response(Map::Window, r, c).clamp(0.0, 1.0),
                        ..voice
                    };
                    if let Some(talker) = self.voiced_vote_peak(peaks, share * voice.confidence) {
                        first = talker;
                    }
                }
                if let Some(talker) = self.voice_votes_talker(peaks, first) {
                    first = talker;
                }
                let (first, second) = match self.cfg.second_source {
                    Some(c) => self.talkers(c, peaks, first, voice.is_some()),
                    None => (first, None),
                };
                Some(DoaResult {
                    azimuth_deg: first.azimuth_deg,
                    elevation_deg: first.elevation_deg,
                    confidence: first.confidence,
                    frames: self.frames,
                    evidence: self.evidence(),
                    second,
                })
            }
            DoaMethod::Gcc2pair => self.gcc2pair(),
        }
    }

    /// The strongest source and a second talker beside it, from the votes' two peaks.
    ///
    /// Mostly the strongest stays where the window's steered response (or the voice map) put
    /// it, and the second is the peak of the votes not nearer it, when that lies at least
    /// `min_separation_deg` away. But two talkers less than a lobe apart make one lobe between
    /// them, and its peak is neither. So where the strongest lies between the votes' two peaks,
    /// more than [`LOBE_BETWEEN_DEG`] from each, the window is long (`split_min_s`), and the
    /// steered response at both peaks is high (`split_min_response`), the two peaks are the
    /// talkers. The one whose direction carries more voice comes first when the voice map
    /// `voice_judges` (a noise under a person speaking is such a second peak), else the one
    /// with the higher response. Without the length and response conditions, a lone talker's
    /// estimate moved onto a reflection's peak in reverberant rooms (docs/benchmarks.md).
    fn talkers(
        &self,
        c: SecondSourceConfig,
        peaks: Option<[f64; 2]>,
        first: Source,
        voice_judges: bool,
    ) -> (Source, Option<Source>) {
        let Some([a, b]) = peaks else {
            return (first, None);
        };
        let off = |az: f64| crate::angles::wrap_delta(az, first.azimuth_deg);
        let (da, db) = (off(a), off(b));
        let between = da.signum() != db.signum()
            && da.abs() + db.abs() < 180.0
            && da.abs().min(db.abs()) > LOBE_BETWEEN_DEG;
        if between && self.window_s() >= c.split_min_s {
            let (sa, sb) = (self.source_at(a), self.source_at(b));
            if sa.confidence.min(sb.confidence) >= c.split_min_response * first.confidence {
                let a_first = if voice_judges {
                    self.voice_response_at(&sa) >= self.voice_response_at(&sb)
                } else {
                    sa.confidence >= sb.confidence
                };
                return if a_first {
                    (sa, Some(sb))
                } else {
                    (sb, Some(sa))
                };
            }
        }
        let other = if da.abs() <= db.abs() { b } else { a };
        let second = (off(other).abs() >= c.min_separation_deg).then(|| self.source_at(other));
        (first, second)
    }

    /// The peak of the votes whose direction carries the most voice, when that is at least
    /// `least_voice`: where the voice map's lobe takes in a person and a harmonic sound beside
    /// them, its peak lies between the two, and the votes place the person. Placed at the
    /// voice map's own peak near the vote where there is one (the window's would lean toward
    /// the louder noise), with the window's response there as its confidence.
    fn voiced_vote_peak(&self, peaks: Option<[f64; 2]>, least_voice: f64) -> Option<Source> {
        let (talker, row, col) = peaks?
            .into_iter()
            .map(|az| self.peak_near(Map::Voice, az))
            .filter(|(s, _, _)| s.confidence >= least_voice)
            .max_by(|a, b| a.0.confidence.total_cmp(&b.0.confidence))?;
        Some(Source {
            confidence: self.response(Map::Window, row, col).clamp(0.0, 1.0),
            ..talker
        })
    }

    /// The talker the voiced bins' votes point to, where that is not `first`: in a window of
    /// at least `split_min_s` (a shorter one's votes are too few, as for the split in
    /// [`DoaEstimator::talkers`]), the voice's votes peak at least [`VOICE_VOTE_AWAY_DEG`]
    /// from it, within [`LOBE_BETWEEN_DEG`] of a peak of all the bins' votes. The voice map
    /// sums its bins into one steered response, whose lobe is tens of degrees wide at the low
    /// frequencies speech's harmonics hold, so a louder sound beside the person pulls its peak
    /// toward the sound; voting, each harmonic bin the person dominates points at them alone.
    fn voice_votes_talker(&self, peaks: Option<[f64; 2]>, first: Source) -> Option<Source> {
        if self.window_s() < self.cfg.second_source?.split_min_s {
            return None;
        }
        let az = self.votes.as_ref()?.voice_peak()?;
        let off = |a: f64, b: f64| crate::angles::wrap_delta(a, b).abs();
        let on_a_peak = peaks?.iter().any(|&p| off(p, az) <= LOBE_BETWEEN_DEG);
        (on_a_peak && off(az, first.azimuth_deg) >= VOICE_VOTE_AWAY_DEG).then(|| self.source_at(az))
    }

    /// The accumulated frames' span in seconds, at half a frame each.
    fn window_s(&self) -> f64 {
        (self.frames * self.cfg.frame_len / 2) as f64 / self.cfg.sample_rate as f64
    }

    /// The voice map's best response over elevations at a source's azimuth.
    fn voice_response_at(&self, source: &Source) -> f64 {
        let col = self.column(source.azimuth_deg);
        self.best_of(Map::Voice, std::iter::once(col)).0
    }

    /// The grid column nearest azimuth `az` (degrees, [0, 360)).
    fn column(&self, az: f64) -> usize {
        (az / self.cfg.az_step_deg).round() as usize % self.azimuths
    }

    /// A source near azimuth `az` (a vote's): where the window's steered response has a peak
    /// within [`VOTE_REFINE_DEG`] of it (the votes of bins that hold both talkers lean toward
    /// the other), else at `az`; with the response there as its confidence.
    fn source_at(&self, az: f64) -> Source {
        self.peak_near(Map::Window, az).0
    }

    /// Where `map` has a peak within [`VOTE_REFINE_DEG`] of azimuth `az`, else `az`, with the
    /// map's response there and the nearest grid row and column.
    fn peak_near(&self, map: Map, az: f64) -> (Source, usize, usize) {
        let n = self.azimuths;
        let col = self.column(az);
        let reach = (VOTE_REFINE_DEG / self.cfg.az_step_deg).round() as usize;
        let cols = (0..=2 * reach).map(|d| (col + n + d - reach) % n);
        let (response, row, best) = self.best_of(map, cols);
        let (response, row, col, azimuth_deg) =
            if best != (col + n - reach) % n && best != (col + reach) % n {
                let at = |c: usize| self.response(map, row, c % n);
                let offset = peak_offset(at(best + n - 1), response, at(best + 1));
                let az = (best as f64 + offset) * self.cfg.az_step_deg;
                (response, row, best, az.rem_euclid(360.0))
            } else {
                let (response, row, _) = self.best_of(map, std::iter::once(col));
                (response, row, col, az)
            };
        let source = Source {
            azimuth_deg,
            elevation_deg: self.cfg.elevations_deg[row],
            confidence: response.clamp(0.0, 1.0),
        };
        (source, row, col)
    }

    /// The voice map's peak, with its grid row and column, once the map has the evidence to
    /// judge ([`VoiceDirectionConfig`]).
    fn voice_peak(&mut self) -> Option<(Source, usize, usize)> {
        let v = self.cfg.voice_direction?;
        if self.voice_evidence() < v.min_evidence {
            return None;
        }
        self.compute_gcc(Map::Voice);
        Some(self.srp_peak(Map::Voice))
    }

    /// The best (response, elevation row, azimuth column) over these columns and every row.
    fn best_of(&self, map: Map, cols: impl Iterator<Item = usize>) -> (f64, usize, usize) {
        let mut best = (f64::MIN, 0, 0);
        for c in cols {
            for r in 0..self.cfg.elevations_deg.len() {
                let v = self.response(map, r, c);
                if v > best.0 {
                    best = (v, r, c);
                }
            }
        }
        best
    }

    /// The grid's best point, by a search every [`COARSE_STEP_DEG`] then around the best of
    /// those at full resolution (a small array's steered response has a main lobe tens of
    /// degrees wide, and the fine grid everywhere cost the estimate twice as much, by
    /// instruction counts), refined by a parabola; with its grid row and column.
    fn srp_peak(&self, map: Map) -> (Source, usize, usize) {
        let azimuths = self.azimuths;
        let coarse = ((COARSE_STEP_DEG / self.cfg.az_step_deg).round() as usize).max(1);
        let (_, _, coarse_col) = self.best_of(map, (0..azimuths).step_by(coarse));
        let around = coarse_col + azimuths - coarse;
        let (best, row, col) = self.best_of(map, (1..2 * coarse).map(|d| (around + d) % azimuths));
        let left = self.response(map, row, (col + azimuths - 1) % azimuths);
        let right = self.response(map, row, (col + 1) % azimuths);
        let offset = peak_offset(left, best, right);
        let source = Source {
            azimuth_deg: ((col as f64 + offset) * self.cfg.az_step_deg).rem_euclid(360.0),
            elevation_deg: self.cfg.elevations_deg[row],
            confidence: best.clamp(0.0, 1.0),
        };
        (source, row, col)
    }

    /// Integer-lag peak of each of the two pairs, then the direction whose delays they are.
    fn gcc2pair(&self) -> Option<DoaResult> {
        let fs = self.cfg.sample_rate as f64;
        let mut taus = [0.0; 2];
        let mut peaks = [0.0; 2];
        for p in 0..2 {
            let max_lag = (self.lag0.abs() * fs).floor() as i64;
            let (mut best, mut best_lag) = (f64::MIN, 0i64);
            for lag in -max_lag..=max_lag {
                let index = ((lag as f64 / fs - self.lag0) / self.lag_step).round() as usize;
                let v = self.gcc[p * self.lags + index.min(self.lags - 1)];
                if v > best {
                    (best, best_lag) = (v, lag);
                }
            }
            taus[p] = best_lag as f64 / fs;
            peaks[p] = best;
        }
        // Solve [b1; b2] · u = c·τ for the planar direction u.
        let (b1, b2) = (self.baselines[0], self.baselines[1]);
        let det = b1[0] * b2[1] - b1[1] * b2[0];
        if det.abs() < 1e-9 {
            return None;
        }
        let (r1, r2) = (SPEED_OF_SOUND * taus[0], SPEED_OF_SOUND * taus[1]);
        let ux = (r1 * b2[1] - r2 * b1[1]) / det;
        let uy = (b1[0] * r2 - b2[0] * r1) / det;
        if ux == 0.0 && uy == 0.0 {
            return None;
        }
        Some(DoaResult {
            azimuth_deg: uy.atan2(ux).to_degrees().rem_euclid(360.0),
            elevation_deg: 0.0,
            confidence: (0.5 * (peaks[0] + peaks[1])).clamp(0.0, 1.0),
            frames: self.frames,
            evidence: self.evidence(),
            second: None,
        })
    }
}

/// Where a peak at a grid point lies between its neighbours, in grid steps (-0.5 to 0.5): the
/// vertex of the parabola through the three values, 0 where they do not bend down.
fn peak_offset(left: f64, peak: f64, right: f64) -> f64 {
    let curvature = left - 2.0 * peak + right;
    if curvature < 0.0 {
        (0.5 * (left - right) / curvature).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// The coherent-to-diffuse power ratio of a pair's bin from its measured complex coherence
/// and the coherence a diffuse field would have there, by the estimator of Schwarz & Kellermann
/// (2015, "Coherent-to-diffuse power ratio estimation for dereverberation", eq. 25) that needs
/// no direction: it assumes only that the direct part is fully coherent, whatever its delay.
/// The direct sound of a talker is coherent across a small array; the room's late reverberation
/// and its noise are diffuse. Ours because no crate provides it.
pub fn coherent_to_diffuse_ratio(coherence_re: f32, coherence_im: f32, diffuse: f32) -> f32 {
    let (re, n) = (coherence_re, diffuse);
    let g2 = (re * re + coherence_im * coherence_im).min(0.9999);
    let root = (g2 + n * n * re * re - n * n * g2 - 2.0 * n * re + n * n)
        .max(0.0)
        .sqrt();
    ((n * re - g2 - root) / (g2 - 1.0)).max(0.0)
}

/// `Σ re·cos − im·sin` in eight independent lanes: a float sum in one accumulator cannot be
/// reordered by the compiler, so it would not vectorise.
fn real_part_of_product(re: &[f32], im: &[f32], cos: &[f32], sin: &[f32]) -> f32 {
    const LANES: usize = 8;
    let mut lanes = [0.0f32; LANES];
    let chunks = re
        .chunks_exact(LANES)
        .zip(im.chunks_exact(LANES))
        .zip(cos.chunks_exact(LANES).zip(sin.chunks_exact(LANES)));
    for ((r, i), (c, s)) in chunks {
        for l in 0..LANES {
            lanes[l] += r[l] * c[l] - i[l] * s[l];
        }
    }
    let tail = re.len() / LANES * LANES;
    let rest: f32 = (tail..re.len())
        .map(|b| re[b] * cos[b] - im[b] * sin[b])
        .sum();
    lanes.iter().sum::<f32>() + rest
}

/// The pitch of a frame's harmonic series and how far it stands out: a sieve over
/// [`PITCH_HZ`] on the frame's power spectrum (`power[b]` at bin `first_bin + b`, `bin_hz`
/// apart), scoring each pitch by the power on its harmonics over the power midway between them
/// (dB; noise of any colour scores about 0, and half or twice the pitch scores far less than the
/// pitch itself). Coarse (3 % steps, harmonics below 1.5 kHz), then fine around the best (0.3 %,
/// up to [`HARMONICS_TOP_HZ`]), so that a frame costs about two thousand look-ups. Ours: the
/// voicing check's autocorrelation needs its own transforms, and these spectra are at hand.
fn harmonic_sieve(power: &[f32], first_bin: usize, bin_hz: f32) -> (f32, f32) {
    let at = |f: f32| power_at(power, first_bin, bin_hz, f);
    let score = |f0: f32, top: f32| {
        let (mut on, mut off) = (0.0f32, 0.0f32);
        let mut k = (first_bin as f32 * bin_hz / f0).ceil().max(1.0);
        while (k + 0.5) * f0 <= top {
            match (at(k * f0), at((k + 0.5) * f0)) {
                (Some(a), Some(b)) => {
                    on += a;
                    off += b;
                }
                _ => break,
            }
            k += 1.0;
        }
        10.0 * (on.max(1e-30) / off.max(1e-30)).log10()
    };
    let best = |candidates: &mut dyn Iterator<Item = f32>, top: f32| {
        candidates
            .map(|f0| (f0, score(f0, top)))
            .fold((PITCH_HZ.0, f32::MIN), |a, b| if b.1 > a.1 { b } else { a })
    };
    let coarse = std::iter::successors(Some(PITCH_HZ.0), |f| Some(f * 1.03))
        .take_while(|&f| f <= PITCH_HZ.1);
    let (f0, _) = best(&mut coarse.into_iter(), 1500.0);
    let fine = (-10..=10).map(|j| f0 * 1.003f32.powi(j));
    best(&mut fine.into_iter(), HARMONICS_TOP_HZ)
}

/// `power` (bins `first_bin..`, `bin_hz` apart) at frequency `f`, linearly between bins;
/// `None` outside them.
fn power_at(power: &[f32], first_bin: usize, bin_hz: f32, f: f32) -> Option<f32> {
    let x = f / bin_hz - first_bin as f32;
    let i = x.floor();
    if i < 0.0 || i as usize + 1 >= power.len() {
        return None;
    }
    let (i, frac) = (i as usize, x - i);
    Some(power[i] * (1.0 - frac) + power[i + 1] * frac)
}

/// The two longest pairs that are not parallel (the diagonals of a square array).
fn two_longest_pairs(geometry: &ArrayGeometry) -> Result<Vec<(usize, usize)>, String> {
    let mut pairs = geometry.pairs();
    let len =
        |&(i, j): &(usize, usize)| super::geometry::distance(&geometry.mics[i], &geometry.mics[j]);
    pairs.sort_by(|a, b| len(b).total_cmp(&len(a)));
    let first = pairs[0];
    let d = |(i, j): (usize, usize)| {
        let (a, b) = (geometry.mics[i], geometry.mics[j]);
        [b[0] - a[0], b[1] - a[1]]
    };
    let f = d(first);
    pairs
        .iter()
        .skip(1)
        .find(|&&p| {
            let g = d(p);
            (f[0] * g[1] - f[1] * g[0]).abs() > 1e-6 * len(&first) * len(&p)
        })
        .map(|&second| vec![first, second])
        .ok_or_else(|| "gcc2pair needs two non-parallel mic pairs".to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::audio::testing::{far_field, far_field_noise, vowel, white_noise, wrap_error};

    fn run(method: DoaMethod, az: f64, el: f64) -> DoaResult {
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        let mut est = DoaEstimator::new(&g, DoaConfig::new(method, 16000)).unwrap();
        let signals = far_field_noise(&g, az, el, 16000, 8192, 7);
        est.accumulate_span(&signals, 0, 8192);
        est.estimate().unwrap()
    }

    #[test]
    fn srp_finds_a_far_source_at_every_azimuth_within_a_degree() {
        for az in (0..360).step_by(15) {
            let r = run(DoaMethod::Srp, az as f64 + 0.4, 0.0);
            assert!(
                wrap_error(r.azimuth_deg, az as f64 + 0.4) < 1.0,
                "az {az}: got {}",
                r.azimuth_deg
            );
            assert!(r.confidence > 0.8, "az {az}: confidence {}", r.confidence);
            assert_eq!(r.second, None, "az {az}: one source");
        }
    }

    #[test]
    fn a_peak_between_grid_points_is_placed_at_its_parabolas_vertex() {
        for vertex in [-0.4, 0.0, 0.3] {
            let y = |x: f64| 2.0 - (x - vertex) * (x - vertex);
            assert!((peak_offset(y(-1.0), y(0.0), y(1.0)) - vertex).abs() < 1e-12);
        }
        // A flat run or a valley has no vertex to move to.
        assert_eq!(peak_offset(1.0, 1.0, 1.0), 0.0);
        assert_eq!(peak_offset(2.0, 1.0, 3.0), 0.0);
    }

    /// SRP on the band of `pipelines/meeting.toml`.
    fn meeting_band() -> DoaConfig {
        DoaConfig {
            band_hz: (300.0, 6000.0),
            ..DoaConfig::new(DoaMethod::Srp, 16000)
        }
    }

    #[test]
    fn two_voices_at_once_are_both_found() {
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        let cfg = meeting_band();
        let mut est = DoaEstimator::new(&g, cfg).unwrap();
        let n = 8192;
        // (stronger azimuth, weaker azimuth, the weaker's amplitude): two voices of different
        // pitch, 40° apart (one lobe of the steered response holds both) and more.
        for (a, b, gain) in [
            (60.0, 150.0, 1.0),
            (60.0, 105.0, 0.9),
            (30.0, 200.0, 0.7),
            (300.0, 340.0, 0.8),
        ] {
            let x = far_field(&g, a, 0.0, 16000, &vowel(n, 16000, (140.0, 160.0)));
            let y = far_field(&g, b, 0.0, 16000, &vowel(n, 16000, (215.0, 230.0)));
            est.accumulate_span(&mix(&x, &y, gain), 0, n);
            let r = est.estimate().unwrap();
            let second = r.second.unwrap_or_else(|| panic!("{a}° and {b}°: {r:?}"));
            let found = [r.azimuth_deg, second.azimuth_deg];
            // Where the voice map judges the strongest, its peak leans a few degrees toward
            // the other voice's harmonics.
            let paired =
                |p: f64, q: f64| wrap_error(found[0], p) < 6.0 && wrap_error(found[1], q) < 3.0;
            assert!(paired(a, b) || paired(b, a), "{a}° and {b}°: {r:?}");
        }
    }

    /// Two fixture voices at once in a reverberant room, 40-180° apart (the bench's scenes):
    /// in every 1-s window where the window's steered response has its peak between them, more
    /// than 10° from each (one lobe of both), both are found within 10°.
    #[test]
    fn two_voices_in_one_lobe_are_both_found() {
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        let cfg = meeting_band();
        let one_source = DoaConfig {
            second_source: None,
            ..cfg.clone()
        };
        let voices = crate::fixtures::clips("speech").expect("speech fixtures");
        let room = crate::sim::room::Room::new([6.0, 5.0, 3.0], 0.6, 16000);
        let mut lobes = 0;
        for seed in 0..20 {
            let mut rng = crate::sim::room::Rng::new(seed);
            let sc = crate::bench::audio::scene(&room, &g, &voices, 2, 20.0, &mut rng);
            let truth = [sc.truth[0].1, sc.truth[1].1];
            for start in (0..sc.mics[0].len().saturating_sub(16000)).step_by(16000) {
                let estimate = |cfg: &DoaConfig| {
                    let mut est = DoaEstimator::new(&g, cfg.clone()).unwrap();
                    est.accumulate_span(&sc.mics, start, start + 16000);
                    est.estimate()
                };
                let Some(lobe) = estimate(&one_source) else {
                    continue;
                };
                let off = truth.map(|t| crate::angles::wrap_delta(t, lobe.azimuth_deg));
                let between = off[0].signum() != off[1].signum()
                    && off[0].abs() + off[1].abs() < 180.0
                    && off[0].abs().min(off[1].abs()) > 10.0;
                if !between {
                    continue;
                }
                lobes += 1;
                let r = estimate(&cfg).unwrap();
                let found = [r.azimuth_deg, r.second.map_or(f64::NAN, |s| s.azimuth_deg)];
                let paired = |p: f64, q: f64| {
                    wrap_error(found[0], p) <= 10.0 && wrap_error(found[1], q) <= 10.0
                };
                assert!(
                    paired(truth[0], truth[1]) || paired(truth[1], truth[0]),
                    "scene {seed}, from {start}: talkers at {truth:?}, one lobe at {:.1}, found {found:?}",
                    lobe.azimuth_deg
                );
            }
        }
        assert!(
            lobes >= 3,
            "only {lobes} windows of one lobe between two talkers"
        );
    }

    fn mix(a: &[Vec<f32>], b: &[Vec<f32>], gain: f32) -> Vec<Vec<f32>> {
        a.iter()
            .zip(b)
            .map(|(p, q)| p.iter().zip(q).map(|(u, v)| u + gain * v).collect())
            .collect()
    }

    #[test]
    fn a_louder_noise_beside_a_voice_gives_the_voices_direction() {
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        let cfg = meeting_band();
        let mut est = DoaEstimator::new(&g, cfg.clone()).unwrap();
        let n = 8192;
        for (voice_az, noise_az) in [
            (70.0, 200.0),
            (10.0, 300.0),
            (150.0, 60.0),
            (250.0, 310.0),
            (330.0, 90.0),
        ] {
            let voice = far_field(&g, voice_az, 0.0, 16000, &vowel(n, 16000, (140.0, 160.0)));
            let noise = far_field(&g, noise_az, 0.0, 16000, &white_noise(n, 5));
            est.accumulate_span(&voice, 0, n);
            let alone = est.estimate().expect("the voice alone");
            assert!(wrap_error(alone.azimuth_deg, voice_az) < 3.0, "{alone:?}");
            // The noise alone carries no voice to judge by: it is kept.
            est.accumulate_span(&noise, 0, n);
            let alone = est.estimate().expect("the noise alone");
            assert!(wrap_error(alone.azimuth_deg, noise_az) < 3.0, "{alone:?}");
            // Together, the noise is the stronger source of the plain steered response.
            // White noise spreads its power over every bin, the vowel over its harmonics: at
            // this level the vowel carries more of the band's power, yet the noise holds most of
            // its bins and wins the plain steered response.
            let both = mix(&voice, &noise, 0.15);
            let mut plain = DoaEstimator::new(
                &g,
                DoaConfig {
                    voice_direction: None,
                    ..cfg.clone()
                },
            )
            .unwrap();
            plain.accumulate_span(&both, 0, n);
            let r = plain.estimate().unwrap();
            assert!(wrap_error(r.azimuth_deg, noise_az) < 10.0, "{r:?}");
            est.accumulate_span(&both, 0, n);
            let r = est.estimate().expect("the voice");
            assert!(wrap_error(r.azimuth_deg, voice_az) < 8.0, "{r:?}");
        }
    }

    /// A person, a harmonic sound 50° beside them (a chime's steady partials, at a pitch no
    /// voice has), and a louder broadband noise elsewhere: the noise wins the plain steered
    /// response, the voice map's one lobe takes in the person and the chime and peaks between
    /// them (9-25° off the person here), and the votes place the person.
    #[test]
    fn a_chime_beside_a_voice_under_a_louder_noise_gives_the_voices_direction() {
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        let n = 8192;
        for (voice_az, chime_az, noise_az) in [
            (70.0, 20.0, 200.0),
            (150.0, 100.0, 300.0),
            (250.0, 300.0, 90.0),
        ] {
            let voice = far_field(&g, voice_az, 0.0, 16000, &vowel(n, 16000, (140.0, 160.0)));
            let chime = far_field(&g, chime_az, 0.0, 16000, &vowel(n, 16000, (330.0, 330.0)));
            let noise = far_field(&g, noise_az, 0.0, 16000, &white_noise(n, 5));
            let mut est = DoaEstimator::new(&g, meeting_band()).unwrap();
            est.accumulate_span(&mix(&mix(&voice, &chime, 0.5), &noise, 0.15), 0, n);
            let r = est.estimate().unwrap();
            assert!(
                wrap_error(r.azimuth_deg, voice_az) < 3.0,
                "{voice_az}°: {r:?}"
            );
        }
    }

    /// Over 12 placements of a fixture voice and a sound as loud at the array (RT60 0.6): the
    /// one-second windows whose estimate by `plain` lies within 10° of the sound, and how many
    /// of those the meeting band's estimator places within 10° of the person. Each placement
    /// draws the array's heading and the person's azimuth from `Rng::new(seed + rng_offset)`,
    /// then the sound's from `sound_azimuth(person, rng)`; `sound(len, seed)` is what it plays.
    fn windows_the_sound_wins(
        plain: &DoaConfig,
        rng_offset: u64,
        sound_azimuth: impl Fn(f64, &mut crate::sim::room::Rng) -> f64,
        sound: impl Fn(usize, u64) -> Vec<f32>,
    ) -> (usize, usize) {
        use crate::bench::audio::{ArrayPose, active_frames, power};
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        let voices = crate::fixtures::clips("speech").expect("speech fixtures");
        let room = crate::sim::room::Room::new([6.0, 5.0, 3.0], 0.6, 16000);
        let (mut won_by_sound, mut voice_found) = (0, 0);
        for seed in 0..12u64 {
            let mut rng = crate::sim::room::Rng::new(seed + rng_offset);
            let pose = ArrayPose {
                center: [3.0, 2.5, 0.5],
                heading_deg: 360.0 * rng.uniform(),
            };
            let mics = pose.mics(&g);
            let voice_az = 360.0 * rng.uniform();
            let sound_az = sound_azimuth(voice_az, &mut rng);
            let clip = &voices[seed as usize % voices.len()].1;
            let voice = room.render(clip, pose.point(voice_az, 1.5, 1.2), &mics, seed);
            let played = sound(clip.len(), seed + 100);
            let mut other = room.render(&played, pose.point(sound_az, 2.0, 1.0), &mics, seed + 7);
            // As loud at mic 0 as the voice is over its active frames.
            let active = active_frames(clip);
            let gain = (power(&voice[0], Some(&active)) / power(&other[0], None)).sqrt() as f32;
            other.iter_mut().flatten().for_each(|x| *x *= gain);
            let both = mix(&voice, &other, 1.0);
            for start in (0..clip.len().saturating_sub(16000)).step_by(8000) {
                let estimate = |cfg: &DoaConfig| {
                    let mut est = DoaEstimator::new(&g, cfg.clone()).unwrap();
                    est.accumulate_span(&both, start, start + 16000);
                    est.estimate()
                };
                let Some(p) = estimate(plain) else {
                    continue;
                };
                if wrap_error(p.azimuth_deg, sound_az) > 10.0 {
                    continue;
                }
                won_by_sound += 1;
                let r = estimate(&meeting_band()).unwrap();
                voice_found += usize::from(wrap_error(r.azimuth_deg, voice_az) <= 10.0);
            }
        }
        (won_by_sound, voice_found)
    }

    /// A person speaking in a reverberant room (RT60 0.6 s) while bursts of white noise sound
    /// 50-80° beside them, as loud at the array: of the 1-s windows whose plain steered
    /// response points at the noise, at least a third are placed at the person (16 of 30; 13
    /// before broadband onsets were damped).
    #[test]
    fn bursts_of_noise_one_lobe_beside_a_voice_give_the_voices_direction() {
        let plain = DoaConfig {
            voice_direction: None,
            broadband_onset_share: 0.0,
            ..meeting_band()
        };
        let (won_by_noise, voice_found) = windows_the_sound_wins(
            &plain,
            0,
            |voice_az, rng| {
                let side = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
                (voice_az + side * (50.0 + 30.0 * rng.uniform())).rem_euclid(360.0)
            },
            |len, seed| {
                white_noise(len, seed)
                    .into_iter()
                    .enumerate()
                    .map(|(i, x)| if i % 12800 < 8000 { x } else { 0.0 })
                    .collect()
            },
        );
        // Without the voice's own votes, the voice map alone found them in 3 of these 30.
        assert!(
            won_by_noise >= 20,
            "only {won_by_noise} windows won by the noise"
        );
        assert!(
            3 * voice_found >= won_by_noise,
            "the person found in {voice_found} of {won_by_noise} windows the noise won"
        );
    }

    /// Plucked notes, a new one every 0.4-0.7 s: each a harmonic series on a pitch of
    /// 150-600 Hz that dies away in a few tenths of a second, struck by a click of noise a few
    /// milliseconds long, as a string is plucked or hammered.
    fn plucked_notes(len: usize, seed: u64) -> Vec<f32> {
        let mut rng = crate::sim::room::Rng::new(seed);
        let mut out = vec![0.0f32; len];
        let mut at = 0;
        while at < len {
            let f0 = 150.0 * 4f64.powf(rng.uniform());
            let harmonics = (6000.0 / f0) as usize;
            for (i, y) in out[at..].iter_mut().enumerate().take(16000) {
                let t = i as f64 / 16000.0;
                let note: f64 = (1..=harmonics)
                    .map(|h| (2.0 * std::f64::consts::PI * f0 * h as f64 * t).sin() / h as f64)
                    .sum();
                let click = rng.normal() * (-t / 0.005).exp();
                *y += (note * (-t / 0.25).exp() + click) as f32;
            }
            at += (16000.0 * (0.4 + 0.3 * rng.uniform())) as usize;
        }
        out
    }

    /// Plucked notes 60-300° from a person speaking, as loud at the array: of the 1-s windows
    /// whose estimate without the damping of broadband onsets points at the notes (where the
    /// person is found in none, by that choice), the damped estimate finds the person in at
    /// least a quarter (6 of 21).
    #[test]
    fn plucked_notes_beside_a_voice_do_not_outweigh_it() {
        let undamped = DoaConfig {
            broadband_onset_share: 0.0,
            ..meeting_band()
        };
        let (won_by_notes, voice_found) = windows_the_sound_wins(
            &undamped,
            50,
            |voice_az, rng| (voice_az + 60.0 + 240.0 * rng.uniform()).rem_euclid(360.0),
            plucked_notes,
        );
        assert!(
            won_by_notes >= 15,
            "only {won_by_notes} windows won by the notes"
        );
        assert!(
            4 * voice_found >= won_by_notes,
            "the person found in {voice_found} of {won_by_notes} windows the notes won"
        );
    }

    #[test]
    fn the_harmonic_sieve_finds_a_vowels_pitch_and_not_one_in_noise() {
        let n = 512;
        let bin_hz = 16000.0 / n as f32;
        let power = |x: &[f32]| {
            let fft = RealFftPlanner::<f32>::new().plan_fft_forward(n);
            let mut input: Vec<f32> = x[..n]
                .iter()
                .enumerate()
                .map(|(i, &v)| {
                    v * (0.5 - 0.5 * (2.0 * std::f32::consts::PI * i as f32 / n as f32).cos())
                })
                .collect();
            let mut out = fft.make_output_vec();
            fft.process(&mut input, &mut out).unwrap();
            out[10..190]
                .iter()
                .map(|c| c.norm_sqr())
                .collect::<Vec<f32>>()
        };
        // 140.6 Hz over the first frame.
        let (f0, contrast) =
            harmonic_sieve(&power(&vowel(8192, 16000, (140.0, 160.0))), 10, bin_hz);
        assert!((f0 - 140.6).abs() < 1.5, "pitch {f0}");
        assert!(contrast > 10.0, "contrast {contrast}");
        for seed in 0..20 {
            let (_, contrast) = harmonic_sieve(&power(&white_noise(n, seed)), 10, bin_hz);
            assert!(contrast < 8.0, "noise {seed}: contrast {contrast}");
        }
    }

    #[test]
    fn srp_azimuth_stays_right_for_a_source_above_the_array() {
        for el in [15.0, 30.0, 40.0] {
            for az in [10.0, 100.0, 222.0] {
                let r = run(DoaMethod::Srp, az, el);
                assert!(
                    wrap_error(r.azimuth_deg, az) < 1.5,
                    "az {az} el {el}: got {}",
                    r.azimuth_deg
                );
            }
        }
    }

    #[test]
    fn gcc2pair_is_coarse_but_in_the_right_quadrant() {
        for az in [0.0, 45.0, 90.0, 200.0, 300.0] {
            let r = run(DoaMethod::Gcc2pair, az, 0.0);
            assert!(
                wrap_error(r.azimuth_deg, az) < 25.0,
                "az {az}: got {}",
                r.azimuth_deg
            );
        }
    }

    #[test]
    fn the_cdr_of_a_direct_wave_in_a_diffuse_field_is_recovered_whatever_its_delay() {
        // Coherence of a mix of a plane wave (coherence e^{jφ}) and a diffuse field (coherence
        // Γn) at power ratio CDR: (CDR·e^{jφ} + Γn) / (CDR + 1).
        for cdr in [0.1f32, 1.0, 3.0, 10.0] {
            for phase in [0.3f32, 1.0, 2.5, -2.0] {
                for diffuse in [0.9f32, 0.5, 0.0, -0.2] {
                    let re = (cdr * phase.cos() + diffuse) / (cdr + 1.0);
                    let im = cdr * phase.sin() / (cdr + 1.0);
                    let got = coherent_to_diffuse_ratio(re, im, diffuse);
                    assert!(
                        (got - cdr).abs() < 1e-3 * cdr.max(1.0),
                        "CDR {cdr}, φ {phase}, Γn {diffuse}: got {got}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_diffuse_bin_has_no_direct_sound_and_a_plane_wave_is_all_direct() {
        assert_eq!(coherent_to_diffuse_ratio(0.6, 0.0, 0.6), 0.0);
        assert!(coherent_to_diffuse_ratio(0.0, 1.0, 0.6) > 1000.0);
    }

    #[test]
    fn a_window_of_diffuse_sound_looks_back_over_its_segment_and_no_further() {
        // 0.2 s of a source at 60°, then 0.4 s of sound incoherent across the mics; the
        // window is the last 0.2 s.
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        let mut est = DoaEstimator::new(&g, DoaConfig::new(DoaMethod::Srp, 16000)).unwrap();
        let mut signals = far_field_noise(&g, 60.0, 0.0, 16000, 3200, 3);
        for (m, s) in signals.iter_mut().enumerate() {
            s.extend(crate::audio::testing::white_noise(6400, 10 + m as u64));
        }
        est.accumulate_span(&signals, 6400, 9600);
        assert_eq!(est.estimate(), None, "the diffuse window alone");
        est.accumulate_back_to(&signals, 6400, 6400, 9600);
        assert_eq!(est.estimate(), None, "its segment starts with it");
        est.accumulate_back_to(&signals, 0, 6400, 9600);
        let r = est.estimate().expect("the segment's source");
        assert!(wrap_error(r.azimuth_deg, 60.0) < 5.0, "{r:?}");
    }

    #[test]
    fn no_frames_no_estimate() {
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        let mut est = DoaEstimator::new(&g, DoaConfig::new(DoaMethod::Srp, 16000)).unwrap();
        assert_eq!(est.estimate(), None);
    }
}
