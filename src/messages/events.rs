//! The lines of the event log, typed: one [`EventKind`] variant per event, written by the actors
//! and the runtime, read by the metrics, the timeline and the tests. A renamed field is a
//! compile error, not a value that silently reads as missing.
//!
//! On the wire each line is one JSON object: `t` (capture time), `wall` (seconds since the run
//! started), `actor`, `event` (the variant's snake_case name) and the variant's fields.

use super::{QualifiedKind, SegmentEdge, StopReason, TurnReason, TurnSource};
use serde::{Deserialize, Serialize};

/// One line of the event log.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Event {
    pub t: f64,
    pub wall: f64,
    pub actor: String,
    #[serde(flatten)]
    pub kind: EventKind,
}

impl Event {
    /// The variant's name, as the `event` field says.
    pub fn name(&self) -> &'static str {
        self.kind.name()
    }
}

/// Which rule decided about a DOA.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Rule1,
    Rule2,
    Rule3,
    Rule4,
    /// A segment that goes on while the robot looks at the middle of an exchange or a group
    /// it belongs to: the robot holds.
    Continuing,
    WhileTurning,
    LowConfidence,
}

/// Why the runtime stopped a base's motors (beside the driver's own `base_stop`s).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotorStopCause {
    /// The driver made no progress for its dead-link time while the base may have been moving.
    Watchdog,
    /// The driver crashed; its restart may take up the interrupted turn.
    DriverCrashed,
    /// Restart intensity was exceeded: the run ends.
    Escalation,
    /// The driver was removed from the pipeline by a reload.
    ActorRemoved,
    /// The run ended (its source finished, its duration passed, or it was asked to stop).
    Shutdown,
    /// A driver (re)starting stops whatever an earlier instance left running.
    DriverStart,
    /// The driver is stopping (restart, reload, shutdown).
    DriverStopping,
}

/// A face in a `faces` event.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FaceSeen {
    pub id: u64,
    pub bearing_deg: f64,
    pub score: f32,
}

/// A face in a `speaking` event.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FaceJudged {
    pub id: u64,
    pub bearing_deg: f64,
    pub speaking: bool,
    pub score: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum EventKind {
    // Lifecycle, from the runtime.
    Started {
        kind: String,
    },
    Crashed {
        reason: String,
    },
    Restarted {
        count: u64,
        instance: u64,
    },
    /// The restart policy says the actor stays down.
    LeftDown {
        policy: String,
    },
    Escalated {
        reason: String,
    },
    MotorsStopped {
        why: MotorStopCause,
    },
    Reloaded {
        changed: Vec<String>,
        added: Vec<String>,
        removed: Vec<String>,
        edges_rewired: Vec<String>,
        edges_removed: Vec<String>,
    },
    ReloadFailed {
        errors: Vec<String>,
    },
    Dropped {
        edge: String,
        count: u64,
        total: u64,
    },
    Fault {
        action: String,
    },
    SourceFinished,
    Stopped,

    // Devices.
    Overrun {
        count: u64,
        total: u64,
    },
    CameraLost {
        times: u64,
    },
    LineGarbage {
        bytes: u64,
        total: u64,
    },
    /// The remote station serves its page and API here (the token is never logged).
    RemoteListening {
        address: String,
        tls: bool,
    },

    // Decisions, from the actors.
    VoiceSegment {
        edge: SegmentEdge,
        segment: u64,
        start: f64,
        length_s: f64,
        speech_activity: bool,
    },
    Doa {
        robot_deg: f64,
        room_deg: f64,
        confidence: f64,
        segment: u64,
        window_start: f64,
        speech_activity: bool,
        while_turning: bool,
        heading_deg: f64,
        /// A second talker heard in the same window.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        second: Option<super::SecondDoa>,
    },
    /// A DOA toward the robot's own loudspeaker while it played: not sent on.
    DoaFromLoudspeaker {
        robot_deg: f64,
        room_deg: f64,
        segment: u64,
    },
    QualifiedDoa {
        rule: Verdict,
        qualified: bool,
        kind: Option<QualifiedKind>,
        doa_deg: f64,
        aim_deg: Option<f64>,
        cluster: u64,
        people: usize,
        speech_activity: bool,
    },
    State {
        theta: [f64; 4],
        f: [u8; 4],
        target_deg: Option<f64>,
        reason: String,
    },
    TurnCommand {
        target_deg: f64,
        reason: TurnReason,
        /// Logs written before the station existed have no source: autonomy made every turn.
        #[serde(default)]
        source: TurnSource,
    },
    BaseTurn {
        target_deg: f64,
        reason: TurnReason,
    },
    BaseStop {
        reason: StopReason,
        heading_deg: Option<f64>,
    },
    BaseResume {
        target_deg: f64,
    },
    Heading {
        heading_deg: f64,
        rate_dps: f64,
    },
    Faces {
        count: usize,
        faces: Vec<FaceSeen>,
    },
    Speaking {
        faces: Vec<FaceJudged>,
    },
}

