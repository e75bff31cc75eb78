//! When to estimate a direction, over which audio, and in which frame (docs/design.md section 4).
//!
//! [`TdoaCore`] keeps the last seconds of array audio, the VAD's frame verdicts and the base's
//! headings, all by capture time, so it gives the same estimates whatever order its three inputs
//! arrive in. A voiced segment gets its first estimate once it has lasted `min_voiced_s` (over
//! the whole segment so far), then one every `update_s` while it continues (over the audio since
//! the last; with too little direct sound, over more of the segment before it, see
//! [`DoaConfig::look_back_s`]). A window in which the base turned fast is of no use to the
//! rules, so once the base has been slow for `min_voiced_s` after a fast turn since the last
//! estimate's window began (the turn may end inside it), the audio since is estimated at once
//! (as the headings received by then tell it; on simulated time their order is fixed), or, if
//! a pause left it too few voiced frames, as soon as it has enough. So is the audio after a
//! pause of `estimate_after_pause_s` inside a segment, once it has lasted `min_voiced_s`: the
//! hangover carries one segment across a person's answer to another.
//! Every STFT frame from the segment's start to its last voiced frame enters an estimate (the
//! hangover after it does not): consonants are broadband onsets, the best frames for direction,
//! and onset weighting discounts the room's decay. The robot-frame azimuth is turned into the
//! room frame with the heading at the window's middle; a window during which the robot turned
//! faster than `max_listen_rate_dps` is marked `while_turning`.
//!
//! The robot's own loudspeaker is a talker too. When the audio carries what it played (the
//! array's playback loopback) and [`TdoaConfig::loudspeaker`] says where it is, a DOA within the
//! gate of its direction while it played, or during the room's decay after, is held back
//! ([`TdoaCore::take_from_loudspeaker`]) instead of sent on; so is one from elsewhere with too
//! weak a peak to be a talker rather than the loudspeaker's reverberation (section 11). The
//! same holds for an estimate's second source; when the gate claims the strongest and not the
//! second, the second (a talker over the remote attendee's voice) is sent on in its place.
//!
//! Before that, where an estimate has a second source, [`VoiceBeams`] asks Silero which of the
//! two directions carries the voice, from beams over the window's audio; if it is the second,
//! the two change places (a harmonic sound under a person speaking can win the estimator's
//! voice map, docs/design.md section 3).

use super::doa::{DoaConfig, DoaEstimator, DoaMethod};
use super::geometry::ArrayGeometry;
use super::voice_beams::{VoiceBeams, VoiceBeamsConfig};
use crate::angles::{lerp_angle, wrap_360};
use crate::messages::{AudioFrame, DoaEstimate, Heading, SecondDoa, VoiceActivity};
use std::collections::VecDeque;

#[derive(Clone, Debug, PartialEq)]
pub struct TdoaConfig {
    pub doa: DoaConfig,
    pub min_voiced_s: f64,
    pub update_s: f64,
    /// Longest stretch of audio one estimate looks at.
    pub max_window_s: f64,
    pub max_listen_rate_dps: f64,
    /// Once the base has been slow for `min_voiced_s` after turning fast, estimate the audio
    /// since at once rather than `update_s` after the last estimate (the paper's pipeline waits).
    pub estimate_after_turn: bool,
    /// Where a segment's voice resumes after a pause at least this long (the hangover bridges
    /// one person's answer to another), the audio since is estimated once it has lasted
    /// `min_voiced_s`, rather than `update_s` after the last estimate. `None`: the paper's
    /// pipeline, one estimate a second. 0.25 s on the development meetings: 0.15 s (the pause
    /// between one person's phrases there) made more needless turns (docs/benchmarks.md).
    pub estimate_after_pause_s: Option<f64>,
    /// How much audio, VAD and heading history is kept.
    pub history_s: f64,
    /// Least share of voiced VAD frames in a window for it to get an estimate. A ringing phone
    /// keeps a segment alive on a few voice-like frames bridged by the hangover (about 0.2 of
    /// them voiced); speech is 0.5-0.8 voiced.
    pub min_voiced_fraction: f64,
    pub loudspeaker: Option<LoudspeakerGate>,
    /// Where an estimate has a second source, Silero on a beam toward each decides which comes
    /// first ([`crate::audio::voice_beams`]).
    pub voice_beams: Option<VoiceBeamsConfig>,
}

/// Where the robot's loudspeaker is, and which DOAs are its.
#[derive(Clone, Debug, PartialEq)]
pub struct LoudspeakerGate {
    /// Robot frame.
    pub azimuth_deg: f64,
    /// A DOA this close to it is the loudspeaker's.
    pub half_width_deg: f64,
    /// How long after the loudspeaker stops the room still carries its sound.
    pub tail_s: f64,
    /// While it plays, a DOA from elsewhere needs this steered response (0-1): what echo
    /// cancellation leaves of it is the room's reverberation, which points nowhere in
    /// particular, where a talker in the room gives a sharp peak.
    pub min_confidence: f64,
}

