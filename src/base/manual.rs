//! `avatar base`: drive a Kobuki by hand to check it, with the same codec and rotation control
//! as the pipeline's BaseDriver but no pipeline: `status`, `turn DEG`, `spin DEG_PER_S --for S`
//! and `stop`. Every way out stops the motors.

use super::drive::{DriveAction, DriveConfig, DriveCore, SensorReading};
use super::link::{FeedbackReader, SerialLink};
use crate::angles::wrap_delta;
use crate::messages::events::MotorStopCause;
use crate::messages::{BaseFeedback, StopReason};
use crate::runtime::Env;
use std::fmt::Write as _;
use std::sync::Arc;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BaseCommand {
    Status,
    /// Rotate by this many degrees from the heading at start, counter-clockwise positive.
    Turn {
        degrees: f64,
    },
    Spin {
        dps: f64,
        seconds: f64,
    },
    Stop,
}

/// How long a silent device may take to say anything.
const FIRST_PACKET_S: f64 = 1.0;
/// A turn that has not settled by then has failed.
const TURN_LIMIT_S: f64 = 30.0;

struct Session {
    env: Arc<Env>,
    link: Arc<SerialLink>,
    reader: FeedbackReader,
    interrupt: crossbeam_channel::Receiver<()>,
}

#[derive(Clone, Copy)]
struct Reading {
    sensors: SensorReading,
    gyro_deg: f64,
    battery_v: f64,
}

impl Session {
    fn next_reading(&mut self, deadline: f64) -> Result<Reading, String> {
        loop {
            if self.interrupt.try_recv().is_ok() {
                return Err("interrupted".into());
            }
            if self.env.now() > deadline {
                return Err(format!(
                    "no feedback from {} for {FIRST_PACKET_S} s: is the Kobuki switched on and is this its port?",
                    self.link.path
                ));
            }
            if let Some(BaseFeedback::Sensors {
                t,
                heading_deg,
                line_garbage_bytes: _,
                gyro_deg,
                rate_dps,
                bumper,
                wheel_drop,
                cliff,
                battery_v,
            }) = self.reader.next(&self.env)
            {
                return Ok(Reading {
                    sensors: SensorReading {
                        t,
                        heading_deg,
                        rate_dps,
                        bumper,
                        wheel_drop,
                        cliff,
                    },
                    gyro_deg,
                    battery_v,
                });
            }
        }
    }

    fn reading_soon(&mut self) -> Result<Reading, String> {
        let deadline = self.env.now() + FIRST_PACKET_S;
        self.next_reading(deadline)
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        self.link.stop_motors(MotorStopCause::Shutdown);
    }
}

fn describe(r: &Reading) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        "battery {:.1} V, bumper {}",
        r.battery_v,
        flags(r.sensors.bumper, &["right", "centre", "left"])
    );
    let _ = write!(
        s,
        ", wheel drop {}",
        flags(r.sensors.wheel_drop, &["right", "left"])
    );
    let _ = write!(
        s,
        ", cliff {}",
        flags(r.sensors.cliff, &["right", "centre", "left"])
    );
    let _ = write!(
        s,
        ", gyro heading {:.2}°, turning {:.1}°/s",
        r.gyro_deg, r.sensors.rate_dps
    );
    s
}

fn flags(bits: u8, names: &[&str]) -> String {
    let on: Vec<&str> = names
        .iter()
        .enumerate()
        .filter(|(i, _)| bits & (1 << i) != 0)
        .map(|(_, n)| *n)
        .collect();
    if on.is_empty() {
        "clear".into()
    } else {
        on.join("+")
    }
}