impl EventKind {
    /// The `event` field of this variant.
    pub fn name(&self) -> &'static str {
        match self {
            EventKind::Started { .. } => "started",
            EventKind::Crashed { .. } => "crashed",
            EventKind::Restarted { .. } => "restarted",
            EventKind::LeftDown { .. } => "left_down",
            EventKind::Escalated { .. } => "escalated",
            EventKind::MotorsStopped { .. } => "motors_stopped",
            EventKind::Reloaded { .. } => "reloaded",
            EventKind::ReloadFailed { .. } => "reload_failed",
            EventKind::Dropped { .. } => "dropped",
            EventKind::Fault { .. } => "fault",
            EventKind::SourceFinished => "source_finished",
            EventKind::Stopped => "stopped",
            EventKind::Overrun { .. } => "overrun",
            EventKind::CameraLost { .. } => "camera_lost",
            EventKind::LineGarbage { .. } => "line_garbage",
            EventKind::RemoteListening { .. } => "remote_listening",
            EventKind::VoiceSegment { .. } => "voice_segment",
            EventKind::Doa { .. } => "doa",
            EventKind::DoaFromLoudspeaker { .. } => "doa_from_loudspeaker",
            EventKind::QualifiedDoa { .. } => "qualified_doa",
            EventKind::State { .. } => "state",
            EventKind::TurnCommand { .. } => "turn_command",
            EventKind::BaseTurn { .. } => "base_turn",
            EventKind::BaseStop { .. } => "base_stop",
            EventKind::BaseResume { .. } => "base_resume",
            EventKind::Heading { .. } => "heading",
            EventKind::Faces { .. } => "faces",
            EventKind::Speaking { .. } => "speaking",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_reads_back_as_the_event_it_was_written_from() {
        let e = Event {
            t: 1.5,
            wall: 0.25,
            actor: "fsm".into(),
            kind: EventKind::TurnCommand {
                target_deg: 60.0,
                reason: TurnReason::Speaker,
                source: TurnSource::Auto,
            },
        };
        let line = serde_json::to_string(&e).unwrap();
        assert_eq!(
            line,
            r#"{"t":1.5,"wall":0.25,"actor":"fsm","event":"turn_command","target_deg":60.0,"reason":"speaker","source":"auto"}"#
        );
        assert_eq!(serde_json::from_str::<Event>(&line).unwrap(), e);
        let before_the_station = line.replace(r#","source":"auto""#, "");
        assert_eq!(
            serde_json::from_str::<Event>(&before_the_station).unwrap(),
            e
        );
    }

    #[test]
    fn every_name_is_the_one_serde_writes() {
        let kinds = [
            EventKind::SourceFinished,
            EventKind::MotorsStopped {
                why: MotorStopCause::Watchdog,
            },
            EventKind::QualifiedDoa {
                rule: Verdict::Rule4,
                qualified: true,
                kind: Some(QualifiedKind::Group),
                doa_deg: 10.0,
                aim_deg: Some(12.0),
                cluster: 3,
                people: 2,
                speech_activity: true,
            },
        ];
        for k in kinds {
            let v = serde_json::to_value(&k).unwrap();
            assert_eq!(v["event"], k.name());
        }
    }
}
