//! MicCapture: multichannel audio from an ALSA device, a WAV file, or the simulated room.
//!
//! A capture thread reads blocks of `sample_rate / rate_hz` frames, keeps the channels that are
//! microphones (in array order), and hands [`AudioFrame`]s to the actor through a bounded source
//! channel; the actor forwards them, with the echo of the robot's own loudspeaker taken out of
//! each mic when the device gives what it played (`reference_channel`; `echo_canceller`,
//! `echo_filter_ms`, see [`Canceller`]). ALSA overruns are recovered, counted and reported as
//! `overrun` events, never fatal. Timestamps: a file's are sample counts; a live device's are
//! sample counts too, anchored to the run clock by the first read (the clock at the end of the
//! read, minus the block and the device's delay), so consecutive blocks abut exactly as the DOA
//! needs; an overrun, or the two clocks drifting apart, anchors them again ([`SampleClock`]).

use crate::audio::echo::{Canceller, CancellerKind};
use crate::messages::events::EventKind;
use crate::messages::{AudioFrame, Message, MessageKind};
use crate::pipeline::params::Params;
use crate::pipeline::schema::OverflowPolicy;
use crate::pipeline::spec::{
    ActorConfig, ActorSpec, KindSpec, ParseContext, PortSpec, RateSpec, SimulatedDevice,
};
use crate::runtime::ActorKind;
use crate::runtime::Env;
use crate::runtime::behavior::{Behavior, CaptureThread, Outbox, SourceSender, StartContext};
use crate::runtime::stats::thread_cpu_time;
use ndarray::Array2;
use serde::Deserialize;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub const KIND: ActorKind = ActorKind {
    spec: KindSpec {
        name: "mic_capture",
        summary: "audio from an ALSA device, a WAV file or the simulated room",
        inputs: &[],
        outputs: &[PortSpec {
            name: "audio",
            kind: MessageKind::Audio,
            required: false,
        }],
        rate: Some(RateSpec {
            default_hz: 50.0,
            min_hz: 31.25,
            max_hz: 62.5,
            meaning: "audio blocks per second (16 to 32 ms blocks)",
            bounded_by_input: None,
        }),
        parse,
        // A WAV file or the simulation brings its own rate; ALSA is asked for one.
        sample_rate: Some(
            |config, _| match &config.downcast_ref::<MicConfig>()?.source {
                MicSource::Alsa(alsa) => Some(alsa.sample_rate),
                MicSource::Wav { .. } | MicSource::Sim => None,
            },
        ),
    },
    build,
};

#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
enum SourceKind {
    Alsa,
    Wav,
    Sim,
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
pub enum SampleFormat {
    #[serde(rename = "S16_LE")]
    S16Le,
    #[serde(rename = "S32_LE")]
    S32Le,
}

/// Known microphone arrays: their ALSA channel count, sample format and mic channels.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
enum ArrayPreset {
    /// ReSpeaker 4-Mic Array HAT for Raspberry Pi: 4 channels, S32_LE.
    Respeaker4Hat,
    /// ReSpeaker USB 4-mic array: 6 channels (0 processed, 1-4 raw mics, 5 playback), S16_LE.
    RespeakerUsb,
}

/// Whether a file plays at the speed it was recorded or as fast as the pipeline takes it.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Pace {
    Realtime,
    Fast,
}

