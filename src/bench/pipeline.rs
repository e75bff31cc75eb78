//! `avatar bench pipeline`: the demo pipeline in the simulated meeting, on simulated time as
//! fast as the CPU allows: CPU per actor and in total per simulated second (what running in real
//! time costs, against the 2-core budget), handler latency, drops, and the delay from a speech
//! onset to the turn command it causes (in simulated time: what the pipeline decides, to which
//! the handlers' latencies add on the robot).

use crate::eval::run::{RunConfig, run_scenario};
use crate::runtime::simtime::Pace;
use crate::runtime::stats::format_table;
use crate::sim::scenario::Scenario;
use std::fmt::Write as _;
use std::path::Path;

/// Actors on the audio path: a drop on their inputs loses microphone data.
const AUDIO_PATH: [&str; 5] = ["mic", "vad", "tdoa", "clusterer", "rules"];

/// CPU seconds this process has used (user + system), from /proc (USER_HZ is 100 on Linux).
fn process_cpu_s() -> Result<f64, String> {
    let stat =
        std::fs::read_to_string("/proc/self/stat").map_err(|e| format!("/proc/self/stat: {e}"))?;
    // Fields after the parenthesised command name: state is field 3, utime 14, stime 15.
    let rest = stat
        .rsplit_once(')')
        .map(|(_, r)| r)
        .ok_or("/proc/self/stat: unexpected format")?;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| -> Result<f64, String> {
        fields
            .get(i - 3)
            .and_then(|v| v.parse::<f64>().ok())
            .ok_or_else(|| format!("/proc/self/stat: field {i} unreadable"))
    };
    Ok((ticks(14)? + ticks(15)?) / 100.0)
}

pub fn run(pipeline: &Path, scenario: &Path) -> Result<String, String> {
    let sc = Scenario::load(scenario).map_err(|e| e.to_string())?;
    let cfg = RunConfig {
        pipeline: pipeline.to_path_buf(),
        pace: Pace::Max,
        faults: Vec::new(),
    };
    let cpu0 = process_cpu_s()?;
    let r = run_scenario(sc.clone(), &cfg, &mut |_| {})?;
    let process_cpu = process_cpu_s()? - cpu0;
    let ran_s = r.wall_s - r.started_wall;
    let mut s = format!(
        "{} on {}: {:.1} s of simulated time in {:.1} s ({:.1}x real time)\n",
        pipeline.display(),
        sc.name,
        r.sim_s,
        ran_s,
        r.sim_s / ran_s
    );
    s.push_str(&format_table(&r.report, r.sim_s));
    let _ = writeln!(
        s,
        "process cpu {process_cpu:.2} s per {:.1} simulated s ({:.1}% of one core in real time, including the simulated room, camera and base)",
        r.sim_s,
        100.0 * process_cpu / r.sim_s
    );
    let audio_drops: u64 = r
        .report
        .iter()
        .filter(|a| AUDIO_PATH.contains(&a.actor.as_str()))
        .map(|a| a.drops)
        .sum();
    let _ = writeln!(s, "drops on the audio path: {audio_drops}");
    let reactions = &r.metrics.totals.reactions_s;
    match (
        r.metrics.reaction_median_s,
        reactions.first(),
        reactions.last(),
    ) {
        (Some(median), Some(min), Some(max)) => {
            let _ = writeln!(
                s,
                "speech onset to turn command over {} episodes (simulated time): median {median:.2} s, min {min:.2} s, max {max:.2} s",
                reactions.len(),
            );
        }
        _ => s.push_str("no turn command followed a speech onset\n"),
    }
    let _ = writeln!(
        s,
        "closed-loop scores: UEI {:.2} (p1 {:.1}, p2 {:.1}, p3 {:.1}, p4 {:.1}, p5 {:.1})",
        r.metrics.uei,
        r.metrics.p1_unnecessary_turns,
        r.metrics.p2_missed_turns,
        r.metrics.p3_turn_accuracy,
        r.metrics.p4_misjudged,
        r.metrics.p5_missed_detections
    );
    Ok(s)
}