impl LoudspeakerGate {
    /// Whether a source heard while the loudspeaker played is its.
    pub fn claims(&self, robot_azimuth_deg: f64, confidence: f64) -> bool {
        crate::angles::wrap_delta(robot_azimuth_deg, self.azimuth_deg).abs() <= self.half_width_deg
            || confidence < self.min_confidence
    }
}

/// A reference block louder than this (-50 dBFS RMS) means the loudspeaker is playing.
const PLAYING_RMS: f32 = 3e-3;

impl TdoaConfig {
    pub fn new(doa: DoaConfig) -> Self {
        TdoaConfig {
            min_voiced_s: 0.3,
            update_s: 1.0,
            max_window_s: 1.0,
            max_listen_rate_dps: 20.0,
            estimate_after_turn: true,
            estimate_after_pause_s: Some(0.25),
            history_s: 4.0,
            min_voiced_fraction: 0.35,
            loudspeaker: None,
            voice_beams: (doa.method == DoaMethod::Srp && doa.second_source.is_some())
                .then(VoiceBeamsConfig::default),
            doa,
        }
    }
}

/// A window waiting for its audio.
#[derive(Clone, Copy, Debug)]
struct Request {
    t0: f64,
    t1: f64,
    segment_id: u64,
    segment_start: f64,
    speech_activity: bool,
}

#[derive(Clone, Copy, Debug)]
struct Track {
    segment_id: u64,
    /// Start and end of the audio the last estimate covered, once there was one.
    covered: Option<(f64, f64)>,
    /// Where its last pause of `estimate_after_pause_s` began, and where its voice resumed.
    resumed: Option<(f64, f64)>,
}

pub struct TdoaCore {
    cfg: TdoaConfig,
    estimator: DoaEstimator,
    fs: f64,
    /// Per-channel audio history and the capture time of its first sample. Plain vectors,
    /// trimmed once they hold twice the history, so STFT frames are slices of them and each
    /// sample is moved about once (trimmed by quarters, it was moved four times).
    audio: Vec<Vec<f32>>,
    audio_t0: f64,
    voice: VecDeque<VoiceActivity>,
    headings: VecDeque<Heading>,
    track: Option<Track>,
    pending: VecDeque<Request>,
    /// Capture times of the reference blocks in which the loudspeaker played: (start, end).
    playing: VecDeque<(f64, f64)>,
    from_loudspeaker: Vec<DoaEstimate>,
    voice_beams: Option<VoiceBeams>,
}

impl TdoaCore {
    pub fn new(geometry: &ArrayGeometry, cfg: TdoaConfig) -> Result<Self, String> {
        let estimator = DoaEstimator::new(geometry, cfg.doa.clone())?;
        let voice_beams = match &cfg.voice_beams {
            Some(c) => Some(VoiceBeams::new(c.clone(), geometry, cfg.doa.sample_rate)?),
            None => None,
        };
        Ok(TdoaCore {
            fs: cfg.doa.sample_rate as f64,
            audio: vec![Vec::new(); geometry.mics.len()],
            audio_t0: 0.0,
            voice: VecDeque::new(),
            headings: VecDeque::new(),
            track: None,
            pending: VecDeque::new(),
            playing: VecDeque::new(),
            from_loudspeaker: Vec::new(),
            voice_beams,
            estimator,
            cfg,
        })
    }

    fn audio_end(&self) -> f64 {
        self.audio_t0 + self.audio.first().map_or(0, |c| c.len()) as f64 / self.fs
    }

    /// A block of array audio; returns the estimates it completed.
    pub fn on_audio(&mut self, a: &AudioFrame) -> Result<Vec<DoaEstimate>, String> {
        if a.samples.nrows() != self.audio.len() {
            return Err(format!(
                "audio has {} channels but the array has {} mics",
                a.samples.nrows(),
                self.audio.len()
            ));
        }
        if a.sample_rate as f64 != self.fs {
            return Err(format!(
                "audio at {} Hz, but DOA is set up for {} Hz",
                a.sample_rate, self.fs
            ));
        }
        if let Some(reference) = &a.reference {
            let rms = (reference.iter().map(|x| x * x).sum::<f32>()
                / reference.len().max(1) as f32)
                .sqrt();
            if rms > PLAYING_RMS {
                let end = a.t + reference.len() as f64 / self.fs;
                self.playing.push_back((a.t, end));
            }
            while self
                .playing
                .front()
                .is_some_and(|p| a.t - p.1 > self.cfg.history_s)
            {
                self.playing.pop_front();
            }
        }
        let empty = self.audio[0].is_empty();
        if empty || (a.t - self.audio_end()).abs() > 0.5 / self.fs {
            // First block, or a gap: the history starts again here.
            self.audio.iter_mut().for_each(Vec::clear);
            self.audio_t0 = a.t;
        }
        for (history, row) in self.audio.iter_mut().zip(a.samples.rows()) {
            match row.as_slice() {
                Some(samples) => history.extend_from_slice(samples),
                None => history.extend(row.iter().copied()),
            }
        }
        let keep = (self.cfg.history_s * self.fs) as usize;
        let excess = self.audio[0].len().saturating_sub(keep);
        if excess > keep {
            for history in &mut self.audio {
                history.drain(..excess);
            }
            self.audio_t0 += excess as f64 / self.fs;
        }
        Ok(self.serve())
    }

