//! Echo cancellation: the robot's own loudspeaker taken out of each mic before anything listens
//! (docs/design.md section 11).
//!
//! What the loudspeaker played comes with the mics (the array's playback loopback), so its echo
//! can be predicted and subtracted: per mic, an adaptive linear filter from the played signal
//! to that mic, a multidelay block frequency-domain NLMS (overlap-save, the filter split into
//! partitions of one block each, one partition of one mic constrained per block in turn, as
//! Speex's AUMDF does). Our own, not WebRTC's echo cancellers (Debian ships the 0.3 library,
//! AEC2 and AECM): theirs end in a nonlinear suppressor per channel, which changes the phases
//! between the mics that every DOA is made of; a linear filter per mic leaves them as the room
//! made them, less the echo. Each call takes one block of the capture, of any length (the
//! first fixes it); while the loudspeaker has been silent for longer than the filter, the mics
//! pass untouched and nothing is computed.

use super::aec3::{Aec3Canceller, Aec3Output};
use ndarray::Array2;
use realfft::num_complex::Complex;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use std::collections::VecDeque;
use std::sync::Arc;

/// NLMS step: the share of each block's error the filter corrects.
const STEP: f32 = 0.3;
/// A reference sample below this is silence (for either canceller).
pub(super) const SILENT: f32 = 1e-6;
/// Regularisation of the step's normalisation, per sample of the transform: a reference at
/// -60 dBFS.
const FLOOR_POWER: f32 = 1e-6;

/// Which canceller takes the loudspeaker out of the mics (a pipeline's `echo_canceller`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CancellerKind {
    /// Ours: [`EchoCanceller`].
    Nlms,
    /// WebRTC's AEC3, its filters and suppressor.
    Aec3,
    /// WebRTC's AEC3, its filters' output alone.
    Aec3Linear,
}

impl CancellerKind {
    pub const ALL: [CancellerKind; 3] = [
        CancellerKind::Nlms,
        CancellerKind::Aec3,
        CancellerKind::Aec3Linear,
    ];

    /// Its name in a pipeline file.
    pub fn name(self) -> &'static str {
        match self {
            CancellerKind::Nlms => "nlms",
            CancellerKind::Aec3 => "aec3",
            CancellerKind::Aec3Linear => "aec3_linear",
        }
    }
}

/// One of the cancellers, made for a stream.
pub enum Canceller {
    Nlms(Box<EchoCanceller>),
    Aec3(Box<Aec3Canceller>),
}

impl Canceller {
    /// `filter_s` is the reach of our filters; AEC3 sizes its own.
    pub fn new(
        kind: CancellerKind,
        filter_s: f64,
        sample_rate: u32,
        mics: usize,
    ) -> Result<Self, String> {
        let aec3 = |output| Aec3Canceller::new(sample_rate, mics, output).map(Box::new);
        Ok(match kind {
            CancellerKind::Nlms => {
                Canceller::Nlms(Box::new(EchoCanceller::new(filter_s, sample_rate, mics)))
            }
            CancellerKind::Aec3 => Canceller::Aec3(aec3(Aec3Output::Suppressed)?),
            CancellerKind::Aec3Linear => Canceller::Aec3(aec3(Aec3Output::Linear)?),
        })
    }

    /// How many samples the mics come out later than they went in.
    pub fn latency(&self) -> usize {
        match self {
            Canceller::Nlms(_) => 0,
            Canceller::Aec3(c) => c.latency(),
        }
    }

    /// Removes the echo of `reference` from each row of `mics` (the same block).
    pub fn process(&mut self, mics: &mut Array2<f32>, reference: &[f32]) -> Result<(), String> {
        match self {
            Canceller::Nlms(c) => c.process(mics, reference),
            Canceller::Aec3(c) => c.process(mics, reference),
        }
    }

