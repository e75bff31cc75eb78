//! Typed payloads of every pipeline edge (docs/design.md, "The pipeline"), and of the event log
//! (`events`), and nothing else.
//!
//! Each payload carries the capture time `t` of the data it derives from: seconds on the
//! pipeline's monotonic clock (sample index / rate for a file, simulated time for the simulated
//! room). Angles are degrees, robot or room frame as the field name says. [`Message`] is what an
//! edge carries; [`MessageKind`] is the type name the pipeline file checks edges against.

use ndarray::Array2;
use serde::{Deserialize, Serialize};

pub mod events;
use std::fmt;
use std::sync::Arc;

/// A block of multichannel audio, planar: `samples[[channel, i]]`, in [-1, 1].
#[derive(Clone, Debug)]
pub struct AudioFrame {
    /// Capture time of the first sample.
    pub t: f64,
    pub sample_rate: u32,
    pub samples: Arc<Array2<f32>>,
    /// What the robot's loudspeaker played during the block, captured with the mics (the
    /// ReSpeaker USB array's playback channel; the simulated room's loudspeaker signal), when
    /// the device gives it: the echo's reference.
    pub reference: Option<Arc<[f32]>>,
}

/// Sound for the robot's loudspeaker: the remote attendee's voice, mono.
#[derive(Clone, Debug)]
pub struct PlaybackAudio {
    /// When it reached the robot (the pipeline's clock): it plays as soon as it can.
    pub t: f64,
    pub sample_rate: u32,
    pub samples: Arc<[f32]>,
}

/// Where a VAD frame sits in a voiced segment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SegmentEdge {
    None,
    Started,
    Ended,
}

/// A stretch of voice without a break longer than the VAD's hangover.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct VoicedSegment {
    pub id: u64,
    pub start: f64,
    /// Length so far (or final length when the segment has ended).
    pub length_s: f64,
    /// The segment has lasted longer than `speech_activity_s` (docs/design.md section 4).
    pub speech_activity: bool,
}

/// The VAD's verdict on one analysis frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct VoiceActivity {
    /// Capture time of the frame's first sample.
    pub t: f64,
    pub t_end: f64,
    /// This frame holds voice.
    pub voiced: bool,
    /// The voiced segment this frame belongs to, if any (hangover frames included).
    pub segment: Option<VoicedSegment>,
    pub edge: SegmentEdge,
}

/// The robot's heading in the room frame, from the base's gyro.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Heading {
    pub t: f64,
    /// [0, 360), counter-clockwise from the heading at driver start.
    pub heading_deg: f64,
    /// Turn rate, counter-clockwise positive.
    pub rate_dps: f64,
}

/// One direction-of-arrival estimate for a voiced segment.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DoaEstimate {
    /// Capture time of the end of the analysed window.
    pub t: f64,
    pub window_start: f64,
    pub robot_azimuth_deg: f64,
    /// `robot_azimuth_deg` plus the heading at capture time.
    pub room_azimuth_deg: f64,
    /// The heading used for the conversion.
    pub heading_deg: f64,
    /// In [0, 1]: how strongly the window's power points this way.
    pub confidence: f64,
    pub segment_id: u64,
    pub segment_start: f64,
    pub speech_activity: bool,
    /// Captured while the robot turned faster than `max_listen_rate_dps`: never qualifies a turn.
    pub while_turning: bool,
    /// A second talker heard in the same window, weaker than this one.
    pub second: Option<SecondDoa>,
}

/// The weaker of two talkers heard at once: where (both frames, the same heading as the
/// estimate it comes with), and its steered response.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SecondDoa {
    pub robot_azimuth_deg: f64,
    pub room_azimuth_deg: f64,
    pub confidence: f64,
}

/// The cluster (room frame) a DOA estimate joined.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ClusterInfo {
    pub id: u64,
    pub mean_deg: f64,
    pub members: usize,
    /// Distinct talkers inside the cluster.
    pub people: usize,
    /// The middle of those talkers: the circular mean of each one's mean, so that one who has
    /// spoken more does not pull it toward them (Rule 4 aims here).
    pub middle_deg: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ClusteredDoa {
    pub doa: DoaEstimate,
    pub cluster: ClusterInfo,
    /// The cluster the estimate's second source joined, when two talked at once.
    pub second: Option<ClusterInfo>,
}