    pub fn on_heading(&mut self, h: &Heading) {
        self.headings.push_back(*h);
        while self
            .headings
            .front()
            .is_some_and(|f| h.t - f.t > self.cfg.history_s)
        {
            self.headings.pop_front();
        }
    }

    /// A VAD verdict; returns the estimates it completed (if the audio is already here).
    pub fn on_voice(&mut self, v: &VoiceActivity) -> Vec<DoaEstimate> {
        self.voice.push_back(*v);
        while self
            .voice
            .front()
            .is_some_and(|f| v.t_end - f.t_end > self.cfg.history_s)
        {
            self.voice.pop_front();
        }
        match v.segment {
            None => self.track = None,
            Some(seg) => {
                if self.track.is_none_or(|t| t.segment_id != seg.id) {
                    self.track = Some(Track {
                        segment_id: seg.id,
                        covered: None,
                        resumed: None,
                    });
                }
                // The segment's voice resumes where a voiced frame follows a pause inside it.
                if let Some(pause) = self.cfg.estimate_after_pause_s
                    && v.voiced
                    && let Some(end) = self.last_voiced_before(v.t).filter(|&e| e > seg.start)
                    && v.t - end >= pause - 1e-9
                {
                    self.track.as_mut().expect("just set").resumed = Some((end, v.t));
                }
                let track = self.track.as_ref().expect("just set");
                let (covered, resumed) = (track.covered, track.resumed);
                let covered_until = covered.map(|(_, until)| until);
                // A window the base turned fast in is of no use to the rules: once the base has
                // been slow for `min_voiced_s`, the audio since comes at once, not a whole
                // `update_s` after the last estimate. The turn may have ended inside the last
                // window, which was then marked as taken while turning.
                let settled = covered
                    .filter(|_| self.cfg.estimate_after_turn)
                    .and_then(|(from, _)| self.slow_since(from, v.t_end));
                // Likewise where the voice resumed after a pause and the last window held voice
                // from before it: another person may have answered within the hangover. After a
                // turn, its audio is the one estimated.
                let resumed = resumed
                    .filter(|&(paused, _)| covered.is_some_and(|(from, _)| from < paused - 1e-9))
                    .map(|(_, at)| at);
                let fresh = settled
                    .or(resumed)
                    .filter(|&since| v.t_end - since >= self.cfg.min_voiced_s - 1e-9);
                let due = fresh.is_some()
                    || match covered_until {
                        None => v.t_end - seg.start >= self.cfg.min_voiced_s - 1e-9,
                        Some(until) => v.t_end - until >= self.cfg.update_s - 1e-9,
                    };
                let from = fresh
                    .or(covered_until)
                    .unwrap_or(seg.start)
                    .max(v.t_end - self.cfg.max_window_s);
                // A window with too few voiced frames (a pause, the hangover) gets no estimate.
                // The segment's first, after a turn or a pause, waits for more voice: a segment
                // the VAD confirmed late (Silero vouching a few frames after its onset) would
                // otherwise wait a whole `update_s` for its first direction. Any other starts
                // where the last ended, `update_s` later.
                let voiced =
                    due && self.voiced_fraction(from, v.t_end) >= self.cfg.min_voiced_fraction;
                let track = self.track.as_mut().expect("just set");
                if due && (voiced || (fresh.is_none() && covered.is_some())) {
                    track.covered = Some((from, v.t_end));
                }
                if voiced {
                    self.pending.push_back(Request {
                        t0: from,
                        t1: v.t_end,
                        segment_id: seg.id,
                        segment_start: seg.start,
                        speech_activity: seg.speech_activity,
                    });
                }
                if v.edge == crate::messages::SegmentEdge::Ended {
                    self.track = None;
                }
            }
        }
        self.serve()
    }

    /// Estimates every pending window whose audio has arrived.
    fn serve(&mut self) -> Vec<DoaEstimate> {
        let mut out = Vec::new();
        while let Some(r) = self.pending.front().copied() {
            if r.t1 > self.audio_end() + 0.5 / self.fs {
                break;
            }
            self.pending.pop_front();
            if let Some(d) = self.estimate(r) {
                out.push(d);
            }
        }
        out
    }

