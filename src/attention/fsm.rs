//! The state model S(θ1, f1, θ2, f2, θ3, f3, θ4, f4) of the paper's Algorithm 1, as docs/design.md
//! section 5 reads it. Pure: inputs carry capture times; outputs are transitions.
//!
//! A qualified DOA always wins: a speaker validates θ1 (f1 = 1), a neutral direction or a group
//! validates θ3 (f3 = 1, which resets f1 and f2), and the robot turns there. Once the base has
//! settled and held still for `min_hold_s`, vision refines the aim among the faces near the
//! audio target: one face in view validates θ2 (center it; f2 = 1 resets f1) until it is within
//! `deadband_deg`; several faces validate θ4 once someone among them visibly speaks: after a
//! group's aim (θ3), toward the middle of them all when they fit in the view together (spread
//! at most `fit_spread_deg`, the HFOV less 10°: swinging between people who are all in view is
//! what annoys a remote attendee most), otherwise, and after a lone speaker's aim (θ1), toward
//! the speaking one, or the middle of several speaking ones (f4 = 1 resets f1, f2, f3). A
//! target reached holds until the next qualified DOA, except that in a group a change of who is
//! speaking moves θ4 again (when it changes the aim). Faces must be stable (seen
//! `stable_frames` frames in a row within `stable_spread_deg`) before they move anything: a
//! robot that never stops twitching is a bug. Faces seen from a still base are remembered in
//! the room for `face_memory_s` (ours; the paper's model remembers none): a speaker's DOA with
//! exactly one of them within `center_window_deg` aims at that face.
//!
//! The remote attendee outranks all of it (docs/design.md section 10): a look turns the robot at
//! once and silences autonomy for `manual_hold_s` after the last one; hold silences it until
//! auto; privacy stops the robot where it is and refuses every turn, the remote's included, until
//! it ends. Silenced inputs still keep the face tracks current, so autonomy resumes on fresh
//! evidence rather than on what it saw before.

use crate::angles::{arc_spread, circular_mean, lerp_angle, wrap_360, wrap_delta};
use crate::messages::{
    AttentionState, ControlSide, Heading, QualifiedDoa, QualifiedKind, RemoteCommand,
    RemoteControl, TurnCommand, TurnReason, TurnSource,
};
use std::collections::{BTreeMap, BTreeSet, VecDeque};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FsmConfig {
    pub deadband_deg: f64,
    pub min_hold_s: f64,
    pub stable_frames: usize,
    pub stable_spread_deg: f64,
    /// The base counts as still below this turn rate.
    pub settle_rate_dps: f64,
    /// Vision only considers faces this close to the audio target.
    pub max_visual_correction_deg: f64,
    /// θ2 only centers a face this close to the audio target (about the DOA's error): a lone
    /// face further off is more likely a bystander than the speaker.
    pub center_window_deg: f64,
    /// The widest spread of faces θ4 frames together rather than pick the speaking one.
    pub fit_spread_deg: f64,
    /// How long a remote look silences autonomy after it.
    pub manual_hold_s: f64,
    /// How long a face seen while the base held still is remembered in the room, for a later
    /// speaker's turn to aim at (0: never, the paper's model).
    pub face_memory_s: f64,
}

impl Default for FsmConfig {
    fn default() -> Self {
        FsmConfig {
            deadband_deg: 3.0,
            min_hold_s: 0.8,
            stable_frames: 3,
            stable_spread_deg: 2.0,
            settle_rate_dps: 5.0,
            max_visual_correction_deg: 30.0,
            center_window_deg: 12.0,
            fit_spread_deg: 50.0,
            manual_hold_s: 10.0,
            face_memory_s: 0.0,
        }
    }
}

/// Faces closer together than this in the room are remembered as one.
const SAME_FACE_DEG: f64 = 4.0;

/// Where a face was seen in the room, and when last.
#[derive(Clone, Copy, Debug, PartialEq)]
struct SeenFace {
    room_deg: f64,
    t: f64,
}

/// One face as the state model sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewFace {
    pub id: u64,
    /// From the optical axis, positive = left.
    pub bearing_deg: f64,
    /// `None` when no lip detector is wired.
    pub speaking: Option<bool>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Mode {
    Idle,
    /// After θ1.
    Speaker,
    /// After θ3.
    Group,
}

/// A state change, with the turn it asks for (if any).
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    pub state: AttentionState,
    pub command: Option<TurnCommand>,
}

pub struct AttentionFsm {
    cfg: FsmConfig,
    theta: [f64; 4],
    f: [bool; 4],
    mode: Mode,
    target: Option<f64>,
    audio_target: Option<f64>,
    /// Capture time of the last turn command, and of the last moment the base was still.
    last_turn_t: f64,
    headings: VecDeque<Heading>,
    /// Room directions of each tracked face over the last frames.
    tracks: BTreeMap<u64, VecDeque<f64>>,
    /// Speaking sets of the last frames, for stability.
    speaking_history: VecDeque<BTreeSet<u64>>,
    /// The speaking set the current θ4 aims at.
    aimed_speakers: BTreeSet<u64>,
    /// Faces seen while the base held still, for `face_memory_s`.
    seen_faces: Vec<SeenFace>,
    reached: bool,
    /// The remote attendee's hold and privacy, and until when their last look holds.
    held: bool,
    privacy: bool,
    manual_until: f64,
}

