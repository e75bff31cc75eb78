//! The base over a pseudo-terminal: closed-loop turns, a driver that crashes mid-turn, and a
//! dead link, garbage on the line and a bumper press, each ending in a stopped base.

use crate::support::{
    RealTimeBase, Run, command_after, env_with_sim_base, of, parse, stop_reasons,
};
use avatar::angles::wrap_delta;
use avatar::base::drive::DriveConfig;
use avatar::messages::events::{Event, EventKind, MotorStopCause};
use avatar::messages::{Message, StopReason, TurnCommand, TurnReason, TurnSource};
use avatar::pipeline::{FaultKind, FaultSpec};
use avatar::sim::kobuki::SimFault;
use std::time::Duration;

const BASE_ONLY: &str = r#"
[actor.base]
kind = "base_driver"
[actor.base.params]
port = "sim"
"#;

fn turn(run: &mut Run, target: f64) {
    let cmd = TurnCommand {
        t: 0.0,
        target_room_deg: target,
        reason: TurnReason::Speaker,
        source: TurnSource::Auto,
    };
    assert!(run.rt.deliver("base", Message::Turn(cmd)));
}

/// Starts the driver alone, waits for its first feedback, and commands a turn to `target`.
fn turning(target: f64, faults: Vec<FaultSpec>) -> (Run, RealTimeBase) {
    let sim = env_with_sim_base();
    let mut run = Run::start_in(parse(BASE_ONLY), faults, sim.env.clone());
    run.drive(
        Duration::from_secs(3),
        |_, _| {},
        |ev| ev.iter().any(|e| e.name() == "heading"),
    );
    turn(&mut run, target);
    (run, sim)
}

fn wait(run: &mut Run, seconds: f64) {
    run.drive(Duration::from_secs_f64(seconds), |_, _| {}, |_| false);
}

#[test]
fn closed_loop_turns_end_within_a_degree_without_overshoot() {
    let base = env_with_sim_base();
    let outcomes = avatar::base::manual::measure_turns(
        base.env.clone(),
        "sim",
        &[45.0, -135.0],
        DriveConfig::default(),
    )
    .unwrap();
    for o in outcomes {
        assert!(o.final_error_deg.abs() <= 1.0, "{o:?}");
        assert!(o.overshoot_deg <= 3.0, "{o:?}");
    }
}

fn crash_mid_turn(kind: FaultKind) {
    let fault = FaultSpec {
        actor: "base".into(),
        at_s: 1.2,
        kind,
    };
    let (mut run, sim) = turning(180.0, vec![fault]);
    run.drive(
        Duration::from_secs(8),
        |_, _| {},
        |ev| stop_reasons(ev).iter().any(|r| r == "target_reached"),
    );
    let events = run.finish();
    let crashed = of(&events, "base", "crashed");
    assert_eq!(crashed.len(), 1, "{kind:?}");
    // Capture times are the simulated base's clock here: the crash's is the last feedback the
    // driver handled.
    let crash_t = crashed[0].t;
    assert!(
        sim.commands()
            .iter()
            .any(|(t, c)| *t <= crash_t && c.speed_mm_s != 0),
        "moving before the crash"
    );
    let stop = command_after(&sim, crash_t, |c| c.speed_mm_s == 0).expect("a stop after the crash");
    assert!(
        stop.0 - crash_t <= 0.1,
        "{kind:?}: stopped {:.3} s of simulated time after the crash",
        stop.0 - crash_t
    );
    assert_eq!(of(&events, "base", "restarted").len(), 1);
    assert_eq!(
        of(&events, "base", "base_resume").len(),
        1,
        "the restarted driver takes the turn up again"
    );
    let reached: Vec<&Event> = of(&events, "base", "base_stop")
        .into_iter()
        .filter(|e| {
            matches!(
                e.kind,
                EventKind::BaseStop {
                    reason: StopReason::TargetReached,
                    ..
                }
            )
        })
        .collect();
    assert_eq!(reached.len(), 1);
    assert!(reached[0].t > crash_t);
    let (heading, _) = sim.heading_at(sim.clock().now());
    assert!(
        wrap_delta(heading, 180.0).abs() <= 1.0,
        "{kind:?}: ended at {heading}"
    );
}

#[test]
fn a_driver_killed_mid_turn_stops_the_base_and_finishes_after_its_restart() {
    crash_mid_turn(FaultKind::Kill);
}

#[test]
fn a_driver_panicking_mid_turn_stops_the_base_and_finishes_after_its_restart() {
    crash_mid_turn(FaultKind::Panic);
}

/// Injects a fault mid-turn; the base must stop with `reason` and the driver must not crash.
fn stops_on(fault: SimFault, reason: &str) {
    let (mut run, sim) = turning(180.0, Vec::new());
    wait(&mut run, 0.8);
    sim.inject(fault);
    run.drive(
        Duration::from_secs(5),
        |_, _| {},
        |ev| !stop_reasons(ev).is_empty(),
    );
    wait(&mut run, 0.5);
    let events = run.finish();
    assert_eq!(
        stop_reasons(&events).first().map(String::as_str),
        Some(reason),
        "{fault:?}"
    );
    assert!(
        of(&events, "base", "crashed").is_empty(),
        "{fault:?}: the driver crashed"
    );
    let (_, model) = sim.model();
    assert_eq!(
        model.command_dps, 0.0,
        "{fault:?}: the base was told to stop"
    );
    assert!(
        model.rate_dps.abs() < 1e-9,
        "{fault:?}: the base still turns"
    );
    let (heading, _) = sim.heading_at(sim.clock().now());
    assert!(
        wrap_delta(heading, 180.0).abs() > 5.0,
        "{fault:?}: the turn was interrupted, not finished"
    );
}