    /// The estimates held back since the last call: DOAs of the robot's own loudspeaker.
    pub fn take_from_loudspeaker(&mut self) -> Vec<DoaEstimate> {
        std::mem::take(&mut self.from_loudspeaker)
    }

    /// The loudspeaker's gate when it played during `[t0, t1]` or its room's decay after.
    fn playing_during(&self, t0: f64, t1: f64) -> Option<&LoudspeakerGate> {
        self.cfg.loudspeaker.as_ref().filter(|gate| {
            self.playing
                .iter()
                .any(|&(a, b)| a <= t1 && b + gate.tail_s >= t0)
        })
    }

    /// Drops what the loudspeaker's gate claims of an estimate: its second source, or its
    /// strongest (then the second, if a talker's, takes its place; else nothing is left).
    fn without_the_loudspeaker(
        &mut self,
        t0: f64,
        t1: f64,
        mut d: DoaEstimate,
    ) -> Option<DoaEstimate> {
        let Some(gate) = self.playing_during(t0, t1) else {
            return Some(d);
        };
        if d.second
            .is_some_and(|s| gate.claims(s.robot_azimuth_deg, s.confidence))
        {
            d.second = None;
        }
        if !gate.claims(d.robot_azimuth_deg, d.confidence) {
            return Some(d);
        }
        self.from_loudspeaker
            .push(DoaEstimate { second: None, ..d });
        d.second.take().map(|s| DoaEstimate {
            robot_azimuth_deg: s.robot_azimuth_deg,
            room_azimuth_deg: s.room_azimuth_deg,
            confidence: s.confidence,
            ..d
        })
    }

    /// End of the last voiced frame at or before `t`.
    fn last_voiced_before(&self, t: f64) -> Option<f64> {
        self.voice
            .iter()
            .rev()
            .find(|v| v.voiced && v.t_end <= t + 1e-9)
            .map(|v| v.t_end)
    }

    /// Heading (room frame) and turn rate at capture time `t`; 0 without a base.
    pub fn heading_at(&self, t: f64) -> (f64, f64) {
        let h = &self.headings;
        match h.iter().position(|x| x.t >= t) {
            None => h.back().map_or((0.0, 0.0), |x| (x.heading_deg, x.rate_dps)),
            Some(0) => (h[0].heading_deg, h[0].rate_dps),
            Some(i) => {
                let (a, b) = (&h[i - 1], &h[i]);
                let f = if b.t > a.t {
                    (t - a.t) / (b.t - a.t)
                } else {
                    1.0
                };
                (
                    lerp_angle(a.heading_deg, b.heading_deg, f),
                    a.rate_dps + (b.rate_dps - a.rate_dps) * f,
                )
            }
        }
    }

    /// When the base turned fast after `t0` and is slow again by `t1`: the first slow heading
    /// after the last fast one.
    fn slow_since(&self, t0: f64, t1: f64) -> Option<f64> {
        let mut slow_after = None;
        for h in self.headings.iter().rev().skip_while(|h| h.t > t1) {
            if h.t <= t0 {
                break;
            }
            if h.rate_dps.abs() > self.cfg.max_listen_rate_dps {
                return slow_after;
            }
            slow_after = Some(h.t);
        }
        None
    }

    fn max_rate_between(&self, t0: f64, t1: f64) -> f64 {
        let inside = self
            .headings
            .iter()
            .filter(|h| h.t >= t0 && h.t <= t1)
            .map(|h| h.rate_dps.abs());
        inside.fold(
            self.heading_at(t0).1.abs().max(self.heading_at(t1).1.abs()),
            f64::max,
        )
    }

    fn voiced_fraction(&self, t0: f64, t1: f64) -> f64 {
        let (frames, voiced) = self
            .voice
            .iter()
            .filter(|v| v.t >= t0 - 1e-9 && v.t_end <= t1 + 1e-9)
            .fold((0usize, 0usize), |(n, k), v| {
                (n + 1, k + usize::from(v.voiced))
            });
        voiced as f64 / frames.max(1) as f64
    }

    /// Index in the audio history of the first sample captured at or after `t`.
    fn first_sample_from(&self, t: f64) -> usize {
        ((t - self.audio_t0) * self.fs).ceil().max(0.0) as usize
    }

