//! What an actor instance's life reports to the controller, and how a run ends.

use std::fmt;

/// Why an actor instance ended.
#[derive(Clone, Debug, PartialEq)]
pub enum ExitReason {
    /// Asked to stop by the runtime.
    Shutdown,
    /// An injected `kill` fault.
    Killed,
    Panic(String),
    /// The behavior returned an error, or its capture thread failed.
    Error(String),
    /// The instance could not be built or started.
    StartFailed(String),
    /// The actor's future was torn down without stopping.
    Aborted,
}

impl ExitReason {
    pub fn is_abnormal(&self) -> bool {
        !matches!(self, ExitReason::Shutdown)
    }
}

impl fmt::Display for ExitReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ExitReason::Shutdown => f.write_str("shutdown"),
            ExitReason::Killed => f.write_str("killed"),
            ExitReason::Panic(m) => write!(f, "panic: {m}"),
            ExitReason::Error(m) => write!(f, "error: {m}"),
            ExitReason::StartFailed(m) => write!(f, "could not start: {m}"),
            ExitReason::Aborted => f.write_str("aborted"),
        }
    }
}

/// What hosts tell the controller.
#[derive(Debug)]
pub enum Lifecycle {
    Started {
        actor: String,
        instance: u64,
        result: Result<(), String>,
    },
    Exited {
        actor: String,
        instance: u64,
        reason: ExitReason,
    },
    SourceFinished {
        actor: String,
    },
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// A finite source ended and the pipeline drained.
    SourceFinished,
    DurationElapsed,
    Interrupted,
    /// Restart intensity was exceeded; the message says who and how often.
    Escalated(String),
}

/// An actor that could not start when the pipeline started.
#[derive(Debug, thiserror::Error)]
#[error("actor \"{actor}\" ({kind}) could not start: {message}")]
pub struct StartError {
    pub actor: String,
    pub kind: &'static str,
    pub message: String,
}