/// Runs one command against the base on `port` (a device path, or "sim" for the one `env`
/// provides); returns what to print.
pub fn run(
    env: Arc<Env>,
    port: &str,
    command: BaseCommand,
    cfg: DriveConfig,
    interrupt: crossbeam_channel::Receiver<()>,
) -> Result<String, String> {
    let link = Arc::new(SerialLink::open(port, &env)?);
    let reader = link.reader()?;
    let mut s = Session {
        env,
        link,
        reader,
        interrupt,
    };
    let first = s.reading_soon()?;
    match command {
        BaseCommand::Status => Ok(describe(&first)),
        BaseCommand::Stop => {
            s.link.spin(0.0)?;
            let mut r = first;
            for _ in 0..50 {
                r = s.reading_soon()?;
                if r.sensors.rate_dps.abs() < 0.5 {
                    return Ok(format!("stopped: {}", describe(&r)));
                }
            }
            Err(format!(
                "the base still turns at {:.1}°/s one second after the stop",
                r.sensors.rate_dps
            ))
        }
        BaseCommand::Spin { dps, seconds } => {
            let limit = cfg.max_rate_dps;
            if dps.abs() > limit {
                return Err(format!("{dps}°/s is faster than the limit of {limit}°/s"));
            }
            let end = first.sensors.t + seconds;
            let mut command = 0.0f64;
            let mut r = first;
            while r.sensors.t < end {
                if let Some(reason) = safety(&r) {
                    return Err(format!("stopped early: {reason:?} ({})", describe(&r)));
                }
                let step = cfg.max_accel_dps2 * 0.02;
                command = dps.clamp(command - step, command + step);
                s.link.spin(command)?;
                r = s.reading_soon()?;
            }
            s.link.spin(0.0)?;
            Ok(format!("spun {seconds} s at {dps}°/s: {}", describe(&r)))
        }
        BaseCommand::Turn { degrees } => {
            let o = turn(&mut s, first, degrees, cfg)?;
            Ok(format!(
                "turned {degrees}° in {:.2} s: error {:+.2}° once still, overshoot {:.2}°",
                o.settle_s, o.final_error_deg, o.overshoot_deg
            ))
        }
    }
}

/// How a turn went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TurnOutcome {
    /// From the command to the driver's "target reached".
    pub settle_s: f64,
    /// Target minus heading once the base is still again.
    pub final_error_deg: f64,
    /// Furthest beyond the target, degrees (0 if it never went past).
    pub overshoot_deg: f64,
}

fn turn(
    s: &mut Session,
    first: Reading,
    degrees: f64,
    cfg: DriveConfig,
) -> Result<TurnOutcome, String> {
    let start = first.sensors.heading_deg;
    let target = start + degrees;
    let mut core = DriveCore::new(cfg);
    core.turn_to(target);
    let mut r = first;
    let mut overshoot = 0.0f64;
    let progress = |h: f64| wrap_delta(h, start) * degrees.signum() - degrees.abs();
    let settle_s = loop {
        if r.sensors.t - first.sensors.t > TURN_LIMIT_S {
            return Err(format!("the turn did not settle within {TURN_LIMIT_S} s"));
        }
        overshoot = overshoot.max(progress(r.sensors.heading_deg));
        match core.on_sensors(r.sensors) {
            Some(DriveAction::Spin(v)) => s.link.spin(v)?,
            Some(DriveAction::Stop(StopReason::TargetReached)) => {
                s.link.spin(0.0)?;
                break r.sensors.t - first.sensors.t;
            }
            Some(DriveAction::Stop(reason)) => {
                s.link.spin(0.0)?;
                return Err(format!("stopped early: {reason:?} ({})", describe(&r)));
            }
            None => {}
        }
        r = s.reading_soon()?;
    };
    // Until still: the wheels take a moment to stop.
    for _ in 0..25 {
        r = s.reading_soon()?;
        overshoot = overshoot.max(progress(r.sensors.heading_deg));
        if r.sensors.rate_dps.abs() < 0.2 {
            break;
        }
    }
    Ok(TurnOutcome {
        settle_s,
        final_error_deg: wrap_delta(target, r.sensors.heading_deg),
        overshoot_deg: overshoot.max(0.0),
    })
}

/// Turns by each of `degrees` in turn on the base at `port` (a device, or "sim" for the one
/// `env` provides).
pub fn measure_turns(
    env: Arc<Env>,
    port: &str,
    degrees: &[f64],
    cfg: DriveConfig,
) -> Result<Vec<TurnOutcome>, String> {
    let link = Arc::new(SerialLink::open(port, &env)?);
    let reader = link.reader()?;
    let (_tx, interrupt) = crossbeam_channel::bounded(1);
    let mut s = Session {
        env,
        link,
        reader,
        interrupt,
    };
    degrees
        .iter()
        .map(|&d| {
            let first = s.reading_soon()?;
            turn(&mut s, first, d, cfg)
        })
        .collect()
}

fn safety(r: &Reading) -> Option<StopReason> {
    if r.sensors.bumper != 0 {
        Some(StopReason::Bumper)
    } else if r.sensors.cliff != 0 {
        Some(StopReason::Cliff)
    } else if r.sensors.wheel_drop != 0 {
        Some(StopReason::WheelDrop)
    } else {
        None
    }
}
