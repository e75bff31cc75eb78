//! The serial link to a Kobuki: the port (opened with `serialport`), the feedback reader thread,
//! and the gyro offset that defines the room frame.
//!
//! A [`SerialLink`] outlives BaseDriver restarts (it is one of the run's `Env` resources), so the
//! runtime can always send a stop even while the driver is down or stuck (it is the base's
//! [`Motors`]), and the room frame's 0° stays the heading the base had when the driver first
//! started. `port = "sim"` opens the serial port the run's provided devices name, like any
//! device.

use super::kobuki::{self, FrameDecoder};
use crate::messages::events::MotorStopCause;
use crate::messages::{BaseFeedback, Message};
use crate::runtime::behavior::SourceSender;
use crate::runtime::devices::BasePort;
use crate::runtime::{Env, Motors};
use serialport::SerialPort;
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

pub const BAUD: u32 = 115_200;
/// Read timeout: how often the reader notices silence and a closed sender.
const READ_TIMEOUT: Duration = Duration::from_millis(10);
/// A silence report goes out after each feedback period without a packet.
const SILENCE_EVERY_S: f64 = 0.02;

pub struct SerialLink {
    pub path: String,
    port: Mutex<Box<dyn SerialPort>>,
    /// Gyro angle that is 0° in the room frame: the first reading after the link opened.
    gyro_offset: Mutex<Option<f64>>,
    /// The turn in progress, kept here so that a driver restarted after a crash finishes it.
    pending_turn: Mutex<Option<f64>>,
    /// The last speed sent was not zero: the base may be turning.
    moving: AtomicBool,
}

impl SerialLink {
    /// Opens a serial device, or, when `port` is `"sim"`, the one the run's devices provide.
    pub fn open(port: &str, env: &Env) -> Result<Self, String> {
        if port == "sim" {
            let provided = env
                .devices("port")
                .and_then(|d| d.base_port())
                .map_err(|e| e.to_string())?;
            return match provided {
                BasePort::Path(path) => SerialLink::open_device(&path),
                BasePort::Open(mut port) => {
                    port.set_timeout(READ_TIMEOUT)
                        .map_err(|e| format!("serial port sim: {e}"))?;
                    Ok(SerialLink::over(port, "sim".into()))
                }
            };
        }
        SerialLink::open_device(port)
    }

    fn open_device(path: &str) -> Result<Self, String> {
        let port = serialport::new(path, BAUD)
            .timeout(READ_TIMEOUT)
            .open()
            .map_err(|e| format!("cannot open serial port {path}: {e}"))?;
        Ok(SerialLink::over(port, path.to_string()))
    }

    fn over(port: Box<dyn SerialPort>, path: String) -> Self {
        SerialLink {
            path,
            port: Mutex::new(port),
            gyro_offset: Mutex::new(None),
            pending_turn: Mutex::new(None),
            moving: AtomicBool::new(false),
        }
    }

    /// Sends a spin in place at `dps` degrees per second (0 stops).
    pub fn spin(&self, dps: f64) -> Result<(), String> {
        let mut port = self.port.lock().unwrap_or_else(|e| e.into_inner());
        // Marked before the write: a write that fails half-way may still have reached the base.
        self.moving.store(dps != 0.0, Ordering::Release);
        port.write_all(&kobuki::spin(dps.to_radians()))
            .and_then(|_| port.flush())
            .map_err(|e| format!("serial port {}: {e}", self.path))
    }

    /// Zero speed, now; failures are logged (there is nothing else left to try).
    pub fn stop_motors(&self, why: MotorStopCause) {
        match self.spin(0.0) {
            Ok(()) => tracing::info!(port = %self.path, "base stopped ({why:?})"),
            Err(e) => tracing::error!("could not stop the base ({why:?}): {e}"),
        }
    }

    pub fn set_pending_turn(&self, target_deg: Option<f64>) {
        *self.pending_turn.lock().unwrap_or_else(|e| e.into_inner()) = target_deg;
    }

