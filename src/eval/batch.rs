//! Many scenarios through one or more pipelines, on every core: `avatar eval`.
//!
//! Each run is a meeting on its own simulated time, so runs side by side do not disturb each
//! other's results (only how long they take); a fixed number of worker threads take the next
//! (scenario, pipeline) pair until none is left. Results come back in input order. A
//! scenario's scene (its rendered room and view, a quarter of a run's CPU) is built by the
//! first of its runs and shared by the others through every pipeline ([`SceneSlot`]), then
//! dropped.
//!
//! Each worker keeps its runs on one core of its own ([`pin_to_core`]): on simulated time a
//! run's threads take turns, one at a time, so they never need two cores, and a turn handed to
//! a thread asleep on another core waits for that core to wake. On the 2-core virtual machine
//! this was measured on, that wait was two thirds of a run's wall time.

use super::run::{RunConfig, ScenarioRun, run_in_scene, scene_of};
use crate::pipeline::FaultSpec;
use crate::runtime::simtime::Pace;
use crate::sim::scenario::Scenario;
use crate::sim::world::Scene;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

pub struct BatchConfig {
    pub pipelines: Vec<PathBuf>,
    pub pace: Pace,
    pub faults: Vec<FaultSpec>,
    /// Runs at once (at least 1).
    pub jobs: usize,
    /// Keep every run's events (for a report); otherwise only the scores are kept.
    pub keep_events: bool,
}

/// One scenario through one pipeline.
pub struct BatchRun {
    pub pipeline: usize,
    pub scenario: usize,
    pub result: Result<ScenarioRun, String>,
}

/// One scenario's scene while some of its runs are still to come: built by the first of them
/// to ask (the others wait for it), dropped when the last is done.
struct SceneSlot {
    scene: Option<Result<Arc<Scene>, String>>,
    runs_left: usize,
}

impl SceneSlot {
    fn take_part(slot: &Mutex<SceneSlot>, scenario: &Scenario) -> Result<Arc<Scene>, String> {
        let mut slot = slot.lock().unwrap_or_else(|e| e.into_inner());
        slot.scene
            .get_or_insert_with(|| scene_of(scenario).map(Arc::new))
            .clone()
    }

    fn done(slot: &Mutex<SceneSlot>) {
        let mut slot = slot.lock().unwrap_or_else(|e| e.into_inner());
        slot.runs_left = slot.runs_left.saturating_sub(1);
        if slot.runs_left == 0 {
            slot.scene = None;
        }
    }
}

/// Runs every scenario through every pipeline; `progress` is told the simulated seconds each
/// run advances by, and when a run ends (with its pipeline, its scenario's name and its UEI).
pub fn run_all(
    scenarios: &[Scenario],
    cfg: &BatchConfig,
    progress: &(dyn Fn(Progress<'_>) + Sync),
) -> Vec<BatchRun> {
    let pipelines = cfg.pipelines.len();
    let work: Vec<(usize, usize)> = (0..scenarios.len())
        .flat_map(|s| (0..pipelines).map(move |p| (p, s)))
        .collect();
    let scenes: Vec<Mutex<SceneSlot>> = (0..scenarios.len())
        .map(|_| {
            Mutex::new(SceneSlot {
                scene: None,
                runs_left: pipelines,
            })
        })
        .collect();
    let next = AtomicUsize::new(0);
    let done: Mutex<Vec<BatchRun>> = Mutex::new(Vec::with_capacity(work.len()));
    std::thread::scope(|scope| {
        for worker in 0..cfg.jobs.max(1).min(work.len().max(1)) {
            let (next, done, work, scenes) = (&next, &done, &work, &scenes);
            scope.spawn(move || {
                pin_to_core(worker);
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(p, s)) = work.get(i) else {
                        return;
                    };
                    let run_cfg = RunConfig {
                        pipeline: cfg.pipelines[p].clone(),
                        pace: cfg.pace,
                        faults: cfg.faults.clone(),
                    };
                    let mut reached = 0.0_f64;
                    let mut result =
                        SceneSlot::take_part(&scenes[s], &scenarios[s]).and_then(|scene| {
                            run_in_scene(&scene, scenarios[s].clone(), &run_cfg, &mut |e| {
                                if e.t > reached {
                                    progress(Progress::Advanced(e.t - reached));
                                    reached = e.t;
                                }
                            })
                        });
                    SceneSlot::done(&scenes[s]);
                    progress(Progress::Advanced(
                        (scenarios[s].duration_s - reached).max(0.0),
                    ));
                    if let Ok(r) = &mut result {
                        progress(Progress::Finished {
                            pipeline: p,
                            scenario: &scenarios[s].name,
                            uei: r.metrics.uei,
                        });
                        if !cfg.keep_events {
                            r.events = Vec::new();
                        }
                    }
                    done.lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .push(BatchRun {
                            pipeline: p,
                            scenario: s,
                            result,
                        });
                }
            });
        }
    });
    let mut all = done.into_inner().unwrap_or_else(|e| e.into_inner());
    all.sort_by_key(|r| (r.pipeline, r.scenario));
    all
}

/// Keeps the calling thread, and the threads it starts from now on, on the `worker`-th of the
/// cores this process may use (round robin). Where the cores cannot be read or set, the thread
/// stays where the system puts it: only speed depends on it.
fn pin_to_core(worker: usize) {
    // SAFETY: `cpu_set_t` is plain data, zeroed is the empty set; the calls get its true size
    // and pid 0 (the calling thread).
    unsafe {
        let mut allowed: libc::cpu_set_t = std::mem::zeroed();
        let size = std::mem::size_of::<libc::cpu_set_t>();
        if libc::sched_getaffinity(0, size, &mut allowed) != 0 {
            return;
        }
        let cores: Vec<usize> = (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &allowed))
            .collect();
        let Some(&core) = cores.get(worker % cores.len().max(1)) else {
            return;
        };
        let mut one: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(core, &mut one);
        if libc::sched_setaffinity(0, size, &one) != 0 {
            tracing::debug!("could not keep eval worker {worker} on core {core}");
        }
    }
}

/// The scores of pipeline `p`'s runs that finished, in scenario order.
pub fn metrics_of(runs: &[BatchRun], p: usize) -> Vec<crate::eval::metrics::Metrics> {
    runs.iter()
        .filter(|r| r.pipeline == p)
        .filter_map(|r| r.result.as_ref().ok().map(|r| r.metrics.clone()))
        .collect()
}

pub enum Progress<'a> {
    /// Simulated seconds one run moved on by.
    Advanced(f64),
    Finished {
        pipeline: usize,
        scenario: &'a str,
        uei: f64,
    },
}
