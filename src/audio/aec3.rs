//! WebRTC's AEC3 (the pure-Rust `aec3` port) behind the same call as our own canceller
//! ([`super::echo::EchoCanceller`]), so the pipeline can run either and `avatar bench
//! loudspeaker` compares them on the same meetings (docs/design.md section 11).
//!
//! AEC3 takes blocks of 64 samples on the 16-bit scale; blocks of any length are cut into
//! them. Its full output ends in a suppressor, here one per mic with gains of its own, which
//! the DOA's phases between mics do not survive intact; its linear output is the adaptive
//! filters' alone, as ours is.

use super::echo::SILENT;
use aec3::api::config::EchoCanceller3Config;
use aec3::audio_processing::aec3::aec_state::AecState;
use aec3::audio_processing::aec3::aec3_common::{
    BLOCK_SIZE, FFT_LENGTH_BY_2, NUM_BLOCKS_PER_SECOND, detect_optimization,
};
use aec3::audio_processing::aec3::block::Block;
use aec3::audio_processing::aec3::echo_path_variability::{DelayAdjustment, EchoPathVariability};
use aec3::audio_processing::aec3::echo_remover::EchoRemover;
use aec3::audio_processing::aec3::filter_analyzer::FilterAnalyzer;
use aec3::audio_processing::aec3::render_buffer::RenderBuffer;
use aec3::audio_processing::aec3::render_delay_buffer::{BufferingEvent, RenderDelayBuffer};
use aec3::audio_processing::aec3::render_signal_analyzer::RenderSignalAnalyzer;
use aec3::audio_processing::aec3::subtractor::Subtractor;
use aec3::audio_processing::aec3::subtractor_output::SubtractorOutput;
use aec3::audio_processing::logging::apm_data_dumper::ApmDataDumper;
use ndarray::Array2;

/// The sample scale AEC3 works on (WebRTC's float path keeps 16-bit magnitudes).
const SCALE: f32 = 32_768.0;
/// Magnitudes (on [`SCALE`]) from which AEC3 takes the capture as clipped.
const SATURATED: f32 = 32_700.0;

/// Samples the capture is delayed by before AEC3 sees it (see `new`).
const CAPTURE_DELAY: usize = 160;
/// Samples AEC3's suppressor delays its output by (its overlap-add, one block).
const SUPPRESSOR_DELAY: usize = BLOCK_SIZE;
/// Samples of silence the output starts with: a block, so that every block of the caller's
/// can be handed back whole, and a 10 ms frame more. The frame is the lag AEC3's own framing
/// (`EchoCanceller3`) added; without it the 150 development meetings of `avatar eval` scored
/// worse (UEI 9.081 against 9.123, 11 more turns missed; docs/benchmarks.md).
const OUTPUT_LEAD: usize = BLOCK_SIZE + 160;

/// Blocks of 64 samples AEC3's adaptive filters reach (32 ms; 13 by default). A shorter
/// filter re-converges sooner when a local talker starts over the loudspeaker; on the
/// development double talk of `avatar bench loudspeaker` 8 blocks kept as many of the talker's
/// slots as 13 and found them in more windows, and its echo still comes down by more than
/// 20 dB on the tests' 50-ms paths, which 7 blocks do not (docs/benchmarks.md).
const FILTER_BLOCKS: usize = 8;

/// Silent blocks after which the linear output is the capture delayed (120 ms): more than the
/// reach of AEC3's filters ([`FILTER_BLOCKS`]) and the capture delay.
const QUIET_BLOCKS: usize = 30;
/// Most skipped blocks replayed when the loudspeaker starts again (1 s). AEC3's slowest
/// statistics keep decaying through any silence, so after a longer one it starts from states
/// a second of silence left, not the whole silence: the echo it leaves once the loudspeaker
/// plays again differs by a fraction of a dB (the test below).
const REPLAY_BLOCKS: usize = 250;

