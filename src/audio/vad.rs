//! Voice activity: which frames hold a human voice, and the voiced segments they make.
//!
//! A [`VadCore`] mixes the array to mono, cuts it into the engine's frames, asks the engine for
//! a verdict per frame, and runs the [`Segmenter`]: a segment is confirmed once it holds
//! `min_segment_s` of voiced frames (clicks never are), goes on at a lower engine score than it
//! took to start (`continue_threshold`), lasts through gaps shorter than `hangover_s`, and is
//! speech activity once longer than `speech_activity_s` (DESIGN.md 4).
//!
//! Engines, compared in `avatar bench audio` on labelled speech and non-speech sounds:
//! - `earshot`: a small neural VAD in pure Rust (16 ms frames);
//! - `webrtc`: the WebRTC VAD (Gaussian mixtures; 10, 20 or 30 ms frames) through `webrtc-vad`;
//! - either combined with our voicing check ([`VoicingCheck`]): a 70-400 Hz pitch with a
//!   harmonic series, which beeps, dual tones and chimes (taken for voice by both engines) lack.

use crate::messages::{SegmentEdge, VoiceActivity, VoicedSegment};
use realfft::num_complex::Complex;
use realfft::{RealFftPlanner, RealToComplex};
use std::sync::Arc;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum VadEngine {
    Earshot,
    Webrtc,
}

#[derive(Clone, Debug, PartialEq)]
pub struct VadConfig {
    pub engine: VadEngine,
    pub sample_rate: u32,
    /// Frame length: 16 ms for earshot; 10, 20 or 30 ms for webrtc.
    pub frame_s: f64,
    /// earshot score above which a frame is voiced. 0.45 rather than earshot's suggested 0.5:
    /// in reverberant rooms at SNR 10 it missed whole quiet stretches of some voices, and the
    /// voicing check keeps noises out. `bench audio` with the check: scores 0.35 / 0.42 found
    /// 95.6 / 93.6 % of speech windows (12 placements), 0.45 / 0.5 92.6 / 90.9 % (24); they
    /// made 1.63 / 1.09 / 0.54 / 0.00 DOAs per minute of non-speech sounds (at most 1 asked).
    pub threshold: f32,
    /// earshot score above which a frame is voiced once a segment is confirmed: a voice's
    /// quieter syllables score lower than its onset, so a segment must start at `threshold`
    /// but may go on at this (Silero's VAD does the same, at `threshold - 0.15`). `bench
    /// audio`, RT60 0.6 s, SNR 10: 94.7 % of speech windows got a DOA at 0.45, 96.5 % at 0.3.
    /// Letting unconfirmed candidates go on at it too found 98.2 %, but confirmed two more
    /// chimes, each a DOA the robot would turn to (4 on the non-speech sounds instead of 1).
    pub continue_threshold: f32,
    /// webrtc aggressiveness, 0 (quality) to 3 (very aggressive).
    pub webrtc_mode: u8,
    /// Also require our voicing check on frames the engine calls voice.
    pub voicing_check: bool,
    /// Voicing check: least normalised autocorrelation at the pitch period.
    pub min_periodicity: f32,
    /// Voicing check: least number of harmonics within 30 dB of the strongest, below 4 kHz.
    pub min_harmonics: usize,
    pub hangover_s: f64,
    pub min_segment_s: f64,
    pub speech_activity_s: f64,
    /// A segment starts where its sound rose this far above the noise floor, up to
    /// `max_pre_roll_s` before its first voiced frame (0 s: at the first voiced frame).
    pub onset_rise_db: f64,
    pub max_pre_roll_s: f64,
    /// Frames at most this far above the noise floor are not voice, and earshot is not asked
    /// (0 dB: only frames at or below the floor). webrtc always is: it adapts its noise model
    /// on every frame, and skipping them cost it 4 points of hit rate (`bench audio`, with the
    /// voicing check: 69.7 % → 65.9 %).
    pub quiet_margin_db: f64,
}

