//! What the remote attendee's page shows of the room, folded from the station's inputs: the
//! heading, the state tuple and its last decision, recent DOAs and their clusters, the faces in
//! view and who among them speaks, and which side is in control. Pure: every input carries its
//! capture time and [`RoomView::snapshot`] takes the time to show it at.

use crate::angles::wrap_360;
use crate::messages::{
    AttentionState, ClusteredDoa, ControlSide, Faces, Heading, Message, RemoteCommand,
    RemoteControl, SpeakingFaces,
};
use serde::Serialize;
use std::collections::{BTreeMap, VecDeque};

/// How long a DOA stays on the polar plot.
const DOA_MEMORY_S: f64 = 10.0;
/// Milliseconds are all the page can use, and keep the lines short.
fn round3(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}

/// Faces older than this are no longer in view (the camera stalled or the detector is down).
const FACES_STALE_S: f64 = 1.0;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DoaView {
    pub room_deg: f64,
    pub age_s: f64,
    pub cluster: u64,
    pub confidence: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClusterView {
    pub id: u64,
    pub mean_deg: f64,
    pub members: usize,
    pub people: usize,
}

/// A face in the last frame, in that frame's pixels, with its room direction.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FaceView {
    pub id: u64,
    pub x: f32,
    pub y: f32,
    pub w: f32,
    pub h: f32,
    pub room_deg: Option<f64>,
    /// `None` until the lip detector has judged this face.
    pub speaking: Option<bool>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StateView {
    pub theta: [f64; 4],
    pub f: [bool; 4],
    pub target_deg: Option<f64>,
    /// The last decision, in words.
    pub reason: String,
}

/// Who decides where the robot looks, as the page says it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Auto,
    Remote,
    Hold,
    Privacy,
}

/// `GET /api/state`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Snapshot {
    pub t: f64,
    pub heading_deg: Option<f64>,
    pub hfov_deg: f64,
    pub control: Side,
    /// Seconds until autonomy resumes after a remote look.
    pub remote_left_s: Option<f64>,
    pub state: Option<StateView>,
    pub doas: Vec<DoaView>,
    pub clusters: Vec<ClusterView>,
    /// Width and height of the frame the faces were found in.
    pub frame: Option<[u32; 2]>,
    pub faces: Vec<FaceView>,
}

pub struct RoomView {
    hfov_deg: f64,
    heading: Option<Heading>,
    state: Option<AttentionState>,
    doas: VecDeque<ClusteredDoa>,
    faces: Option<Faces>,
    /// The lip detector's last word on each face.
    speaking: BTreeMap<u64, bool>,
    /// Privacy as the station last asked it: media and tracking stop at the request, not when
    /// the state model next reports.
    privacy_asked: bool,
}

impl RoomView {
    pub fn new(hfov_deg: f64) -> Self {
        RoomView {
            hfov_deg,
            heading: None,
            state: None,
            doas: VecDeque::new(),
            faces: None,
            speaking: BTreeMap::new(),
            privacy_asked: false,
        }
    }

    /// Takes in one input of the station (other kinds are not shown).
    pub fn on_message(&mut self, msg: &Message) {
        match msg {
            Message::Heading(h) => self.heading = Some(*h),
            Message::State(s) => self.state = Some(s.clone()),
            Message::ClusteredDoa(d) => {
                self.doas.push_back(**d);
                while self
                    .doas
                    .front()
                    .is_some_and(|old| d.doa.t - old.doa.t > DOA_MEMORY_S)
                {
                    self.doas.pop_front();
                }
            }
            Message::Faces(f) => {
                self.speaking
                    .retain(|id, _| f.faces.iter().any(|face| face.id == *id));
                self.faces = Some(f.clone());
            }
            Message::SpeakingFaces(s) => self.on_speaking(s),
            Message::Remote(r) => self.on_remote(r),
            _ => {}
        }
    }

    fn on_speaking(&mut self, s: &SpeakingFaces) {
        self.speaking = s.faces.iter().map(|f| (f.id, f.speaking)).collect();
    }

    fn on_remote(&mut self, r: &RemoteControl) {
        if let RemoteCommand::Privacy { on } = r.command {
            self.privacy_asked = on;
        }
    }