impl AttentionFsm {
    pub fn new(cfg: FsmConfig) -> Self {
        AttentionFsm {
            cfg,
            theta: [0.0; 4],
            f: [false; 4],
            mode: Mode::Idle,
            target: None,
            audio_target: None,
            last_turn_t: f64::NEG_INFINITY,
            headings: VecDeque::new(),
            tracks: BTreeMap::new(),
            speaking_history: VecDeque::new(),
            aimed_speakers: BTreeSet::new(),
            seen_faces: Vec::new(),
            reached: false,
            held: false,
            privacy: false,
            manual_until: f64::NEG_INFINITY,
        }
    }

    /// Who decides at capture time `t`.
    pub fn control(&self, t: f64) -> ControlSide {
        if self.privacy {
            ControlSide::Privacy
        } else if self.held {
            ControlSide::Hold
        } else if t < self.manual_until {
            ControlSide::Remote {
                until: self.manual_until,
            }
        } else {
            ControlSide::Auto
        }
    }

    pub fn flags(&self) -> [bool; 4] {
        self.f
    }

    pub fn target(&self) -> Option<f64> {
        self.target
    }

    pub fn on_heading(&mut self, h: &Heading) {
        self.headings.push_back(*h);
        while self.headings.front().is_some_and(|f| h.t - f.t > 5.0) {
            self.headings.pop_front();
        }
    }

    fn heading_at(&self, t: f64) -> (f64, f64) {
        let h = &self.headings;
        match h.iter().position(|x| x.t >= t) {
            None => h.back().map_or((0.0, 0.0), |x| (x.heading_deg, x.rate_dps)),
            Some(0) => (h[0].heading_deg, h[0].rate_dps),
            Some(i) => {
                let (a, b) = (&h[i - 1], &h[i]);
                let f = if b.t > a.t {
                    (t - a.t) / (b.t - a.t)
                } else {
                    1.0
                };
                (lerp_angle(a.heading_deg, b.heading_deg, f), b.rate_dps)
            }
        }
    }

    fn now_heading(&self) -> (f64, f64) {
        self.headings
            .back()
            .map_or((0.0, 0.0), |h| (h.heading_deg, h.rate_dps))
    }

    fn transition(
        &mut self,
        t: f64,
        turn_to: Option<(f64, TurnReason)>,
        reason: String,
    ) -> Transition {
        if let Some((target, _)) = turn_to {
            self.target = Some(target);
            self.last_turn_t = t;
        }
        Transition {
            state: AttentionState {
                t,
                theta: self.theta,
                f: self.f,
                target_room_deg: self.target,
                reason,
                control: self.control(t),
            },
            command: turn_to.map(|(target, reason)| TurnCommand {
                t,
                target_room_deg: target,
                reason,
                source: match reason {
                    TurnReason::Remote => TurnSource::Remote,
                    _ => TurnSource::Auto,
                },
            }),
        }
    }

    /// Forgets the autonomous aim: after the remote took over, autonomy starts afresh.
    fn reset_autonomy(&mut self) {
        self.theta = [0.0; 4];
        self.f = [false; 4];
        self.mode = Mode::Idle;
        self.audio_target = None;
        self.reached = false;
        self.aimed_speakers.clear();
        self.speaking_history.clear();
    }

    /// A command of the remote attendee.
    pub fn on_remote(&mut self, r: &RemoteControl) -> Transition {
        let (heading, _) = self.now_heading();
        match r.command {
            RemoteCommand::Look { .. } if self.privacy => {
                self.transition(r.t, None, "remote look refused: privacy is on".into())
            }
            RemoteCommand::Look { target_room_deg } => {
                self.reset_autonomy();
                self.manual_until = r.t + self.cfg.manual_hold_s;
                let target = wrap_360(target_room_deg);
                self.transition(
                    r.t,
                    Some((target, TurnReason::Remote)),
                    format!("remote look toward {target:.0}°"),
                )
            }
            RemoteCommand::Hold => {
                self.held = true;
                self.reset_autonomy();
                self.transition(
                    r.t,
                    Some((heading, TurnReason::Remote)),
                    "remote hold: autonomy paused, the robot stays where it looks".into(),
                )
            }
            RemoteCommand::Auto => {
                self.held = false;
                self.manual_until = f64::NEG_INFINITY;
                let why = if self.privacy {
                    "autonomy will resume when privacy ends"
                } else {
                    "autonomy resumed"
                };
                self.transition(r.t, None, why.into())
            }
            RemoteCommand::Privacy { on: true } => {
                self.privacy = true;
                self.reset_autonomy();
                self.transition(
                    r.t,
                    Some((heading, TurnReason::Remote)),
                    "privacy on: no tracking, the robot stays still".into(),
                )
            }
            RemoteCommand::Privacy { on: false } => {
                self.privacy = false;
                self.transition(r.t, None, "privacy off".into())
            }
        }
    }