impl VadConfig {
    pub fn new(engine: VadEngine) -> Self {
        let threshold = 0.45;
        VadConfig {
            engine,
            sample_rate: 16_000,
            frame_s: match engine {
                VadEngine::Earshot => 0.016,
                VadEngine::Webrtc => 0.02,
            },
            threshold,
            continue_threshold: VadConfig::continue_threshold_for(threshold),
            webrtc_mode: 3,
            voicing_check: true,
            min_periodicity: 0.3,
            min_harmonics: 5,
            hangover_s: 0.3,
            min_segment_s: 0.12,
            speech_activity_s: 1.0,
            onset_rise_db: 6.0,
            max_pre_roll_s: 0.2,
            quiet_margin_db: 3.0,
        }
    }

    /// The default `continue_threshold` for a start `threshold`: 0.15 under it, as Silero's.
    pub fn continue_threshold_for(threshold: f32) -> f32 {
        (threshold - 0.15).max(0.0)
    }

    /// Checks the engine's constraints on rate and frame length.
    pub fn validate(&self) -> Result<(), String> {
        if self.sample_rate != 16_000 {
            return Err(format!(
                "the VAD runs on 16 kHz audio, not {} Hz",
                self.sample_rate
            ));
        }
        let ms = (self.frame_s * 1000.0).round() as u32;
        match self.engine {
            VadEngine::Earshot if ms != 16 => Err(format!(
                "earshot takes 16 ms frames (rate_hz = 62.5), not {ms} ms"
            )),
            VadEngine::Webrtc if ![10, 20, 30].contains(&ms) => Err(format!(
                "webrtc takes 10, 20 or 30 ms frames (rate_hz = 100, 50 or 33.3), not {ms} ms"
            )),
            _ if !(0.0..=self.threshold).contains(&self.continue_threshold) => Err(format!(
                "continue_threshold {} is not 0 to threshold ({})",
                self.continue_threshold, self.threshold
            )),
            _ if self.webrtc_mode > 3 => {
                Err(format!("webrtc_mode {} is not 0 to 3", self.webrtc_mode))
            }
            _ if !(self.onset_rise_db > 0.0 && self.onset_rise_db.is_finite()) => Err(format!(
                "onset_rise_db {} is not a positive number of dB",
                self.onset_rise_db
            )),
            _ if !(0.0..=self.onset_rise_db).contains(&self.quiet_margin_db) => Err(format!(
                "quiet_margin_db {} is not 0 to onset_rise_db ({} dB)",
                self.quiet_margin_db, self.onset_rise_db
            )),
            _ if !(0.0..=1.0).contains(&self.max_pre_roll_s) => Err(format!(
                "max_pre_roll_s {} is not 0 to 1 s",
                self.max_pre_roll_s
            )),
            _ => Ok(()),
        }
    }
}

/// The WebRTC VAD handle. The C state has no thread affinity; it is only ever used by one
/// thread at a time (the actor that owns it), so moving it between threads is sound.
struct WebrtcVad(webrtc_vad::Vad);

// SAFETY: see the type's comment: exclusive ownership, no thread-local state in libfvad.
unsafe impl Send for WebrtcVad {}

enum Engine {
    Earshot(Box<EarshotModel>),
    Webrtc(WebrtcVad, Vec<i16>),
}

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
struct EarshotModel {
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
    fn new() -> Self {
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
    fn predict(&mut self, frame: &[f32]) -> f32 {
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
}

/// What [`VoicingCheck::check`] found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Voicing {
    pub f0_hz: Option<f32>,
    pub periodicity: f32,
    pub harmonics: usize,
    pub voice: bool,
}

const VOICING_WINDOW: usize = 512;

impl VoicingCheck {
    pub fn new(sample_rate: u32, min_periodicity: f32, min_harmonics: usize) -> Self {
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
        }
    }