#[derive(Clone, Debug, PartialEq)]
pub struct AlsaConfig {
    pub device: String,
    pub sample_rate: u32,
    pub channels: u32,
    pub format: SampleFormat,
    pub mic_channels: Vec<usize>,
    /// The channel that carries what the robot's loudspeaker played, if the device has one.
    pub reference_channel: Option<usize>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum MicSource {
    Alsa(AlsaConfig),
    Wav {
        path: PathBuf,
        pace: Pace,
        /// `None`: every channel of the file is a microphone.
        mic_channels: Option<Vec<usize>>,
    },
    Sim,
}

#[derive(Clone, Debug, PartialEq)]
pub struct MicConfig {
    pub source: MicSource,
    /// How much echo of the robot's loudspeaker is cancelled, seconds; 0: none.
    pub echo_filter_s: f64,
    /// Which canceller does it.
    pub echo_canceller: CancellerKind,
    pub block_s: f64,
    /// Capacity of the channel from the capture thread.
    pub queue: usize,
}

fn parse(p: &mut Params<'_>, ctx: &ParseContext<'_>) -> Option<ActorConfig> {
    let source = p.required::<SourceKind>("source", "\"alsa\", \"wav\" or \"sim\"")?;
    let queue = p.or::<usize>("queue", 8);
    let source = match source {
        SourceKind::Alsa => {
            let preset = p.or("array", ArrayPreset::Respeaker4Hat);
            let (channels, format, mics, reference) = match preset {
                ArrayPreset::Respeaker4Hat => (4, SampleFormat::S32Le, vec![0, 1, 2, 3], None),
                ArrayPreset::RespeakerUsb => (6, SampleFormat::S16Le, vec![1, 2, 3, 4], Some(5)),
            };
            let cfg = AlsaConfig {
                device: p.or("device", "default".to_string()),
                sample_rate: p.or("sample_rate", 16_000),
                channels: p.or("channels", channels),
                format: p.or("format", format),
                mic_channels: p.or("mic_channels", mics),
                reference_channel: p.optional("reference_channel").or(reference),
            };
            if cfg
                .reference_channel
                .is_some_and(|c| c >= cfg.channels as usize)
            {
                p.reject(
                    "reference_channel",
                    format!("expected a channel of the {}-channel stream", cfg.channels),
                );
            }
            if let Some(&c) = cfg
                .mic_channels
                .iter()
                .find(|&&c| c >= cfg.channels as usize)
            {
                p.reject(
                    "mic_channels",
                    format!(
                        "channel {c} does not exist in a {}-channel stream",
                        cfg.channels
                    ),
                );
            }
            MicSource::Alsa(cfg)
        }
        SourceKind::Wav => {
            let path = ctx.resolve(&p.required::<String>("path", "the WAV file to play")?);
            if !path.is_file() {
                p.reject("path", format!("no such file: {}", path.display()));
            }
            MicSource::Wav {
                path,
                pace: p.or("pace", Pace::Realtime),
                mic_channels: p.optional("mic_channels"),
            }
        }
        SourceKind::Sim => {
            ctx.uses_simulated(SimulatedDevice::Capture);
            MicSource::Sim
        }
    };
    let echo_filter_s = p.or_within::<f64>(
        "echo_filter_ms",
        64.0,
        0.0..=500.0,
        "expected 0 (off) to 500 ms",
    ) / 1000.0;
    let echo_canceller = p.or("echo_canceller", CancellerKind::Aec3Linear);
    Some(Arc::new(MicConfig {
        source,
        echo_filter_s,
        echo_canceller,
        block_s: 1.0 / ctx.rate_hz,
        queue: queue.max(1),
    }))
}

fn build(spec: &ActorSpec) -> Result<Box<dyn Behavior>, String> {
    Ok(Box::new(MicCapture {
        config: spec.config::<MicConfig>().clone(),
        capture: None,
        echo: None,
        overruns: Arc::new(AtomicU64::new(0)),
        overruns_reported: 0,
    }))
}

pub struct MicCapture {
    config: MicConfig,
    capture: Option<CaptureThread>,
    /// Made at the first block that carries what the loudspeaker played.
    echo: Option<Canceller>,
    overruns: Arc<AtomicU64>,
    overruns_reported: u64,
}

impl Behavior for MicCapture {
    fn start(&mut self, ctx: &mut StartContext<'_>) -> Result<(), String> {
        let policy = match &self.config.source {
            // A file read as fast as the pipeline takes it must wait, not lose blocks.
            MicSource::Wav {
                pace: Pace::Fast, ..
            } => OverflowPolicy::Block,
            _ => OverflowPolicy::DropOldest,
        };
        let sender = ctx.source("capture", self.config.queue, policy);
        let thread = match &self.config.source {
            MicSource::Alsa(cfg) => spawn_alsa(
                cfg.clone(),
                self.config.block_s,
                sender.clone(),
                ctx.env().clone(),
                self.overruns.clone(),
            )?,
            MicSource::Wav {
                path,
                pace,
                mic_channels,
            } => {
                let progress = ctx.env().resources.get_or_try_insert(ctx.actor(), || {
                    Ok::<_, String>(WavProgress {
                        started: Instant::now(),
                        frames_sent: AtomicU64::new(0),
                    })
                })?;
                spawn_wav(
                    path.clone(),
                    *pace,
                    mic_channels.clone(),
                    self.config.block_s,
                    sender.clone(),
                    progress,
                )?
            }
            MicSource::Sim => ctx
                .env()
                .devices("source")
                .and_then(|d| d.spawn_microphones(self.config.block_s, sender.clone()))
                .map_err(|e| e.to_string())?,
        };
        self.capture = Some(CaptureThread::new(sender, thread));
        Ok(())
    }

