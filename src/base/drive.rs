//! Rotation control of the base with the gyro in the loop, and every reason to stop. Pure.
//!
//! [`DriveCore`] is told the commanded room heading ([`DriveCore::turn_to`]) and each feedback
//! reading ([`DriveCore::on_sensors`], 50 Hz), and answers with the spin rate to send, or a stop
//! and why. The profile brakes along `v = sqrt(2·a·error)` (predicted one feedback period ahead,
//! since a command takes effect at the next packet), cruises at `max_rate_dps`, and changes speed
//! by at most `max_accel` per second, so a new target mid-turn bends the motion instead of
//! jerking it. Safety stops (bumper, cliff, wheel drop, dead link) clear the target: the robot
//! moves again only on a new command.

use crate::angles::{wrap_360, wrap_delta};
use crate::messages::StopReason;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriveConfig {
    pub max_rate_dps: f64,
    pub max_accel_dps2: f64,
    /// The turn is done once within this of the target and (nearly) still.
    pub tolerance_deg: f64,
    /// "Still": slower than this.
    pub settle_rate_dps: f64,
    /// Slowest useful spin outside the tolerance: the wheels stall below it on carpet.
    pub min_rate_dps: f64,
    /// No feedback for this long is a dead link.
    pub dead_link_s: f64,
}

impl Default for DriveConfig {
    fn default() -> Self {
        DriveConfig {
            max_rate_dps: 90.0,
            max_accel_dps2: 3.5_f64.to_degrees(),
            tolerance_deg: 1.0,
            settle_rate_dps: 2.0,
            min_rate_dps: 3.0,
            dead_link_s: 0.1,
        }
    }
}

/// One feedback packet, in the room frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorReading {
    pub t: f64,
    pub heading_deg: f64,
    pub rate_dps: f64,
    pub bumper: u8,
    pub wheel_drop: u8,
    pub cliff: u8,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DriveAction {
    /// Spin at this rate, degrees per second, counter-clockwise positive.
    Spin(f64),
    /// Zero speed, and why.
    Stop(StopReason),
}

pub struct DriveCore {
    cfg: DriveConfig,
    target: Option<f64>,
    /// What was last sent, deg/s.
    command_dps: f64,
    last_feedback: Option<SensorReading>,
    /// Set once the dead-link stop was sent, so it is sent once per outage.
    link_lost: bool,
}

impl DriveCore {
    pub fn new(cfg: DriveConfig) -> Self {
        DriveCore {
            cfg,
            target: None,
            command_dps: 0.0,
            last_feedback: None,
            link_lost: false,
        }
    }

    pub fn target(&self) -> Option<f64> {
        self.target
    }

    pub fn is_moving(&self) -> bool {
        self.command_dps != 0.0
    }

    pub fn last_feedback(&self) -> Option<&SensorReading> {
        self.last_feedback.as_ref()
    }

    fn safety(&self, r: &SensorReading) -> Option<StopReason> {
        if r.bumper != 0 {
            Some(StopReason::Bumper)
        } else if r.cliff != 0 {
            Some(StopReason::Cliff)
        } else if r.wheel_drop != 0 {
            Some(StopReason::WheelDrop)
        } else {
            None
        }
    }

    fn halt(&mut self, reason: StopReason) -> DriveAction {
        self.target = None;
        self.command_dps = 0.0;
        DriveAction::Stop(reason)
    }

    /// A new target room heading; the motion retargets smoothly on the next feedback.
    pub fn turn_to(&mut self, target_deg: f64) -> Option<DriveAction> {
        if let Some(reason) = self.last_feedback.as_ref().and_then(|r| self.safety(r)) {
            return Some(self.halt(reason));
        }
        self.target = Some(wrap_360(target_deg));
        None
    }

    pub fn stop(&mut self, reason: StopReason) -> DriveAction {
        self.halt(reason)
    }

    /// A feedback packet: the next command to send (the command is resent on every packet
    /// while moving), or `None` while idle.
    pub fn on_sensors(&mut self, r: SensorReading) -> Option<DriveAction> {
        let dt = self
            .last_feedback
            .map_or(0.02, |p| (r.t - p.t).clamp(0.005, 0.05));
        self.last_feedback = Some(r);
        self.link_lost = false;
        if let Some(reason) = self.safety(&r) {
            return (self.target.is_some() || self.is_moving()).then(|| self.halt(reason));
        }
        let Some(target) = self.target else {
            // Idle, but a restarted or confused base may still turn: hold it.
            return (r.rate_dps.abs() > self.cfg.settle_rate_dps * 2.0 || self.is_moving())
                .then(|| self.halt(StopReason::Commanded));
        };
        let error = wrap_delta(target, r.heading_deg);
        if error.abs() <= self.cfg.tolerance_deg && r.rate_dps.abs() <= self.cfg.settle_rate_dps {
            return Some(self.halt(StopReason::TargetReached));
        }
        // Where the heading will be when this command takes effect.
        let predicted = error - r.rate_dps * dt;
        let a = self.cfg.max_accel_dps2;
        let mut wanted = predicted.signum()
            * (2.0 * a * predicted.abs())
                .sqrt()
                .min(self.cfg.max_rate_dps);
        if error.abs() > self.cfg.tolerance_deg && wanted.abs() < self.cfg.min_rate_dps {
            wanted = error.signum() * self.cfg.min_rate_dps;
        }
        if error.abs() <= self.cfg.tolerance_deg {
            wanted = 0.0;
        }
        let step = a * dt;
        self.command_dps = wanted.clamp(self.command_dps - step, self.command_dps + step);
        Some(DriveAction::Spin(self.command_dps))
    }