/// AEC3's settings here, for `output`.
fn config(output: Aec3Output) -> EchoCanceller3Config {
    let mut config = EchoCanceller3Config::default();
    config.filter.export_linear_aec_output = output == Aec3Output::Linear;
    // The array's loopback is sample-aligned with its mics, so the echo arrives within a
    // millisecond of what was played, ahead of the earliest delay AEC3's render buffer can
    // align (it cancelled nothing of an echo 10 samples late, all of one 1600 late);
    // delaying the capture by 10 ms first puts the echo where it looks. The render buffer
    // aligns to this delay, which it is told of; the capture is delayed in `recent`.
    config.delay.fixed_capture_delay_samples = CAPTURE_DELAY;
    // The delay is known; AEC3's own estimator would cost as much as the rest and first
    // has to find it.
    config.delay.use_external_delay_estimator = true;
    config.filter.main.length_blocks = FILTER_BLOCKS;
    config.filter.shadow.length_blocks = FILTER_BLOCKS;
    config.filter.main_initial.length_blocks = FILTER_BLOCKS;
    config.filter.shadow_initial.length_blocks = FILTER_BLOCKS;
    config.validate();
    config
}

/// AEC3's adaptive filters for one mic, driven as the port's `EchoRemover` drives them, without
/// what only its suppressor's output uses: the capture's and the error's spectra, the ERLE and
/// ERL estimators, the reverberation model, comfort noise and metrics, which `EchoRemover` runs
/// even when told its output is unused (a fifth of AEC3's CPU here, docs/benchmarks.md). What
/// its filters do read of its state is kept: the capture's saturation (through an [`AecState`]
/// that is otherwise never updated), the direct path's delay (the port's [`FilterAnalyzer`],
/// for its render signal analyzer) and the end of its initial phase.
/// The port keeps the last and the choice between its two filters' outputs private, so they
/// are restated here; the test `each_mic_gets_what_the_ports_own_canceller_gives_it` holds them
/// to the port's whole canceller, sample for sample.
struct LinearRemover {
    subtractor: Subtractor,
    render_analyzer: RenderSignalAnalyzer,
    state: AecState,
    filter_analyzer: FilterAnalyzer,
    /// The direct path's delay in blocks, from the filter analyzer at the last block.
    filter_delay: i32,
    /// Blocks of strong render with the capture not saturated, the blocks after which AEC3
    /// leaves its initial phase (its faster initial filter settings), and whether the last
    /// block left it.
    strong_render_blocks: usize,
    initial_blocks: f32,
    initial_phase_ended: bool,
    /// A render block's energy over which it is strong.
    active_render_energy: f32,
    output: Vec<SubtractorOutput>,
    /// Whether the shadow filter's output may be taken where it is the better, and whether
    /// the last block took the main filter's.
    shadow_output_allowed: bool,
    main_output_last: bool,
}

impl LinearRemover {
    fn new(config: &EchoCanceller3Config) -> LinearRemover {
        let initial_s = if config.filter.conservative_initial_phase {
            5.0
        } else {
            config.filter.initial_state_seconds
        };
        let active = config.render_levels.active_render_limit;
        LinearRemover {
            subtractor: Subtractor::new(
                config.clone(),
                1,
                1,
                ApmDataDumper::new_unique(),
                detect_optimization(),
            ),
            render_analyzer: RenderSignalAnalyzer::new(config),
            state: AecState::new(config.clone(), 1),
            filter_analyzer: FilterAnalyzer::new(config, 1),
            filter_delay: 0,
            strong_render_blocks: 0,
            initial_blocks: initial_s * NUM_BLOCKS_PER_SECOND as f32,
            initial_phase_ended: false,
            active_render_energy: active * active * FFT_LENGTH_BY_2 as f32,
            output: vec![SubtractorOutput::default()],
            shadow_output_allowed: config.filter.enable_shadow_filter_output_usage,
            main_output_last: true,
        }
    }

