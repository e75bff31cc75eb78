//! `avatar bench eval`: the closed loop at scale. Generated meetings through our pipeline and the
//! paper's, on every core, on simulated time: every metric, ours beside the paper's, and how
//! long it took.
//!
//! Two sets, never mixed: the development set (seed 1) is the one to look at while changing the
//! policy; the held-out set (seed 2) is what the figures are quoted on. The paper's pipeline runs
//! the Haar cascade and costs what it costs: its time is reported apart.

use crate::eval::batch::{BatchConfig, Progress, metrics_of, run_all};
use crate::eval::metrics::{Metrics, overall, table};
use crate::eval::report::comparison;
use crate::pipeline::diag::SourceText;
use crate::runtime::simtime::Pace;
use crate::sim::generate::meetings;
use crate::sim::scenario::Scenario;
use std::fmt::Write as _;
use std::path::PathBuf;

pub const DEVELOPMENT_SEED: u64 = 1;
pub const HELD_OUT_SEED: u64 = 2;

pub struct Options {
    /// Held-out meetings through our pipeline.
    pub count: usize,
    /// Of those, how many also go through the paper's (its Haar cascade is slow).
    pub paper_count: usize,
    /// Development meetings through our pipeline.
    pub development: usize,
    pub jobs: usize,
}

fn generated(count: usize, seed: u64) -> Result<Vec<Scenario>, String> {
    meetings(count, seed)
        .into_iter()
        .map(|(name, text)| {
            Scenario::parse(&SourceText::new(&name, &text)).map_err(|e| e.to_string())
        })
        .collect()
}

/// One pipeline over a set: each meeting's figures (in order), its worst five meetings as a
/// table, and the wall time.
fn through(
    label: &str,
    pipeline: &str,
    scenarios: &[Scenario],
    jobs: usize,
) -> Result<(Vec<Metrics>, String, f64), String> {
    let cfg = BatchConfig {
        pipelines: vec![PathBuf::from(pipeline)],
        pace: Pace::Max,
        faults: Vec::new(),
        jobs,
        keep_events: false,
    };
    let started = std::time::Instant::now();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let runs = run_all(scenarios, &cfg, &|p| {
        if let Progress::Finished { .. } = p {
            let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            if n.is_multiple_of(10) || n == scenarios.len() {
                eprintln!("{label}: {n}/{} meetings", scenarios.len());
            }
        }
    });
    let wall_s = started.elapsed().as_secs_f64();
    if let Some(failed) = runs.iter().find_map(|r| r.result.as_ref().err()) {
        return Err(format!("{label}: a meeting failed: {failed}"));
    }
    let each = metrics_of(&runs, 0);
    let mut worst = each.clone();
    worst.sort_by(|a, b| a.uei.total_cmp(&b.uei));
    worst.truncate(5);
    Ok((each, table(&worst), wall_s))
}

pub fn run(o: &Options) -> Result<String, String> {
    let held_out = generated(o.count, HELD_OUT_SEED)?;
    let development = generated(o.development, DEVELOPMENT_SEED)?;
    let simulated = |set: &[Scenario]| set.iter().map(|s| s.duration_s).sum::<f64>();
    let mut s = String::new();
    let (ours_each, ours_worst, ours_wall) = through(
        "ours, held out",
        "pipelines/meeting.toml",
        &held_out,
        o.jobs,
    )?;
    let paper_set = &held_out[..o.paper_count.min(held_out.len())];
    let (paper_each, _, paper_wall) =
        through("paper, held out", "pipelines/paper.toml", paper_set, o.jobs)?;
    let (dev_each, _, _) = through(
        "ours, development",
        "pipelines/meeting.toml",
        &development,
        o.jobs,
    )?;
    // The paper's set is the first meetings of ours, in the same order.
    let ours_on_paper_set = overall(&ours_each[..paper_set.len().min(ours_each.len())]);
    let _ = writeln!(
        s,
        "held-out set (seed {HELD_OUT_SEED}): {} meetings, {:.0} simulated s; ours took {ours_wall:.0} s on {} jobs ({:.1}x real time, {:.1}x per core)",
        held_out.len(),
        simulated(&held_out),
        o.jobs,
        simulated(&held_out) / ours_wall,
        simulated(&held_out) / ours_wall / o.jobs as f64
    );
    let _ = writeln!(
        s,
        "the paper's pipeline on the first {} of them ({:.0} simulated s) took {paper_wall:.0} s ({:.1}x real time)\n",
        paper_set.len(),
        simulated(paper_set),
        simulated(paper_set) / paper_wall
    );
    let pipelines = [
        PathBuf::from("ours (all)"),
        PathBuf::from(format!("ours ({})", paper_set.len())),
        PathBuf::from(format!("paper ({})", paper_set.len())),
        PathBuf::from("ours (dev)"),
    ];
    s.push_str(&comparison(
        &pipelines,
        &[
            overall(&ours_each),
            ours_on_paper_set,
            overall(&paper_each),
            overall(&dev_each),
        ],
    ));
    let _ = writeln!(
        s,
        "\n(dev: the development set, seed {DEVELOPMENT_SEED}, {} meetings, the only one looked at while changing the policy)\n\nours, the five worst held-out meetings:\n{ours_worst}",
        development.len()
    );
    Ok(s)
}