    fn handle(&mut self, msg: Message, out: &mut Outbox<'_>) -> Result<(), String> {
        let t = msg.t();
        if let Message::Audio(mut a) = msg {
            if let Some(reference) = a.reference.clone()
                && self.config.echo_filter_s > 0.0
            {
                let echo = match &mut self.echo {
                    Some(echo) => echo,
                    None => self.echo.insert(Canceller::new(
                        self.config.echo_canceller,
                        self.config.echo_filter_s,
                        a.sample_rate,
                        a.samples.nrows(),
                    )?),
                };
                echo.process(Arc::make_mut(&mut a.samples), &reference)?;
                // What comes out was captured that much earlier.
                a.t -= echo.latency() as f64 / a.sample_rate as f64;
            }
            out.send(Message::Audio(a));
        }
        let overruns = self.overruns.load(Ordering::Relaxed);
        if overruns > self.overruns_reported {
            out.event(
                t,
                EventKind::Overrun {
                    count: overruns - self.overruns_reported,
                    total: overruns,
                },
            );
            self.overruns_reported = overruns;
        }
        Ok(())
    }

    fn stop(&mut self) {
        if let Some(c) = self.capture.take() {
            c.stop();
        }
    }
}

/// Turns interleaved frames into a planar block of the chosen channels.
fn planar(interleaved: &[f32], channels: usize, mics: &[usize]) -> Array2<f32> {
    let frames = interleaved.len() / channels;
    Array2::from_shape_fn((mics.len(), frames), |(m, i)| {
        interleaved[i * channels + mics[m]]
    })
}

/// How far a file has been played, kept across restarts of the actor: a restarted file source
/// goes on where the last one stopped (or, paced in real time, where the clock is now), as a live
/// microphone would, instead of replaying the recording from its start.
struct WavProgress {
    started: Instant,
    frames_sent: AtomicU64,
}

fn spawn_wav(
    path: PathBuf,
    pace: Pace,
    mics: Option<Vec<usize>>,
    block_s: f64,
    sender: SourceSender,
    progress: Arc<WavProgress>,
) -> Result<JoinHandle<()>, String> {
    let mut reader = hound::WavReader::open(&path)
        .map_err(|e| format!("cannot read WAV file {}: {e}", path.display()))?;
    let spec = reader.spec();
    let channels = spec.channels as usize;
    let mics = mics.unwrap_or_else(|| (0..channels).collect());
    if let Some(&c) = mics.iter().find(|&&c| c >= channels) {
        return Err(format!(
            "WAV file {} has {channels} channels; mic channel {c} does not exist",
            path.display()
        ));
    }
    let rate = spec.sample_rate;
    let block = ((rate as f64 * block_s).round() as usize).max(1);
    let sent = progress.frames_sent.load(Ordering::Acquire) as usize;
    let resume = match pace {
        Pace::Fast => sent,
        Pace::Realtime => {
            sent.max((progress.started.elapsed().as_secs_f64() * rate as f64) as usize)
        }
    }
    .min(reader.duration() as usize);
    reader.seek(resume as u32).map_err(|e| {
        format!(
            "WAV file {}: cannot resume at frame {resume}: {e}",
            path.display()
        )
    })?;
    let samples = crate::audio::wav::WavSamples::new(reader, &path)
        .map_err(|e| e.to_string())?
        .starting_at(resume as u64);
    std::thread::Builder::new()
        .name("mic-wav".into())
        .spawn(move || {
            let started = progress.started;
            let mut frame_index = resume;
            let mut buf = Vec::with_capacity(block * channels);
            let mut samples = samples;
            let mut cpu_mark = thread_cpu_time();
            loop {
                if sender.is_closed() {
                    return;
                }
                buf.clear();
                for s in samples.by_ref().take(block * channels) {
                    match s {
                        Ok(s) => buf.push(s),
                        Err(e) => return sender.fail(e.to_string()),
                    }
                }
                let frames = buf.len() / channels;
                if frames == 0 {
                    if let Some(cut) = samples.truncated() {
                        tracing::warn!("{}: {cut}", path.display());
                    }
                    sender.finish();
                    return;
                }
                let t = frame_index as f64 / rate as f64;
                if pace == Pace::Realtime {
                    let due = Duration::from_secs_f64(t + frames as f64 / rate as f64);
                    if let Some(wait) = due.checked_sub(started.elapsed()) {
                        std::thread::sleep(wait);
                    }
                }
                let block = planar(&buf[..frames * channels], channels, &mics);
                frame_index += frames;
                progress
                    .frames_sent
                    .store(frame_index as u64, Ordering::Release);
                let now = thread_cpu_time();
                sender.add_cpu(now.saturating_sub(cpu_mark));
                cpu_mark = now;
                sender.send(Message::Audio(AudioFrame {
                    t,
                    sample_rate: rate,
                    samples: Arc::new(block),
                    reference: None,
                }));
            }
        })
        .map_err(|e| format!("cannot start the capture thread: {e}"))
}

/// How far a device's sample count may drift from the run clock before it is anchored again.
const MAX_CLOCK_DRIFT_S: f64 = 0.05;

/// Capture times of a live device's blocks, by sample count from an anchor on the run clock.
/// Each read's own clock reading jitters by the scheduler's latency; the samples do not.
#[derive(Debug)]
struct SampleClock {
    rate: f64,
    anchor: Option<f64>,
    frames: u64,
}

impl SampleClock {
    fn new(rate: f64) -> Self {
        SampleClock {
            rate,
            anchor: None,
            frames: 0,
        }
    }