    /// Whether video, sound and tracking must be withheld from the remote attendee.
    pub fn privacy(&self) -> bool {
        self.privacy_asked
            || self
                .state
                .as_ref()
                .is_some_and(|s| s.control == ControlSide::Privacy)
    }

    /// Where the room's sound is beamed from, robot frame: the attention target, or straight
    /// ahead (where the camera looks) while there is none or no heading yet.
    pub fn beam_deg(&self) -> f64 {
        let target = self.state.as_ref().and_then(|s| s.target_room_deg);
        match (target, self.heading) {
            (Some(target), Some(h)) => wrap_360(target - h.heading_deg),
            _ => 0.0,
        }
    }

    fn side(&self, t: f64) -> (Side, Option<f64>) {
        if self.privacy() {
            return (Side::Privacy, None);
        }
        match self.state.as_ref().map(|s| s.control) {
            Some(ControlSide::Hold) => (Side::Hold, None),
            Some(ControlSide::Remote { until }) if until > t => (Side::Remote, Some(until - t)),
            _ => (Side::Auto, None),
        }
    }

    /// What the page shows at capture time `t`.
    pub fn snapshot(&self, t: f64) -> Snapshot {
        let (control, remote_left_s) = self.side(t);
        let state = self.state.as_ref().map(|s| StateView {
            theta: s.theta,
            f: s.f,
            target_deg: s.target_room_deg,
            reason: s.reason.clone(),
        });
        let mut snap = Snapshot {
            t: round3(t),
            heading_deg: self.heading.map(|h| h.heading_deg),
            hfov_deg: self.hfov_deg,
            control,
            remote_left_s: remote_left_s.map(round3),
            state,
            doas: Vec::new(),
            clusters: Vec::new(),
            frame: None,
            faces: Vec::new(),
        };
        if control == Side::Privacy {
            return snap;
        }
        let recent = self
            .doas
            .iter()
            .filter(|d| (0.0..=DOA_MEMORY_S).contains(&(t - d.doa.t)));
        let mut clusters = BTreeMap::new();
        for d in recent {
            snap.doas.push(DoaView {
                room_deg: d.doa.room_azimuth_deg,
                age_s: round3(t - d.doa.t),
                cluster: d.cluster.id,
                confidence: d.doa.confidence,
            });
            // The latest word on each cluster is the one to show.
            clusters.insert(
                d.cluster.id,
                ClusterView {
                    id: d.cluster.id,
                    mean_deg: d.cluster.mean_deg,
                    members: d.cluster.members,
                    people: d.cluster.people,
                },
            );
        }
        snap.clusters = clusters.into_values().collect();
        if let Some(f) = self.faces.as_ref().filter(|f| t - f.t <= FACES_STALE_S) {
            snap.frame = Some([f.width, f.height]);
            let heading = self.heading.map(|h| h.heading_deg);
            snap.faces = f
                .faces
                .iter()
                .map(|face| FaceView {
                    id: face.id,
                    x: face.x,
                    y: face.y,
                    w: face.w,
                    h: face.h,
                    room_deg: heading.map(|h| wrap_360(h + face.bearing_deg)),
                    speaking: self.speaking.get(&face.id).copied(),
                })
                .collect();
        }
        snap
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{ClusterInfo, DoaEstimate, Face, SpeakingFace};

    fn doa(t: f64, room: f64, cluster: u64) -> Message {
        Message::ClusteredDoa(Box::new(ClusteredDoa {
            doa: DoaEstimate {
                t,
                window_start: t - 0.5,
                robot_azimuth_deg: room,
                room_azimuth_deg: room,
                heading_deg: 0.0,
                confidence: 0.8,
                segment_id: 1,
                segment_start: t - 1.0,
                speech_activity: false,
                while_turning: false,
                second: None,
            },
            cluster: ClusterInfo {
                id: cluster,
                mean_deg: room,
                members: 1,
                people: 1,
                middle_deg: room,
            },
            second: None,
        }))
    }

    fn state(t: f64, control: ControlSide) -> Message {
        Message::State(AttentionState {
            t,
            theta: [0.0; 4],
            f: [false; 4],
            target_room_deg: Some(30.0),
            reason: "speaker (rule 1)".into(),
            control,
        })
    }

    fn face(id: u64, bearing_deg: f64) -> Face {
        Face {
            id,
            x: 100.0,
            y: 80.0,
            w: 40.0,
            h: 50.0,
            landmarks: None,
            score: 0.9,
            bearing_deg,
        }
    }

    #[test]
    fn doas_leave_the_plot_after_ten_seconds_and_clusters_show_their_latest_mean() {
        let mut v = RoomView::new(60.0);
        v.on_message(&doa(1.0, 40.0, 7));
        v.on_message(&doa(2.0, 44.0, 7));
        v.on_message(&doa(9.0, 200.0, 8));
        let s = v.snapshot(12.0);
        let shown: Vec<f64> = s.doas.iter().map(|d| d.room_deg).collect();
        assert_eq!(shown, vec![44.0, 200.0]);
        assert_eq!(s.doas[0].age_s, 10.0);
        assert_eq!(s.clusters.len(), 2);
        assert_eq!(s.clusters[0].mean_deg, 44.0);
    }

    #[test]
    fn faces_carry_their_room_direction_and_the_lip_detectors_verdict() {
        let mut v = RoomView::new(60.0);
        v.on_message(&Message::Heading(Heading {
            t: 0.9,
            heading_deg: 350.0,
            rate_dps: 0.0,
        }));
        v.on_message(&Message::Faces(Faces {
            t: 1.0,
            width: 320,
            height: 240,
            faces: vec![face(1, 20.0), face(2, -5.0)],
        }));
        v.on_message(&Message::SpeakingFaces(SpeakingFaces {
            t: 1.0,
            faces: vec![SpeakingFace {
                id: 1,
                bearing_deg: 20.0,
                speaking: true,
                score: 0.7,
            }],
        }));
        let s = v.snapshot(1.5);
        assert_eq!(s.frame, Some([320, 240]));
        let got: Vec<(u64, Option<f64>, Option<bool>)> = s
            .faces
            .iter()
            .map(|f| (f.id, f.room_deg, f.speaking))
            .collect();
        assert_eq!(
            got,
            vec![(1, Some(10.0), Some(true)), (2, Some(345.0), None)]
        );
        // A camera that stalled shows no faces rather than old ones.
        assert!(v.snapshot(3.0).faces.is_empty());
    }

    #[test]
    fn a_remote_look_shows_how_long_it_holds_then_auto() {
        let mut v = RoomView::new(60.0);
        v.on_message(&state(1.0, ControlSide::Remote { until: 11.0 }));
        let s = v.snapshot(4.0);
        assert_eq!((s.control, s.remote_left_s), (Side::Remote, Some(7.0)));
        assert_eq!(v.snapshot(11.5).control, Side::Auto);
        v.on_message(&state(12.0, ControlSide::Hold));
        assert_eq!(v.snapshot(100.0).control, Side::Hold);
    }

    #[test]
    fn privacy_withholds_tracking_from_the_moment_it_is_asked() {
        let mut v = RoomView::new(60.0);
        v.on_message(&doa(1.0, 40.0, 7));
        v.on_message(&Message::Faces(Faces {
            t: 1.0,
            width: 320,
            height: 240,
            faces: vec![face(1, 0.0)],
        }));
        v.on_message(&Message::Remote(RemoteControl {
            t: 1.1,
            command: RemoteCommand::Privacy { on: true },
        }));
        let s = v.snapshot(1.2);
        assert_eq!(s.control, Side::Privacy);
        assert!(s.doas.is_empty() && s.faces.is_empty() && s.clusters.is_empty());
        v.on_message(&Message::Remote(RemoteControl {
            t: 1.3,
            command: RemoteCommand::Privacy { on: false },
        }));
        assert_eq!(v.snapshot(1.4).faces.len(), 1);
    }

    #[test]
    fn the_beam_points_at_the_target_in_the_robot_frame_else_ahead() {
        let mut v = RoomView::new(60.0);
        assert_eq!(v.beam_deg(), 0.0);
        // Target 30 (room), heading 350: 40 to the left of ahead.
        v.on_message(&state(1.0, ControlSide::Auto));
        assert_eq!(v.beam_deg(), 0.0);
        v.on_message(&Message::Heading(Heading {
            t: 1.0,
            heading_deg: 350.0,
            rate_dps: 0.0,
        }));
        assert!((v.beam_deg() - 40.0).abs() < 1e-9);
    }
}