    /// One block: the capture's echo removed by the filters, into `linear`.
    fn process(
        &mut self,
        delay_change: DelayAdjustment,
        saturated: bool,
        render: &RenderBuffer<'_>,
        capture: &Block,
        linear: &mut Block,
    ) {
        self.state.update_capture_saturation(saturated);
        if !matches!(delay_change, DelayAdjustment::None) {
            let variability = EchoPathVariability::new(false, delay_change, false);
            self.subtractor.handle_echo_path_change(&variability);
            // AEC3's state starts over (its saturation flag included); its delay does not.
            self.state.handle_echo_path_change(&variability);
            self.filter_analyzer.reset();
            self.strong_render_blocks = 0;
            self.initial_phase_ended = false;
        }
        let delay = (self.filter_delay >= 0).then_some(self.filter_delay as usize);
        self.render_analyzer.update(render, delay);
        if self.initial_phase_ended {
            self.subtractor.exit_initial_state();
        }
        self.subtractor.process(
            render,
            capture,
            &self.render_analyzer,
            &self.state,
            &mut self.output,
        );
        self.form_linear_output(linear.view_mut(0, 0));

        let (mut consistent, mut gain) = (false, 0.0);
        self.filter_analyzer.update(
            self.subtractor.filter_impulse_responses(),
            render,
            &mut consistent,
            &mut gain,
        );
        self.filter_delay = self.filter_analyzer.filter_delays_blocks()[0];
        let aligned = render.block(-(self.filter_delay as isize));
        let active = aligned
            .band_channels(0)
            .any(|x| x.iter().map(|v| v * v).sum::<f32>() > self.active_render_energy);
        let was_initial = (self.strong_render_blocks as f32) < self.initial_blocks;
        if active && !self.state.saturated_capture() {
            self.strong_render_blocks += 1;
        }
        let initial = (self.strong_render_blocks as f32) < self.initial_blocks;
        self.initial_phase_ended = was_initial && !initial;
    }

    /// The main filter's error, or the shadow filter's where it is clearly the lower, with the
    /// first 30 samples cross-faded when the choice changes (as the port's echo remover forms
    /// its linear output).
    fn form_linear_output(&mut self, out: &mut [f32; BLOCK_SIZE]) {
        const CROSSFADE: usize = 30;
        let o = &self.output[0];
        let block_power = |level: f32| level * level * BLOCK_SIZE as f32;
        let use_main = !self.shadow_output_allowed
            || !((o.e2_shadow < 0.9 * o.e2_main
                && o.y2 > block_power(30.0)
                && (o.s2_main > block_power(60.0) || o.s2_shadow > block_power(60.0)))
                || (o.e2_shadow < o.e2_main && o.y2 < o.e2_main));
        let pick = |main: bool| if main { &o.e_main } else { &o.e_shadow };
        let (from, to) = (pick(self.main_output_last), pick(use_main));
        out.copy_from_slice(to);
        if self.main_output_last != use_main {
            let step = 1.0 / (CROSSFADE as f32 + 1.0);
            for k in 0..CROSSFADE {
                let a = (k as f32 + 1.0) * step;
                out[k] = a * to[k] + (1.0 - a) * from[k];
            }
        }
        self.main_output_last = use_main;
    }
}

/// A mic's echo remover: AEC3's filters alone, or the port's whole echo remover (its filters,
/// then its suppressor).
enum MicRemover {
    Linear(Box<LinearRemover>),
    Suppressed(Box<EchoRemover>),
}