    pub fn pending_turn(&self) -> Option<f64> {
        *self.pending_turn.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The room-frame heading for a gyro angle; the first call fixes the frame.
    pub fn room_heading(&self, gyro_deg: f64) -> f64 {
        let mut offset = self.gyro_offset.lock().unwrap_or_else(|e| e.into_inner());
        let zero = *offset.get_or_insert(gyro_deg);
        crate::angles::wrap_360(gyro_deg - zero)
    }

    /// A reader of decoded feedback on its own handle of the port.
    pub fn reader(self: &Arc<Self>) -> Result<FeedbackReader, String> {
        let port = self
            .port
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .try_clone()
            .map_err(|e| format!("serial port {}: {e}", self.path))?;
        Ok(FeedbackReader {
            link: self.clone(),
            port,
            decoder: FrameDecoder::new(),
            buf: [0; 256],
            ready: std::collections::VecDeque::new(),
            last_packet: None,
            last_silence: f64::NEG_INFINITY,
        })
    }

    /// Starts the thread that decodes feedback into `sender`, stamped with `env.now()`.
    pub fn spawn_reader(
        self: &Arc<Self>,
        env: Arc<Env>,
        sender: SourceSender,
    ) -> Result<JoinHandle<()>, String> {
        let mut reader = self.reader()?;
        std::thread::Builder::new()
            .name("kobuki-reader".into())
            .spawn(move || {
                while !sender.is_closed() {
                    if let Some(fb) = reader.next(&env) {
                        sender.send(Message::BaseFeedback(fb));
                    }
                }
            })
            .map_err(|e| format!("cannot start the serial reader: {e}"))
    }
}

/// Reads the port and turns bytes into [`BaseFeedback`]: a packet, or a silence report for
/// each feedback period that passes without one.
pub struct FeedbackReader {
    link: Arc<SerialLink>,
    port: Box<dyn SerialPort>,
    decoder: FrameDecoder,
    buf: [u8; 256],
    ready: std::collections::VecDeque<BaseFeedback>,
    last_packet: Option<f64>,
    last_silence: f64,
}

impl FeedbackReader {
    /// Waits at most the read timeout for bytes; returns what they completed, if anything.
    pub fn next(&mut self, env: &Env) -> Option<BaseFeedback> {
        if let Some(fb) = self.ready.pop_front() {
            return Some(fb);
        }
        match self.port.read(&mut self.buf) {
            Ok(n) if n > 0 => self.decoder.feed(&self.buf[..n]),
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            // A hung-up line: keep reporting silence so the driver stops and says why.
            Err(_) => std::thread::sleep(READ_TIMEOUT),
        }
        let now = env.now();
        while let Some(payload) = self.decoder.next_payload() {
            let Ok(fb) = kobuki::parse_feedback(&payload) else {
                continue;
            };
            let (Some(basic), Some(inertial)) = (fb.basic, fb.inertial) else {
                continue;
            };
            self.last_packet = Some(now);
            let gyro_deg = inertial.angle as f64 / 100.0;
            self.ready.push_back(BaseFeedback::Sensors {
                t: now,
                line_garbage_bytes: self.decoder.stats.garbage_bytes,
                heading_deg: self.link.room_heading(gyro_deg),
                gyro_deg,
                rate_dps: inertial.angle_rate as f64 / 100.0,
                bumper: basic.bumper,
                wheel_drop: basic.wheel_drop,
                cliff: basic.cliff,
                battery_v: basic.battery as f64 / 10.0,
            });
        }
        let since = now - *self.last_packet.get_or_insert(now);
        if self.ready.is_empty()
            && since >= SILENCE_EVERY_S
            && now - self.last_silence >= SILENCE_EVERY_S
        {
            self.last_silence = now;
            return Some(BaseFeedback::Silence { t: now });
        }
        self.ready.pop_front()
    }

    pub fn decode_stats(&self) -> kobuki::DecodeStats {
        self.decoder.stats
    }
}

impl Motors for SerialLink {
    fn stop(&self, why: MotorStopCause) {
        // A crash or a stall interrupts the turn; every other stop ends it.
        if !matches!(
            why,
            MotorStopCause::DriverCrashed | MotorStopCause::Watchdog
        ) {
            self.set_pending_turn(None);
        }
        self.stop_motors(why);
    }

    fn may_be_moving(&self) -> bool {
        self.moving.load(Ordering::Acquire)
    }
}
