//! A simulated Kobuki, speaking the protocol from the robot's side.
//!
//! [`BaseModel`] is the physics (pure): the commanded spin rate is reached under an acceleration
//! limit and the heading integrates it; like the real firmware it keeps the last velocity forever
//! when no new command comes. [`SimKobuki`] runs it on a thread: it reads Base Control frames from
//! its line, steps the model every 20 ms of simulated time and streams feedback (Basic Sensor
//! Data + Inertial Sensor) at 50 Hz. Alone ([`standalone`]) the line is a pseudo-terminal whose
//! slave path the driver opens like any serial port, on the real-time clock; in a simulated
//! meeting it is an in-process [`SimLine`] on the meeting's simulated time, carrying the same
//! bytes. Faults ([`SimFault`]) press the bumper, inject garbage bytes, stall the feedback or
//! unplug the cable; every command received is logged with its time for tests.

use super::clock::SimClock;
use super::line::SimLine;
use crate::angles::{wrap_360, wrap_delta};
use crate::base::kobuki::{self, BaseControl, BasicSensorData, FrameDecoder, InertialSensor};
use crate::runtime::Env;
use crate::runtime::devices::{BasePort, DeviceError, ProvidedDevices};
use crate::runtime::simtime::SimTime;
use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// Simulation step and feedback period, seconds.
pub const PERIOD_S: f64 = 0.02;

/// The base's rotation, in degrees and degrees per second.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaseModel {
    pub heading_deg: f64,
    pub rate_dps: f64,
    pub command_dps: f64,
    /// How fast the motors can change the spin rate.
    pub max_accel_dps2: f64,
}

impl BaseModel {
    pub fn new(heading_deg: f64, max_accel_dps2: f64) -> Self {
        BaseModel {
            heading_deg: wrap_360(heading_deg),
            rate_dps: 0.0,
            command_dps: 0.0,
            max_accel_dps2,
        }
    }

    /// Applies a Base Control command: radius 1 spins in place, 0 drives straight (no rotation),
    /// any other radius turns on an arc (ω = v / r).
    pub fn command(&mut self, c: BaseControl) {
        let omega_rad_s = match c.radius_mm {
            0 => 0.0,
            1 => c.speed_mm_s as f64 / kobuki::MM_PER_S_PER_RAD_S,
            r => c.speed_mm_s as f64 / r as f64,
        };
        self.command_dps = omega_rad_s.to_degrees();
    }