    /// A whole recording (one signal per mic, and what was played over it) in blocks of
    /// `block` samples, as a capture would deliver them; what comes out realigned with what
    /// went in (the last [`Canceller::latency`] samples, still inside, are left off).
    pub fn process_recording(
        &mut self,
        mics: &[Vec<f32>],
        played: &[f32],
        block: usize,
    ) -> Result<Vec<Vec<f32>>, String> {
        let mut out = vec![Vec::with_capacity(played.len()); mics.len()];
        for (b, reference) in played.chunks_exact(block.max(1)).enumerate() {
            let mut samples =
                Array2::from_shape_fn((mics.len(), block), |(m, i)| mics[m][b * block + i]);
            self.process(&mut samples, reference)?;
            for (o, row) in out.iter_mut().zip(samples.rows()) {
                o.extend(row.iter());
            }
        }
        let latency = self.latency();
        out.iter_mut()
            .for_each(|o| drop(o.drain(..latency.min(o.len()))));
        Ok(out)
    }
}

pub struct EchoCanceller {
    filter_samples: usize,
    /// Samples per block, set by the first block; 0 before.
    block: usize,
    forward: Arc<dyn RealToComplex<f32>>,
    inverse: Arc<dyn ComplexToReal<f32>>,
    /// The reference's previous block: the first half of each transform.
    last_reference: Vec<f32>,
    /// Spectra of the last reference windows, newest first, one per partition.
    history: VecDeque<Vec<Complex<f32>>>,
    /// Per mic, per partition: the filter's spectrum.
    filters: Vec<Vec<Vec<Complex<f32>>>>,
    /// Blocks since the reference last carried sound.
    quiet_blocks: usize,
    /// The partition whose gradient is constrained next.
    constrain_next: usize,
    time: Vec<f32>,
    spectrum: Vec<Complex<f32>>,
    /// Per bin: the NLMS step of the current block.
    step: Vec<f32>,
}

impl EchoCanceller {
    /// A canceller whose filters reach `filter_s` of echo, for `mics` channels.
    pub fn new(filter_s: f64, sample_rate: u32, mics: usize) -> Self {
        let mut planner = RealFftPlanner::<f32>::new();
        EchoCanceller {
            filter_samples: ((filter_s * sample_rate as f64).round() as usize).max(1),
            block: 0,
            forward: planner.plan_fft_forward(2),
            inverse: planner.plan_fft_inverse(2),
            last_reference: Vec::new(),
            history: VecDeque::new(),
            filters: vec![Vec::new(); mics],
            quiet_blocks: 0,
            constrain_next: 0,
            time: Vec::new(),
            spectrum: Vec::new(),
            step: Vec::new(),
        }
    }

    fn partitions(&self) -> usize {
        self.filter_samples.div_ceil(self.block.max(1))
    }

    /// Starts over for blocks of `block` samples.
    fn reset(&mut self, block: usize) {
        let mut planner = RealFftPlanner::<f32>::new();
        self.block = block;
        self.forward = planner.plan_fft_forward(2 * block);
        self.inverse = planner.plan_fft_inverse(2 * block);
        self.spectrum = self.forward.make_output_vec();
        self.time = vec![0.0; 2 * block];
        self.step = vec![0.0; block + 1];
        self.last_reference = vec![0.0; block];
        let zero = vec![Complex::default(); block + 1];
        let partitions = self.partitions();
        self.history = std::iter::repeat_n(zero.clone(), partitions).collect();
        for f in &mut self.filters {
            *f = vec![zero.clone(); partitions];
        }
        self.quiet_blocks = partitions;
        self.constrain_next = 0;
    }