    /// The capture time of a block of `n` frames whose first frame the run clock dates at
    /// `clock_t`.
    fn stamp(&mut self, clock_t: f64, n: usize) -> f64 {
        let counted = self.anchor.map(|a| a + self.frames as f64 / self.rate);
        let t = match counted {
            Some(c) if (c - clock_t).abs() <= MAX_CLOCK_DRIFT_S => c,
            _ => {
                self.anchor = Some(clock_t);
                self.frames = 0;
                clock_t
            }
        };
        self.frames += n as u64;
        t
    }

    /// Samples were lost (an overrun): the next block is anchored afresh.
    fn lost_samples(&mut self) {
        self.anchor = None;
    }
}

fn spawn_alsa(
    cfg: AlsaConfig,
    block_s: f64,
    sender: SourceSender,
    env: Arc<Env>,
    overruns: Arc<AtomicU64>,
) -> Result<JoinHandle<()>, String> {
    use alsa::pcm::{Access, Format, HwParams, PCM};
    use alsa::{Direction, ValueOr};
    let device = cfg.device.clone();
    let err = |what: &str, e: alsa::Error| format!("ALSA device \"{device}\": {what}: {e}");
    let pcm = PCM::new(&cfg.device, Direction::Capture, false)
        .map_err(|e| err("cannot open it for capture", e))?;
    let block = ((cfg.sample_rate as f64 * block_s).round() as usize).max(1);
    {
        let hw = HwParams::any(&pcm).map_err(|e| err("no hardware parameters", e))?;
        hw.set_access(Access::RWInterleaved)
            .map_err(|e| err("interleaved access refused", e))?;
        let format = match cfg.format {
            SampleFormat::S16Le => Format::S16LE,
            SampleFormat::S32Le => Format::S32LE,
        };
        hw.set_format(format)
            .map_err(|e| err(&format!("format {format} refused"), e))?;
        hw.set_channels(cfg.channels).map_err(|e| {
            err(
                &format!(
                    "{} channels refused (pipeline file says channels = {})",
                    cfg.channels, cfg.channels
                ),
                e,
            )
        })?;
        hw.set_rate(cfg.sample_rate, ValueOr::Nearest)
            .map_err(|e| err(&format!("rate {} Hz refused", cfg.sample_rate), e))?;
        hw.set_period_size_near(block as alsa::pcm::Frames, ValueOr::Nearest)
            .map_err(|e| err("period size refused", e))?;
        hw.set_buffer_size_near((block * 8) as alsa::pcm::Frames)
            .map_err(|e| err("buffer size refused", e))?;
        pcm.hw_params(&hw)
            .map_err(|e| err("cannot apply the hardware parameters", e))?;
    }
    pcm.prepare().map_err(|e| err("cannot prepare", e))?;
    let channels = cfg.channels as usize;
    let rate = cfg.sample_rate as f64;
    std::thread::Builder::new()
        .name("mic-alsa".into())
        .spawn(move || {
            let mut raw16 = vec![0i16; block * channels];
            let mut raw32 = vec![0i32; block * channels];
            let mut floats = vec![0f32; block * channels];
            let mut clock = SampleClock::new(rate);
            let mut cpu_mark = thread_cpu_time();
            while !sender.is_closed() {
                let read = match cfg.format {
                    SampleFormat::S16Le => pcm
                        .io_i16()
                        .and_then(|io| io.readi(&mut raw16))
                        .inspect(|&n| {
                            for (f, s) in floats.iter_mut().zip(&raw16[..n * channels]) {
                                *f = *s as f32 / 32768.0;
                            }
                        }),
                    SampleFormat::S32Le => pcm
                        .io_i32()
                        .and_then(|io| io.readi(&mut raw32))
                        .inspect(|&n| {
                            for (f, s) in floats.iter_mut().zip(&raw32[..n * channels]) {
                                *f = *s as f32 / 2_147_483_648.0;
                            }
                        }),
                };
                match read {
                    Ok(n) if n > 0 => {
                        let delay = pcm.delay().unwrap_or(0).max(0) as f64;
                        let t = clock.stamp(env.now() - (n as f64 + delay) / rate, n);
                        let now = thread_cpu_time();
                        sender.add_cpu(now.saturating_sub(cpu_mark));
                        cpu_mark = now;
                        sender.send(Message::Audio(AudioFrame {
                            t,
                            sample_rate: cfg.sample_rate,
                            samples: Arc::new(planar(
                                &floats[..n * channels],
                                channels,
                                &cfg.mic_channels,
                            )),
                            reference: cfg.reference_channel.map(|c| {
                                floats[..n * channels]
                                    .iter()
                                    .skip(c)
                                    .step_by(channels)
                                    .copied()
                                    .collect()
                            }),
                        }));
                    }
                    Ok(_) => {}
                    Err(e) => {
                        // EPIPE is an overrun: the pipeline fell behind the device. Recover and go on.
                        if e.errno() == libc::EPIPE {
                            overruns.fetch_add(1, Ordering::Relaxed);
                        }
                        clock.lost_samples();
                        if let Err(e) = pcm.try_recover(e, true) {
                            sender.fail(format!("ALSA device \"{}\" failed: {e}", cfg.device));
                            return;
                        }
                    }
                }
            }
        })
        .map_err(|e| format!("cannot start the capture thread: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn live_blocks_abut_by_sample_count_whatever_the_clock_readings_jitter() {
        let mut c = SampleClock::new(16_000.0);
        // 20 ms blocks read late by 0-9 ms each.
        let jitter = [0.004, 0.009, 0.0, 0.006, 0.002];
        let stamps: Vec<f64> = (0..5)
            .map(|k| c.stamp(10.0 + 0.02 * k as f64 + jitter[k], 320))
            .collect();
        for (k, t) in stamps.iter().enumerate() {
            assert!(
                (t - (10.004 + 0.02 * k as f64)).abs() < 1e-9,
                "block {k}: {t}"
            );
        }
        // The device's clock 60 ms away from the run's: anchored again.
        assert_eq!(c.stamp(10.16 + 0.06, 320), 10.22);
        // An overrun lost samples: the next block starts a new anchor.
        c.lost_samples();
        assert_eq!(c.stamp(11.0, 320), 11.0);
        assert!((c.stamp(11.02, 320) - 11.02).abs() < 1e-9);
    }

    #[test]
    fn planar_picks_the_mic_channels_in_array_order() {
        // 2 frames of a 6-channel stream, value = 10 * frame + channel.
        let interleaved: Vec<f32> = (0..2)
            .flat_map(|f| (0..6).map(move |c| (10 * f + c) as f32))
            .collect();
        let p = planar(&interleaved, 6, &[1, 2, 3, 4]);
        assert_eq!(p.shape(), &[4, 2]);
        assert_eq!(p.row(0).to_vec(), vec![1.0, 11.0]);
        assert_eq!(p.row(3).to_vec(), vec![4.0, 14.0]);
    }
}
