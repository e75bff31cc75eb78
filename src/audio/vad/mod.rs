//! Voice activity: which frames hold a human voice, and the voiced segments they make.
//!
//! A [`VadCore`] mixes the array to mono (raised by `input_gain_db`, any DC offset taken out),
//! cuts it into the engine's frames, asks the engine for a verdict per frame, and runs the
//! [`Segmenter`]: a segment is confirmed once it holds `min_segment_s` of voiced frames (clicks
//! never are), goes on at a lower engine score than it took to start (`continue_threshold`),
//! lasts through gaps shorter than `hangover_s`, and is speech activity once longer than
//! `speech_activity_s` (docs/design.md section 4).
//!
//! Engines, compared in `avatar bench audio` on labelled speech and non-speech sounds:
//! - `earshot`: a small neural VAD in pure Rust (16 ms frames);
//! - `webrtc`: the WebRTC VAD (Gaussian mixtures; 10, 20 or 30 ms frames) through `webrtc-vad`;
//! - either combined with our voicing check ([`VoicingCheck`]): a 70-400 Hz pitch with a
//!   harmonic series, which beeps, dual tones and chimes (taken for voice by both engines) lack;
//! - and with Silero's VAD as a second opinion ([`SileroVad`]), which instrument notes and
//!   chords (voiced, harmonic, and taken for voice by all of the above) do not pass.

mod earshot_model;
mod motion;
mod segmenter;
mod silero;
mod voicing;

pub use motion::SpectralMotion;
pub use segmenter::{OnsetFinder, Segmenter};
pub use silero::{SileroVad, default_model_path as default_silero_model};
use voicing::VOICING_WINDOW;
pub use voicing::{Voicing, VoicingCheck};

use crate::messages::VoiceActivity;
use earshot_model::EarshotModel;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum VadEngine {
    Earshot,
    Webrtc,
}

/// How long Silero's word that it heard speech stands for the frames after it: about the voiced
/// time a segment takes to be confirmed and its first DOA to form.
const SILERO_VOUCH_S: f64 = 0.5;

/// Silero's VAD as a second opinion on a segment's start: until a segment is confirmed, a frame
/// is voice only if, within the last `SILERO_VOUCH_S`, Silero scored at least `threshold` (its
/// authors' default, 0.5, not tuned here) for `min_heard_s`, or `alone_threshold` once.
#[derive(Clone, Debug, PartialEq)]
pub struct SileroConfig {
    pub model_path: std::path::PathBuf,
    pub threshold: f32,
    /// How long, of the last `SILERO_VOUCH_S`, Silero must have scored `threshold` (counted in
    /// the engine's frames: earshot's 16 ms are two to each of Silero's 32-ms chunks). A single
    /// chunk let harmonic sounds it wavers on (organs, synth sweeps, chimes) start segments; a
    /// voice keeps scoring. 0.128 s (8 of earshot's frames) was chosen on the development part of the hearing corpus: development
    /// non-speech alone 1.29 / 0.37 / 0.87 → 0.81 / 0.14 / 0.19 DOAs a minute (once, repeated,
    /// on-off), development voices' windows with a DOA at SNR ≥ 10 at least 95.5 % in every
    /// room (docs/benchmarks.md, "Silero's word, heard for longer").
    pub min_heard_s: f64,
    /// A score this high vouches by itself: a word alone in a reverberant room may score
    /// `threshold` too briefly for `min_heard_s` (without it, the development voices at
    /// RT60 1.0 / SNR 20 had a DOA in 86.7 % of their speech windows, not 98.4 %).
    pub alone_threshold: f32,
    /// A score this high stands in for the spectral motion test (`min_motion_db`) on the
    /// frame it is given for. A word that glides into its vowel ("rear", "well", "yes") moves
    /// the spectrum less than the test asks, so its segment began a word late; Silero is sure
    /// of such words. 0.9 was chosen on the development part of the hearing corpus, where it
    /// let no more non-speech start a segment and 0.8 did (docs/benchmarks.md).
    pub sure_threshold: f32,
}

