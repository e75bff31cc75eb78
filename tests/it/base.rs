//! The base over a pseudo-terminal: closed-loop turns, a driver that crashes mid-turn, and a
//! dead link, garbage on the line and a bumper press, each ending in a stopped base.

use crate::support::{Run, command_after, env_with_sim_base, of, parse, stop_reasons};
use avatar::angles::wrap_delta;
use avatar::base::drive::DriveConfig;
use avatar::messages::events::{Event, EventKind};
use avatar::messages::{Message, StopReason, TurnCommand, TurnReason};
use avatar::pipeline::{FaultKind, FaultSpec};
use avatar::sim::kobuki::{SimFault, SimKobuki};
use std::sync::Arc;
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
    };
    assert!(run.rt.deliver("base", Message::Turn(cmd)));
}

/// Starts the driver alone, waits for its first feedback, and commands a turn to `target`.
fn turning(target: f64, faults: Vec<FaultSpec>) -> (Run, Arc<SimKobuki>) {
    let (env, sim) = env_with_sim_base();
    let mut run = Run::start_in(parse(BASE_ONLY), faults, env);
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
    let (env, _base) = env_with_sim_base();
    let outcomes =
        avatar::base::manual::measure_turns(env, "sim", &[45.0, -135.0], DriveConfig::default())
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