/// A block [`Aec3Canceller::run_block`] feeds AEC3.
enum Fed {
    /// The newest block of `recent`, with this span of the pending reference played.
    Played(std::ops::Range<usize>),
    /// The block `ago` blocks before the newest of `recent` (which holds every block skipped
    /// since, up to `REPLAY_BLOCKS`), with silence played: a replay, its output dropped.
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

/// AEC3 built from the port's parts rather than its `EchoCanceller3`, which holds what was
/// played once per capture channel: its multichannel capture cancelled next to nothing of a
/// two-mic echo that its mono capture took down by 44 dB (the same room, the same signals), so
/// each mic needs its own mono echo remover, and four `EchoCanceller3`s buffered, decimated and
/// transformed the same played signal four times. Here one render buffer serves every mic's
/// remover, fed as `EchoCanceller3`'s block processor feeds it, in 64-sample blocks.
pub struct Aec3Canceller {
    /// What was played, as AEC3's filters read it.
    render: RenderDelayBuffer,
    /// One mono echo remover per mic.
    per_mic: Vec<MicRemover>,
    output: Aec3Output,
    /// Whether a capture block has been through; AEC3 resets the render buffer at the first.
    capturing: bool,
    /// What has come in and does not yet make a whole block: per mic, and what was played.
    pending: Vec<Vec<f32>>,
    pending_reference: Vec<f32>,
    /// Per mic, what has come out and not yet been handed back ([`OUTPUT_LEAD`] first).
    ready: Vec<Vec<f32>>,
    render_block: Block,
    capture_block: Block,
    linear_block: Block,
    /// Consecutive silent blocks of what was played, and per mic at least the last
    /// `REPLAY_BLOCKS + 1` blocks of capture with `CAPTURE_DELAY` samples before them (what
    /// AEC3 is fed, what the bypass of the linear output hands out and what a replay feeds).
    quiet_blocks: usize,
    recent: Vec<Vec<f32>>,
    /// Whether the linear output skips silence ([`QUIET_BLOCKS`]); off only in tests, to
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
        let rate = sample_rate as i32;
        let config = config(output);
        let mut render = RenderDelayBuffer::new(config.clone(), rate, 1);
        render.set_audio_buffer_delay(0);
        let per_mic = (0..mics)
            .map(|_| match output {
                Aec3Output::Linear => MicRemover::Linear(Box::new(LinearRemover::new(&config))),
                Aec3Output::Suppressed => {
                    MicRemover::Suppressed(Box::new(EchoRemover::new(config.clone(), rate, 1, 1)))
                }
            })
            .collect();
        Ok(Aec3Canceller {
            render,
            per_mic,
            output,
            capturing: false,
            pending: vec![Vec::new(); mics],
            pending_reference: Vec::new(),
            ready: vec![vec![0.0; OUTPUT_LEAD]; mics],
            render_block: Block::new(1, 1),
            capture_block: Block::new(1, 1),
            linear_block: Block::new(1, 1),
            quiet_blocks: 0,
            recent: vec![vec![0.0; CAPTURE_DELAY]; mics],
            skips_silence: output == Aec3Output::Linear,
        })
    }