/// Why a DOA qualified for a turn (docs/design.md section 4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QualifiedKind {
    /// Rule 1: a lone new speaker.
    Speaker,
    /// Rule 2: several DOAs in a short time; look at their circular mean.
    Neutral,
    /// Rule 4: speech activity from a cluster of people; look at its mean.
    Group,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct QualifiedDoa {
    pub t: f64,
    pub kind: QualifiedKind,
    /// Room-frame direction to turn to.
    pub target_room_deg: f64,
    pub doa: DoaEstimate,
}

/// A camera image, BGR, row-major, 3 bytes a pixel.
#[derive(Clone, Debug)]
pub struct Frame {
    pub t: f64,
    pub width: u32,
    pub height: u32,
    pub bgr: Arc<Vec<u8>>,
}

/// One detected face. Pixel coordinates of the frame it was found in.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Face {
    /// Stable across frames while the face stays tracked.
    pub id: u64,
    pub x: f32,
    pub y: f32,
    pub w: f32,
    pub h: f32,
    /// Right eye, left eye, nose tip, right mouth corner, left mouth corner (YuNet only).
    pub landmarks: Option<[(f32, f32); 5]>,
    pub score: f32,
    /// Bearing of the box center from the optical axis, positive = left.
    pub bearing_deg: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Faces {
    pub t: f64,
    pub width: u32,
    pub height: u32,
    pub faces: Vec<Face>,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SpeakingFace {
    pub id: u64,
    pub bearing_deg: f64,
    pub speaking: bool,
    pub score: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SpeakingFaces {
    pub t: f64,
    pub faces: Vec<SpeakingFace>,
}

/// Which part of the state model asked for a turn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TurnReason {
    /// θ1: a qualified speaker DOA.
    Speaker,
    /// θ2: center the single face in view.
    CenterFace,
    /// θ3: neutral direction or group mean.
    Neutral,
    /// θ4: the speaking face, or the midpoint of several.
    SpeakingFace,
    /// The remote attendee asked to look there (or to stop where the robot looks now).
    Remote,
}

/// Who asked for a turn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TurnSource {
    /// The state model, by itself.
    #[default]
    Auto,
    /// The remote attendee, through the station.
    Remote,
}

/// Turn the base to a room-frame heading.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TurnCommand {
    pub t: f64,
    pub target_room_deg: f64,
    pub reason: TurnReason,
    pub source: TurnSource,
}

/// What the remote attendee asked of the robot (docs/design.md, "The remote attendee station").
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "command", rename_all = "snake_case")]
pub enum RemoteCommand {
    /// Look toward a room-frame direction; autonomy waits `manual_hold_s` after it.
    Look { target_room_deg: f64 },
    /// Pause autonomy until `Auto`.
    Hold,
    /// Autonomy resumes now.
    Auto,
    /// No tracking and no movement while on (the station also stops its media).
    Privacy { on: bool },
}

/// A remote command, stamped on the pipeline's clock when the station received it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RemoteControl {
    pub t: f64,
    pub command: RemoteCommand,
}

/// Who decides where the robot looks, as the state model sees it after a transition.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
#[serde(tag = "side", rename_all = "snake_case")]
pub enum ControlSide {
    #[default]
    Auto,
    /// A remote look holds until `until` (capture time), then autonomy resumes by itself.
    Remote {
        until: f64,
    },
    Hold,
    Privacy,
}

/// The state tuple S(θ1, f1, θ2, f2, θ3, f3, θ4, f4) after a transition. Each θ is a signed
/// rotation in degrees from the heading at the time of the transition; `f` says it is valid.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AttentionState {
    pub t: f64,
    pub theta: [f64; 4],
    pub f: [bool; 4],
    /// Room-frame heading the robot is turning to or holding.
    pub target_room_deg: Option<f64>,
    pub reason: String,
    pub control: ControlSide,
}

/// Why the base stopped its motors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    TargetReached,
    DeadLink,
    Bumper,
    Cliff,
    WheelDrop,
    Commanded,
    Shutdown,
    DriverRestart,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct BaseStatus {
    pub t: f64,
    pub battery_v: f64,
    pub bumper: u8,
    pub wheel_drop: u8,
    pub cliff: u8,
    pub moving: bool,
    pub stop_reason: Option<StopReason>,
}