    /// Why autonomy may not turn the robot at capture time `t`, if it may not.
    fn silenced(&self, t: f64) -> Option<&'static str> {
        match self.control(t) {
            ControlSide::Auto => None,
            ControlSide::Remote { .. } => Some("the remote attendee's look holds"),
            ControlSide::Hold => Some("the remote attendee holds"),
            ControlSide::Privacy => Some("privacy is on"),
        }
    }

    /// A qualified DOA: preempts any visual adjustment.
    pub fn on_qualified(&mut self, q: &QualifiedDoa) -> Transition {
        if let Some(why) = self.silenced(q.t) {
            return self.transition(q.t, None, format!("qualified DOA ignored: {why}"));
        }
        let (heading, _) = self.now_heading();
        let remembered = match q.kind {
            QualifiedKind::Speaker => self.remembered_face_near(q.t, q.target_room_deg),
            QualifiedKind::Neutral | QualifiedKind::Group => None,
        };
        let target = remembered.unwrap_or(q.target_room_deg);
        let rotation = wrap_delta(target, heading);
        let (index, mode, reason, why) = match q.kind {
            QualifiedKind::Speaker => (0, Mode::Speaker, TurnReason::Speaker, "speaker (rule 1)"),
            QualifiedKind::Neutral => (
                2,
                Mode::Group,
                TurnReason::Neutral,
                "neutral direction (rule 2)",
            ),
            QualifiedKind::Group => (2, Mode::Group, TurnReason::Neutral, "group mean (rule 4)"),
        };
        self.theta = [0.0; 4];
        self.theta[index] = rotation;
        self.f = [false; 4];
        self.f[index] = true;
        self.mode = mode;
        self.audio_target = Some(target);
        self.reached = false;
        self.aimed_speakers.clear();
        self.speaking_history.clear();
        let why = if remembered.is_some() {
            format!("{why}, at the face remembered there")
        } else {
            why.to_string()
        };
        // The rules measure Rule 3 against their own last aim; a visual correction may have
        // moved the robot's since. An aim within the deadband of where it looks now is no turn.
        if self
            .target
            .is_some_and(|now| wrap_delta(target, now).abs() <= self.cfg.deadband_deg)
        {
            return self.transition(
                q.t,
                None,
                format!("qualified DOA: {why}, within the deadband of the current aim"),
            );
        }
        self.transition(
            q.t,
            Some((wrap_360(target), reason)),
            format!("qualified DOA: {why}"),
        )
    }

    /// The room direction of the one face remembered within `center_window_deg` of a
    /// speaker's DOA at capture time `t`, if exactly one is. A DOA errs by several degrees
    /// where the room's reflections pull it (the same ones every time the person speaks); a
    /// face seen while the base held still is where the person is, within a degree. Two faces
    /// near the DOA leave it to the DOA, as θ2 does.
    fn remembered_face_near(&self, t: f64, doa_deg: f64) -> Option<f64> {
        let mut near = self.seen_faces.iter().filter(|f| {
            t - f.t <= self.cfg.face_memory_s
                && wrap_delta(f.room_deg, doa_deg).abs() <= self.cfg.center_window_deg
        });
        match (near.next(), near.next()) {
            (Some(f), None) => Some(f.room_deg),
            _ => None,
        }
    }

    /// The faces seen `stable_frames` frames in a row within `stable_spread_deg`, with their
    /// room directions.
    fn stable_faces(&self) -> impl Iterator<Item = (u64, f64)> + '_ {
        self.tracks
            .iter()
            .filter(|(_, tr)| {
                tr.len() >= self.cfg.stable_frames && spread(tr) <= self.cfg.stable_spread_deg
            })
            .filter_map(|(&id, tr)| circular_mean(tr.iter().copied()).map(|d| (id, d)))
    }

    /// Remembers the stable faces of a frame at capture time `t`, seen while the base held
    /// still, each in place of what was remembered within [`SAME_FACE_DEG`] of it.
    fn remember_faces(&mut self, t: f64, rate_then: f64) {
        if self.cfg.face_memory_s <= 0.0 || rate_then.abs() > self.cfg.settle_rate_dps {
            return;
        }
        let memory_s = self.cfg.face_memory_s;
        self.seen_faces.retain(|f| t - f.t <= memory_s);
        let stable: Vec<f64> = self.stable_faces().map(|(_, d)| d).collect();
        for room_deg in stable {
            self.seen_faces
                .retain(|f| wrap_delta(f.room_deg, room_deg).abs() > SAME_FACE_DEG);
            self.seen_faces.push(SeenFace { room_deg, t });
        }
    }

    /// A frame's faces (with speaking flags when a lip detector is wired) at capture time `t`.
    pub fn on_faces(&mut self, t: f64, faces: &[ViewFace]) -> Option<Transition> {
        let (heading_then, rate_then) = self.heading_at(t);
        let seen: BTreeSet<u64> = faces.iter().map(|f| f.id).collect();
        self.tracks.retain(|id, _| seen.contains(id));
        for f in faces {
            let track = self.tracks.entry(f.id).or_default();
            track.push_back(wrap_360(heading_then + f.bearing_deg));
            while track.len() > self.cfg.stable_frames {
                track.pop_front();
            }
        }
        let speaking: BTreeSet<u64> = faces
            .iter()
            .filter(|f| f.speaking == Some(true))
            .map(|f| f.id)
            .collect();
        self.speaking_history.push_back(speaking.clone());
        while self.speaking_history.len() > self.cfg.stable_frames {
            self.speaking_history.pop_front();
        }
        self.remember_faces(t, rate_then);
        if self.silenced(t).is_some() {
            return None;
        }
        let audio_target = self.audio_target?;
        let (heading, rate) = self.now_heading();
        if self.mode == Mode::Idle
            || rate.abs() > self.cfg.settle_rate_dps
            || t - self.last_turn_t < self.cfg.min_hold_s
        {
            return None;
        }
        // Stable faces near the audio target, with their room directions.
        let candidates: Vec<(u64, f64)> = self
            .stable_faces()
            .filter(|&(_, d)| {
                wrap_delta(d, audio_target).abs() <= self.cfg.max_visual_correction_deg
            })
            .collect();
        match candidates.len() {
            0 => None,
            1 if wrap_delta(candidates[0].1, audio_target).abs() <= self.cfg.center_window_deg => {
                self.center_single(t, heading, candidates[0])
            }
            1 => None,
            _ => self.face_speakers(t, heading, &candidates, &speaking),
        }
    }

    /// θ2: center the one face in view.
    fn center_single(&mut self, t: f64, heading: f64, (id, dir): (u64, f64)) -> Option<Transition> {
        if self.reached {
            return None;
        }
        let rotation = wrap_delta(dir, heading);
        if rotation.abs() > self.cfg.deadband_deg {
            self.theta[1] = rotation;
            self.f[1] = true;
            self.f[0] = false;
            Some(self.transition(
                t,
                Some((dir, TurnReason::CenterFace)),
                format!("center face {id}"),
            ))
        } else {
            self.f[1] = false;
            self.reached = true;
            Some(self.transition(t, None, format!("face {id} centered: target state reached")))
        }
    }

    /// θ4: in a group, the middle of the faces when they fit in the view; else the speaking
    /// face among several, or the middle of several speaking faces.
    fn face_speakers(
        &mut self,
        t: f64,
        heading: f64,
        candidates: &[(u64, f64)],
        speaking: &BTreeSet<u64>,
    ) -> Option<Transition> {
        let stable = self.speaking_history.len() >= self.cfg.stable_frames
            && self.speaking_history.iter().all(|s| s == speaking);
        let speakers: Vec<(u64, f64)> = candidates
            .iter()
            .copied()
            .filter(|(id, _)| speaking.contains(id))
            .collect();
        if !stable || speakers.is_empty() {
            return None;
        }
        // A lone speaker (rule 1) is centred, the faces around them notwithstanding; only a
        // conversation or group (rules 2 and 4) is framed as a whole.
        let framed = self.mode == Mode::Group
            && arc_spread(candidates.iter().map(|c| c.1)) <= self.cfg.fit_spread_deg;
        let aimed: &[(u64, f64)] = if framed { candidates } else { &speakers };
        let ids: BTreeSet<u64> = aimed.iter().map(|s| s.0).collect();
        // Reached holds until the next qualified DOA, but in a group a new speaker moves θ4.
        if self.reached && (self.mode != Mode::Group || ids == self.aimed_speakers) {
            return None;
        }
        let dir = circular_mean(aimed.iter().map(|s| s.1))?;
        let rotation = wrap_delta(dir, heading);
        self.aimed_speakers = ids.clone();
        let who = ids
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", ");
        if rotation.abs() > self.cfg.deadband_deg {
            self.theta[3] = rotation;
            self.f = [false, false, false, true];
            self.reached = false;
            let reason = if framed {
                format!("middle of faces {who}, who all fit in view")
            } else if ids.len() == 1 {
                format!("speaking face {who}")
            } else {
                format!("middle of speaking faces {who}")
            };
            Some(self.transition(t, Some((dir, TurnReason::SpeakingFace)), reason))
        } else {
            self.f[3] = false;
            self.reached = true;
            Some(self.transition(
                t,
                None,
                format!("faces {who} centered: target state reached"),
            ))
        }
    }
}