    /// `window` holds the last 32 ms of audio (shorter is zero-padded).
    pub fn check(&mut self, window: &[f32]) -> Voicing {
        let none = Voicing {
            f0_hz: None,
            periodicity: 0.0,
            harmonics: 0,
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
        let f0 = fs / period as f32;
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
        Voicing {
            f0_hz: Some(f0),
            periodicity: best,
            harmonics,
            voice: harmonics >= self.min_harmonics,
        }
    }
}

/// Turns per-frame verdicts into voiced segments.
#[derive(Clone, Debug)]
pub struct Segmenter {
    hangover_s: f64,
    min_segment_s: f64,
    speech_activity_s: f64,
    next_id: u64,
    state: SegState,
}

#[derive(Clone, Copy, Debug)]
enum SegState {
    Idle,
    Candidate {
        start: f64,
        voiced_s: f64,
        last_voiced: f64,
    },
    Active {
        id: u64,
        start: f64,
        last_voiced: f64,
    },
}

impl Segmenter {
    pub fn new(hangover_s: f64, min_segment_s: f64, speech_activity_s: f64) -> Self {
        Segmenter {
            hangover_s,
            min_segment_s,
            speech_activity_s,
            next_id: 1,
            state: SegState::Idle,
        }
    }

    /// Whether a confirmed segment is going on (in its hangover too).
    pub fn is_confirmed(&self) -> bool {
        matches!(self.state, SegState::Active { .. })
    }

    fn segment(&self, id: u64, start: f64, end: f64) -> VoicedSegment {
        let length_s = end - start;
        VoicedSegment {
            id,
            start,
            length_s,
            speech_activity: length_s > self.speech_activity_s,
        }
    }

    /// The verdict on the frame `[t, t_end)`; `onset` (at most `t`) is where the sound this
    /// frame belongs to began, where a segment it starts is dated from.
    pub fn push(&mut self, t: f64, t_end: f64, voiced: bool, onset: f64) -> VoiceActivity {
        let mut edge = SegmentEdge::None;
        let mut segment = None;
        self.state = match (self.state, voiced) {
            (SegState::Idle, false) => SegState::Idle,
            (SegState::Idle, true) => {
                self.confirm(onset.min(t), t_end - t, t_end, &mut edge, &mut segment)
            }
            (
                SegState::Candidate {
                    start, voiced_s, ..
                },
                true,
            ) => self.confirm(
                start,
                voiced_s + (t_end - t),
                t_end,
                &mut edge,
                &mut segment,
            ),
            (SegState::Candidate { last_voiced, .. }, false)
                if t_end - last_voiced > self.hangover_s =>
            {
                SegState::Idle
            }
            (s @ SegState::Candidate { .. }, false) => s,
            (SegState::Active { id, start, .. }, true) => {
                segment = Some(self.segment(id, start, t_end));
                SegState::Active {
                    id,
                    start,
                    last_voiced: t_end,
                }
            }
            (
                SegState::Active {
                    id,
                    start,
                    last_voiced,
                },
                false,
            ) => {
                segment = Some(self.segment(id, start, last_voiced));
                if t_end - last_voiced > self.hangover_s {
                    edge = SegmentEdge::Ended;
                    SegState::Idle
                } else {
                    SegState::Active {
                        id,
                        start,
                        last_voiced,
                    }
                }
            }
        };
        VoiceActivity {
            t,
            t_end,
            voiced,
            segment,
            edge,
        }
    }

