//! `avatar eval --report DIR`: a summary of every pipeline's scores, worst scenarios first, and
//! each run's timeline, events and scores in a folder of its own.

use super::batch::{BatchRun, metrics_of};
use super::metrics::{Metrics, overall, table};
use super::plot::timeline_svg;
use crate::sim::scenario::Scenario;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A pipeline's name in the report: its file's stem.
pub fn pipeline_name(path: &Path) -> String {
    path.file_stem().map_or_else(
        || path.display().to_string(),
        |s| s.to_string_lossy().into(),
    )
}

/// How one metric of a pipeline's overall scores is written.
type Cell = fn(&Metrics) -> String;

/// The overall scores of each pipeline side by side, one metric per row.
pub fn comparison(pipelines: &[PathBuf], overall_by_pipeline: &[Metrics]) -> String {
    let mut s = format!("{:<28}", "metric");
    for p in pipelines {
        let _ = write!(s, " {:>14}", pipeline_name(p));
    }
    s.push('\n');
    let rows: [(&str, Cell); 12] = [
        ("UEI", |m| format!("{:.2}", m.uei)),
        ("p1 unnecessary turns", |m| {
            format!("{:.2}", m.p1_unnecessary_turns)
        }),
        ("p2 missed turns", |m| format!("{:.2}", m.p2_missed_turns)),
        ("p3 turn accuracy", |m| format!("{:.2}", m.p3_turn_accuracy)),
        ("p4 misjudged speaker", |m| format!("{:.2}", m.p4_misjudged)),
        ("p5 missed detections", |m| {
            format!("{:.2}", m.p5_missed_detections)
        }),
        ("view_share", |m| format!("{:.3}", m.view_share)),
        ("centered_share", |m| format!("{:.3}", m.centered_share)),
        ("turns_per_min (ideal)", |m| {
            format!("{:.2} ({:.2})", m.turns_per_min, m.ideal_turns_per_min)
        }),
        ("rotation_deg_per_min (ideal)", |m| {
            format!(
                "{:.0} ({:.0})",
                m.rotation_deg_per_min, m.ideal_rotation_deg_per_min
            )
        }),
        ("reaction_s median", |m| {
            m.reaction_median_s
                .map_or("-".to_string(), |v| format!("{v:.2}"))
        }),
        ("reaction_s p95", |m| {
            m.reaction_p95_s
                .map_or("-".to_string(), |v| format!("{v:.2}"))
        }),
    ];
    for (name, value) in rows {
        let _ = write!(s, "{name:<28}");
        for m in overall_by_pipeline {
            let _ = write!(s, " {:>14}", value(m));
        }
        s.push('\n');
    }
    s
}

/// The overall scores of each pipeline, from the runs that finished.
pub fn overall_by_pipeline(pipelines: usize, runs: &[BatchRun]) -> Vec<Metrics> {
    (0..pipelines)
        .map(|p| overall(&metrics_of(runs, p)))
        .collect()
}

/// Writes `dir/summary.md`, `dir/summary.json` and, per run,
/// `dir/<pipeline>/<scenario>/{timeline.svg,events.jsonl,metrics.json}`.
pub fn write(
    dir: &Path,
    pipelines: &[PathBuf],
    scenarios: &[Scenario],
    runs: &[BatchRun],
    header: &str,
) -> Result<(), String> {
    let io = |p: &Path, e: std::io::Error| format!("{}: {e}", p.display());
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let overall = overall_by_pipeline(pipelines.len(), runs);
    let mut md = format!("# avatar eval\n\n{header}\n\n## Overall\n\n```\n");
    md.push_str(&comparison(pipelines, &overall));
    md.push_str("```\n");
    let mut json = Vec::new();
    for (p, path) in pipelines.iter().enumerate() {
        let name = pipeline_name(path);
        let mut mine: Vec<&BatchRun> = runs.iter().filter(|r| r.pipeline == p).collect();
        // Worst first: lowest UEI, then least time in view.
        mine.sort_by(|a, b| match (&a.result, &b.result) {
            (Ok(x), Ok(y)) => x
                .metrics
                .uei
                .total_cmp(&y.metrics.uei)
                .then(x.metrics.view_share.total_cmp(&y.metrics.view_share)),
            (Err(_), Ok(_)) => std::cmp::Ordering::Less,
            (Ok(_), Err(_)) => std::cmp::Ordering::Greater,
            (Err(_), Err(_)) => std::cmp::Ordering::Equal,
        });
        let _ = write!(
            md,
            "\n## {name} ({}), worst scenarios first\n\n```\n",
            path.display()
        );
        let mut rows: Vec<Metrics> = Vec::new();
        for r in &mine {
            let scenario = &scenarios[r.scenario];
            match &r.result {
                Err(e) => {
                    let _ = writeln!(md, "{}: failed: {e}", scenario.name);
                }
                Ok(run) => {
                    rows.push(run.metrics.clone());
                    json.push(serde_json::json!({
                        "pipeline": name,
                        "metrics": run.metrics,
                        "wall_s": run.wall_s - run.started_wall,
                    }));
                    let folder = dir.join(&name).join(&scenario.name);
                    std::fs::create_dir_all(&folder).map_err(|e| io(&folder, e))?;
                    let mut log = String::new();
                    for e in &run.events {
                        log.push_str(&serde_json::to_string(e).expect("events are plain data"));
                        log.push('\n');
                    }
                    let events = folder.join("events.jsonl");
                    std::fs::write(&events, log).map_err(|e| io(&events, e))?;
                    let metrics = folder.join("metrics.json");
                    std::fs::write(
                        &metrics,
                        serde_json::to_string_pretty(&run.metrics).expect("plain numbers"),
                    )
                    .map_err(|e| io(&metrics, e))?;
                    timeline_svg(&folder.join("timeline.svg"), scenario, &run.events)?;
                }
            }
        }
        rows.push(overall[p].clone());
        md.push_str(&table(&rows));
        md.push_str("```\n");
    }
    let summary = dir.join("summary.md");
    std::fs::write(&summary, md).map_err(|e| io(&summary, e))?;
    let summary_json = dir.join("summary.json");
    std::fs::write(
        &summary_json,
        serde_json::to_string_pretty(&json).expect("plain numbers"),
    )
    .map_err(|e| io(&summary_json, e))
}