    /// Removes the echo of `reference` (what the loudspeaker played over the block) from each
    /// row of `mics` (the same block).
    pub fn process(&mut self, mics: &mut Array2<f32>, reference: &[f32]) -> Result<(), String> {
        let block = reference.len();
        if mics.ncols() != block || mics.nrows() != self.filters.len() {
            return Err(format!(
                "echo cancellation got {} mics of {} samples and a reference of {block}, for {} mics",
                mics.nrows(),
                mics.ncols(),
                self.filters.len()
            ));
        }
        if block == 0 {
            return Ok(());
        }
        if block != self.block {
            self.reset(block);
        }
        let partitions = self.partitions();
        let silent = reference.iter().all(|x| x.abs() < SILENT);
        self.quiet_blocks = if silent { self.quiet_blocks + 1 } else { 0 };
        if self.quiet_blocks > partitions {
            // Nothing played within the filter's reach: no echo, and the history is silence.
            return Ok(());
        }
        let n = 2 * block;
        self.time[..block].copy_from_slice(&self.last_reference);
        self.time[block..].copy_from_slice(reference);
        self.last_reference.copy_from_slice(reference);
        // The oldest window's spectrum leaves the filters' reach: its buffer takes the newest.
        let mut newest = self.history.pop_back().expect("one window per partition");
        self.forward
            .process(&mut self.time, &mut newest)
            .map_err(|e| e.to_string())?;
        self.history.push_front(newest);
        // Per bin, the NLMS step over the reference's power in every partition.
        self.step.fill(FLOOR_POWER * n as f32 * block as f32);
        for x in &self.history {
            for (s, x) in self.step.iter_mut().zip(x) {
                *s += x.norm_sqr();
            }
        }
        self.step.iter_mut().for_each(|s| *s = STEP / *s);
        // One partition of one mic is constrained per block, in turn.
        let constrained = self.constrain_next;
        self.constrain_next = (self.constrain_next + 1) % (partitions * self.filters.len());
        for (m, mut row) in mics.rows_mut().into_iter().enumerate() {
            let filters = &mut self.filters[m];
            // The echo predicted for this block: the overlap-save output's second half.
            self.spectrum.fill(Complex::default());
            for (w, x) in filters.iter().zip(&self.history) {
                for ((y, w), x) in self.spectrum.iter_mut().zip(w).zip(x) {
                    *y += w * x;
                }
            }
            self.inverse
                .process(&mut self.spectrum, &mut self.time)
                .map_err(|e| e.to_string())?;
            self.time[..block].fill(0.0);
            for (k, d) in row.iter_mut().enumerate() {
                let error = *d - self.time[block + k] / n as f32;
                *d = error;
                self.time[block + k] = error;
            }
            self.forward
                .process(&mut self.time, &mut self.spectrum)
                .map_err(|e| e.to_string())?;
            for (e, s) in self.spectrum.iter_mut().zip(&self.step) {
                *e *= *s;
            }
            for (w, x) in filters.iter_mut().zip(&self.history) {
                for ((w, x), e) in w.iter_mut().zip(x).zip(&self.spectrum) {
                    *w += x.conj() * e;
                }
            }
            if constrained / partitions != m {
                continue;
            }
            // The constraint: a partition's filter is one block long, so whatever its
            // unconstrained update put in the second half of its impulse response is
            // circular wrap-around and is cut.
            let w = &mut filters[constrained % partitions];
            self.spectrum.copy_from_slice(w);
            self.inverse
                .process(&mut self.spectrum, &mut self.time)
                .map_err(|e| e.to_string())?;
            self.time[block..].fill(0.0);
            self.time[..block].iter_mut().for_each(|x| *x /= n as f32);
            self.forward
                .process(&mut self.time, w)
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::audio::testing::white_noise;

    fn rms(x: &[f32]) -> f32 {
        (x.iter().map(|v| v * v).sum::<f32>() / x.len().max(1) as f32).sqrt()
    }

    /// `x` through the FIR `h`.
    fn fir(x: &[f32], h: &[f32]) -> Vec<f32> {
        (0..x.len())
            .map(|i| {
                h.iter()
                    .enumerate()
                    .filter(|(k, _)| *k <= i)
                    .map(|(k, c)| c * x[i - k])
                    .sum()
            })
            .collect()
    }

    /// Two mics hearing a loudspeaker through different decaying paths of 50 ms, and a talker
    /// of their own from the seventh second on; 20 ms blocks.
    fn room(seconds: f64) -> (Vec<f32>, Vec<Vec<f32>>, Vec<Vec<f32>>) {
        let fs = 16_000usize;
        let len = (seconds * fs as f64) as usize;
        // Speech-like: noise with a syllable-rate envelope.
        let played: Vec<f32> = white_noise(len, 5)
            .into_iter()
            .enumerate()
            .map(|(i, x)| {
                let env = (0.5 + 0.5 * (i as f32 / fs as f32 * 2.0 * 3.1 * 4.0).sin()).powi(2);
                0.17 * env * x
            })
            .collect();
        let paths: Vec<Vec<f32>> = (0..2)
            .map(|m| {
                white_noise(800, 6 + m as u64)
                    .into_iter()
                    .enumerate()
                    .map(|(k, x)| {
                        let direct = if k == 3 + 2 * m { 0.6 } else { 0.0 };
                        direct + 0.09 * (-(k as f32) / 200.0).exp() * x
                    })
                    .collect()
            })
            .collect();
        let near: Vec<f32> = white_noise(len, 8)
            .into_iter()
            .enumerate()
            .map(|(i, x)| if i > 7 * fs { 0.035 * x } else { 0.0 })
            .collect();
        let echoes: Vec<Vec<f32>> = paths.iter().map(|h| fir(&played, h)).collect();
        let mics = echoes
            .iter()
            .map(|e| e.iter().zip(&near).map(|(a, b)| a + b).collect())
            .collect();
        (played, mics, vec![near.clone(), near])
    }

    /// What `kind` leaves of `mics`, realigned with them: each output sample at the index of
    /// the input sample it came from (the tail the canceller still holds is left off).
    fn cancel(kind: CancellerKind, played: &[f32], mics: &[Vec<f32>]) -> Vec<Vec<f32>> {
        Canceller::new(kind, 0.06, 16_000, mics.len())
            .and_then(|mut aec| aec.process_recording(mics, played, 320))
            .unwrap()
    }

    const KINDS: [CancellerKind; 2] = [CancellerKind::Nlms, CancellerKind::Aec3Linear];

    #[test]
    fn the_echo_of_what_was_played_is_taken_out_of_every_mic() {
        let (played, mics, _) = room(7.0);
        for kind in KINDS {
            let out = cancel(kind, &played, &mics);
            let (a, b) = (4 * 16_000, 6 * 16_000);
            for (m, o) in out.iter().enumerate() {
                let erle = 20.0 * (rms(&mics[m][a..b]) / rms(&o[a..b])).log10();
                assert!(
                    erle > 20.0,
                    "{kind:?}, mic {m}: echo down by only {erle:.1} dB"
                );
            }
        }
    }

    #[test]
    fn a_talker_in_the_room_comes_through_while_the_loudspeaker_plays() {
        let (played, mics, near) = room(10.0);
        for kind in KINDS {
            let out = cancel(kind, &played, &mics);
            let (a, b) = (8 * 16_000, 9 * 16_000 + 8_000);
            for (m, o) in out.iter().enumerate() {
                let residue: Vec<f32> = o[a..b]
                    .iter()
                    .zip(&near[m][a..b])
                    .map(|(x, y)| x - y)
                    .collect();
                let talker_over_rest = 20.0 * (rms(&near[m][a..b]) / rms(&residue)).log10();
                let before: Vec<f32> = mics[m][a..b]
                    .iter()
                    .zip(&near[m][a..b])
                    .map(|(x, y)| x - y)
                    .collect();
                let talker_over_echo = 20.0 * (rms(&near[m][a..b]) / rms(&before)).log10();
                assert!(
                    talker_over_rest > talker_over_echo + 10.0,
                    "{kind:?}, mic {m}: the talker stands {talker_over_rest:.1} dB over what is left, {talker_over_echo:.1} dB over the echo before"
                );
            }
        }
    }

    #[test]
    fn without_a_sound_played_the_mics_pass_untouched() {
        let mut aec = EchoCanceller::new(0.06, 16_000, 2);
        let noise = white_noise(2 * 320 * 20, 9);
        for b in 0..20 {
            let mut block = Array2::from_shape_fn((2, 320), |(m, i)| noise[(b * 2 + m) * 320 + i]);
            let before = block.clone();
            aec.process(&mut block, &[0.0; 320]).unwrap();
            assert_eq!(block, before);
        }
    }
}
