//! Evaluation in simulated meetings: running scenarios (`run`, and many at once: `batch`),
//! scoring p1-p5, UEI and the view against their ground truth (`metrics`), the report of a batch
//! (`report`), the demo's live timeline (`timeline`) and picture (`plot`).

pub mod batch;
pub mod metrics;
pub mod plot;
pub mod report;
pub mod run;
pub mod timeline;