/// What the base's serial link delivered to the BaseDriver (its capture edge).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum BaseFeedback {
    /// A feedback packet; the heading is already in the room frame.
    Sensors {
        t: f64,
        /// Bytes the decoder has thrown away so far (garbage, corrupt frames).
        line_garbage_bytes: u64,
        heading_deg: f64,
        /// The gyro's own angle, before the room-frame offset.
        gyro_deg: f64,
        rate_dps: f64,
        bumper: u8,
        wheel_drop: u8,
        cliff: u8,
        battery_v: f64,
    },
    /// Nothing arrived for a feedback period (or the line failed).
    Silence { t: f64 },
}

/// What an edge carries.
#[derive(Clone, Debug)]
pub enum Message {
    Audio(AudioFrame),
    Voice(VoiceActivity),
    Heading(Heading),
    Doa(DoaEstimate),
    /// Boxed, as the next: a DOA with its second source is the largest message by far, and
    /// every message is as large as the largest.
    ClusteredDoa(Box<ClusteredDoa>),
    QualifiedDoa(Box<QualifiedDoa>),
    Frame(Frame),
    Faces(Faces),
    SpeakingFaces(SpeakingFaces),
    Turn(TurnCommand),
    State(AttentionState),
    BaseStatus(BaseStatus),
    BaseFeedback(BaseFeedback),
    Remote(RemoteControl),
    Playback(PlaybackAudio),
}

/// The type of a port, as the pipeline file names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum MessageKind {
    Audio,
    Voice,
    Heading,
    Doa,
    ClusteredDoa,
    QualifiedDoa,
    Frame,
    Faces,
    SpeakingFaces,
    Turn,
    State,
    BaseStatus,
    BaseFeedback,
    Remote,
    Playback,
}

impl Message {
    pub fn kind(&self) -> MessageKind {
        match self {
            Message::Audio(_) => MessageKind::Audio,
            Message::Voice(_) => MessageKind::Voice,
            Message::Heading(_) => MessageKind::Heading,
            Message::Doa(_) => MessageKind::Doa,
            Message::ClusteredDoa(_) => MessageKind::ClusteredDoa,
            Message::QualifiedDoa(_) => MessageKind::QualifiedDoa,
            Message::Frame(_) => MessageKind::Frame,
            Message::Faces(_) => MessageKind::Faces,
            Message::SpeakingFaces(_) => MessageKind::SpeakingFaces,
            Message::Turn(_) => MessageKind::Turn,
            Message::State(_) => MessageKind::State,
            Message::BaseStatus(_) => MessageKind::BaseStatus,
            Message::BaseFeedback(_) => MessageKind::BaseFeedback,
            Message::Remote(_) => MessageKind::Remote,
            Message::Playback(_) => MessageKind::Playback,
        }
    }

    /// Capture time of the data the message derives from.
    pub fn t(&self) -> f64 {
        match self {
            Message::Audio(m) => m.t,
            Message::Voice(m) => m.t,
            Message::Heading(m) => m.t,
            Message::Doa(m) => m.t,
            Message::ClusteredDoa(m) => m.doa.t,
            Message::QualifiedDoa(m) => m.t,
            Message::Frame(m) => m.t,
            Message::Faces(m) => m.t,
            Message::SpeakingFaces(m) => m.t,
            Message::Turn(m) => m.t,
            Message::State(m) => m.t,
            Message::BaseStatus(m) => m.t,
            Message::BaseFeedback(
                BaseFeedback::Sensors { t, .. } | BaseFeedback::Silence { t },
            ) => *t,
            Message::Remote(m) => m.t,
            Message::Playback(m) => m.t,
        }
    }
}

impl MessageKind {
    pub fn name(self) -> &'static str {
        match self {
            MessageKind::Audio => "AudioFrame",
            MessageKind::Voice => "VoiceActivity",
            MessageKind::Heading => "Heading",
            MessageKind::Doa => "DoaEstimate",
            MessageKind::ClusteredDoa => "ClusteredDoa",
            MessageKind::QualifiedDoa => "QualifiedDoa",
            MessageKind::Frame => "Frame",
            MessageKind::Faces => "Faces",
            MessageKind::SpeakingFaces => "SpeakingFaces",
            MessageKind::Turn => "TurnCommand",
            MessageKind::State => "AttentionState",
            MessageKind::BaseStatus => "BaseStatus",
            MessageKind::BaseFeedback => "BaseFeedback",
            MessageKind::Remote => "RemoteControl",
            MessageKind::Playback => "PlaybackAudio",
        }
    }
}

impl fmt::Display for MessageKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}