    /// Called when no packet has come for a while (`t` is now): stops once per outage.
    pub fn on_silence(&mut self, t: f64) -> Option<DriveAction> {
        let last = self.last_feedback.map_or(f64::NEG_INFINITY, |r| r.t);
        if self.link_lost || t - last < self.cfg.dead_link_s {
            return None;
        }
        self.link_lost = true;
        Some(self.halt(StopReason::DeadLink))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(t: f64, heading_deg: f64, rate_dps: f64) -> SensorReading {
        SensorReading {
            t,
            heading_deg,
            rate_dps,
            bumper: 0,
            wheel_drop: 0,
            cliff: 0,
        }
    }

    /// A base that follows the command exactly one packet later, as the real one does.
    fn turn(from: f64, to: f64) -> (Vec<(f64, f64)>, Option<StopReason>) {
        let mut core = DriveCore::new(DriveConfig::default());
        core.turn_to(to);
        let (mut heading, mut rate, mut pending) = (from, 0.0, 0.0);
        let mut trace = Vec::new();
        for i in 0..500 {
            let t = i as f64 * 0.02;
            heading = wrap_360(heading + rate * 0.02);
            rate = pending;
            trace.push((t, heading));
            match core.on_sensors(reading(t, heading, rate)) {
                Some(DriveAction::Spin(v)) => pending = v,
                Some(DriveAction::Stop(reason)) => return (trace, Some(reason)),
                None => {}
            }
        }
        (trace, None)
    }

    #[test]
    fn turns_end_within_tolerance_under_the_limits() {
        let cfg = DriveConfig::default();
        for (from, to) in [
            (0.0, 5.0),
            (0.0, 45.0),
            (10.0, 100.0),
            (0.0, 180.0),
            (350.0, 215.0),
        ] {
            let (trace, reason) = turn(from, to);
            assert_eq!(reason, Some(StopReason::TargetReached), "{from} -> {to}");
            let last = trace.last().unwrap().1;
            assert!(
                wrap_delta(to, last).abs() <= cfg.tolerance_deg,
                "{from} -> {to}: ended at {last}"
            );
            let total = wrap_delta(to, from);
            let max_progress = trace
                .iter()
                .map(|&(_, h)| wrap_delta(h, from) * total.signum())
                .fold(f64::MIN, f64::max);
            assert!(
                max_progress - total.abs() <= 3.0,
                "{from} -> {to}: overshoot {}",
                max_progress - total.abs()
            );
        }
    }

    #[test]
    fn speed_and_acceleration_stay_within_their_limits() {
        let cfg = DriveConfig::default();
        let mut core = DriveCore::new(cfg);
        core.turn_to(180.0);
        let mut last = 0.0;
        for i in 0..200 {
            if let Some(DriveAction::Spin(v)) = core.on_sensors(reading(i as f64 * 0.02, 0.0, last))
            {
                assert!(v.abs() <= cfg.max_rate_dps + 1e-9);
                assert!((v - last).abs() <= cfg.max_accel_dps2 * 0.02 + 1e-9);
                last = v;
            }
        }
        assert!(last > 0.0, "counter-clockwise toward 180");
    }

    #[test]
    fn a_new_target_mid_turn_bends_the_motion_without_a_jump() {
        let cfg = DriveConfig::default();
        let mut core = DriveCore::new(cfg);
        core.turn_to(90.0);
        let mut v = 0.0;
        for i in 0..20 {
            if let Some(DriveAction::Spin(x)) =
                core.on_sensors(reading(i as f64 * 0.02, i as f64, v))
            {
                v = x;
            }
        }
        assert!(v > 50.0);
        core.turn_to(300.0);
        let Some(DriveAction::Spin(next)) = core.on_sensors(reading(0.40, 20.0, v)) else {
            panic!("still moving")
        };
        assert!(
            next < v && v - next <= cfg.max_accel_dps2 * 0.02 + 1e-9,
            "{v} -> {next}"
        );
    }

    #[test]
    fn bumper_cliff_and_wheel_drop_stop_and_clear_the_target() {
        for (field, reason) in [
            (0, StopReason::Bumper),
            (1, StopReason::Cliff),
            (2, StopReason::WheelDrop),
        ] {
            let mut core = DriveCore::new(DriveConfig::default());
            core.turn_to(90.0);
            assert!(matches!(
                core.on_sensors(reading(0.0, 0.0, 0.0)),
                Some(DriveAction::Spin(_))
            ));
            let mut r = reading(0.02, 1.0, 4.0);
            match field {
                0 => r.bumper = 2,
                1 => r.cliff = 1,
                _ => r.wheel_drop = 1,
            }
            assert_eq!(core.on_sensors(r), Some(DriveAction::Stop(reason)));
            assert_eq!(core.target(), None);
            // While the flag is up, a new turn is refused with the same reason.
            assert_eq!(core.turn_to(45.0), Some(DriveAction::Stop(reason)));
        }
    }

    #[test]
    fn silence_longer_than_the_dead_link_time_stops_once() {
        let mut core = DriveCore::new(DriveConfig::default());
        core.turn_to(90.0);
        core.on_sensors(reading(1.0, 0.0, 0.0));
        assert_eq!(core.on_silence(1.05), None);
        assert_eq!(
            core.on_silence(1.11),
            Some(DriveAction::Stop(StopReason::DeadLink))
        );
        assert_eq!(core.on_silence(1.2), None);
        assert_eq!(core.target(), None);
    }

    #[test]
    fn an_idle_base_that_turns_is_told_to_stop() {
        let mut core = DriveCore::new(DriveConfig::default());
        assert_eq!(core.on_sensors(reading(0.0, 0.0, 0.0)), None);
        assert_eq!(
            core.on_sensors(reading(0.02, 1.0, 30.0)),
            Some(DriveAction::Stop(StopReason::Commanded))
        );
    }
}
