//! WebRTC's AEC3 (the pure-Rust `aec3` port) behind the same call as our own canceller
//! ([`super::echo::EchoCanceller`]), so the pipeline can run either and `avatar bench
//! loudspeaker` compares them on the same meetings (docs/design.md section 11).
//!
//! AEC3 takes 10 ms frames of samples on the 16-bit scale; blocks of any length are cut into
//! them, one frame more of delay paying for the remainders.
//! Its full output ends in a suppressor whose gains are shared by every capture channel (one
//! gain per band for all mics, so the phases between mics survive it, less the comfort noise it
//! adds per channel); its linear output is the adaptive filters' alone, as ours is.

use super::echo::SILENT;
use aec3::api::config::EchoCanceller3Config;
use aec3::api::control::EchoControl;
use aec3::audio_processing::aec3::echo_canceller3::EchoCanceller3;
use aec3::audio_processing::audio_buffer::AudioBuffer;
use ndarray::Array2;
use std::collections::VecDeque;

/// The sample scale AEC3 works on (WebRTC's float path keeps 16-bit magnitudes).
const SCALE: f32 = 32_768.0;

/// Samples the capture is delayed by before AEC3 sees it (see `new`).
const CAPTURE_DELAY: usize = 160;
/// Samples AEC3's framing into 64-sample blocks and back adds: two blocks to the suppressed
/// output, one to the linear output.
const SUPPRESSED_FRAMING: usize = 128;
const LINEAR_FRAMING: usize = 64;

/// Blocks of 64 samples AEC3's adaptive filters reach (32 ms; 13 by default). A shorter
/// filter re-converges sooner when a local talker starts over the loudspeaker; on the
/// development double talk of `avatar bench loudspeaker` 8 blocks kept as many of the talker's
/// slots as 13 and found them in more windows, and its echo still comes down by more than
/// 20 dB on the tests' 50-ms paths, which 7 blocks do not (docs/benchmarks.md).
const FILTER_BLOCKS: usize = 8;

/// Silent 10 ms frames after which the linear output is the capture delayed: more than the
/// reach of AEC3's filters ([`FILTER_BLOCKS`]) and the capture delay.
const QUIET_FRAMES: usize = 12;
/// Most skipped frames replayed when the loudspeaker starts again (1 s). AEC3's slowest
/// statistics keep decaying through any silence, so after a longer one it starts from states
/// a second of silence left, not the whole silence: the echo it leaves once the loudspeaker
/// plays again differs by a fraction of a dB (the test below).
const REPLAY_FRAMES: usize = 100;

/// A frame [`Aec3Canceller::run_frame`] feeds AEC3.
enum Frame {
    /// The newest frame of `recent`, with this span of the pending reference played.
    Played(std::ops::Range<usize>),
    /// The frame `ago` frames before the newest of `recent` (which holds every frame skipped
    /// since, up to `REPLAY_FRAMES`), with silence played: a replay, its output dropped.
    Replay { ago: usize },
}

/// Which of AEC3's outputs the mics get.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Aec3Output {
    /// The adaptive filters' output and the suppressor after them.
    Suppressed,
    /// The adaptive filters' output alone.
    Linear,
}

/// The AEC3 instance. It holds owned buffers only, but its block processor sits behind a trait
/// object declared without `Send`, so the compiler cannot see that it may move between threads.
struct Aec3Instance(EchoCanceller3);

// SAFETY: `EchoCanceller3`'s only block processor at run time is `BlockProcessor`, made of
// owned vectors and numbers (no `Rc`, no thread-locals, no raw pointers; checked in the
// crate's 0.4.0 source and by `the_block_processor_is_send` below); it is only ever used by the
// thread of the actor that owns it.
unsafe impl Send for Aec3Instance {}

pub struct Aec3Canceller {
    /// One mono AEC3 per mic: the port's multichannel capture cancelled next to nothing of a
    /// two-mic echo that its mono capture took down by 44 dB (the same room, the same signals).
    per_mic: Vec<Aec3Instance>,
    /// Samples of one 10 ms frame.
    frame: usize,
    /// What has come in and does not yet make a whole frame: per mic, and what was played.
    pending: Vec<Vec<f32>>,
    pending_reference: Vec<f32>,
    /// Per mic, what has come out and not yet been handed back (a frame of silence first, so
    /// that every block can be handed back whole).
    ready: Vec<VecDeque<f32>>,
    render: AudioBuffer,
    capture: AudioBuffer,
    linear: Option<AudioBuffer>,
    /// Consecutive silent frames of what was played, and per mic the last `REPLAY_FRAMES + 1`
    /// frames of capture with AEC3's delay's worth of samples before them (what AEC3 is fed,
    /// what the bypass of the linear output hands out and what a replay feeds).
    quiet_frames: usize,
    recent: Vec<VecDeque<f32>>,
    /// Whether the linear output skips silence ([`QUIET_FRAMES`]); off only in tests, to
    /// compare against.
    skips_silence: bool,
}