    /// How many samples the output lags the input by.
    pub fn latency(&self) -> usize {
        OUTPUT_LEAD
            + CAPTURE_DELAY
            + match self.output {
                Aec3Output::Linear => 0,
                Aec3Output::Suppressed => SUPPRESSOR_DELAY,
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
        let blocks = self.pending_reference.len() / BLOCK_SIZE;
        for k in 0..blocks {
            let span = k * BLOCK_SIZE..(k + 1) * BLOCK_SIZE;
            let silent = self.pending_reference[span.clone()]
                .iter()
                .all(|x| x.abs() < SILENT);
            let skipped = if self.skips_silence {
                self.quiet_blocks.saturating_sub(QUIET_BLOCKS)
            } else {
                0
            };
            self.quiet_blocks = if silent { self.quiet_blocks + 1 } else { 0 };
            let bypass = self.skips_silence && self.quiet_blocks > QUIET_BLOCKS;
            self.remember(span.clone());
            if bypass {
                self.pass_delayed();
                continue;
            }
            if skipped > 0 {
                // Silence was skipped: AEC3 hears the last of it first, its output dropped
                // (the bypass handed the same samples out).
                for ago in (1..=skipped.min(REPLAY_BLOCKS)).rev() {
                    self.run_block(Fed::Replay { ago });
                }
            }
            self.run_block(Fed::Played(span));
        }
        let used = blocks * BLOCK_SIZE;
        self.pending_reference.drain(..used);
        for pending in &mut self.pending {
            pending.drain(..used);
        }
        for (ready, mut row) in self.ready.iter_mut().zip(mics.rows_mut()) {
            row.assign(&ndarray::aview1(&ready[..block]));
            ready.drain(..block);
        }
        Ok(())
    }

    /// Keeps block `span` of the capture in `recent`, beside as much before it as a replay
    /// and the delay need.
    fn remember(&mut self, span: std::ops::Range<usize>) {
        let keep = (REPLAY_BLOCKS + 1) * BLOCK_SIZE + CAPTURE_DELAY;
        for (recent, pending) in self.recent.iter_mut().zip(&self.pending) {
            recent.extend_from_slice(&pending[span.clone()]);
            // Trimmed once it holds twice what is kept, so that a block costs a copy and
            // not a shift of everything kept.
            if recent.len() > 2 * keep {
                recent.drain(..recent.len() - keep);
            }
        }
    }

    /// The delayed capture of the block `ago` blocks before the newest in `recent`.
    fn delayed(recent: &[f32], ago: usize) -> &[f32] {
        let end = recent.len() - ago * BLOCK_SIZE - CAPTURE_DELAY;
        &recent[end - BLOCK_SIZE..end]
    }

    /// The capture of the newest block in `recent`, as late as AEC3 would hand it out.
    fn pass_delayed(&mut self) {
        for (recent, ready) in self.recent.iter().zip(&mut self.ready) {
            ready.extend_from_slice(Self::delayed(recent, 0));
        }
    }

    /// One block through the render buffer and every mic's remover, in the order AEC3's
    /// block processor takes them; only a played block's output is kept.
    fn run_block(&mut self, fed: Fed) {
        let played = self.render_block.view_mut(0, 0);
        let ago = match &fed {
            Fed::Played(span) => {
                for (dst, &x) in played.iter_mut().zip(&self.pending_reference[span.clone()]) {
                    *dst = x * SCALE;
                }
                0
            }
            Fed::Replay { ago } => {
                played.fill(0.0);
                *ago
            }
        };
        let overrun = matches!(
            self.render.insert(&self.render_block),
            BufferingEvent::RenderOverrun
        );
        if !self.capturing {
            self.capturing = true;
            self.render.reset();
        }
        self.render.prepare_capture_processing();
        self.render.align_from_external_delay();
        let render = self.render.render_buffer();
        let delay_change = if overrun {
            DelayAdjustment::BufferFlush
        } else {
            DelayAdjustment::None
        };
        let keep = matches!(fed, Fed::Played(_));
        for ((remover, recent), ready) in self
            .per_mic
            .iter_mut()
            .zip(&self.recent)
            .zip(&mut self.ready)
        {
            let capture = self.capture_block.view_mut(0, 0);
            for (dst, &x) in capture.iter_mut().zip(Self::delayed(recent, ago)) {
                *dst = x * SCALE;
            }
            let saturated = capture.iter().any(|x| x.abs() >= SATURATED);
            let out = match remover {
                MicRemover::Linear(remover) => {
                    remover.process(
                        delay_change,
                        saturated,
                        &render,
                        &self.capture_block,
                        &mut self.linear_block,
                    );
                    &self.linear_block
                }
                MicRemover::Suppressed(remover) => {
                    remover.process_capture(
                        EchoPathVariability::new(false, delay_change, false),
                        saturated,
                        None,
                        &render,
                        None,
                        &mut self.capture_block,
                    );
                    &self.capture_block
                }
            };
            if keep {
                ready.extend(out.view(0, 0).iter().map(|y| y / SCALE));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::audio::echo::Canceller;

    /// Two mics, each hearing the echo of `played` (its direct path `direct[m]` samples late,
    /// and a decaying tail) over a noise of its own (from `noise`, which holds three times
    /// `played`'s length).
    fn echoed(played: &[f32], noise: &[f32], direct: [usize; 2]) -> Vec<Vec<f32>> {
        let len = played.len();
        (0..2)
            .map(|m| {
                (0..len)
                    .map(|i| {
                        let echo = |d: usize, g: f32| if i >= d { g * played[i - d] } else { 0.0 };
                        echo(direct[m], 0.5)
                            + echo(300 + 7 * m, 0.1)
                            + 0.01 * noise[len * (m + 1) + i]
                    })
                    .collect()
            })
            .collect()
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
    fn each_mic_gets_what_the_ports_own_canceller_gives_it() {
        use aec3::api::control::EchoControl;
        use aec3::audio_processing::aec3::echo_canceller3::EchoCanceller3;
        use aec3::audio_processing::audio_buffer::AudioBuffer;
        // 4 s played: noise, half a second of silence, a tone (narrowband, which AEC3 treats
        // apart, by the direct path's delay), noise again. The second mic's direct path is four
        // blocks late, and the silence starts three blocks before AEC3 has heard the 2.5 s of
        // playing that end its initial phase, as it takes them at that delay.
        let (fs, len) = (16_000, 64_000);
        let noise = crate::audio::testing::white_noise(len * 3, 5);
        let silence = 622 * BLOCK_SIZE;
        let played: Vec<f32> = (0..len)
            .map(|i| match i {
                _ if i < silence => 0.3 * noise[i],
                _ if i < silence + fs / 2 => 0.0,
                _ if i < silence + fs => {
                    0.3 * (std::f32::consts::TAU * 1000.0 * i as f32 / fs as f32).sin()
                }
                _ => 0.3 * noise[i],
            })
            .collect();
        let mics = echoed(&played, &noise, [5, 5 + 4 * BLOCK_SIZE]);
        let mut ours = Aec3Canceller::new(fs as u32, 2, Aec3Output::Linear).unwrap();
        ours.skips_silence = false;
        let ours = Canceller::Aec3(Box::new(ours))
            .process_recording(&mics, &played, 320)
            .unwrap();
        // The port's whole canceller, one per mic, fed its 10 ms frames; it delays the capture
        // itself by the same setting, and its framing adds a block.
        let port_lag = CAPTURE_DELAY + BLOCK_SIZE;
        for (m, mic) in mics.iter().enumerate() {
            let mut aec = EchoCanceller3::new(config(Aec3Output::Linear), fs as i32, 1, 1);
            let buffer = || AudioBuffer::from_sample_rates(fs, 1, fs, 1, fs);
            let (mut render, mut capture, mut linear) = (buffer(), buffer(), buffer());
            let mut port = Vec::new();
            for (x, y) in played
                .chunks_exact(fs / 100)
                .zip(mic.chunks_exact(fs / 100))
            {
                for (dst, v) in render.channel_mut(0).iter_mut().zip(x) {
                    *dst = v * SCALE;
                }
                for (dst, v) in capture.channel_mut(0).iter_mut().zip(y) {
                    *dst = v * SCALE;
                }
                aec.analyze_render(&mut render);
                aec.analyze_capture(&mut capture);
                aec.set_audio_buffer_delay(0);
                aec.process_capture_with_linear_output(&mut capture, &mut linear, false);
                port.extend(linear.channel(0).iter().map(|v| v / SCALE));
            }
            let port = &port[port_lag..];
            let n = ours[m].len().min(port.len());
            assert!(n > len - fs / 10, "mic {m}: {n} samples compared");
            assert_eq!(ours[m][..n], port[..n], "mic {m}");
        }
    }

    #[test]
    fn skipping_silence_gives_what_running_through_it_gives() {
        let (fs, block) = (16_000, 320);
        // Played 0-2 s and 6-9 s, silent between and after, and echoed.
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
        let mics = echoed(&played, &noise, [5, 6]);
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
