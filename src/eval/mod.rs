//! Evaluation in simulated meetings: running scenarios (`run`), scoring p1-p5 and UEI against
//! their ground truth (`metrics`), the demo's live timeline (`timeline`) and picture (`plot`).

pub mod metrics;
pub mod plot;
pub mod run;
pub mod timeline;
