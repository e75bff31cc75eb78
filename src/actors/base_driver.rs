//! BaseDriver: turns the Kobuki to the commanded room heading and publishes the heading at 50 Hz.
//!
//! The shell around [`DriveCore`]: turn commands come in on `turn`, feedback packets come from
//! the serial reader thread, and every packet is answered with the core's command (resent while
//! moving, as kobuki_driver does). It hands the serial link to the runtime as the base's motors,
//! so a crash, an escalation, a shutdown or a stalled handler (the runtime's watchdog) stops the
//! base even when this actor is the one that failed, and a restart sends a stop before anything
//! else. Each stop of its own is a `base_stop` event with its reason.

use crate::base::drive::{DriveAction, DriveConfig, DriveCore, SensorReading};
use crate::base::link::SerialLink;
use crate::messages::events::{EventKind, MotorStopCause};
use crate::messages::{BaseFeedback, BaseStatus, Heading, Message, MessageKind, StopReason};
use crate::pipeline::params::Params;
use crate::pipeline::schema::OverflowPolicy;
use crate::pipeline::spec::{
    ActorConfig, ActorSpec, KindSpec, ParseContext, PortSpec, RateSpec, SimulatedDevice,
};
use crate::runtime::ActorKind;
use crate::runtime::behavior::{Behavior, CaptureThread, Outbox, StartContext};
use std::sync::Arc;

pub const KIND: ActorKind = ActorKind {
    spec: KindSpec {
        name: "base_driver",
        summary: "Kobuki base over a serial port (or \"sim\"): turns to room headings, publishes the heading",
        inputs: &[PortSpec {
            name: "turn",
            kind: MessageKind::Turn,
            required: false,
        }],
        outputs: &[
            PortSpec {
                name: "heading",
                kind: MessageKind::Heading,
                required: false,
            },
            PortSpec {
                name: "status",
                kind: MessageKind::BaseStatus,
                required: false,
            },
        ],
        rate: Some(RateSpec {
            default_hz: 50.0,
            min_hz: 50.0,
            max_hz: 50.0,
            meaning: "feedback packets per second (the Kobuki streams at 50 Hz)",
            bounded_by_input: None,
        }),
        parse,
        sample_rate: None,
    },
    build,
};

/// The spin rate above which the Kobuki's gyro loses accuracy (docs/design.md section 2).
const GYRO_LIMIT_DPS: f64 = 110.0;

#[derive(Clone, Debug)]
pub struct BaseConfig {
    pub port: String,
    pub drive: DriveConfig,
    /// Heading events per second in the event log (the `heading` edge always gets all 50).
    pub heading_events_hz: f64,
}

fn parse(p: &mut Params<'_>, ctx: &ParseContext<'_>) -> Option<ActorConfig> {
    let d = DriveConfig::default();
    let port = p.required::<String>(
        "port",
        "a serial device such as \"/dev/kobuki\", or \"sim\"",
    );
    let max_rate_dps = p.or("max_rate_dps", d.max_rate_dps);
    if !(max_rate_dps > 0.0 && max_rate_dps <= GYRO_LIMIT_DPS) {
        p.reject("max_rate_dps", format!("{max_rate_dps} is out of range: expected more than 0 and at most {GYRO_LIMIT_DPS} (gyro accuracy)"));
    }
    let max_accel = p.or("max_accel_rad_s2", 3.5_f64);
    if !(max_accel > 0.0 && max_accel <= 3.5) {
        p.reject(
            "max_accel_rad_s2",
            format!("{max_accel} is out of range: expected more than 0 and at most 3.5"),
        );
    }
    let drive = DriveConfig {
        max_rate_dps,
        max_accel_dps2: max_accel.to_degrees(),
        tolerance_deg: p.or("tolerance_deg", d.tolerance_deg),
        settle_rate_dps: p.or("settle_rate_dps", d.settle_rate_dps),
        min_rate_dps: p.or("min_rate_dps", d.min_rate_dps),
        dead_link_s: p.or::<f64>("dead_link_ms", d.dead_link_s * 1000.0) / 1000.0,
    };
    let port = port?;
    if port == "sim" {
        ctx.uses_simulated(SimulatedDevice::Base);
    }
    Some(Arc::new(BaseConfig {
        port,
        drive,
        heading_events_hz: p.or("heading_events_hz", 10.0),
    }))
}

fn build(spec: &ActorSpec) -> Result<Box<dyn Behavior>, String> {
    let cfg = spec.config::<BaseConfig>().clone();
    Ok(Box::new(BaseDriver {
        core: DriveCore::new(cfg.drive),
        cfg,
        link: None,
        reader: None,
        last_status: None,
        last_heading_event: f64::NEG_INFINITY,
        resumed: None,
        garbage_reported: 0,
    }))
}

pub struct BaseDriver {
    cfg: BaseConfig,
    core: DriveCore,
    link: Option<Arc<SerialLink>>,
    reader: Option<CaptureThread>,
    last_status: Option<BaseStatus>,
    last_heading_event: f64,
    /// A turn taken up again after a restart, to be announced with the first feedback.
    resumed: Option<f64>,
    garbage_reported: u64,
}

