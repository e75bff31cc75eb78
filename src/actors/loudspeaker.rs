//! Loudspeaker: plays the remote attendee's voice on the robot (docs/design.md section 10), on
//! an ALSA device or the simulated room's loudspeaker (`sink = "sim"`, which the robot's own
//! microphones then hear), and/or records what it played to a WAV file (`record`).
//!
//! The ALSA writes block, so they happen in a thread of their own behind a bounded queue of
//! half a second: a stalled device drops the attendee's oldest words (counted and reported
//! as `overrun` events), never holds up the actor; an underrun (nobody talking) is recovered
//! at the next write.

use crate::messages::events::EventKind;
use crate::messages::{Message, MessageKind, PlaybackAudio};
use crate::pipeline::params::Params;
use crate::pipeline::spec::{
    ActorConfig, ActorSpec, KindSpec, ParseContext, PortSpec, SimulatedDevice,
};
use crate::runtime::ActorKind;
use crate::runtime::behavior::{Behavior, Outbox, StartContext};
use crate::runtime::devices::ProvidedSpeaker;
use serde::Deserialize;
use std::io::BufWriter;
use std::path::PathBuf;
use std::sync::Arc;
use std::thread::JoinHandle;

pub const KIND: ActorKind = ActorKind {
    spec: KindSpec {
        name: "loudspeaker",
        summary: "plays the remote attendee's voice on ALSA or in the simulated room, and/or records it to a WAV file",
        inputs: &[PortSpec {
            name: "audio",
            kind: MessageKind::Playback,
            required: true,
        }],
        outputs: &[],
        rate: None,
        parse,
        sample_rate: Some(|config, _| {
            config
                .downcast_ref::<LoudspeakerConfig>()
                .map(|c| c.sample_rate)
        }),
    },
    build,
};

/// Chunks (20 ms each) waiting for the device: half a second.
const PLAY_QUEUE: usize = 25;

#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
enum SinkKind {
    Alsa,
    Sim,
    None,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Sink {
    /// An ALSA device.
    Alsa(String),
    /// The run's provided loudspeaker.
    Provided,
    /// None: record only.
    None,
}

#[derive(Clone, Debug, PartialEq)]
pub struct LoudspeakerConfig {
    pub sink: Sink,
    pub sample_rate: u32,
    pub record: Option<PathBuf>,
}

fn parse(p: &mut Params<'_>, ctx: &ParseContext<'_>) -> Option<ActorConfig> {
    let sink = match p.required::<SinkKind>("sink", "\"alsa\", \"sim\" or \"none\"")? {
        SinkKind::Alsa => Sink::Alsa(p.or("device", "default".to_string())),
        SinkKind::Sim => {
            ctx.uses_simulated(SimulatedDevice::Capture);
            Sink::Provided
        }
        SinkKind::None => Sink::None,
    };
    let record = p.optional::<String>("record").map(|f| ctx.resolve(&f));
    if let Some(dir) = record.as_ref().and_then(|f| f.parent())
        && !dir.as_os_str().is_empty()
        && !dir.is_dir()
    {
        p.reject("record", format!("no such folder: {}", dir.display()));
    }
    Some(Arc::new(LoudspeakerConfig {
        sink,
        sample_rate: p.or("sample_rate", 16_000),
        record,
    }))
}

fn build(spec: &ActorSpec) -> Result<Box<dyn Behavior>, String> {
    Ok(Box::new(Loudspeaker {
        config: spec.config::<LoudspeakerConfig>().clone(),
        device: None,
        record: None,
        dropped: 0,
    }))
}

/// Where the sound goes.
enum Device {
    /// The playback thread and the queue into it.
    Alsa(crossbeam_channel::Sender<Arc<[f32]>>, JoinHandle<()>),
    Provided(Arc<dyn ProvidedSpeaker>),
}

pub struct Loudspeaker {
    config: LoudspeakerConfig,
    device: Option<Device>,
    record: Option<hound::WavWriter<BufWriter<std::fs::File>>>,
    /// Chunks the device had no room for.
    dropped: u64,
}

impl Behavior for Loudspeaker {
    fn start(&mut self, ctx: &mut StartContext<'_>) -> Result<(), String> {
        self.device = match &self.config.sink {
            Sink::Alsa(device) => Some(spawn_alsa(device, self.config.sample_rate)?),
            Sink::Provided => Some(Device::Provided(
                ctx.env()
                    .devices("sink")
                    .and_then(|d| d.loudspeaker())
                    .map_err(|e| e.to_string())?,
            )),
            Sink::None => None,
        };
        if let Some(path) = &self.config.record {
            let spec = hound::WavSpec {
                channels: 1,
                sample_rate: self.config.sample_rate,
                bits_per_sample: 16,
                sample_format: hound::SampleFormat::Int,
            };
            let cannot = |e: hound::Error| format!("cannot record to {}: {e}", path.display());
            // A restarted loudspeaker continues this run's recording: the instance before it
            // finalised the file when it stopped, which the runtime waits for.
            let writer = if ctx.is_restart() && path.is_file() {
                let writer = hound::WavWriter::append(path).map_err(cannot)?;
                if writer.spec() != spec {
                    return Err(format!(
                        "cannot go on recording to {}: it holds {} channel(s) at {} Hz, {} bits, \
                         and the loudspeaker now plays 1 channel at {} Hz, 16 bits",
                        path.display(),
                        writer.spec().channels,
                        writer.spec().sample_rate,
                        writer.spec().bits_per_sample,
                        spec.sample_rate
                    ));
                }
                writer
            } else {
                hound::WavWriter::create(path, spec).map_err(cannot)?
            };
            self.record = Some(writer);
        }
        Ok(())
    }