    fn confirm(
        &mut self,
        start: f64,
        voiced_s: f64,
        t_end: f64,
        edge: &mut SegmentEdge,
        segment: &mut Option<VoicedSegment>,
    ) -> SegState {
        if voiced_s + 1e-9 < self.min_segment_s {
            return SegState::Candidate {
                start,
                voiced_s,
                last_voiced: t_end,
            };
        }
        let id = self.next_id;
        self.next_id += 1;
        *edge = SegmentEdge::Started;
        *segment = Some(self.segment(id, start, t_end));
        SegState::Active {
            id,
            start,
            last_voiced: t_end,
        }
    }
}

/// Where a sound began: frame energies against a tracked noise floor.
///
/// The VAD engine and the voicing check call a frame voice some frames into a word (a median of
/// 50 ms, up to 270 ms after a soft consonant, on the fixture voices), so a segment dated from
/// its first voiced frame starts late, and so does its first DOA. The onset is the first frame
/// of the run of frames, ending at the current one, that stand `rise` above the floor. The
/// floor follows the quietest frames: down at once, up by 3 dB a second, so speech does not
/// lift it.
#[derive(Clone, Debug)]
pub struct OnsetFinder {
    rise: f32,
    floor_rise_per_frame: f32,
    floor: Option<f32>,
    /// Start of the current loud run, if the current frame is loud.
    run_start: Option<f64>,
    max_pre_roll_s: f64,
}

impl OnsetFinder {
    pub fn new(rise_db: f64, max_pre_roll_s: f64, frame_s: f64) -> Self {
        OnsetFinder {
            rise: 10f32.powf(rise_db as f32 / 10.0),
            floor_rise_per_frame: 10f32.powf(0.3 * frame_s as f32),
            floor: None,
            run_start: None,
            max_pre_roll_s,
        }
    }

    /// The noise floor (mean power per sample) so far, once a frame has been seen.
    pub fn floor(&self) -> Option<f32> {
        self.floor
    }

    /// Takes the frame `[t, …)` of mean power `power`; returns where its sound began (`t` when
    /// the frame is not above the floor).
    pub fn push(&mut self, t: f64, power: f32) -> f64 {
        let floor = self.floor.get_or_insert(power);
        let loud = power > *floor * self.rise;
        *floor = if power < *floor {
            power
        } else {
            *floor * self.floor_rise_per_frame
        };
        self.run_start = if loud {
            Some(self.run_start.unwrap_or(t))
        } else {
            None
        };
        self.run_start
            .map_or(t, |start| start.max(t - self.max_pre_roll_s))
    }
}

pub struct VadCore {
    cfg: VadConfig,
    engine: Engine,
    voicing: VoicingCheck,
    /// The last 32 ms of mono audio, for the voicing check.
    recent: Vec<f32>,
    segmenter: Segmenter,
    onsets: OnsetFinder,
    frame_len: usize,
    mono: Vec<f32>,
    frame: Vec<f32>,
    /// Capture time of `mono[0]`.
    mono_t: f64,
    /// Last frame's engine score (earshot) or 0/1 (webrtc), and our check's verdict.
    pub last_score: f32,
    pub last_voicing: Option<Voicing>,
    /// `quiet_margin_db` as a power ratio, for the engine that skips quiet frames (earshot;
    /// webrtc sees every frame, see `quiet_margin_db`).
    quiet_ratio: Option<f32>,
}

impl VadCore {
    pub fn new(cfg: VadConfig) -> Result<Self, String> {
        cfg.validate()?;
        let frame_len = (cfg.frame_s * cfg.sample_rate as f64).round() as usize;
        let engine = match cfg.engine {
            VadEngine::Earshot => Engine::Earshot(Box::new(EarshotModel::new())),
            VadEngine::Webrtc => {
                let mode = match cfg.webrtc_mode {
                    0 => webrtc_vad::VadMode::Quality,
                    1 => webrtc_vad::VadMode::LowBitrate,
                    2 => webrtc_vad::VadMode::Aggressive,
                    _ => webrtc_vad::VadMode::VeryAggressive,
                };
                let vad = webrtc_vad::Vad::new_with_rate_and_mode(
                    webrtc_vad::SampleRate::Rate16kHz,
                    mode,
                );
                Engine::Webrtc(WebrtcVad(vad), vec![0; frame_len])
            }
        };
        Ok(VadCore {
            voicing: VoicingCheck::new(cfg.sample_rate, cfg.min_periodicity, cfg.min_harmonics),
            recent: vec![0.0; VOICING_WINDOW],
            segmenter: Segmenter::new(cfg.hangover_s, cfg.min_segment_s, cfg.speech_activity_s),
            onsets: OnsetFinder::new(cfg.onset_rise_db, cfg.max_pre_roll_s, cfg.frame_s),
            engine,
            frame_len,
            mono: Vec::with_capacity(frame_len * 4),
            frame: Vec::with_capacity(frame_len),
            mono_t: 0.0,
            last_score: 0.0,
            last_voicing: None,
            quiet_ratio: (cfg.engine == VadEngine::Earshot)
                .then(|| 10f32.powf(cfg.quiet_margin_db as f32 / 10.0)),
            cfg,
        })
    }