    pub fn step(&mut self, dt: f64) {
        let before = self.rate_dps;
        let step = self.max_accel_dps2 * dt;
        self.rate_dps = self.command_dps.clamp(before - step, before + step);
        // Trapezoidal integration of the rate over the step.
        self.heading_deg = wrap_360(self.heading_deg + 0.5 * (before + self.rate_dps) * dt);
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SimFault {
    /// Hold the centre bumper pressed for this many simulated seconds.
    Bumper { duration_s: f64 },
    /// Write this many garbage bytes before the next packet.
    Garbage { bytes: usize },
    /// Send no feedback for this many simulated seconds (the base keeps moving).
    Stall { duration_s: f64 },
    /// Close the line for good.
    Unplug,
}

#[derive(Clone, Copy, Debug)]
pub struct SimKobukiConfig {
    pub start_heading_deg: f64,
    pub max_accel_dps2: f64,
    /// Battery voltage reported, volts.
    pub battery_v: f64,
}

impl Default for SimKobukiConfig {
    fn default() -> Self {
        SimKobukiConfig {
            start_heading_deg: 0.0,
            // The motors themselves are faster than the driver's 3.5 rad/s² limit.
            max_accel_dps2: 6.0_f64.to_degrees(),
            battery_v: 16.2,
        }
    }
}

#[derive(Default)]
struct FaultState {
    bumper_until: f64,
    stall_until: f64,
    garbage: usize,
    unplugged: bool,
}

/// How much heading history the simulated base keeps for `heading_at`, seconds.
const HISTORY_S: f64 = 3.0;

struct Shared {
    model: Mutex<(f64, BaseModel)>,
    /// (simulated time, heading, rate) after each step, oldest first.
    history: Mutex<std::collections::VecDeque<(f64, f64, f64)>>,
    faults: Mutex<FaultState>,
    commands: Mutex<Vec<(f64, BaseControl)>>,
    stop: AtomicBool,
}

impl Shared {
    fn new(cfg: &SimKobukiConfig, now: f64) -> Arc<Shared> {
        Arc::new(Shared {
            model: Mutex::new((
                now,
                BaseModel::new(cfg.start_heading_deg, cfg.max_accel_dps2),
            )),
            history: Mutex::new(std::collections::VecDeque::new()),
            faults: Mutex::new(FaultState::default()),
            commands: Mutex::new(Vec::new()),
            stop: AtomicBool::new(false),
        })
    }
}

fn spawn(body: impl FnOnce() + Send + 'static) -> Result<JoinHandle<()>, String> {
    std::thread::Builder::new()
        .name("sim-kobuki".into())
        .spawn(body)
        .map_err(|e| format!("cannot start the simulated base: {e}"))
}

/// The base's end of its line.
trait BaseLine {
    /// Bytes the driver sent since the last call (without waiting).
    fn received(&mut self, into: &mut FrameDecoder);
    /// Sends bytes to the driver; false once the line is gone.
    fn send(&mut self, bytes: &[u8]) -> bool;
    /// The cable is pulled: the driver's reads and writes fail from now on.
    fn hang_up(&mut self);
}

/// The master side; dropping it hangs up the line.
struct PtyLine(Option<TTYPort>);

impl BaseLine for PtyLine {
    fn received(&mut self, into: &mut FrameDecoder) {
        let Some(master) = self.0.as_mut() else {
            return;
        };
        let mut buf = [0u8; 512];
        loop {
            match master.bytes_to_read() {
                Ok(n) if n > 0 => match master.read(&mut buf[..(n as usize).min(512)]) {
                    Ok(read) => into.feed(&buf[..read]),
                    Err(_) => return,
                },
                _ => return,
            }
        }
    }

    fn send(&mut self, bytes: &[u8]) -> bool {
        self.0.as_mut().is_some_and(|m| m.write_all(bytes).is_ok())
    }

    fn hang_up(&mut self) {
        self.0 = None;
    }
}

struct StepLine(Arc<SimLine>);

impl BaseLine for StepLine {
    fn received(&mut self, into: &mut FrameDecoder) {
        into.feed(&self.0.take_from_driver());
    }

    fn send(&mut self, bytes: &[u8]) -> bool {
        self.0.send_to_driver(bytes);
        true
    }

    fn hang_up(&mut self) {
        self.0.hang_up();
    }
}

/// The clock a simulated base runs on.
#[derive(Clone)]
pub enum BaseClock {
    /// Wall time (times a speed-up), beside a real-time driver.
    Wall(SimClock),
    /// A simulated meeting's stepped time.
    Stepped(Arc<SimTime>),
}

impl BaseClock {
    pub fn now(&self) -> f64 {
        match self {
            BaseClock::Wall(c) => c.now(),
            BaseClock::Stepped(t) => t.now(),
        }
    }
}

/// Where the driver reaches the base.
enum Port {
    /// A pseudo-terminal's slave path; the slave is held open so the master never sees a
    /// hang-up between driver restarts.
    Pty { path: String, _slave: TTYPort },
    /// An in-process line on simulated time.
    Line(Arc<SimLine>),
}

pub struct SimKobuki {
    port: Port,
    clock: BaseClock,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl SimKobuki {
    /// A base on a pseudo-terminal, on a wall clock.
    pub fn start(cfg: SimKobukiConfig, clock: SimClock) -> Result<Self, String> {
        let (mut master, slave) =
            TTYPort::pair().map_err(|e| format!("cannot open a pseudo-terminal: {e}"))?;
        let path = slave.name().ok_or("the pseudo-terminal has no path")?;
        master
            .set_timeout(std::time::Duration::from_millis(1))
            .map_err(|e| format!("pseudo-terminal: {e}"))?;
        let shared = Shared::new(&cfg, clock.now());
        let thread = {
            let (shared, clock) = (shared.clone(), clock.clone());
            spawn(move || {
                run(
                    &mut PtyLine(Some(master)),
                    &shared,
                    &mut |t| {
                        clock.sleep_until(t);
                        true
                    },
                    cfg.battery_v,
                )
            })?
        };
        Ok(SimKobuki {
            port: Port::Pty {
                path,
                _slave: slave,
            },
            clock: BaseClock::Wall(clock),
            shared,
            thread: Some(thread),
        })
    }

    /// A base on an in-process line, on simulated time.
    pub fn on_sim_time(cfg: SimKobukiConfig, time: &Arc<SimTime>) -> Result<Self, String> {
        let line = Arc::new(SimLine::new(time.clone()));
        let shared = Shared::new(&cfg, time.now());
        let participant = time.join("kobuki");
        let thread = {
            let (shared, line) = (shared.clone(), line.clone());
            spawn(move || {
                let stop = || shared.stop.load(Ordering::Acquire);
                let mut wait = |t| participant.wait_until(t, &stop);
                run(&mut StepLine(line), &shared, &mut wait, cfg.battery_v)
            })?
        };
        Ok(SimKobuki {
            port: Port::Line(line),
            clock: BaseClock::Stepped(time.clone()),
            shared,
            thread: Some(thread),
        })
    }

    /// The port a driver opens: the pty's path, or a handle of the in-process line.
    pub fn port(&self) -> BasePort {
        match &self.port {
            Port::Pty { path, .. } => BasePort::Path(path.clone()),
            Port::Line(line) => BasePort::Open(line.driver_end()),
        }
    }

    /// The pseudo-terminal's path, for a base on one.
    pub fn pty_path(&self) -> Option<&str> {
        match &self.port {
            Port::Pty { path, .. } => Some(path),
            Port::Line(_) => None,
        }
    }

    pub fn clock(&self) -> BaseClock {
        self.clock.clone()
    }

    /// The true heading (the simulation's frame) and turn rate at simulated time `t`:
    /// interpolated in the recent history, extrapolated a little past the last step.
    pub fn heading_at(&self, t: f64) -> (f64, f64) {
        let bracket = {
            let history = self
                .shared
                .history
                .lock()
                .unwrap_or_else(|e| e.into_inner());
            match history.iter().position(|&(ht, _, _)| ht >= t) {
                Some(0) => Some((history[0], history[0])),
                Some(i) => Some((history[i - 1], history[i])),
                None => None,
            }
        };
        match bracket {
            Some((a, b)) => {
                let f = if b.0 > a.0 {
                    (t - a.0) / (b.0 - a.0)
                } else {
                    0.0
                };
                (
                    crate::angles::lerp_angle(a.1, b.1, f),
                    a.2 + (b.2 - a.2) * f,
                )
            }
            None => {
                let (t0, m) = *self.shared.model.lock().unwrap_or_else(|e| e.into_inner());
                (
                    wrap_360(m.heading_deg + m.rate_dps * (t - t0).clamp(0.0, PERIOD_S * 2.0)),
                    m.rate_dps,
                )
            }
        }
    }

    pub fn model(&self) -> (f64, BaseModel) {
        *self.shared.model.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn inject(&self, fault: SimFault) {
        let now = self.clock.now();
        let mut f = self.shared.faults.lock().unwrap_or_else(|e| e.into_inner());
        match fault {
            SimFault::Bumper { duration_s } => f.bumper_until = now + duration_s,
            SimFault::Stall { duration_s } => f.stall_until = now + duration_s,
            SimFault::Garbage { bytes } => f.garbage += bytes,
            SimFault::Unplug => f.unplugged = true,
        }
    }

    /// Every Base Control received so far, with the simulated time it arrived.
    pub fn commands(&self) -> Vec<(f64, BaseControl)> {
        self.shared
            .commands
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }
}

/// A simulated base alone, on a pseudo-terminal and the real-time clock, and a run environment
/// that provides it as the base of `port = "sim"` (`avatar base --port sim`, `avatar bench
/// base`, tests).
pub fn standalone() -> Result<(Arc<Env>, Arc<SimKobuki>), String> {
    let base = Arc::new(SimKobuki::start(
        SimKobukiConfig::default(),
        SimClock::realtime(),
    )?);
    Ok((Arc::new(Env::with_devices(base.clone())), base))
}

impl ProvidedDevices for SimKobuki {
    fn base_port(&self) -> Result<BasePort, DeviceError> {
        Ok(self.port())
    }

    fn now(&self) -> f64 {
        self.clock.now()
    }
}

impl Drop for SimKobuki {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        if let BaseClock::Stepped(time) = &self.clock {
            time.interrupt();
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The base's loop: every period, take in the commands, step the model, send feedback.
/// `wait_until` returns false when the base must stop.
fn run(
    line: &mut dyn BaseLine,
    shared: &Shared,
    wait_until: &mut dyn FnMut(f64) -> bool,
    battery_v: f64,
) {
    let mut decoder = FrameDecoder::new();
    let mut noise_state = 0x2545_F491_4F6C_DD1Du64;
    let mut t = shared.model.lock().unwrap_or_else(|e| e.into_inner()).0;
    let mut encoder_ticks = 0u16;
    while !shared.stop.load(Ordering::Acquire) {
        t += PERIOD_S;
        if !wait_until(t) {
            return;
        }
        if shared
            .faults
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .unplugged
        {
            line.hang_up();
            return;
        }
        line.received(&mut decoder);
        let mut received = Vec::new();
        while let Some(payload) = decoder.next_payload() {
            if let Ok(cmds) = kobuki::parse_commands(&payload) {
                received.extend(cmds);
            }
        }
        let model = {
            let mut guard = shared.model.lock().unwrap_or_else(|e| e.into_inner());
            let mut m = guard.1;
            for c in &received {
                m.command(*c);
            }
            let before = m.heading_deg;
            m.step(PERIOD_S);
            // Wheel encoders count opposite ways in a spin; ~11.7 ticks per degree of base turn.
            encoder_ticks = encoder_ticks
                .wrapping_add((wrap_delta(m.heading_deg, before) * 11.7).round() as i16 as u16);
            *guard = (t, m);
            m
        };
        {
            // Taken after the model's lock is released: readers take them one at a time too.
            let mut history = shared.history.lock().unwrap_or_else(|e| e.into_inner());
            history.push_back((t, model.heading_deg, model.rate_dps));
            while history.front().is_some_and(|h| t - h.0 > HISTORY_S) {
                history.pop_front();
            }
        }
        if !received.is_empty() {
            let mut log = shared.commands.lock().unwrap_or_else(|e| e.into_inner());
            log.extend(received.into_iter().map(|c| (t, c)));
        }
        let (bumper, stalled, garbage) = {
            let mut f = shared.faults.lock().unwrap_or_else(|e| e.into_inner());
            let g = std::mem::take(&mut f.garbage);
            (if t < f.bumper_until { 2 } else { 0 }, t < f.stall_until, g)
        };
        if stalled {
            continue;
        }
        let mut out = Vec::with_capacity(64 + garbage);
        for _ in 0..garbage {
            noise_state ^= noise_state << 13;
            noise_state ^= noise_state >> 7;
            noise_state ^= noise_state << 17;
            out.push(noise_state as u8);
        }
        let basic = BasicSensorData {
            timestamp_ms: ((t * 1000.0) as u64 % 65536) as u16,
            bumper,
            left_encoder: 0u16.wrapping_sub(encoder_ticks),
            right_encoder: encoder_ticks,
            battery: (battery_v * 10.0).round() as u8,
            ..BasicSensorData::default()
        };
        let half = wrap_delta(model.heading_deg, 0.0);
        let inertial = InertialSensor {
            angle: (half * 100.0).round() as i16,
            angle_rate: (model.rate_dps * 100.0)
                .round()
                .clamp(i16::MIN as f64, i16::MAX as f64) as i16,
        };
        out.extend(kobuki::encode_feedback(&basic, &inertial));
        if !line.send(&out) {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_model_reaches_the_commanded_rate_under_its_acceleration_limit() {
        let mut m = BaseModel::new(0.0, 200.0);
        m.command(BaseControl {
            speed_mm_s: 115,
            radius_mm: 1,
        });
        assert!((m.command_dps - 57.2958).abs() < 1e-3, "1 rad/s");
        m.step(0.1);
        assert!((m.rate_dps - 20.0).abs() < 1e-9);
        for _ in 0..10 {
            m.step(0.1);
        }
        assert!((m.rate_dps - m.command_dps).abs() < 1e-9);
    }

    #[test]
    fn the_model_keeps_its_last_velocity_without_new_commands() {
        let mut m = BaseModel::new(350.0, 1000.0);
        m.command(BaseControl {
            speed_mm_s: -115,
            radius_mm: 1,
        });
        for _ in 0..100 {
            m.step(0.02);
        }
        // 2 s at -57.3°/s from 350°, less what the 1000°/s² ramp-up lost: v² / 2a.
        let expected = wrap_360(350.0 - 57.2958 * 2.0 + 57.2958_f64.powi(2) / 2000.0);
        assert!(
            wrap_delta(m.heading_deg, expected).abs() < 0.3,
            "{} vs {expected}",
            m.heading_deg
        );
        m.command(BaseControl {
            speed_mm_s: 0,
            radius_mm: 0,
        });
        m.step(0.1);
        assert_eq!(m.rate_dps, 0.0);
    }
}