impl Aec3Canceller {
    /// An AEC3 for `mics` channels at `sample_rate`: 16 kHz, where AEC3 works in one band
    /// (the pipeline's rate; its linear output exists only there).
    pub fn new(sample_rate: u32, mics: usize, output: Aec3Output) -> Result<Self, String> {
        if sample_rate != 16_000 {
            return Err(format!("AEC3 runs here at 16 kHz, not {sample_rate} Hz"));
        }
        let rate = sample_rate as usize;
        let mut config = EchoCanceller3Config::default();
        config.filter.export_linear_aec_output = output == Aec3Output::Linear;
        // The array's loopback is sample-aligned with its mics, so the echo arrives within a
        // millisecond of what was played, ahead of the earliest delay AEC3's render buffer can
        // align (it cancelled nothing of an echo 10 samples late, all of one 1600 late);
        // delaying the capture by 10 ms first puts the echo where it looks.
        config.delay.fixed_capture_delay_samples = CAPTURE_DELAY;
        config.delay.use_external_delay_estimator = true;
        config.filter.main.length_blocks = FILTER_BLOCKS;
        config.filter.shadow.length_blocks = FILTER_BLOCKS;
        config.filter.main_initial.length_blocks = FILTER_BLOCKS;
        config.filter.shadow_initial.length_blocks = FILTER_BLOCKS;
        let mono = || AudioBuffer::from_sample_rates(rate, 1, rate, 1, rate);
        Ok(Aec3Canceller {
            per_mic: (0..mics)
                .map(|_| {
                    let mut aec = EchoCanceller3::new(config.clone(), sample_rate as i32, 1, 1);
                    // The linear output is formed before the suppressor, which then has no
                    // use: telling AEC3 so skips its residual echo estimate and gains (a
                    // tenth of its CPU; the linear output is the same to the bit).
                    aec.set_capture_output_usage(output == Aec3Output::Suppressed);
                    Aec3Instance(aec)
                })
                .collect(),
            frame: rate / 100,
            pending: vec![Vec::new(); mics],
            pending_reference: Vec::new(),
            ready: vec![std::iter::repeat_n(0.0, rate / 100).collect(); mics],
            render: mono(),
            capture: mono(),
            linear: (output == Aec3Output::Linear).then(mono),
            quiet_frames: 0,
            recent: vec![VecDeque::new(); mics],
            skips_silence: output == Aec3Output::Linear,
        })
    }

    /// Samples AEC3 itself delays the capture by (the output lags by a frame more).
    fn internal_delay(&self) -> usize {
        self.latency() - self.frame
    }

    /// How many samples the output lags the input by.
    pub fn latency(&self) -> usize {
        self.frame
            + CAPTURE_DELAY
            + match self.linear {
                Some(_) => LINEAR_FRAMING,
                None => SUPPRESSED_FRAMING,
            }
    }