impl Default for SileroConfig {
    fn default() -> Self {
        SileroConfig {
            model_path: default_silero_model(),
            threshold: 0.5,
            min_heard_s: 0.128,
            alone_threshold: 0.8,
            sure_threshold: 0.9,
        }
    }
}

/// The level a talker 1-2 m from the array reaches it at in the simulated room, dBFS (a dry
/// voice's RMS over the image-source model's 4πd): the level the meeting's `input_gain_db` was
/// chosen for.
pub const SIMULATED_TALKER_DBFS: f64 = -45.0;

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
    /// Voicing check: least power at the harmonics over power between them, dB: broadband
    /// noise of any colour has 0, a voice 4-15 (less for a low voice in a reverberant room).
    pub min_contrast_db: f32,
    /// Least spectral motion (`SpectralMotion`: band levels against 48 ms before, averaged over
    /// 160 ms) for a frame to start a segment, dB per band. Held notes, chords and tones move
    /// under 2; speech 3-6, less in reverberant rooms. 3 on the development part of the hearing
    /// corpus, in a quick setting (one room and place per sound, repeated bursts): DOAs on
    /// non-speech 6.1 → 1.8 a minute, voiced speech windows 86 → 80 % (4: 0.4 a minute, 32 %).
    /// `bench audio` has the figures of both parts (docs/benchmarks.md).
    pub min_motion_db: f32,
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
    /// Gain on the mono mix before every test, dB. earshot's and Silero's scores depend on
    /// the input's level, not only on its shape, and a talker 1-2 m from the array reaches it
    /// at about -45 dBFS in the simulated room (a real array's level depends on its
    /// preamplifier); both engines hear such a voice better 20 dB up (docs/benchmarks.md,
    /// "The input's level"), which `pipelines/meeting.toml` sets. The other tests compare
    /// levels and do not care. 0 dB by default: the paper's pipeline has no such gain.
    pub input_gain_db: f32,
    /// Silero's second opinion, if asked for (`pipelines/meeting.toml` does).
    pub silero: Option<SileroConfig>,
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
            min_motion_db: 3.0,
            min_contrast_db: 3.0,
            hangover_s: 0.3,
            min_segment_s: 0.12,
            speech_activity_s: 1.0,
            onset_rise_db: 6.0,
            max_pre_roll_s: 0.2,
            quiet_margin_db: 3.0,
            input_gain_db: 0.0,
            silero: None,
        }
    }

    /// The VAD of `pipelines/meeting.toml`: earshot, the voicing check and Silero, 20 dB up.
    pub fn meeting() -> Self {
        VadConfig {
            input_gain_db: 20.0,
            silero: Some(SileroConfig::default()),
            ..VadConfig::new(VadEngine::Earshot)
        }
    }

    /// The `input_gain_db` that brings voices arriving at `voice_dbfs` where the meeting's gain
    /// brings the simulated talker, within the range `validate` allows: how a real array's
    /// level is matched (`avatar doa` measures it).
    pub fn input_gain_for(voice_dbfs: f64) -> f32 {
        let meeting = VadConfig::meeting().input_gain_db as f64;
        (meeting + SIMULATED_TALKER_DBFS - voice_dbfs).clamp(-40.0, 60.0) as f32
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
            _ if !(-40.0..=60.0).contains(&self.input_gain_db) => Err(format!(
                "input_gain_db {} is not -40 to 60 dB",
                self.input_gain_db
            )),
            _ if !(0.0..=1.0).contains(&self.max_pre_roll_s) => Err(format!(
                "max_pre_roll_s {} is not 0 to 1 s",
                self.max_pre_roll_s
            )),
            _ => match &self.silero {
                Some(s) if !(0.15..=1.0).contains(&s.threshold) => {
                    Err(format!("silero_threshold {} is not 0.15 to 1", s.threshold))
                }
                Some(s) if !(s.threshold..=1.0).contains(&s.sure_threshold) => Err(format!(
                    "silero_sure_threshold {} is not silero_threshold ({}) to 1",
                    s.sure_threshold, s.threshold
                )),
                Some(s) if !(s.threshold..=1.0).contains(&s.alone_threshold) => Err(format!(
                    "silero_alone_threshold {} is not silero_threshold ({}) to 1",
                    s.alone_threshold, s.threshold
                )),
                Some(s) if !(0.0..=SILERO_VOUCH_S).contains(&s.min_heard_s) => Err(format!(
                    "silero_min_heard_s {} is not 0 to {SILERO_VOUCH_S} s",
                    s.min_heard_s
                )),
                _ => Ok(()),
            },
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

/// Takes a constant offset out of the mono mix: a capture device's DC offset is not sound, but
/// it adds to every frame's power, which the noise floor, the quiet test and the onset finder
/// read, and a voice over a large offset stood too close to that floor to be asked about
/// (docs/benchmarks.md, "A voice over a DC offset"). A one-pole high-pass at about 20 Hz,
/// below any voice's pitch.
struct DcBlocker {
    pole: f32,
    last_in: f32,
    last_out: f32,
}

impl DcBlocker {
    const CUTOFF_HZ: f32 = 20.0;

    fn new(sample_rate: u32) -> Self {
        DcBlocker {
            pole: 1.0 - std::f32::consts::TAU * Self::CUTOFF_HZ / sample_rate as f32,
            last_in: 0.0,
            last_out: 0.0,
        }
    }

    fn reset(&mut self) {
        self.last_in = 0.0;
        self.last_out = 0.0;
    }

    fn apply(&mut self, x: &mut [f32]) {
        for v in x {
            let out = *v - self.last_in + self.pole * self.last_out;
            self.last_in = *v;
            self.last_out = out;
            *v = out;
        }
    }
}

pub struct VadCore {
    cfg: VadConfig,
    engine: Engine,
    voicing: VoicingCheck,
    motion: SpectralMotion,
    silero: Option<SileroVad>,
    /// The last 32 ms of mono audio, for the voicing check.
    recent: Vec<f32>,
    segmenter: Segmenter,
    onsets: OnsetFinder,
    frame_len: usize,
    mono: Vec<f32>,
    /// `input_gain_db` as a factor, computed once.
    mix_gain: f32,
    dc_blocker: DcBlocker,
    frame: Vec<f32>,
    /// Capture time of `mono[0]`.
    mono_t: f64,
    /// Last frame's engine score (earshot) or 0/1 (webrtc), and our check's verdict.
    pub last_score: f32,
    pub last_voicing: Option<Voicing>,
    /// The frames of the last `SILERO_VOUCH_S` in which Silero's probability passed its
    /// threshold: their times and probabilities.
    silero_heard: std::collections::VecDeque<(f64, f32)>,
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
            voicing: VoicingCheck::new(
                cfg.sample_rate,
                cfg.min_periodicity,
                cfg.min_harmonics,
                cfg.min_contrast_db,
            ),
            motion: SpectralMotion::new(cfg.sample_rate, cfg.frame_s),
            silero: match &cfg.silero {
                Some(s) => Some(SileroVad::load(&s.model_path)?),
                None => None,
            },
            recent: vec![0.0; VOICING_WINDOW],
            segmenter: Segmenter::new(cfg.hangover_s, cfg.min_segment_s, cfg.speech_activity_s),
            onsets: OnsetFinder::new(cfg.onset_rise_db, cfg.max_pre_roll_s, cfg.frame_s),
            engine,
            frame_len,
            mono: Vec::with_capacity(frame_len * 4),
            mix_gain: 10f32.powf(cfg.input_gain_db / 20.0),
            dc_blocker: DcBlocker::new(cfg.sample_rate),
            frame: Vec::with_capacity(frame_len),
            mono_t: 0.0,
            last_score: 0.0,
            last_voicing: None,
            silero_heard: std::collections::VecDeque::new(),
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
            self.dc_blocker.reset();
        }
        let n = channels.iter().map(|c| c.len()).min().unwrap_or(0);
        let scale = self.mix_gain / channels.len().max(1) as f32;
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
        self.dc_blocker.apply(&mut self.mono[from..]);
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
            self.recent.drain(..frame.len().min(VOICING_WINDOW));
            self.recent
                .extend_from_slice(&frame[frame.len().saturating_sub(VOICING_WINDOW)..]);
            self.motion.push(&self.recent, quiet);
            // Silero hears every frame: its recurrent state must follow the sound, quiet or not.
            // It vouches for a segment's start, as the motion test does: a voice in a
            // reverberant room scores under its threshold in many chunks, and asking it of every
            // frame cost such voices most of their DOAs.
            let mut silero_sure = false;
            let mut silero_vouches = true;
            if let (Some(vad), Some(c)) = (&mut self.silero, &self.cfg.silero) {
                let p = vad.push(&frame);
                if p >= c.threshold {
                    self.silero_heard.push_back((frame_t, p));
                }
                while self
                    .silero_heard
                    .front()
                    .is_some_and(|&(heard, _)| frame_t - heard > SILERO_VOUCH_S)
                {
                    self.silero_heard.pop_front();
                }
                silero_sure = p >= c.sure_threshold;
                let heard_s = self.silero_heard.len() as f64 * self.cfg.frame_s;
                silero_vouches = heard_s >= c.min_heard_s - 1e-9
                    || self
                        .silero_heard
                        .iter()
                        .any(|&(_, p)| p >= c.alone_threshold);
            }
            // A segment starts only where the spectrum moves as speech does, or where Silero is
            // sure of a voice; once it is confirmed, a voice's held vowels and pauses must not
            // end it.
            let moving = self.segmenter.is_confirmed()
                || silero_sure
                || self
                    .motion
                    .recent_db()
                    .is_some_and(|m| m >= self.cfg.min_motion_db);
            let vouched = silero_vouches || self.segmenter.is_confirmed();
            let voiced = !quiet && self.classify(&frame) && moving && vouched;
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

    #[test]
    fn engines_refuse_frame_lengths_they_cannot_take() {
        let mut c = VadConfig::new(VadEngine::Earshot);
        c.frame_s = 0.02;
        assert!(c.validate().unwrap_err().contains("16 ms"));
        let mut w = VadConfig::new(VadEngine::Webrtc);
        w.frame_s = 0.016;
        assert!(w.validate().unwrap_err().contains("10, 20 or 30 ms"));
    }

    #[test]
    fn silero_settings_out_of_range_are_refused_by_name() {
        let with = |s: SileroConfig| VadConfig {
            silero: Some(s),
            ..VadConfig::meeting()
        };
        let d = SileroConfig::default();
        for (cfg, name) in [
            (
                with(SileroConfig {
                    alone_threshold: 0.3,
                    ..d.clone()
                }),
                "silero_alone_threshold 0.3",
            ),
            (
                with(SileroConfig {
                    min_heard_s: 0.6,
                    ..d.clone()
                }),
                "silero_min_heard_s 0.6",
            ),
            (
                with(SileroConfig {
                    sure_threshold: 0.4,
                    ..d.clone()
                }),
                "silero_sure_threshold 0.4",
            ),
        ] {
            let e = cfg.validate().unwrap_err();
            assert!(e.starts_with(name), "{e}");
        }
        assert_eq!(with(d).validate(), Ok(()));
    }

    fn rms(x: &[f32]) -> f32 {
        (x.iter().map(|v| v * v).sum::<f32>() / x.len().max(1) as f32).sqrt()
    }

    /// The names of the clips in which the VAD confirms a segment, each clip played dry three
    /// times with a second of silence around it, at the level a talker 1 m away reaches the
    /// array in the simulated room (RMS 0.0056, about -45 dBFS).
    fn clips_heard_as_voice(cfg: &VadConfig, clips: &[(String, Vec<f32>)]) -> Vec<String> {
        let silence = vec![0.0f32; 16_000];
        clips
            .iter()
            .filter(|(_, clip)| {
                let rms = rms(clip);
                let level = 0.0056 / rms.max(1e-9);
                let played: Vec<f32> = (0..3)
                    .flat_map(|_| silence.iter().chain(clip))
                    .chain(&silence)
                    .map(|x| x * level)
                    .collect();
                crate::audio::offline::voice_activity(cfg, &[played])
                    .expect("valid config")
                    .iter()
                    .any(|a| a.segment.is_some())
            })
            .map(|(name, _)| name.clone())
            .collect()
    }

    #[test]
    fn a_devices_dc_offset_costs_a_quiet_voice_none_of_its_voiced_frames() {
        // A quiet voice (RMS 0.01) in faint noise, as the array hears a talker across the
        // room, under an offset three times its RMS, as a capture device may add.
        let mut rng = crate::sim::room::Rng::new(3);
        let voices = crate::fixtures::clips("speech").expect("speech fixtures");
        for (name, clip) in voices.iter().take(3) {
            let rms = rms(clip);
            let played: Vec<f32> = std::iter::repeat_n(0.0, 16_000)
                .chain(clip.iter().map(|x| 0.01 * x / rms))
                .chain(std::iter::repeat_n(0.0, 16_000))
                .map(|x| x + 3e-4 * rng.normal() as f32)
                .collect();
            let voiced = |offset: f32| {
                let heard: Vec<f32> = played.iter().map(|x| x + offset).collect();
                crate::audio::offline::voice_activity(&VadConfig::meeting(), &[heard])
                    .expect("valid config")
                    .iter()
                    .filter(|a| a.voiced)
                    .count()
            };
            let (clean, offset) = (voiced(0.0), voiced(0.03));
            assert!(
                clean > 20,
                "{name}: {clean} voiced frames without an offset"
            );
            assert!(
                offset * 10 >= clean * 9,
                "{name}: {offset} voiced frames over the offset, {clean} without"
            );
        }
    }

    #[test]
    fn a_talker_across_a_reverberant_room_is_heard_at_the_level_the_array_gives() {
        // Development telephone voices 1-2 m away in a room of RT60 1.0 s at SNR 10, at the
        // array's level (about -45 dBFS): the share of their speech frames in a segment, with
        // the input gain and without it.
        let g = crate::audio::geometry::ArrayGeometry::preset("respeaker4").expect("preset");
        let room = crate::sim::room::Room::new([6.0, 5.0, 3.0], 1.0, 16_000);
        let voices = crate::fixtures::corpus("corpus/speech", crate::fixtures::Part::Development)
            .expect("hearing corpus fetched by setup");
        let mut rng = crate::sim::room::Rng::new(11);
        let scenes: Vec<_> = (0..8)
            .map(|_| crate::bench::audio::scene(&room, &g, &voices, 1, 10.0, &mut rng))
            .collect();
        let heard = |cfg: &VadConfig| {
            let (mut speech, mut voiced) = (0, 0);
            for sc in &scenes {
                let active = crate::bench::audio::active_frames(&sc.truth[0].0);
                let verdicts = crate::audio::offline::voice_activity(cfg, &sc.mics).expect("valid");
                for v in &verdicts {
                    if active.get((v.t * 16_000.0) as usize / 256) == Some(&true) {
                        speech += 1;
                        voiced += usize::from(v.segment.is_some());
                    }
                }
            }
            voiced as f64 / speech.max(1) as f64
        };
        let with_gain = heard(&VadConfig::meeting());
        let without = heard(&VadConfig {
            input_gain_db: 0.0,
            ..VadConfig::meeting()
        });
        assert!(
            with_gain >= 0.75 && with_gain >= without + 0.15,
            "speech frames in a segment: {with_gain:.2} with the gain, {without:.2} without"
        );
    }

    #[test]
    fn silero_keeps_every_fixture_voice_and_drops_most_instrument_notes_the_other_tests_pass() {
        let voices = crate::fixtures::clips("speech").expect("speech fixtures");
        let meeting = VadConfig::meeting();
        assert_eq!(clips_heard_as_voice(&meeting, &voices).len(), voices.len());
        // Instrument notes of the development part (held, harmonic, voiced: the kind earshot
        // and the voicing check take for voice).
        let instruments: Vec<(String, Vec<f32>)> =
            crate::fixtures::corpus("corpus/nonspeech", crate::fixtures::Part::Development)
                .expect("hearing corpus")
                .into_iter()
                .filter(|(n, _)| {
                    ["organ", "piano", "strings", "guitar", "synth", "trumpet"]
                        .iter()
                        .any(|i| n.contains(i))
                })
                .collect();
        let without = clips_heard_as_voice(
            &VadConfig {
                silero: None,
                ..VadConfig::meeting()
            },
            &instruments,
        );
        let with = clips_heard_as_voice(&meeting, &instruments);
        assert!(without.len() >= 5, "only {without:?} pass without Silero");
        assert!(
            with.len() * 3 <= without.len(),
            "with Silero {with:?} of {without:?}"
        );
    }

    #[test]
    fn silero_must_hear_a_voice_for_longer_than_the_single_chunk_it_wavers_on_sounds_with() {
        // Every development non-speech recording. The fixture voices are all still heard with
        // the meeting's VAD (the test above).
        let sounds =
            crate::fixtures::corpus("corpus/nonspeech", crate::fixtures::Part::Development)
                .expect("hearing corpus");
        let one_chunk = VadConfig {
            silero: Some(SileroConfig {
                alone_threshold: 0.5,
                ..SileroConfig::default()
            }),
            ..VadConfig::meeting()
        };
        let on_one_chunk = clips_heard_as_voice(&one_chunk, &sounds);
        let heard = clips_heard_as_voice(&VadConfig::meeting(), &sounds);
        assert!(
            on_one_chunk.len() >= 6,
            "only {on_one_chunk:?} pass on one chunk"
        );
        assert!(
            heard.len() * 2 <= on_one_chunk.len(),
            "{heard:?} still pass, of {on_one_chunk:?}"
        );
    }

    #[test]
    fn a_word_that_glides_into_its_vowel_starts_its_segment_where_silero_is_sure_of_it() {
        // "Rear ... right": the /r/ glides into the vowel, moving the spectrum less than the
        // motion test asks; the second word starts about 0.9 s later.
        let rear = crate::fixtures::voice_clips("alsa_rear_right").expect("speech fixtures");
        let clip = &rear[0];
        let frame = 160;
        let loud = |x: &[f32]| x.iter().map(|v| v * v).sum::<f32>() / x.len() as f32 > 1e-4;
        let frames: Vec<bool> = clip.chunks_exact(frame).map(loud).collect();
        let word_at = frames.iter().position(|&l| l).expect("a word");
        let gap_at = word_at + frames[word_at..].iter().position(|&l| !l).expect("a gap");
        let second_at = gap_at + frames[gap_at..].iter().position(|&l| l).expect("a word");
        let (word_at, second_at) = (word_at * frame, second_at * frame);
        let lead = vec![0.0f32; 16_000];
        let noise = crate::audio::testing::white_noise(lead.len() + clip.len(), 7);
        let played: Vec<f32> = lead
            .iter()
            .chain(clip)
            .zip(&noise)
            .map(|(x, n)| x + 3e-4 * n)
            .collect();
        let first_start = |cfg: &VadConfig| {
            crate::audio::offline::voice_activity(cfg, std::slice::from_ref(&played))
                .expect("valid config")
                .iter()
                .find_map(|a| a.segment)
                .map(|s| s.start)
                .expect("a segment")
        };
        let word_s = (lead.len() + word_at) as f64 / 16_000.0;
        let second_s = (lead.len() + second_at) as f64 / 16_000.0;
        assert!(second_s - word_s > 0.6, "words at {word_s} and {second_s}");
        let mut unsure = VadConfig::meeting();
        if let Some(s) = &mut unsure.silero {
            s.sure_threshold = 1.0;
        }
        let (sure, without) = (first_start(&VadConfig::meeting()), first_start(&unsure));
        assert!(
            (sure - word_s).abs() < 0.15,
            "segment from {sure} s, the word at {word_s} s"
        );
        // Without Silero's word, the motion test lets the segment start only at the second.
        assert!(
            (without - second_s).abs() < 0.15,
            "{without} s, not the second word's"
        );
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
}
