//! The pipeline file: its schema (first pass), validation (second pass), and the validated
//! [`PipelineSpec`] the runtime starts. See `schema` for the file format.

pub mod diag;
pub mod params;
pub mod schema;
pub mod spec;
pub mod validate;
pub mod watch;

pub use diag::{Diagnostic, Diagnostics, SourceText};
pub use spec::{ActorSpec, EdgeSpec, FaultKind, FaultSpec, KindSpec, PipelineSpec};
pub use validate::{load, parse};