    /// Removes the echo of `reference` (what the loudspeaker played over the block) from each
    /// row of `mics` (the same block); the rows come back [`Self::latency`] samples late.
    pub fn process(&mut self, mics: &mut Array2<f32>, reference: &[f32]) -> Result<(), String> {
        let block = reference.len();
        if mics.ncols() != block || mics.nrows() != self.per_mic.len() {
            return Err(format!(
                "AEC3 got {} mics of {} samples and a reference of {block}, for {} mics",
                mics.nrows(),
                mics.ncols(),
                self.per_mic.len()
            ));
        }
        self.pending_reference.extend_from_slice(reference);
        for (pending, row) in self.pending.iter_mut().zip(mics.rows()) {
            pending.extend(row.iter());
        }
        let frames = self.pending_reference.len() / self.frame;
        for k in 0..frames {
            let span = k * self.frame..(k + 1) * self.frame;
            let silent = self.pending_reference[span.clone()]
                .iter()
                .all(|x| x.abs() < SILENT);
            let skipped = if self.skips_silence {
                self.quiet_frames.saturating_sub(QUIET_FRAMES)
            } else {
                0
            };
            self.quiet_frames = if silent { self.quiet_frames + 1 } else { 0 };
            let bypass = self.skips_silence && self.quiet_frames > QUIET_FRAMES;
            self.remember(span.clone());
            if bypass {
                self.pass_delayed();
                continue;
            }
            if skipped > 0 {
                // Silence was skipped: AEC3 hears the last of it first, its output dropped
                // (the bypass handed the same samples out).
                for ago in (1..=skipped.min(REPLAY_FRAMES)).rev() {
                    self.run_frame(Frame::Replay { ago });
                }
            }
            self.run_frame(Frame::Played(span));
        }
        let used = frames * self.frame;
        self.pending_reference.drain(..used);
        for pending in &mut self.pending {
            pending.drain(..used);
        }
        for (ready, mut row) in self.ready.iter_mut().zip(mics.rows_mut()) {
            for (dst, y) in row.iter_mut().zip(ready.drain(..block)) {
                *dst = y;
            }
        }
        Ok(())
    }

    /// Keeps frame `span` of the capture in `recent`, beside as much before it as a replay
    /// and the delay line need.
    fn remember(&mut self, span: std::ops::Range<usize>) {
        let keep = (REPLAY_FRAMES + 1) * self.frame + self.internal_delay();
        for (recent, pending) in self.recent.iter_mut().zip(&self.pending) {
            recent.extend(&pending[span.clone()]);
            let excess = recent.len().saturating_sub(keep);
            recent.drain(..excess);
        }
    }

    /// The capture of the newest frame in `recent`, as late as AEC3 would hand it out (the
    /// bypass starts after `QUIET_FRAMES` frames, so `recent` holds more than the delay).
    fn pass_delayed(&mut self) {
        let (frame, delay) = (self.frame, self.internal_delay());
        for (recent, ready) in self.recent.iter().zip(&mut self.ready) {
            // The newest frame ends at the back; its output is `delay` samples older.
            let end = recent.len() - delay;
            ready.extend(recent.range(end - frame..end));
        }
    }