    fn handle(&mut self, msg: Message, out: &mut Outbox<'_>) -> Result<(), String> {
        let Message::Playback(PlaybackAudio {
            t,
            sample_rate,
            samples,
        }) = msg
        else {
            return Ok(());
        };
        if sample_rate != self.config.sample_rate {
            return Err(format!(
                "audio at {sample_rate} Hz reached a loudspeaker set to {} Hz: give the station \
                 speaker_rate_hz = {} or the loudspeaker sample_rate = {sample_rate}",
                self.config.sample_rate, self.config.sample_rate
            ));
        }
        if let Some(Device::Provided(speaker)) = &self.device {
            speaker.play(&samples, sample_rate)?;
        }
        if let Some(Device::Alsa(queue, _)) = &self.device
            && queue.try_send(samples.clone()).is_err()
        {
            self.dropped += 1;
            // A stalled device drops 50 chunks a second: one event a second says so.
            if self.dropped % 50 == 1 {
                out.event(
                    t,
                    EventKind::Overrun {
                        count: 1,
                        total: self.dropped,
                    },
                );
            }
        }
        if let Some(writer) = &mut self.record {
            for &s in samples.iter() {
                writer
                    .write_sample(to_i16(s))
                    .map_err(|e| format!("cannot record what the loudspeaker played: {e}"))?;
            }
        }
        Ok(())
    }

    fn stop(&mut self) {
        if let Some(Device::Alsa(queue, thread)) = self.device.take() {
            drop(queue);
            let _ = thread.join();
        }
        if let Some(writer) = self.record.take()
            && let Err(e) = writer.finalize()
        {
            tracing::error!("the loudspeaker's recording is incomplete: {e}");
        }
    }
}

/// A sample as the device and the WAV take it: 16 bits, clipped.
fn to_i16(s: f32) -> i16 {
    (s.clamp(-1.0, 1.0) * 32767.0) as i16
}

fn spawn_alsa(device: &str, sample_rate: u32) -> Result<Device, String> {
    use alsa::pcm::{Access, Format, HwParams, PCM};
    use alsa::{Direction, ValueOr};
    let err = |what: &str, e: alsa::Error| format!("ALSA device \"{device}\": {what}: {e}");
    let pcm = PCM::new(device, Direction::Playback, false)
        .map_err(|e| err("cannot open it for playback", e))?;
    {
        let hw = HwParams::any(&pcm).map_err(|e| err("no hardware parameters", e))?;
        hw.set_access(Access::RWInterleaved)
            .map_err(|e| err("interleaved access refused", e))?;
        hw.set_format(Format::S16LE)
            .map_err(|e| err("format S16_LE refused", e))?;
        hw.set_channels(1).map_err(|e| err("mono refused", e))?;
        hw.set_rate(sample_rate, ValueOr::Nearest)
            .map_err(|e| err(&format!("rate {sample_rate} Hz refused"), e))?;
        // 100 ms of buffer: short enough for conversation, long enough for a busy machine.
        hw.set_buffer_size_near((sample_rate / 10) as alsa::pcm::Frames)
            .map_err(|e| err("buffer size refused", e))?;
        pcm.hw_params(&hw)
            .map_err(|e| err("cannot apply the hardware parameters", e))?;
    }
    pcm.prepare().map_err(|e| err("cannot prepare", e))?;
    let (tx, rx) = crossbeam_channel::bounded::<Arc<[f32]>>(PLAY_QUEUE);
    let device = device.to_string();
    let thread = std::thread::Builder::new()
        .name("loudspeaker-alsa".into())
        .spawn(move || {
            let mut raw = Vec::new();
            while let Ok(chunk) = rx.recv() {
                raw.clear();
                raw.extend(chunk.iter().copied().map(to_i16));
                let written = pcm.io_i16().and_then(|io| io.writei(&raw));
                if let Err(e) = written {
                    // An underrun after silence: start the stream again and go on.
                    if let Err(e) = pcm.try_recover(e, true) {
                        tracing::error!("ALSA device \"{device}\" failed for playback: {e}");
                        return;
                    }
                }
            }
            let _ = pcm.drain();
        })
        .map_err(|e| format!("cannot start the loudspeaker thread: {e}"))?;
    Ok(Device::Alsa(tx, thread))
}