/// Largest angular distance between any direction in a track and their mean.
fn spread(track: &VecDeque<f64>) -> f64 {
    let Some(m) = circular_mean(track.iter().copied()) else {
        return f64::INFINITY;
    };
    track
        .iter()
        .map(|&d| wrap_delta(d, m).abs())
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::DoaEstimate;

    fn q(t: f64, kind: QualifiedKind, target: f64) -> QualifiedDoa {
        QualifiedDoa {
            t,
            kind,
            target_room_deg: target,
            doa: DoaEstimate {
                t,
                window_start: t - 0.3,
                robot_azimuth_deg: target,
                room_azimuth_deg: target,
                heading_deg: 0.0,
                confidence: 0.9,
                segment_id: 1,
                segment_start: t - 0.3,
                speech_activity: false,
                while_turning: false,
                second: None,
            },
        }
    }

    enum Step {
        Turned(f64, f64),
        Qualified(QualifiedDoa),
        /// Frames at t, t+0.1, ... each with the same faces: (id, room direction, speaking).
        Frames(f64, usize, Vec<(u64, f64, Option<bool>)>),
    }

    /// What a step must produce: the flags after it, and the last turn target (if any).
    type Expect = ([u8; 4], Option<f64>);

    fn run(name: &str, steps: Vec<(Step, Expect)>) {
        run_with(FsmConfig::default(), name, steps);
    }

    fn run_with(cfg: FsmConfig, name: &str, steps: Vec<(Step, Expect)>) {
        let mut fsm = AttentionFsm::new(cfg);
        let mut heading = 0.0;
        for (i, (step, (flags, turn))) in steps.into_iter().enumerate() {
            let mut last_turn = None;
            match step {
                Step::Turned(t, h) => {
                    heading = h;
                    fsm.on_heading(&crate::messages::Heading {
                        t,
                        heading_deg: h,
                        rate_dps: 0.0,
                    });
                }
                Step::Qualified(qd) => {
                    last_turn = fsm.on_qualified(&qd).command.map(|c| c.target_room_deg)
                }
                Step::Frames(t0, n, faces) => {
                    for k in 0..n {
                        let t = t0 + 0.1 * k as f64;
                        fsm.on_heading(&crate::messages::Heading {
                            t,
                            heading_deg: heading,
                            rate_dps: 0.0,
                        });
                        let view: Vec<ViewFace> = faces
                            .iter()
                            .map(|&(id, dir, speaking)| ViewFace {
                                id,
                                bearing_deg: wrap_delta(dir, heading),
                                speaking,
                            })
                            .collect();
                        if let Some(c) = fsm.on_faces(t, &view).and_then(|tr| tr.command) {
                            last_turn = Some(c.target_room_deg);
                        }
                    }
                }
            }
            let got = fsm.flags().map(u8::from);
            assert_eq!(got, flags, "{name}: step {i} flags");
            match (last_turn, turn) {
                (None, None) => {}
                (Some(a), Some(b)) => assert!(
                    wrap_delta(a, b).abs() < 0.01,
                    "{name}: step {i}: turned to {a}, expected {b}"
                ),
                (a, b) => panic!("{name}: step {i}: turned to {a:?}, expected {b:?}"),
            }
        }
    }

    use QualifiedKind::*;
    use Step::*;

    #[test]
    fn one_speaker_after_silence_is_faced_then_centered() {
        run(
            "one speaker",
            vec![
                (Turned(0.0, 0.0), ([0, 0, 0, 0], None)),
                (Qualified(q(1.0, Speaker, 90.0)), ([1, 0, 0, 0], Some(90.0))),
                (Turned(2.0, 90.0), ([1, 0, 0, 0], None)),
                // The face is 6° left of where the voice came from: center it (θ2 resets f1).
                (
                    Frames(2.0, 4, vec![(1, 96.0, None)]),
                    ([0, 1, 0, 0], Some(96.0)),
                ),
                (Turned(3.0, 96.0), ([0, 1, 0, 0], None)),
                (Frames(3.0, 10, vec![(1, 96.5, None)]), ([0, 0, 0, 0], None)),
            ],
        );
    }

    #[test]
    fn a_face_within_the_deadband_is_left_alone() {
        run(
            "centered already",
            vec![
                (Qualified(q(1.0, Speaker, 90.0)), ([1, 0, 0, 0], Some(90.0))),
                (Turned(2.0, 90.0), ([1, 0, 0, 0], None)),
                (Frames(2.0, 5, vec![(1, 92.0, None)]), ([1, 0, 0, 0], None)),
            ],
        );
    }

    #[test]
    fn a_quick_exchange_turns_to_the_middle_and_waits_for_a_speaker() {
        run(
            "exchange",
            vec![
                (Qualified(q(1.0, Speaker, 60.0)), ([1, 0, 0, 0], Some(60.0))),
                (Qualified(q(2.0, Neutral, 80.0)), ([0, 0, 1, 0], Some(80.0))),
                (Turned(3.0, 80.0), ([0, 0, 1, 0], None)),
                // Two faces too far apart to frame together, nobody visibly speaking: θ4 stays
                // invalid.
                (
                    Frames(
                        3.0,
                        5,
                        vec![(1, 55.0, Some(false)), (2, 110.0, Some(false))],
                    ),
                    ([0, 0, 1, 0], None),
                ),
                // The right one speaks: θ4 to it (resets f3).
                (
                    Frames(3.5, 5, vec![(1, 55.0, Some(false)), (2, 110.0, Some(true))]),
                    ([0, 0, 0, 1], Some(110.0)),
                ),
            ],
        );
    }

    #[test]
    fn a_qualified_aim_within_the_deadband_of_a_visual_correction_moves_nothing() {
        run(
            "neutral next to a framed pair",
            vec![
                (Qualified(q(1.0, Group, 86.0)), ([0, 0, 1, 0], Some(86.0))),
                (Turned(2.0, 86.0), ([0, 0, 1, 0], None)),
                (
                    Frames(2.0, 4, vec![(1, 78.0, Some(true)), (2, 102.0, Some(false))]),
                    ([0, 0, 0, 1], Some(90.0)),
                ),
                (Turned(3.0, 90.0), ([0, 0, 0, 1], None)),
                // Rule 2's middle, 2° from where vision put the robot: no turn.
                (Qualified(q(4.0, Neutral, 88.0)), ([0, 0, 1, 0], None)),
            ],
        );
    }

    #[test]
    fn faces_that_fit_in_view_are_framed_not_swung_between() {
        run(
            "a pair in view",
            vec![
                (Qualified(q(1.0, Group, 86.0)), ([0, 0, 1, 0], Some(86.0))),
                (Turned(2.0, 86.0), ([0, 0, 1, 0], None)),
                // One speaks: θ4 frames both (their middle, 90°), not the speaker (78°).
                (
                    Frames(2.0, 4, vec![(1, 78.0, Some(true)), (2, 102.0, Some(false))]),
                    ([0, 0, 0, 1], Some(90.0)),
                ),
                (Turned(3.0, 90.0), ([0, 0, 0, 1], None)),
                (
                    Frames(
                        3.0,
                        10,
                        vec![(1, 78.0, Some(true)), (2, 102.0, Some(false))],
                    ),
                    ([0, 0, 0, 0], None),
                ),
                // The other one takes over: both are still in view, nothing moves.
                (
                    Frames(
                        4.0,
                        10,
                        vec![(1, 78.0, Some(false)), (2, 102.0, Some(true))],
                    ),
                    ([0, 0, 0, 0], None),
                ),
            ],
        );
    }

    #[test]
    fn a_lone_speaker_among_faces_that_fit_in_view_is_centred_not_framed() {
        run(
            "a speaker beside a listener",
            vec![
                (Qualified(q(1.0, Speaker, 84.0)), ([1, 0, 0, 0], Some(84.0))),
                (Turned(2.0, 84.0), ([1, 0, 0, 0], None)),
                // Rule 1 heard one person: the speaking face is centred (78°), not the middle
                // of both faces (90°), which would leave the speaker 12° off.
                (
                    Frames(2.0, 4, vec![(1, 78.0, Some(true)), (2, 102.0, Some(false))]),
                    ([0, 0, 0, 1], Some(78.0)),
                ),
                (Turned(3.0, 78.0), ([0, 0, 0, 1], None)),
                (
                    Frames(
                        3.0,
                        10,
                        vec![(1, 78.0, Some(true)), (2, 102.0, Some(false))],
                    ),
                    ([0, 0, 0, 0], None),
                ),
            ],
        );
    }

    #[test]
    fn two_speaking_faces_put_the_middle_in_view() {
        run(
            "two speaking",
            vec![
                (Qualified(q(1.0, Group, 90.0)), ([0, 0, 1, 0], Some(90.0))),
                (Turned(2.0, 90.0), ([0, 0, 1, 0], None)),
                (
                    Frames(
                        2.0,
                        5,
                        vec![
                            (1, 80.0, Some(true)),
                            (2, 110.0, Some(true)),
                            (3, 95.0, Some(false)),
                        ],
                    ),
                    ([0, 0, 0, 1], Some(95.0)),
                ),
            ],
        );
    }

    #[test]
    fn in_a_group_a_new_speaker_moves_theta4_again() {
        run(
            "group turn-taking",
            vec![
                (Qualified(q(1.0, Group, 90.0)), ([0, 0, 1, 0], Some(90.0))),
                (Turned(2.0, 90.0), ([0, 0, 1, 0], None)),
                // 56° apart: more than a view can frame together.
                (
                    Frames(2.0, 4, vec![(1, 62.0, Some(true)), (2, 118.0, Some(false))]),
                    ([0, 0, 0, 1], Some(62.0)),
                ),
                (Turned(3.0, 62.0), ([0, 0, 0, 1], None)),
                (
                    Frames(
                        3.0,
                        10,
                        vec![(1, 62.0, Some(true)), (2, 118.0, Some(false))],
                    ),
                    ([0, 0, 0, 0], None),
                ),
                (
                    Frames(4.0, 4, vec![(1, 62.0, Some(false)), (2, 118.0, Some(true))]),
                    ([0, 0, 0, 1], Some(118.0)),
                ),
            ],
        );
    }

    #[test]
    fn a_new_qualified_doa_preempts_a_visual_adjustment() {
        run(
            "preempt",
            vec![
                (Qualified(q(1.0, Speaker, 90.0)), ([1, 0, 0, 0], Some(90.0))),
                (Turned(2.0, 90.0), ([1, 0, 0, 0], None)),
                (
                    Frames(2.0, 4, vec![(1, 97.0, None)]),
                    ([0, 1, 0, 0], Some(97.0)),
                ),
                (
                    Qualified(q(2.5, Speaker, 250.0)),
                    ([1, 0, 0, 0], Some(250.0)),
                ),
                // Frames arriving while still looking the old way move nothing: the base is
                // turning and the faces are far from the new audio target.
                (Frames(2.6, 5, vec![(1, 97.0, None)]), ([1, 0, 0, 0], None)),
            ],
        );
    }

    #[test]
    fn unstable_or_far_faces_move_nothing() {
        let mut fsm = AttentionFsm::new(FsmConfig::default());
        fsm.on_heading(&crate::messages::Heading {
            t: 0.0,
            heading_deg: 0.0,
            rate_dps: 0.0,
        });
        fsm.on_qualified(&q(0.0, Speaker, 0.0));
        // A jittering detection (±5°) never settles; a face 60° off is someone else.
        for k in 0..20 {
            let t = 1.0 + 0.1 * k as f64;
            fsm.on_heading(&crate::messages::Heading {
                t,
                heading_deg: 0.0,
                rate_dps: 0.0,
            });
            let jitter = if k % 2 == 0 { 10.0 } else { 0.0 };
            let r = fsm.on_faces(
                t,
                &[
                    ViewFace {
                        id: 1,
                        bearing_deg: jitter,
                        speaking: None,
                    },
                    ViewFace {
                        id: 2,
                        bearing_deg: 60.0,
                        speaking: None,
                    },
                ],
            );
            assert!(r.is_none(), "frame {k}: {r:?}");
        }
    }

    #[test]
    fn nothing_moves_while_the_base_turns_or_before_the_hold_time() {
        let mut fsm = AttentionFsm::new(FsmConfig::default());
        fsm.on_qualified(&q(1.0, Speaker, 0.0));
        for k in 0..5 {
            let t = 1.1 + 0.1 * k as f64;
            fsm.on_heading(&crate::messages::Heading {
                t,
                heading_deg: 0.0,
                rate_dps: 0.0,
            });
            assert!(
                fsm.on_faces(
                    t,
                    &[ViewFace {
                        id: 1,
                        bearing_deg: 8.0,
                        speaking: None
                    }]
                )
                .is_none(),
                "hold: frame {k}"
            );
        }
        for k in 0..5 {
            let t = 3.0 + 0.1 * k as f64;
            fsm.on_heading(&crate::messages::Heading {
                t,
                heading_deg: 0.0,
                rate_dps: 40.0,
            });
            assert!(
                fsm.on_faces(
                    t,
                    &[ViewFace {
                        id: 1,
                        bearing_deg: 8.0,
                        speaking: None
                    }]
                )
                .is_none(),
                "turning: frame {k}"
            );
        }
    }

    fn remote(t: f64, command: RemoteCommand) -> RemoteControl {
        RemoteControl { t, command }
    }

    fn still_at(fsm: &mut AttentionFsm, t: f64, heading_deg: f64) {
        fsm.on_heading(&crate::messages::Heading {
            t,
            heading_deg,
            rate_dps: 0.0,
        });
    }

    #[test]
    fn a_remote_look_turns_at_once_and_silences_autonomy_for_the_manual_hold() {
        let mut fsm = AttentionFsm::new(FsmConfig::default());
        still_at(&mut fsm, 0.0, 0.0);
        let look = fsm.on_remote(&remote(
            1.0,
            RemoteCommand::Look {
                target_room_deg: -90.0,
            },
        ));
        let c = look.command.expect("a look is a turn");
        assert_eq!(
            (c.target_room_deg, c.reason, c.source),
            (270.0, TurnReason::Remote, TurnSource::Remote)
        );
        assert_eq!(look.state.control, ControlSide::Remote { until: 11.0 });
        // A speaker qualifies during the hold: nothing moves, and the state says why.
        let during = fsm.on_qualified(&q(5.0, Speaker, 40.0));
        assert!(during.command.is_none(), "{during:?}");
        assert!(during.state.reason.contains("ignored"), "{during:?}");
        // Nor do faces move it.
        still_at(&mut fsm, 6.0, 270.0);
        for k in 0..5 {
            let face = ViewFace {
                id: 1,
                bearing_deg: 8.0,
                speaking: Some(true),
            };
            assert!(fsm.on_faces(6.0 + 0.1 * k as f64, &[face]).is_none());
        }
        // After manual_hold_s autonomy resumes by itself.
        let after = fsm.on_qualified(&q(11.5, Speaker, 40.0));
        let c = after.command.expect("autonomy is back");
        assert_eq!((c.target_room_deg, c.source), (40.0, TurnSource::Auto));
        assert_eq!(after.state.control, ControlSide::Auto);
    }

    #[test]
    fn hold_stops_where_the_robot_looks_until_auto() {
        let mut fsm = AttentionFsm::new(FsmConfig::default());
        still_at(&mut fsm, 0.0, 33.0);
        let hold = fsm.on_remote(&remote(1.0, RemoteCommand::Hold));
        let c = hold.command.expect("hold stops the robot where it looks");
        assert_eq!((c.target_room_deg, c.source), (33.0, TurnSource::Remote));
        // Held for longer than any manual hold: still silenced.
        assert!(fsm.on_qualified(&q(60.0, Speaker, 120.0)).command.is_none());
        assert_eq!(fsm.control(60.0), ControlSide::Hold);
        fsm.on_remote(&remote(61.0, RemoteCommand::Auto));
        assert!(fsm.on_qualified(&q(62.0, Speaker, 120.0)).command.is_some());
    }

    /// The robot sees `faces` (room directions) from 90° while nobody speaks, looks away to
    /// 300°, and a speaker's DOA comes from 88.6° at capture time `t`.
    fn seen_then_heard(faces: &[f64], t: f64) -> Vec<(Step, Expect)> {
        let faces = faces
            .iter()
            .enumerate()
            .map(|(i, &d)| (i as u64, d, None))
            .collect();
        vec![
            (Turned(0.0, 90.0), ([0, 0, 0, 0], None)),
            (Frames(0.0, 5, faces), ([0, 0, 0, 0], None)),
            (Turned(1.0, 300.0), ([0, 0, 0, 0], None)),
            (Frames(1.0, 5, vec![(9, 305.0, None)]), ([0, 0, 0, 0], None)),
        ]
        .into_iter()
        .chain([(Qualified(q(t, Speaker, 88.6)), ([1, 0, 0, 0], None))])
        .collect()
    }

    fn with_the_turn(mut steps: Vec<(Step, Expect)>, target: f64) -> Vec<(Step, Expect)> {
        if let Some(last) = steps.last_mut() {
            last.1.1 = Some(target);
        }
        steps
    }

    fn remembering() -> FsmConfig {
        FsmConfig {
            face_memory_s: 60.0,
            ..FsmConfig::default()
        }
    }

    #[test]
    fn a_speaker_seen_before_is_turned_to_at_their_face_not_at_the_doa() {
        run_with(
            remembering(),
            "one face remembered near the DOA",
            with_the_turn(seen_then_heard(&[95.0], 3.0), 95.0),
        );
        run(
            "the paper's model remembers nothing",
            with_the_turn(seen_then_heard(&[95.0], 3.0), 88.6),
        );
    }

    #[test]
    fn two_faces_remembered_near_the_doa_leave_the_aim_to_the_doa() {
        run_with(
            remembering(),
            "two faces near the DOA",
            with_the_turn(seen_then_heard(&[84.0, 95.0], 3.0), 88.6),
        );
        run_with(
            remembering(),
            "a face beyond the centring window",
            with_the_turn(seen_then_heard(&[101.0], 3.0), 88.6),
        );
    }

    #[test]
    fn a_face_seen_longer_ago_than_the_memory_is_forgotten() {
        run_with(
            remembering(),
            "seen 70 s before",
            with_the_turn(seen_then_heard(&[95.0], 70.0), 88.6),
        );
    }

    #[test]
    fn privacy_refuses_every_turn_until_it_ends() {
        let mut fsm = AttentionFsm::new(FsmConfig::default());
        still_at(&mut fsm, 0.0, 10.0);
        let on = fsm.on_remote(&remote(1.0, RemoteCommand::Privacy { on: true }));
        assert_eq!(on.command.map(|c| c.target_room_deg), Some(10.0));
        let look = fsm.on_remote(&remote(
            2.0,
            RemoteCommand::Look {
                target_room_deg: 90.0,
            },
        ));
        assert!(look.command.is_none(), "{look:?}");
        assert!(fsm.on_qualified(&q(3.0, Speaker, 90.0)).command.is_none());
        // Auto does not end privacy; only privacy off does.
        fsm.on_remote(&remote(4.0, RemoteCommand::Auto));
        assert_eq!(fsm.control(4.0), ControlSide::Privacy);
        fsm.on_remote(&remote(5.0, RemoteCommand::Privacy { on: false }));
        assert_eq!(fsm.control(5.0), ControlSide::Auto);
        assert!(fsm.on_qualified(&q(6.0, Speaker, 90.0)).command.is_some());
    }
}