    /// One 10 ms frame through every mic's AEC3; only a played frame's output is kept.
    fn run_frame(&mut self, which: Frame) {
        let ago = match &which {
            Frame::Played(span) => {
                for (dst, &x) in self
                    .render
                    .channel_mut(0)
                    .iter_mut()
                    .zip(&self.pending_reference[span.clone()])
                {
                    *dst = x * SCALE;
                }
                0
            }
            Frame::Replay { ago } => {
                self.render.channel_mut(0).fill(0.0);
                *ago
            }
        };
        let keep = matches!(which, Frame::Played(_));
        let frame = self.frame;
        for ((aec, recent), ready) in self
            .per_mic
            .iter_mut()
            .zip(&self.recent)
            .zip(&mut self.ready)
        {
            let aec = &mut aec.0;
            let end = recent.len() - ago * frame;
            for (dst, &x) in self
                .capture
                .channel_mut(0)
                .iter_mut()
                .zip(recent.range(end - frame..end))
            {
                *dst = x * SCALE;
            }
            aec.analyze_render(&mut self.render);
            aec.analyze_capture(&mut self.capture);
            // The delay is known (see `new`); AEC3's own estimator would cost it as much
            // again and first has to find it.
            aec.set_audio_buffer_delay(0);
            let out = match self.linear.as_mut() {
                Some(linear) => {
                    aec.process_capture_with_linear_output(&mut self.capture, linear, false);
                    &*linear
                }
                None => {
                    aec.process_capture(&mut self.capture, false);
                    &self.capture
                }
            };
            if keep {
                ready.extend(out.channel(0).iter().map(|y| y / SCALE));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::audio::echo::Canceller;

    #[test]
    fn the_block_processor_is_send() {
        fn send<T: Send>() {}
        send::<aec3::audio_processing::aec3::block_processor::BlockProcessor>();
    }

    #[test]
    fn its_output_lags_its_input_by_its_latency_in_blocks_of_any_length() {
        for (output, block) in [
            (Aec3Output::Linear, 320),
            (Aec3Output::Suppressed, 320),
            (Aec3Output::Linear, 256),
        ] {
            let mut aec = Aec3Canceller::new(16_000, 2, output).unwrap();
            let (len, at) = (64_000, 32_000);
            let mut mics = Array2::zeros((2, len));
            mics[[1, at]] = 0.5;
            let mut out = Array2::zeros((2, 0));
            for b in 0..len / block {
                let mut part = mics
                    .slice(ndarray::s![.., b * block..(b + 1) * block])
                    .to_owned();
                aec.process(&mut part, &vec![0.0; block]).unwrap();
                out = ndarray::concatenate![ndarray::Axis(1), out, part];
            }
            let peak = out
                .row(1)
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                .map(|(i, _)| i);
            let case = format!("{output:?}, blocks of {block}");
            assert_eq!(peak, Some(at + aec.latency()), "{case}");
            assert!((out[[1, at + aec.latency()]] - 0.5).abs() < 1e-3, "{case}");
            assert!(out.row(0).iter().all(|x| x.abs() < 1e-6), "{case}");
        }
    }

    #[test]
    fn skipping_silence_gives_what_running_through_it_gives() {
        let (fs, block) = (16_000, 320);
        // Played 0-2 s and 6-9 s, silent between and after; each mic hears its echo (a delay
        // and a decaying tail) over a noise of its own.
        let len = 12 * fs;
        let noise = crate::audio::testing::white_noise(len * 3, 3);
        let played: Vec<f32> = (0..len)
            .map(|i| {
                let t = i / fs;
                if t < 2 || (6..9).contains(&t) {
                    0.3 * noise[i]
                } else {
                    0.0
                }
            })
            .collect();
        let mics: Vec<Vec<f32>> = (0..2)
            .map(|m| {
                (0..len)
                    .map(|i| {
                        let echo = |d: usize, g: f32| if i >= d { g * played[i - d] } else { 0.0 };
                        echo(5 + m, 0.5) + echo(300 + 7 * m, 0.1) + 0.01 * noise[len * (m + 1) + i]
                    })
                    .collect()
            })
            .collect();
        // Each output sample at the index of the input sample it came from.
        let run = |skips: bool| {
            let mut aec = Aec3Canceller::new(fs as u32, 2, Aec3Output::Linear).unwrap();
            aec.skips_silence = skips;
            Canceller::Aec3(Box::new(aec))
                .process_recording(&mics, &played, block)
                .unwrap()
        };
        let (skipped, through) = (run(true), run(false));
        // Through the silence, sample for sample.
        let (a, b) = (3 * fs, 5 * fs);
        for m in 0..2 {
            assert_eq!(skipped[m][a..b], through[m][a..b], "mic {m}");
        }
        // Where it starts again, AEC3 hears silence before it, not what played before that
        // silence (the replay).
        let resumed = 6 * fs..6 * fs + fs / 10;
        let power = |x: &mut dyn Iterator<Item = f32>| x.map(|v| f64::from(v).powi(2)).sum::<f64>();
        let differs: f64 = (0..2)
            .map(|m| {
                power(
                    &mut skipped[m][resumed.clone()]
                        .iter()
                        .zip(&through[m][resumed.clone()])
                        .map(|(x, y)| x - y),
                )
            })
            .sum();
        let heard: f64 = (0..2)
            .map(|m| power(&mut mics[m][resumed.clone()].iter().copied()))
            .sum();
        let apart_db = 10.0 * (differs / heard).log10();
        assert!(
            apart_db < -40.0,
            "{apart_db:.1} dB apart where it starts again"
        );
        // Once it plays again, as much echo taken out.
        let echo_left_db = |out: &[Vec<f32>], m: usize| {
            let (mut left, mut echo) = (0.0f64, 0.0f64);
            for i in 6 * fs + fs / 2..9 * fs {
                let near = 0.01 * noise[len * (m + 1) + i];
                left += f64::from(out[m][i] - near).powi(2);
                echo += f64::from(mics[m][i] - near).powi(2);
            }
            10.0 * (left / echo).log10()
        };
        for m in 0..2 {
            let (a, b) = (echo_left_db(&skipped, m), echo_left_db(&through, m));
            assert!(
                a < -20.0 && (a - b).abs() < 1.0,
                "mic {m}: echo left {a:.1} dB skipping the silence, {b:.1} dB running through it"
            );
        }
    }

    #[test]
    fn it_runs_at_16_khz_only() {
        assert!(Aec3Canceller::new(48_000, 2, Aec3Output::Linear).is_err());
    }
}
