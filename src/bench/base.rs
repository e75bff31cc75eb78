//! `avatar bench base`: turns of the real driver code over the simulated Kobuki on a
//! pseudo-terminal, real time: settle time, final error once still, overshoot.

use crate::base::drive::DriveConfig;
use crate::base::manual::measure_turns;
use std::fmt::Write as _;

pub const TURNS: [f64; 5] = [5.0, 45.0, 90.0, 180.0, -135.0];

pub fn run() -> Result<String, String> {
    let cfg = DriveConfig::default();
    let (env, _) = crate::sim::kobuki::standalone()?;
    let outcomes = measure_turns(env, "sim", &TURNS, cfg)?;
    let mut s = format!(
        "Closed-loop turns over the pseudo-terminal (max {}°/s, {:.1} rad/s², stop within ±{}°)\n",
        cfg.max_rate_dps,
        cfg.max_accel_dps2.to_radians(),
        cfg.tolerance_deg
    );
    let _ = writeln!(
        s,
        "{:>8} {:>10} {:>12} {:>12}",
        "turn°", "settle_s", "error°", "overshoot°"
    );
    for (d, o) in TURNS.iter().zip(&outcomes) {
        let _ = writeln!(
            s,
            "{d:>8.0} {:>10.2} {:>+12.2} {:>12.2}",
            o.settle_s, o.final_error_deg, o.overshoot_deg
        );
    }
    Ok(s)
}
