//! Offline direction finding on a whole recording, window by window: what `avatar doa` prints
//! and what `avatar bench audio` scores.
//!
//! The VAD runs over the mono mix; each window of `window_s` (consecutive, from t = 0) is
//! `voice` when it holds a voiced frame of a VAD segment, and a voice window's DOA is estimated
//! from all its STFT frames: unvoiced consonants are broadband onsets, the best frames for
//! direction, and onset weighting discounts the room's decay (figures in README). A window
//! with too little direct sound of its own looks back over its segment
//! ([`DoaConfig::look_back_s`]).

use super::doa::{DoaConfig, DoaEstimator, DoaMethod};
use super::geometry::ArrayGeometry;
use super::vad::{VadConfig, VadCore};
use crate::messages::VoiceActivity;

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct WindowDoa {
    pub t0: f64,
    pub t1: f64,
    pub voice: bool,
    /// Robot frame, [0, 360); `None` when the window holds no voiced frame.
    pub azimuth_deg: Option<f64>,
    pub confidence: f64,
    /// Every source heard in the window, strongest first (the first is `azimuth_deg`'s): up to
    /// two when two people talk at once.
    pub sources: Vec<WindowSource>,
    /// The level of the mics' mean over the window, dBFS (RMS against full scale; -120 for
    /// digital silence): what the VAD hears before its `input_gain_db`.
    pub level_dbfs: f64,
}

/// The floor `WindowDoa::level_dbfs` gives digital silence.
const SILENCE_DBFS: f64 = -120.0;