impl BaseDriver {
    fn apply(&mut self, t: f64, action: DriveAction, out: &mut Outbox<'_>) -> Result<(), String> {
        let link = self.link.as_ref().ok_or("the serial link is not open")?;
        match action {
            DriveAction::Spin(dps) => link.spin(dps),
            DriveAction::Stop(reason) => {
                link.set_pending_turn(None);
                let sent = link.spin(0.0);
                let heading_deg = self.core.last_feedback().map(|r| r.heading_deg);
                out.event(
                    t,
                    EventKind::BaseStop {
                        reason,
                        heading_deg,
                    },
                );
                self.publish_status(t, Some(reason), out);
                match (sent, reason) {
                    // A dead link cannot carry the stop; saying so is all that is left.
                    (Err(e), StopReason::DeadLink) => {
                        tracing::warn!("dead link: {e}");
                        Ok(())
                    }
                    (r, _) => r,
                }
            }
        }
    }

    fn publish_status(&mut self, t: f64, stop_reason: Option<StopReason>, out: &mut Outbox<'_>) {
        let r = self.core.last_feedback().copied();
        let status = BaseStatus {
            t,
            battery_v: self.last_status.map_or(0.0, |s| s.battery_v),
            bumper: r.map_or(0, |r| r.bumper),
            wheel_drop: r.map_or(0, |r| r.wheel_drop),
            cliff: r.map_or(0, |r| r.cliff),
            moving: self.core.is_moving(),
            stop_reason,
        };
        self.last_status = Some(status);
        out.send(Message::BaseStatus(status));
    }
}

impl Behavior for BaseDriver {
    fn start(&mut self, ctx: &mut StartContext<'_>) -> Result<(), String> {
        let env = ctx.env().clone();
        let port = self.cfg.port.clone();
        let link = env
            .resources
            .get_or_try_insert(&port, || SerialLink::open(&port, &env))?;
        // Whatever an earlier instance left running stops first.
        link.stop_motors(MotorStopCause::DriverStart);
        ctx.register_motors(link.clone(), self.cfg.drive.dead_link_s);
        if let Some(target) = link.pending_turn() {
            // A crash interrupted this turn: finish it, from the next feedback on.
            self.core.turn_to(target);
            self.resumed = Some(target);
        }
        let sender = ctx.source("serial", 16, OverflowPolicy::DropOldest);
        let thread = link.spawn_reader(env, sender.clone())?;
        self.reader = Some(CaptureThread::new(sender, thread));
        self.link = Some(link);
        Ok(())
    }

    fn handle(&mut self, msg: Message, out: &mut Outbox<'_>) -> Result<(), String> {
        match msg {
            Message::Turn(cmd) => {
                out.event(
                    cmd.t,
                    EventKind::BaseTurn {
                        target_deg: cmd.target_room_deg,
                        reason: cmd.reason,
                    },
                );
                if let Some(link) = &self.link {
                    link.set_pending_turn(Some(cmd.target_room_deg));
                }
                if let Some(action) = self.core.turn_to(cmd.target_room_deg) {
                    self.apply(cmd.t, action, out)?;
                }
            }
            Message::BaseFeedback(BaseFeedback::Sensors {
                t,
                heading_deg,
                rate_dps,
                bumper,
                wheel_drop,
                cliff,
                battery_v,
                line_garbage_bytes,
                ..
            }) => {
                if let Some(target) = self.resumed.take() {
                    out.event(t, EventKind::BaseResume { target_deg: target });
                }
                if line_garbage_bytes > self.garbage_reported {
                    out.event(
                        t,
                        EventKind::LineGarbage {
                            bytes: line_garbage_bytes - self.garbage_reported,
                            total: line_garbage_bytes,
                        },
                    );
                    self.garbage_reported = line_garbage_bytes;
                }
                let flags_before = self.last_status.map(|s| (s.bumper, s.wheel_drop, s.cliff));
                let action = self.core.on_sensors(SensorReading {
                    t,
                    heading_deg,
                    rate_dps,
                    bumper,
                    wheel_drop,
                    cliff,
                });
                out.send(Message::Heading(Heading {
                    t,
                    heading_deg,
                    rate_dps,
                }));
                if t - self.last_heading_event >= 1.0 / self.cfg.heading_events_hz {
                    self.last_heading_event = t;
                    out.event(
                        t,
                        EventKind::Heading {
                            heading_deg,
                            rate_dps,
                        },
                    );
                }
                if let Some(s) = self.last_status.as_mut() {
                    s.battery_v = battery_v;
                }
                if let Some(action) = action {
                    self.apply(t, action, out)?;
                } else if flags_before != Some((bumper, wheel_drop, cliff)) {
                    self.publish_status(t, None, out);
                    if let Some(s) = self.last_status.as_mut() {
                        s.battery_v = battery_v;
                    }
                }
            }
            Message::BaseFeedback(BaseFeedback::Silence { t }) => {
                if let Some(action) = self.core.on_silence(t) {
                    self.apply(t, action, out)?;
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn stop(&mut self) {
        if let Some(link) = &self.link {
            link.stop_motors(MotorStopCause::DriverStopping);
        }
        if let Some(reader) = self.reader.take() {
            reader.stop();
        }
    }
}