#[test]
fn a_dead_link_stops_the_base() {
    stops_on(SimFault::Stall { duration_s: 0.6 }, "dead_link");
}

#[test]
fn a_bumper_press_stops_the_base() {
    stops_on(SimFault::Bumper { duration_s: 1.0 }, "bumper");
}

#[test]
fn garbage_on_the_line_is_skipped_and_the_turn_completes() {
    let (mut run, sim) = turning(120.0, Vec::new());
    wait(&mut run, 0.6);
    sim.inject(SimFault::Garbage { bytes: 700 });
    run.drive(
        Duration::from_secs(6),
        |_, _| {},
        |ev| !stop_reasons(ev).is_empty(),
    );
    let events = run.finish();
    let garbage: u64 = events
        .iter()
        .filter_map(|e| match e.kind {
            EventKind::LineGarbage { bytes, .. } => Some(bytes),
            _ => None,
        })
        .sum();
    assert!(garbage >= 600, "reported {garbage} bytes of garbage");
    assert!(of(&events, "base", "crashed").is_empty());
    assert_eq!(
        stop_reasons(&events).first().map(String::as_str),
        Some("target_reached")
    );
    let (heading, _) = sim.heading_at(sim.clock().now());
    assert!(
        wrap_delta(heading, 120.0).abs() <= 1.0,
        "ended at {heading}"
    );
}

/// The robot turning toward the first speaker of a simulated meeting, its driver stalled
/// mid-turn: the runtime's watchdog, not the driver, stops the base.
#[test]
fn a_driver_stalled_mid_turn_is_stopped_by_the_watchdog_within_its_dead_link_time() {
    let _beside = crate::support::simulated_beside_others();
    let (mut run, world) = crate::support::sim_meeting("one_speaker_behind.toml", Vec::new());
    // Until the base turns fast toward ben (the scenario's 200°, 180° from the start heading).
    run.drive(
        Duration::from_secs(30),
        |_, _| {},
        |ev| {
            ev.iter().any(
                |e| matches!(e.kind, EventKind::Heading { rate_dps, .. } if rate_dps.abs() > 40.0),
            )
        },
    );
    let stall_s = 2.0;
    assert!(
        run.rt
            .inject("base", FaultKind::Stall(Duration::from_secs_f64(stall_s)))
    );
    let injected = world.time.now();
    // Until the stall is over and the driver has finished the turn.
    run.drive(
        Duration::from_secs(30),
        |_, _| {},
        |ev| stop_reasons(ev).iter().any(|r| r == "target_reached"),
    );
    let events = run.finish();
    let dead_link_s = DriveConfig::default().dead_link_s;
    let commands = world.kobuki.commands();
    // The watchdog's zero speed: the first stop after the fault; the driver's last command
    // before it is when its stalled handler began (within a 20 ms step of the base's clock).
    let zero = commands
        .iter()
        .position(|(t, c)| *t >= injected && c.speed_mm_s == 0)
        .expect("a stop while the driver was stalled");
    let last_moving = commands[..zero]
        .iter()
        .rposition(|(_, c)| c.speed_mm_s != 0)
        .expect("moving before the stall");
    let (t_zero, t_last) = (commands[zero].0, commands[last_moving].0);
    assert!(
        t_zero - t_last <= dead_link_s + 0.02 + 1e-6,
        "zero speed {:.3} s of simulated time after the driver's last command",
        t_zero - t_last
    );
    assert!(
        t_zero < injected + stall_s,
        "the stop came during the stall, not after it"
    );
    let watchdog: Vec<&Event> = events
        .iter()
        .filter(|e| {
            e.actor == "base"
                && e.kind
                    == EventKind::MotorsStopped {
                        why: MotorStopCause::Watchdog,
                    }
        })
        .collect();
    assert_eq!(watchdog.len(), 1, "one watchdog stop");
    // Stopped within a few degrees of where it was, and the turn ends on its target.
    let (at_stop, _) = world.kobuki.heading_at(t_zero);
    let (at_stall_end, _) = world.kobuki.heading_at(injected + stall_s - 0.05);
    // What braking from the top spin rate at the simulated motors' 6 rad/s² takes, and a little.
    let braking_deg = 90.0_f64.powi(2) / (2.0 * 6.0_f64.to_degrees()) + 3.0;
    assert!(
        wrap_delta(at_stall_end, at_stop).abs() < braking_deg,
        "drifted from {at_stop:.1}° to {at_stall_end:.1}° while stalled"
    );
    let target = events
        .iter()
        .rev()
        .find_map(|e| match e.kind {
            EventKind::BaseTurn { target_deg, .. } => Some(target_deg),
            _ => None,
        })
        .unwrap();
    let (end, _) = world.kobuki.heading_at(world.time.now());
    assert!(
        wrap_delta(world.scenario.room_azimuth(end), target).abs() <= 2.0,
        "ended at {:.1}°, target {target:.1}°",
        world.scenario.room_azimuth(end)
    );
    assert!(of(&events, "base", "crashed").is_empty());
}