/// The RMS level, dBFS, of the mean of `channels` over samples `from..to`.
fn mean_level_dbfs(channels: &[Vec<f32>], from: usize, to: usize) -> f64 {
    let n = channels.len().max(1) as f64;
    let power = (from..to)
        .map(|i| {
            let mean = channels.iter().map(|c| c[i] as f64).sum::<f64>() / n;
            mean * mean
        })
        .sum::<f64>()
        / (to - from).max(1) as f64;
    if power > 0.0 {
        (10.0 * power.log10()).max(SILENCE_DBFS)
    } else {
        SILENCE_DBFS
    }
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct WindowSource {
    /// Robot frame, [0, 360).
    pub azimuth_deg: f64,
    pub confidence: f64,
}

/// The span of every VAD segment, start to last voiced frame. Offline, the whole recording is
/// known, so the frames a segment was confirmed on count as the segment's too.
fn segment_spans(voice: &[VoiceActivity]) -> Vec<(f64, f64)> {
    let mut spans: Vec<(u64, f64, f64)> = Vec::new();
    for seg in voice.iter().filter_map(|v| v.segment) {
        let end = seg.start + seg.length_s;
        match spans.last_mut() {
            Some(last) if last.0 == seg.id => last.2 = end,
            _ => spans.push((seg.id, seg.start, end)),
        }
    }
    spans.into_iter().map(|(_, a, b)| (a, b)).collect()
}

/// The verdicts of a VAD set up as `vad` over a whole recording (one slice per mic), from t = 0.
pub fn voice_activity(
    vad: &VadConfig,
    channels: &[Vec<f32>],
) -> Result<Vec<VoiceActivity>, String> {
    let mut vad = VadCore::new(vad.clone())?;
    let views: Vec<&[f32]> = channels.iter().map(Vec::as_slice).collect();
    let mut out = Vec::new();
    vad.push(0.0, &views, &mut out);
    Ok(out)
}

pub struct OfflineDoa {
    estimator: DoaEstimator,
    vad: VadConfig,
    fs: u32,
    channels: usize,
}

impl OfflineDoa {
    pub fn new(
        geometry: &ArrayGeometry,
        method: DoaMethod,
        sample_rate: u32,
        vad: VadConfig,
    ) -> Result<Self, String> {
        let band = DoaConfig::new(method, sample_rate).band_hz;
        OfflineDoa::with_band(geometry, method, sample_rate, vad, band)
    }

    pub fn with_band(
        geometry: &ArrayGeometry,
        method: DoaMethod,
        sample_rate: u32,
        vad: VadConfig,
        band_hz: (f64, f64),
    ) -> Result<Self, String> {
        let doa = DoaConfig {
            band_hz,
            ..DoaConfig::new(method, sample_rate)
        };
        OfflineDoa::with_config(geometry, doa, vad)
    }

    pub fn with_config(
        geometry: &ArrayGeometry,
        doa: DoaConfig,
        vad: VadConfig,
    ) -> Result<Self, String> {
        Ok(OfflineDoa {
            fs: doa.sample_rate,
            estimator: DoaEstimator::new(geometry, doa)?,
            vad,
            channels: geometry.mics.len(),
        })
    }

    /// The VAD's verdicts over the whole recording.
    pub fn voice(&self, channels: &[Vec<f32>]) -> Result<Vec<VoiceActivity>, String> {
        voice_activity(
            &VadConfig {
                sample_rate: self.fs,
                ..self.vad.clone()
            },
            channels,
        )
    }

    /// One result per window.
    pub fn analyse(
        &mut self,
        channels: &[Vec<f32>],
        window_s: f64,
    ) -> Result<Vec<WindowDoa>, String> {
        if channels.len() != self.channels {
            return Err(format!(
                "the recording has {} channels but the array has {} mics",
                channels.len(),
                self.channels
            ));
        }
        let voice = self.voice(channels)?;
        self.analyse_with(channels, window_s, &voice)
    }

    /// As [`OfflineDoa::analyse`], with the VAD's verdicts given.
    pub fn analyse_with(
        &mut self,
        channels: &[Vec<f32>],
        window_s: f64,
        voice: &[VoiceActivity],
    ) -> Result<Vec<WindowDoa>, String> {
        let fs = self.fs as f64;
        let len = channels.iter().map(Vec::len).min().unwrap_or(0);
        let win = ((window_s * fs).round() as usize).max(1);
        let segments = segment_spans(voice);
        let in_segment = |t: f64| segments.iter().any(|&(a, b)| t >= a - 1e-9 && t < b + 1e-9);
        let mut out = Vec::new();
        let mut start = 0;
        while start + win <= len {
            let (t0, t1) = (start as f64 / fs, (start + win) as f64 / fs);
            let overlap: f64 = segments
                .iter()
                .map(|&(a, b)| (b.min(t1) - a.max(t0)).max(0.0))
                .sum();
            let voice = 2.0 * overlap >= t1 - t0
                || voice
                    .iter()
                    .any(|v| v.voiced && v.t >= t0 && v.t_end <= t1 + 1e-9 && in_segment(v.t));
            if voice {
                // The segment this window continues: a look-back stays inside it.
                let segment_start = segments
                    .iter()
                    .filter(|&&(a, b)| a < t1 && b > t0)
                    .map(|&(a, _)| a)
                    .reduce(f64::max)
                    .unwrap_or(t0);
                let earliest = ((segment_start * fs).ceil().max(0.0) as usize).min(start);
                self.estimator
                    .accumulate_back_to(channels, earliest, start, start + win);
            } else {
                self.estimator.clear();
            }
            let est = self.estimator.estimate();
            let sources = est.as_ref().map_or(Vec::new(), |e| {
                let second = e.second.map(|s| WindowSource {
                    azimuth_deg: s.azimuth_deg,
                    confidence: s.confidence,
                });
                std::iter::once(WindowSource {
                    azimuth_deg: e.azimuth_deg,
                    confidence: e.confidence,
                })
                .chain(second)
                .collect()
            });
            out.push(WindowDoa {
                t0,
                t1,
                voice,
                azimuth_deg: est.as_ref().map(|e| e.azimuth_deg),
                confidence: est.map_or(0.0, |e| e.confidence),
                sources,
                level_dbfs: mean_level_dbfs(channels, start, start + win),
            });
            start += win;
        }
        Ok(out)
    }

    pub fn estimator(&self) -> &DoaEstimator {
        &self.estimator
    }
}