    fn estimate(&mut self, r: Request) -> Option<DoaEstimate> {
        let n = self.cfg.doa.frame_len;
        let frame_s = n as f64 / self.fs;
        // STFT frames on the audio history's sample grid, inside [t0, t1].
        let end = self
            .last_voiced_before(r.t1)
            .unwrap_or(r.t1)
            .max(r.t0 + frame_s);
        let first = self.first_sample_from(r.t0);
        let last = ((end - self.audio_t0) * self.fs).floor() as usize;
        let earliest = self.first_sample_from(r.segment_start);
        self.estimator
            .accumulate_back_to(&self.audio, earliest, first, last);
        let mut result = self.estimator.estimate()?;
        if let (Some(beams), Some(second)) = (&mut self.voice_beams, result.second)
            && beams.second_carries_voice(
                &self.audio,
                (self.audio_t0 * self.fs).round() as i64,
                first..last,
                result.azimuth_deg,
                second.azimuth_deg,
            )
        {
            result = result.second_first();
        }
        let (heading, _) = self.heading_at(0.5 * (r.t0 + r.t1));
        let estimate = DoaEstimate {
            t: r.t1,
            window_start: r.t0,
            robot_azimuth_deg: result.azimuth_deg,
            room_azimuth_deg: wrap_360(result.azimuth_deg + heading),
            heading_deg: heading,
            confidence: result.confidence,
            segment_id: r.segment_id,
            segment_start: r.segment_start,
            speech_activity: r.speech_activity,
            while_turning: self.max_rate_between(r.t0, r.t1) > self.cfg.max_listen_rate_dps,
            second: result.second.map(|s| SecondDoa {
                robot_azimuth_deg: s.azimuth_deg,
                room_azimuth_deg: wrap_360(s.azimuth_deg + heading),
                confidence: s.confidence,
            }),
        };
        self.without_the_loudspeaker(r.t0, r.t1, estimate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::audio::doa::DoaMethod;
    use crate::audio::testing::{far_field, vowel, wrap_error};
    use crate::messages::{SegmentEdge, VoicedSegment};
    use ndarray::Array2;
    use std::sync::Arc;

    const FS: f64 = 16000.0;

    fn core() -> TdoaCore {
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        TdoaCore::new(&g, TdoaConfig::new(DoaConfig::new(DoaMethod::Srp, 16000))).unwrap()
    }

    /// 3 s of a voice at 60° (robot frame), in 20 ms blocks.
    fn blocks() -> Vec<AudioFrame> {
        blocks_of(&[(60.0, 1.0)])
    }

    /// 3 s of voices at once, each (robot-frame azimuth, amplitude), in 20 ms blocks.
    fn blocks_of(sources: &[(f64, f32)]) -> Vec<AudioFrame> {
        let all: Vec<_> = sources
            .iter()
            .map(|&(az, gain)| (az, gain, 0.0..3.0))
            .collect();
        blocks_during(&all)
    }

    /// As [`blocks_of`], each voice sounding only over its span of seconds.
    fn blocks_during(sources: &[(f64, f32, std::ops::Range<f64>)]) -> Vec<AudioFrame> {
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        let mut s = vec![vec![0.0f32; 48000]; 4];
        for (k, &(az, gain, ref span)) in sources.iter().enumerate() {
            // Voices of different pitch, in syllables (4 a second, out of step): two talkers'
            // harmonics fall in different bins, and each syllable starts anew.
            let pitch = 140.0 + 75.0 * k as f64;
            let voice: Vec<f32> = vowel(48000, 16000, (pitch, pitch + 15.0))
                .iter()
                .enumerate()
                .map(|(i, v)| {
                    let phase = 2.0 * std::f32::consts::PI * (4.0 * i as f32 / 16000.0);
                    let on = if span.contains(&(i as f64 / FS)) {
                        1.0
                    } else {
                        0.0
                    };
                    v * (0.5 - 0.5 * (phase + k as f32 * 2.0).cos()) * on
                })
                .collect();
            let x = far_field(&g, az, 0.0, 16000, &voice);
            for (mix, x) in s.iter_mut().zip(&x) {
                mix.iter_mut().zip(x).for_each(|(m, v)| *m += gain * v);
            }
        }
        (0..150)
            .map(|b| AudioFrame {
                t: b as f64 * 0.02,
                sample_rate: 16000,
                samples: Arc::new(Array2::from_shape_fn((4, 320), |(m, i)| s[m][b * 320 + i])),
                reference: None,
            })
            .collect()
    }

    /// VAD frames of 16 ms: voiced from 0.5 s to 2.5 s, one segment.
    fn verdicts() -> Vec<VoiceActivity> {
        (0..187)
            .map(|i| {
                let t = i as f64 * 0.016;
                let voiced = (0.5..2.5).contains(&t);
                VoiceActivity {
                    t,
                    t_end: t + 0.016,
                    voiced,
                    segment: voiced.then_some(VoicedSegment {
                        id: 7,
                        start: 0.496,
                        length_s: t + 0.016 - 0.496,
                        speech_activity: t + 0.016 - 0.496 > 1.0,
                    }),
                    edge: SegmentEdge::None,
                }
            })
            .collect()
    }

    /// A core whose loudspeaker is at `azimuth_deg`, fed `blocks` with the loudspeaker
    /// playing over `playing` seconds (a reference of white noise) and `verdicts()`.
    fn gated_estimates_of(
        blocks: Vec<AudioFrame>,
        azimuth_deg: f64,
        playing: std::ops::Range<f64>,
    ) -> (Vec<DoaEstimate>, Vec<DoaEstimate>) {
        let g = ArrayGeometry::preset("respeaker4").unwrap();
        let mut cfg = TdoaConfig::new(DoaConfig::new(DoaMethod::Srp, 16000));
        // The gate alone: which of two synthetic vowels Silero hears more speech in is not
        // what these tests are about.
        cfg.voice_beams = None;
        cfg.loudspeaker = Some(LoudspeakerGate {
            azimuth_deg,
            half_width_deg: 20.0,
            tail_s: 0.5,
            min_confidence: 0.0,
        });
        let mut c = TdoaCore::new(&g, cfg).unwrap();
        let played = crate::audio::testing::white_noise(320, 3);
        let mut out = Vec::new();
        for mut b in blocks {
            b.reference = Some(if playing.contains(&b.t) {
                played.iter().map(|x| 0.1 * x).collect()
            } else {
                vec![0.0; 320].into()
            });
            out.extend(c.on_audio(&b).unwrap());
        }
        for v in verdicts() {
            out.extend(c.on_voice(&v));
        }
        (out, c.take_from_loudspeaker())
    }

    fn gated_estimates(
        azimuth_deg: f64,
        playing: std::ops::Range<f64>,
    ) -> (Vec<DoaEstimate>, Vec<DoaEstimate>) {
        gated_estimates_of(blocks(), azimuth_deg, playing)
    }

    #[test]
    fn a_talker_heard_second_under_the_loudspeaker_is_sent_on_in_its_place() {
        // The loudspeaker at 180° and louder than the talker at 60°.
        let (sent, held) =
            gated_estimates_of(blocks_of(&[(60.0, 0.9), (180.0, 1.0)]), 180.0, 0.0..3.0);
        assert_eq!((sent.len(), held.len()), (2, 2), "{sent:?} {held:?}");
        for (s, h) in sent.iter().zip(&held) {
            assert!(wrap_error(s.robot_azimuth_deg, 60.0) < 3.0, "{s:?}");
            assert_eq!(s.second, None);
            // The other's lobe pulls the strongest's peak by a few degrees.
            assert!(wrap_error(h.robot_azimuth_deg, 180.0) < 10.0, "{h:?}");
        }
        // Without the gate, the loudspeaker is the strongest and the talker its second.
        let (sent, _) =
            gated_estimates_of(blocks_of(&[(60.0, 0.9), (180.0, 1.0)]), 300.0, 0.0..3.0);
        assert!(
            sent.iter()
                .all(|d| wrap_error(d.robot_azimuth_deg, 180.0) < 10.0
                    && d.second
                        .is_some_and(|s| wrap_error(s.robot_azimuth_deg, 60.0) < 10.0)),
            "{sent:?}"
        );
    }

    #[test]
    fn a_doa_toward_the_playing_loudspeaker_is_held_back_and_others_go_on() {
        // The source is at 60°: with the loudspeaker there and playing, both windows are its.
        let (sent, held) = gated_estimates(70.0, 0.0..3.0);
        assert!(sent.is_empty(), "{sent:?}");
        assert_eq!(held.len(), 2);
        assert!(
            held.iter()
                .all(|d| wrap_error(d.robot_azimuth_deg, 60.0) < 1.5)
        );
        // With the loudspeaker elsewhere, or playing only after the windows (0.5-0.8, 0.8-1.8 s).
        assert_eq!(gated_estimates(180.0, 0.0..3.0).0.len(), 2);
        let (sent, held) = gated_estimates(70.0, 2.0..3.0);
        assert_eq!((sent.len(), held.len()), (2, 0));
        // Playing until 0.2 s: its tail (0.5 s) covers the first window, not the second.
        let (sent, held) = gated_estimates(70.0, 0.0..0.2);
        assert_eq!((sent.len(), held.len()), (1, 1));
        assert!(held[0].t < sent[0].t);
    }

    fn heading(t: f64, heading_deg: f64, rate_dps: f64) -> Heading {
        Heading {
            t,
            heading_deg,
            rate_dps,
        }
    }

    #[test]
    fn estimates_come_after_min_voiced_then_every_update_whatever_the_input_order() {
        for audio_first in [true, false] {
            let mut c = core();
            c.on_heading(&heading(0.0, 100.0, 0.0));
            c.on_heading(&heading(3.0, 100.0, 0.0));
            let mut out = Vec::new();
            if audio_first {
                for b in blocks() {
                    out.extend(c.on_audio(&b).unwrap());
                }
                for v in verdicts() {
                    out.extend(c.on_voice(&v));
                }
            } else {
                for v in verdicts() {
                    out.extend(c.on_voice(&v));
                }
                for b in blocks() {
                    out.extend(c.on_audio(&b).unwrap());
                }
            }
            let times: Vec<f64> = out
                .iter()
                .map(|d| (d.t * 1000.0).round() / 1000.0)
                .collect();
            // First once 0.3 s of the segment has passed, then every 1.0 s of it.
            assert_eq!(times, vec![0.8, 1.808], "audio first: {audio_first}");
            for d in &out {
                assert!(wrap_error(d.robot_azimuth_deg, 60.0) < 1.5, "{d:?}");
                assert!(wrap_error(d.room_azimuth_deg, 160.0) < 1.5, "{d:?}");
                assert!(!d.while_turning);
            }
            assert!(!out[0].speech_activity && out[1].speech_activity);
        }
    }

    #[test]
    fn windows_captured_while_turning_fast_are_marked() {
        let mut c = core();
        for i in 0..=150 {
            let t = i as f64 * 0.02;
            c.on_heading(&heading(t, wrap_360(40.0 * t), 40.0));
        }
        let mut out = Vec::new();
        for b in blocks() {
            out.extend(c.on_audio(&b).unwrap());
        }
        for v in verdicts() {
            out.extend(c.on_voice(&v));
        }
        assert!(!out.is_empty());
        assert!(out.iter().all(|d| d.while_turning));
        // The room azimuth uses the heading at the window's middle.
        let d = &out[0];
        let mid = 0.5 * (d.window_start + d.t);
        assert!((d.heading_deg - wrap_360(40.0 * mid)).abs() < 0.5, "{d:?}");
    }

    #[test]
    fn once_a_turn_ends_the_audio_after_it_is_estimated_without_waiting_a_whole_update() {
        let after_turn = |on: bool| {
            let g = ArrayGeometry::preset("respeaker4").unwrap();
            let mut cfg = TdoaConfig::new(DoaConfig::new(DoaMethod::Srp, 16000));
            cfg.estimate_after_turn = on;
            estimates_around_a_turn(TdoaCore::new(&g, cfg).unwrap(), 1.2)
        };
        let out = after_turn(true);
        assert!(out[0].while_turning, "{:?}", out[0]);
        let after = out
            .iter()
            .find(|d| !d.while_turning)
            .expect("an estimate after the turn");
        // The first heading that is slow again is at 1.22 s; 0.3 s of voice after it.
        assert!(
            after.window_start >= 1.22 - 1e-9 && after.t <= 1.22 + 0.3 + 0.02,
            "{after:?}"
        );
        assert!(wrap_error(after.robot_azimuth_deg, 60.0) < 1.5, "{after:?}");
        assert!(wrap_error(after.room_azimuth_deg, 108.0) < 1.5, "{after:?}");
        // Switched off (the paper's pipeline), the next estimate waits its whole second.
        let times: Vec<f64> = after_turn(false).iter().map(|d| d.t).collect();
        assert!(times.iter().all(|t| !(1.0..=1.8).contains(t)), "{times:?}");
    }

    #[test]
    fn a_turn_that_ends_inside_an_estimates_window_is_followed_by_an_estimate_after_it() {
        let out = estimates_around_a_turn(core(), 0.7);
        // The first window, 0.496-0.8 s, holds the turn's end.
        assert!(out[0].while_turning && out[0].t <= 0.82, "{:?}", out[0]);
        let after = &out[1];
        // Slow again from 0.72 s; 0.3 s of voice after that, not a whole second.
        assert!(!after.while_turning, "{after:?}");
        assert!(
            after.window_start >= 0.72 - 1e-9 && after.t <= 0.72 + 0.3 + 0.02,
            "{after:?}"
        );
        assert!(wrap_error(after.room_azimuth_deg, 88.0) < 1.5, "{after:?}");
    }

    #[test]
    fn a_pause_after_a_turn_delays_the_estimate_after_it_only_until_voice_resumes() {
        // The talker pauses from the turn's end (1.2 s) to 1.5 s; the segment goes on.
        let paused = |v: &VoiceActivity| (1.2..1.5).contains(&v.t);
        let out = estimates_around(core(), 1.2, paused);
        let after = out
            .iter()
            .find(|d| !d.while_turning)
            .expect("an estimate after the turn");
        // From 1.22 s, the window is voiced enough (0.35) by about 1.65 s, not 2.5 s.
        assert!(
            after.window_start >= 1.22 - 1e-9 && after.t <= 1.7,
            "{after:?}"
        );
        assert!(wrap_error(after.room_azimuth_deg, 108.0) < 1.5, "{after:?}");
    }

    /// The estimates of `verdicts()` over `blocks()` while the base turns at 40°/s until
    /// `turn_until_s`, then stays where it got to.
    fn estimates_around_a_turn(c: TdoaCore, turn_until_s: f64) -> Vec<DoaEstimate> {
        estimates_around(c, turn_until_s, |_| false)
    }

    /// As [`estimates_around_a_turn`], with the frames `paused` picks unvoiced (their segment
    /// going on).
    fn estimates_around(
        mut c: TdoaCore,
        turn_until_s: f64,
        paused: impl Fn(&VoiceActivity) -> bool,
    ) -> Vec<DoaEstimate> {
        for i in 0..=150 {
            let t = i as f64 * 0.02;
            let turning = t <= turn_until_s + 1e-9;
            let heading_deg = 40.0 * t.min(turn_until_s);
            c.on_heading(&heading(t, heading_deg, if turning { 40.0 } else { 0.0 }));
        }
        let mut out = Vec::new();
        for b in blocks() {
            out.extend(c.on_audio(&b).unwrap());
        }
        for mut v in verdicts() {
            v.voiced &= !paused(&v);
            out.extend(c.on_voice(&v));
        }
        out
    }

    #[test]
    fn where_another_voice_answers_within_the_hangover_its_audio_is_estimated_at_once() {
        // One talker at 60° until 1.2 s, a pause the hangover bridges, another at 200° from
        // 1.5 s: one VAD segment.
        let answer = |pause_s: Option<f64>| {
            let g = ArrayGeometry::preset("respeaker4").unwrap();
            let mut cfg = TdoaConfig::new(DoaConfig::new(DoaMethod::Srp, 16000));
            cfg.estimate_after_pause_s = pause_s;
            let mut c = TdoaCore::new(&g, cfg).unwrap();
            let mut out = Vec::new();
            for b in blocks_during(&[(60.0, 1.0, 0.0..1.2), (200.0, 1.0, 1.5..3.0)]) {
                out.extend(c.on_audio(&b).unwrap());
            }
            for mut v in verdicts() {
                v.voiced &= !(1.2..1.5).contains(&v.t);
                out.extend(c.on_voice(&v));
            }
            out
        };
        let out = answer(Some(0.25));
        assert!(
            wrap_error(out[0].robot_azimuth_deg, 60.0) < 1.5,
            "{:?}",
            out[0]
        );
        let second = &out[1];
        // Voice resumed at 1.504 s; 0.3 s of it, not the whole second after the first window.
        assert!(
            second.window_start >= 1.5 && second.t <= 1.504 + 0.3 + 0.02,
            "{second:?}"
        );
        assert!(
            wrap_error(second.robot_azimuth_deg, 200.0) < 1.5,
            "{second:?}"
        );
        // Switched off (the paper's pipeline), the second estimate comes a second after the
        // first.
        let times: Vec<f64> = answer(None).iter().map(|d| d.t).collect();
        assert!(times.iter().all(|t| !(0.81..=1.8).contains(t)), "{times:?}");
    }

    #[test]
    fn a_segment_whose_first_frames_are_unvoiced_gets_its_first_estimate_once_voice_fills_it() {
        // The segment starts at its onset, 0.496 s; its frames are voiced only from 0.704 s
        // (as when Silero vouches for the voice a little after the onset). No turn.
        let out = estimates_around(core(), -1.0, |v| v.t < 0.7);
        // At 0.35 voiced, the window from the onset is full enough at about 0.82 s; a whole
        // update later would be 1.8 s.
        let first = &out[0];
        assert!(first.t < 0.9, "{first:?}");
        assert!((first.window_start - 0.496).abs() < 1e-6, "{first:?}");
        assert!(wrap_error(first.robot_azimuth_deg, 60.0) < 1.5, "{first:?}");
    }

    #[test]
    fn a_segment_that_is_mostly_hangover_gets_no_estimate() {
        let mut c = core();
        for b in blocks() {
            c.on_audio(&b).unwrap();
        }
        // One voiced frame in five, bridged into one long segment by the hangover.
        let mut out = Vec::new();
        for (i, mut v) in verdicts().into_iter().enumerate() {
            if v.segment.is_some() {
                v.voiced = i % 5 == 0;
            }
            out.extend(c.on_voice(&v));
        }
        assert!(out.is_empty(), "{out:?}");
    }

    #[test]
    fn heading_is_interpolated_the_short_way_across_zero() {
        let mut c = core();
        c.on_heading(&heading(1.0, 350.0, 0.0));
        c.on_heading(&heading(2.0, 10.0, 0.0));
        assert!(
            (c.heading_at(1.5).0 - 0.0).abs() < 1e-9 || (c.heading_at(1.5).0 - 360.0).abs() < 1e-9
        );
        assert_eq!(c.heading_at(5.0).0, 10.0);
        let _ = FS;
    }
}