    pub fn frame_len(&self) -> usize {
        self.frame_len
    }

    /// One frame's verdict, before segmenting.
    pub fn classify(&mut self, frame: &[f32]) -> bool {
        let score = match &mut self.engine {
            Engine::Earshot(model) => model.predict(frame),
            Engine::Webrtc(v, pcm) => {
                for (dst, &s) in pcm.iter_mut().zip(frame) {
                    *dst = (s.clamp(-1.0, 1.0) * 32767.0) as i16;
                }
                match v.0.is_voice_segment(pcm) {
                    Ok(true) => 1.0,
                    _ => 0.0,
                }
            }
        };
        self.last_score = score;
        self.recent.drain(..frame.len().min(VOICING_WINDOW));
        self.recent
            .extend_from_slice(&frame[frame.len().saturating_sub(VOICING_WINDOW)..]);
        let threshold = if self.segmenter.is_confirmed() {
            self.cfg.continue_threshold
        } else {
            self.cfg.threshold
        };
        let voiced = score >= threshold;
        self.last_voicing = None;
        if voiced && self.cfg.voicing_check {
            let v = self.voicing.check(&self.recent);
            self.last_voicing = Some(v);
            v.voice
        } else {
            voiced
        }
    }

    /// Takes a block of planar audio (`channels[m][i]`) starting at capture time `t`, and
    /// appends the verdict of every frame it completes to `out`.
    pub fn push(&mut self, t: f64, channels: &[&[f32]], out: &mut Vec<VoiceActivity>) {
        let fs = self.cfg.sample_rate as f64;
        let expected = self.mono_t + self.mono.len() as f64 / fs;
        if self.mono.is_empty() || (t - expected).abs() > 0.5 / fs {
            // First block, or a gap (dropped blocks): start framing afresh at this block.
            self.mono.clear();
            self.mono_t = t;
        }
        let n = channels.iter().map(|c| c.len()).min().unwrap_or(0);
        let scale = 1.0 / channels.len().max(1) as f32;
        let from = self.mono.len();
        self.mono.resize(from + n, 0.0);
        // Channel by channel over slices: the per-sample sum across channels did not vectorise
        // and cost as much as the DOA.
        for c in channels {
            for (m, &x) in self.mono[from..].iter_mut().zip(*c) {
                *m += x;
            }
        }
        self.mono[from..].iter_mut().for_each(|m| *m *= scale);
        let mut consumed = 0;
        while self.mono.len() - consumed >= self.frame_len {
            let frame_t = self.mono_t + consumed as f64 / fs;
            let mut frame = std::mem::take(&mut self.frame);
            frame.clear();
            frame.extend_from_slice(&self.mono[consumed..consumed + self.frame_len]);
            let power = frame.iter().map(|x| x * x).sum::<f32>() / frame.len() as f32;
            // No voice stands within a few dB of the noise floor, so earshot is not asked
            // (about a fifth of the frames of a minute of turn-taking, by instruction counts).
            // Its recurrent state carries on from the last frame it saw: reset after each
            // skip instead, it found 69 % of the speech windows of `bench audio`, not 90 %.
            let quiet = self
                .quiet_ratio
                .zip(self.onsets.floor())
                .is_some_and(|(ratio, floor)| power <= floor * ratio);
            let voiced = !quiet && self.classify(&frame);
            let onset = self.onsets.push(frame_t, power);
            self.frame = frame;
            out.push(self.segmenter.push(
                frame_t,
                frame_t + self.frame_len as f64 / fs,
                voiced,
                onset,
            ));
            consumed += self.frame_len;
        }
        self.mono.drain(..consumed);
        self.mono_t += consumed as f64 / fs;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Frames of 10 ms from a string: '#' voiced, '.' not.
    fn run(pattern: &str) -> Vec<VoiceActivity> {
        let mut s = Segmenter::new(0.05, 0.03, 0.1);
        pattern
            .chars()
            .enumerate()
            .map(|(i, c)| {
                let t = i as f64 * 0.01;
                s.push(t, t + 0.01, c == '#', t)
            })
            .collect()
    }

    fn edges(v: &[VoiceActivity]) -> Vec<(usize, SegmentEdge)> {
        v.iter()
            .enumerate()
            .filter(|(_, a)| a.edge != SegmentEdge::None)
            .map(|(i, a)| (i, a.edge))
            .collect()
    }

    #[test]
    fn a_click_shorter_than_the_minimum_is_never_a_segment() {
        let v = run("..##........");
        assert!(edges(&v).is_empty());
        assert!(v.iter().all(|a| a.segment.is_none()));
    }

    #[test]
    fn a_segment_starts_once_confirmed_and_ends_after_the_hangover() {
        let v = run("..######.......");
        // Confirmed at the third voiced frame (30 ms); ends 6 frames after the last voiced one.
        assert_eq!(
            edges(&v),
            vec![(4, SegmentEdge::Started), (13, SegmentEdge::Ended)]
        );
        let seg = v[4].segment.unwrap();
        assert!((seg.start - 0.02).abs() < 1e-9);
        let end = v[13].segment.unwrap();
        assert!((end.length_s - 0.06).abs() < 1e-9, "{end:?}");
    }

    #[test]
    fn gaps_shorter_than_the_hangover_do_not_split_a_segment() {
        let v = run("####...####..####........");
        let e = edges(&v);
        assert_eq!(e.len(), 2);
        let ids: std::collections::BTreeSet<u64> =
            v.iter().filter_map(|a| a.segment.map(|s| s.id)).collect();
        assert_eq!(ids.len(), 1);
    }

    #[test]
    fn speech_activity_is_flagged_once_longer_than_its_threshold() {
        let v = run("##############......");
        assert!(!v[8].segment.unwrap().speech_activity);
        assert!(v[12].segment.unwrap().speech_activity);
    }

    #[test]
    fn a_segment_is_dated_from_the_onset_of_its_sound() {
        let mut s = Segmenter::new(0.05, 0.03, 0.1);
        assert!(s.push(0.00, 0.01, false, 0.00).segment.is_none());
        s.push(0.01, 0.02, true, 0.005);
        s.push(0.02, 0.03, true, 0.005);
        let v = s.push(0.03, 0.04, true, 0.005);
        assert_eq!(v.edge, SegmentEdge::Started);
        assert_eq!(v.segment.unwrap().start, 0.005);
    }

    /// Onsets found over frames of 10 ms with these powers in dB (noise floor at 0 dB).
    fn onsets(powers_db: &[f32], max_pre_roll_s: f64) -> Vec<f64> {
        let mut f = OnsetFinder::new(6.0, max_pre_roll_s, 0.01);
        powers_db
            .iter()
            .enumerate()
            .map(|(i, db)| f.push(i as f64 * 0.01, 10f32.powf(db / 10.0)))
            .map(|t| (t * 100.0).round() / 100.0)
            .collect()
    }

    #[test]
    fn the_onset_is_where_the_sound_rose_above_the_floor() {
        let o = onsets(&[0.0, 1.0, 0.0, 10.0, 20.0, 25.0, 0.0, 12.0], 1.0);
        assert_eq!(o, vec![0.0, 0.01, 0.02, 0.03, 0.03, 0.03, 0.06, 0.07]);
    }

    #[test]
    fn the_onset_is_at_most_the_pre_roll_back() {
        let o = onsets(&[0.0, 20.0, 20.0, 20.0, 20.0, 20.0], 0.02);
        assert_eq!(o, vec![0.0, 0.01, 0.01, 0.01, 0.02, 0.03]);
    }

    #[test]
    fn the_floor_follows_a_quieter_room_at_once_and_a_louder_one_slowly() {
        // The room falls 20 dB quieter: the old level is now a sound.
        let o = onsets(&[20.0, 0.0, 20.0], 1.0);
        assert_eq!(o[2], 0.02);
        // The room turns 10 dB louder for good (a fan starts): a sound at first, then, once
        // the floor has risen 3 dB a second to within 6 dB of it (after about 1.3 s), not.
        let mut p = vec![0.0];
        p.extend(std::iter::repeat_n(10.0, 300));
        let o = onsets(&p, 1.0);
        assert_eq!((o[1], o[100]), (0.01, 0.01));
        assert_eq!((o[200], o[300]), (2.0, 3.0));
    }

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
        let mut c = VoicingCheck::new(16000, 0.3, 5);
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
        let mut c = VoicingCheck::new(16000, 0.3, 5);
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

    #[test]
    fn engines_refuse_frame_lengths_they_cannot_take() {
        let mut c = VadConfig::new(VadEngine::Earshot);
        c.frame_s = 0.02;
        assert!(c.validate().unwrap_err().contains("16 ms"));
        let mut w = VadConfig::new(VadEngine::Webrtc);
        w.frame_s = 0.016;
        assert!(w.validate().unwrap_err().contains("10, 20 or 30 ms"));
    }

    /// Per frame of the fixture voices: (a segment was confirmed before it, its score,
    /// its verdict).
    fn verdicts(cfg: VadConfig) -> Vec<(bool, f32, bool)> {
        let speech = crate::fixtures::clips("speech").expect("speech fixtures");
        let mut out = Vec::new();
        for (_, clip) in &speech {
            let mut vad = VadCore::new(cfg.clone()).expect("valid config");
            let mut activity = Vec::new();
            for (i, frame) in clip.chunks_exact(vad.frame_len()).enumerate() {
                let confirmed = vad.segmenter.is_confirmed();
                // A frame at the noise floor is not scored; it must not keep the last score.
                vad.last_score = 0.0;
                activity.clear();
                vad.push(i as f64 * cfg.frame_s, &[frame], &mut activity);
                out.push((confirmed, vad.last_score, activity[0].voiced));
            }
        }
        out
    }

    #[test]
    fn a_segment_starts_at_the_threshold_and_goes_on_at_the_lower_one() {
        let cfg = VadConfig::new(VadEngine::Earshot);
        let (start, go_on) = (cfg.threshold, cfg.continue_threshold);
        let frames = verdicts(cfg.clone());
        let between = |&&(_, score, voiced): &&(bool, f32, bool)| voiced && score < start;
        // Frames under the threshold are voice only inside a confirmed segment, and never
        // under the lower threshold.
        assert!(frames.iter().filter(between).all(|f| f.0 && f.1 >= go_on));
        let carried = frames.iter().filter(between).count();
        assert!(carried >= 10, "{carried} frames carried a segment on");
        // With one threshold, no frame under it is voice.
        let strict = verdicts(VadConfig {
            continue_threshold: start,
            ..cfg
        });
        assert_eq!(strict.iter().filter(between).count(), 0);
    }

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
