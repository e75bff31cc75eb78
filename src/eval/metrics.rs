//! p1-p5 and UEI (docs/design.md section 8), from a run's event log against the scenario's truth.
//! Pure: events and a scenario in, scores out.
//!
//! Definitions (the README repeats them):
//! - **Episode**: utterances each starting less than `GAP_S` (2 s) after the previous one ended
//!   (overlaps included). Its target is its one participant's direction, or the circular mean
//!   of its participants' directions (the neutral direction of an exchange, a group's center).
//! - **Necessary turn** (N): an episode whose target is more than `NEW_TARGET_DEG` (10°) from
//!   the previous episode's target (the first: from the start heading).
//! - **Turn** (T): a `turn_command` whose target is more than 3° from the heading at the time.
//!   Its final heading is the heading just before the next turn command, or 4 s later.
//! - **Unnecessary** (p1): a turn with no utterance starting in the 4 s before it (noise, or
//!   nothing), or one that ends within 15° of a noise that just sounded and not within 15° of
//!   anyone speaking.
//! - **Missed** (p2): a necessary episode whose target the heading does not come within 10° of
//!   in the 5 s after it starts.
//! - **Accurate** (p3): a turn whose final heading is within ±5° of its episode's target, or of a
//!   participant speaking in the 3 s after the turn.
//! - **Wrong person** (p4): a turn during an episode that ends within 10° of someone who is not
//!   taking part, and not within 10° of the episode's target.
//! - **Unreacted** (p5): an utterance of at least 1 s with no DOA within 20° of its speaker
//!   during it (or 0.5 s after).
//!
//! Scores: p1 = 10·(1 − min(1, unnecessary / max(N, 1))); p2 = 10·(1 − missed / max(N, 1));
//! p3 = 10·(accurate / max(T, 1)); p4 = 10·(1 − wrong / max(T, 1)); p5 = 10·(1 − unreacted /
//! max(Q, 1)); UEI = their mean.

use crate::angles::{circular_mean, wrap_delta};
use crate::messages::events::{Event, EventKind};
use crate::sim::scenario::Scenario;

pub const GAP_S: f64 = 2.0;
pub const NEW_TARGET_DEG: f64 = 10.0;
const TURN_MIN_DEG: f64 = 3.0;
const FINAL_AFTER_S: f64 = 4.0;
const CAUSE_WINDOW_S: f64 = 4.0;
const NOISE_TOLERANCE_DEG: f64 = 15.0;
const FACED_DEG: f64 = 10.0;
const FACE_WITHIN_S: f64 = 5.0;
const ACCURATE_DEG: f64 = 5.0;
const REACT_DEG: f64 = 20.0;

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Metrics {
    pub scenario: String,
    pub p1_unnecessary_turns: f64,
    pub p2_missed_turns: f64,
    pub p3_turn_accuracy: f64,
    pub p4_misjudged: f64,
    pub p5_missed_detections: f64,
    pub uei: f64,
    pub necessary_turns: usize,
    pub turns: usize,
    pub unnecessary: usize,
    pub missed: usize,
    pub accurate: usize,
    pub wrong_person: usize,
    pub utterances: usize,
    pub unreacted: usize,
    pub duration_s: f64,
}

/// One conversation episode of the ground truth, in the room frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    pub start: f64,
    pub end: f64,
    pub participants: Vec<usize>,
    pub target_deg: f64,
}

pub fn episodes(s: &Scenario) -> Vec<Episode> {
    let mut utt: Vec<_> = s.utterances.iter().collect();
    utt.sort_by(|a, b| a.start_s.total_cmp(&b.start_s));
    let mut out: Vec<Episode> = Vec::new();
    for u in utt {
        let az = s.room_azimuth(s.people[u.who].azimuth_deg);
        match out.last_mut() {
            Some(e) if u.start_s - e.end < GAP_S => {
                e.end = e.end.max(u.start_s + u.duration_s);
                if !e.participants.contains(&u.who) {
                    e.participants.push(u.who);
                }
            }
            _ => out.push(Episode {
                start: u.start_s,
                end: u.start_s + u.duration_s,
                participants: vec![u.who],
                target_deg: az,
            }),
        }
    }
    for e in &mut out {
        let dirs = e
            .participants
            .iter()
            .map(|&p| s.room_azimuth(s.people[p].azimuth_deg));
        e.target_deg = circular_mean(dirs).unwrap_or(e.target_deg);
    }
    out
}

/// The heading track of a run: `heading` events and the headings at `base_stop`.
fn heading_track(events: &[Event]) -> Vec<(f64, f64)> {
    let mut track: Vec<(f64, f64)> = events
        .iter()
        .filter_map(|e| match e.kind {
            EventKind::Heading { heading_deg, .. } => Some((e.t, heading_deg)),
            EventKind::BaseStop { heading_deg, .. } => heading_deg.map(|h| (e.t, h)),
            _ => None,
        })
        .collect();
    track.sort_by(|a, b| a.0.total_cmp(&b.0));
    track
}

/// (capture time, room target) of every turn command.
pub fn turn_commands(events: &[Event]) -> Vec<(f64, f64)> {
    events
        .iter()
        .filter_map(|e| match e.kind {
            EventKind::TurnCommand { target_deg, .. } => Some((e.t, target_deg)),
            _ => None,
        })
        .collect()
}

/// (capture time, room azimuth) of every DOA estimate.
pub fn doas(events: &[Event]) -> Vec<(f64, f64)> {
    events
        .iter()
        .filter_map(|e| match e.kind {
            EventKind::Doa { room_deg, .. } => Some((e.t, room_deg)),
            _ => None,
        })
        .collect()
}

fn heading_at(track: &[(f64, f64)], t: f64) -> f64 {
    track
        .iter()
        .take_while(|(tt, _)| *tt <= t)
        .last()
        .or(track.first())
        .map_or(0.0, |&(_, h)| h)
}

/// Scores from counts (one scenario's, or several scenarios' summed).
#[allow(clippy::too_many_arguments)]
pub fn from_counts(
    scenario: String,
    necessary: usize,
    turns: usize,
    unnecessary: usize,
    missed: usize,
    accurate: usize,
    wrong: usize,
    utterances: usize,
    unreacted: usize,
    duration_s: f64,
) -> Metrics {
    let p1 = 10.0 * (1.0 - (unnecessary as f64 / necessary.max(1) as f64).min(1.0));
    let p2 = 10.0 * (1.0 - missed as f64 / necessary.max(1) as f64);
    let p3 = 10.0 * accurate as f64 / turns.max(1) as f64;
    let p4 = 10.0 * (1.0 - wrong as f64 / turns.max(1) as f64);
    let p5 = 10.0 * (1.0 - unreacted as f64 / utterances.max(1) as f64);
    Metrics {
        scenario,
        p1_unnecessary_turns: p1,
        p2_missed_turns: p2,
        p3_turn_accuracy: p3,
        p4_misjudged: p4,
        p5_missed_detections: p5,
        uei: (p1 + p2 + p3 + p4 + p5) / 5.0,
        necessary_turns: necessary,
        turns,
        unnecessary,
        missed,
        accurate,
        wrong_person: wrong,
        utterances,
        unreacted,
        duration_s,
    }
}

/// All scenarios together: scores from the summed counts.
pub fn overall(all: &[Metrics]) -> Metrics {
    let sum = |f: fn(&Metrics) -> usize| all.iter().map(f).sum::<usize>();
    from_counts(
        "overall".into(),
        sum(|m| m.necessary_turns),
        sum(|m| m.turns),
        sum(|m| m.unnecessary),
        sum(|m| m.missed),
        sum(|m| m.accurate),
        sum(|m| m.wrong_person),
        sum(|m| m.utterances),
        sum(|m| m.unreacted),
        all.iter().map(|m| m.duration_s).sum(),
    )
}

pub fn score(s: &Scenario, events: &[Event]) -> Metrics {
    let eps = episodes(s);
    let track = heading_track(events);
    let person_dir = |p: usize| s.room_azimuth(s.people[p].azimuth_deg);

    let mut necessary = Vec::new();
    let mut previous = 0.0;
    for e in &eps {
        if wrap_delta(e.target_deg, previous).abs() > NEW_TARGET_DEG {
            necessary.push(e);
        }
        previous = e.target_deg;
    }
    let missed = necessary
        .iter()
        .filter(|e| {
            !track.iter().any(|&(t, h)| {
                t >= e.start
                    && t <= e.start + FACE_WITHIN_S
                    && wrap_delta(h, e.target_deg).abs() <= FACED_DEG
            })
        })
        .count();

    let mut commands = turn_commands(events);
    commands.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut turns = 0;
    let (mut unnecessary, mut accurate, mut wrong) = (0, 0, 0);
    for (i, &(t, target)) in commands.iter().enumerate() {
        if wrap_delta(target, heading_at(&track, t)).abs() <= TURN_MIN_DEG {
            continue;
        }
        turns += 1;
        let until = commands
            .get(i + 1)
            .map_or(t + FINAL_AFTER_S, |n| n.0.min(t + FINAL_AFTER_S));
        let final_heading = heading_at(&track, until - 1e-3);
        let speaking: Vec<usize> = s
            .utterances
            .iter()
            .filter(|u| u.start_s <= t + 3.0 && u.start_s + u.duration_s >= t - 0.5)
            .map(|u| u.who)
            .collect();
        let caused = s
            .utterances
            .iter()
            .any(|u| u.start_s <= t && u.start_s >= t - CAUSE_WINDOW_S);
        let near_speaker = speaking
            .iter()
            .any(|&p| wrap_delta(final_heading, person_dir(p)).abs() <= NOISE_TOLERANCE_DEG);
        let toward_noise = s.noises.iter().any(|n| {
            n.start_s <= t
                && n.start_s >= t - CAUSE_WINDOW_S
                && wrap_delta(final_heading, s.room_azimuth(n.azimuth_deg)).abs()
                    <= NOISE_TOLERANCE_DEG
        });
        if !caused || (toward_noise && !near_speaker) {
            unnecessary += 1;
        }
        let episode = eps
            .iter()
            .find(|e| t >= e.start - 0.5 && t <= e.end + GAP_S);
        if let Some(e) = episode {
            let on_target = wrap_delta(final_heading, e.target_deg).abs() <= ACCURATE_DEG;
            let on_speaker = e.participants.iter().any(|&p| {
                speaking.contains(&p)
                    && wrap_delta(final_heading, person_dir(p)).abs() <= ACCURATE_DEG
            });
            if on_target || on_speaker {
                accurate += 1;
            }
            let outsider = (0..s.people.len())
                .filter(|p| !e.participants.contains(p))
                .any(|p| wrap_delta(final_heading, person_dir(p)).abs() <= FACED_DEG);
            if outsider && wrap_delta(final_heading, e.target_deg).abs() > FACED_DEG {
                wrong += 1;
            }
        }
    }

    let doas = doas(events);
    let long: Vec<_> = s
        .utterances
        .iter()
        .filter(|u| u.duration_s >= 1.0)
        .collect();
    let unreacted = long
        .iter()
        .filter(|u| {
            let dir = person_dir(u.who);
            !doas.iter().any(|&(t, d)| {
                t >= u.start_s
                    && t <= u.start_s + u.duration_s + 0.5
                    && wrap_delta(d, dir).abs() <= REACT_DEG
            })
        })
        .count();

    from_counts(
        s.name.clone(),
        necessary.len(),
        turns,
        unnecessary,
        missed,
        accurate,
        wrong,
        long.len(),
        unreacted,
        s.duration_s,
    )
}

/// The per-scenario table of `avatar eval` and `avatar demo`.
pub fn table(rows: &[Metrics]) -> String {
    let mut s = format!(
        "{:<22} {:>5} {:>5} {:>5} {:>5} {:>5} {:>5}   {:>3} {:>3} {:>4} {:>4} {:>4} {:>4} {:>4}\n",
        "scenario",
        "p1",
        "p2",
        "p3",
        "p4",
        "p5",
        "UEI",
        "N",
        "T",
        "unn",
        "miss",
        "acc",
        "wrng",
        "unre"
    );
    for m in rows {
        s.push_str(&format!(
            "{:<22} {:>5.1} {:>5.1} {:>5.1} {:>5.1} {:>5.1} {:>5.2}   {:>3} {:>3} {:>4} {:>4} {:>4} {:>4} {:>4}\n",
            m.scenario,
            m.p1_unnecessary_turns,
            m.p2_missed_turns,
            m.p3_turn_accuracy,
            m.p4_misjudged,
            m.p5_missed_detections,
            m.uei,
            m.necessary_turns,
            m.turns,
            m.unnecessary,
            m.missed,
            m.accurate,
            m.wrong_person,
            m.unreacted
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::diag::SourceText;

    const SCENARIO: &str = r#"
duration_s = 30.0
[room]
size_m = [6.0, 5.0, 3.0]
rt60_s = 0.4
[robot]
position_m = [3.0, 2.5]
[[person]]
name = "a"
azimuth_deg = 40.0
distance_m = 1.5
voice = "espeak_v1"
[[person]]
name = "b"
azimuth_deg = 120.0
distance_m = 1.5
voice = "espeak_v0"
[[person]]
name = "c"
azimuth_deg = 220.0
distance_m = 1.5
voice = "espeak_v4"
[[utterance]]
who = "a"
start_s = 2.0
duration_s = 3.0
[[utterance]]
who = "b"
start_s = 10.0
duration_s = 2.0
[[utterance]]
who = "a"
start_s = 12.5
duration_s = 2.0
[[noise]]
sound = "bell"
azimuth_deg = 300.0
distance_m = 2.0
start_s = 20.0
"#;

    fn scenario() -> Scenario {
        Scenario::parse(&SourceText::new("s.toml", SCENARIO)).unwrap()
    }

    fn ev(t: f64, kind: EventKind) -> Event {
        Event {
            t,
            wall: t,
            actor: "x".into(),
            kind,
        }
    }

    /// A robot that turns at each time to a heading and holds it: turn commands plus a heading
    /// track at 10 Hz that jumps there.
    fn robot(turns: &[(f64, f64)]) -> Vec<Event> {
        let mut events: Vec<Event> = turns
            .iter()
            .map(|&(t, d)| {
                let reason = crate::messages::TurnReason::Speaker;
                ev(
                    t,
                    EventKind::TurnCommand {
                        target_deg: d,
                        reason,
                    },
                )
            })
            .collect();
        for i in 0..300 {
            let t = i as f64 * 0.1;
            let h = turns
                .iter()
                .take_while(|(tt, _)| *tt + 0.5 <= t)
                .last()
                .map_or(0.0, |&(_, d)| d);
            events.push(ev(
                t,
                EventKind::Heading {
                    heading_deg: h,
                    rate_dps: 0.0,
                },
            ));
        }
        events
    }

    fn doas(list: &[(f64, f64)]) -> Vec<Event> {
        list.iter()
            .map(|&(t, d)| {
                ev(
                    t,
                    EventKind::Doa {
                        robot_deg: d,
                        room_deg: d,
                        confidence: 1.0,
                        segment: 0,
                        window_start: t - 0.2,
                        speech_activity: false,
                        while_turning: false,
                        heading_deg: 0.0,
                    },
                )
            })
            .collect()
    }

    #[test]
    fn episodes_group_quick_replies_and_aim_at_their_middle() {
        let e = episodes(&scenario());
        assert_eq!(e.len(), 2);
        assert_eq!(e[0].participants, vec![0]);
        assert_eq!(e[1].participants, vec![1, 0]);
        assert!((e[1].target_deg - 80.0).abs() < 1e-9);
    }

    #[test]
    fn a_robot_that_does_it_right_scores_ten() {
        let mut events = robot(&[(2.5, 40.0), (10.5, 120.0), (12.8, 80.0)]);
        events.extend(doas(&[(2.4, 41.0), (10.4, 119.0), (12.9, 40.5)]));
        let m = score(&scenario(), &events);
        assert_eq!(
            (
                m.necessary_turns,
                m.turns,
                m.missed,
                m.unnecessary,
                m.wrong_person,
                m.unreacted
            ),
            (2, 3, 0, 0, 0, 0)
        );
        assert_eq!(m.accurate, 3);
        assert!((m.uei - 10.0).abs() < 1e-9, "{m:?}");
    }

    #[test]
    fn a_robot_that_never_moves_scores_badly() {
        let m = score(&scenario(), &robot(&[]));
        assert_eq!((m.missed, m.turns, m.unreacted), (2, 0, 3));
        assert_eq!(m.p2_missed_turns, 0.0);
        assert_eq!(m.p5_missed_detections, 0.0);
        assert!(m.uei <= 6.0, "{m:?}");
    }

    #[test]
    fn a_robot_that_turns_to_every_sound_scores_badly() {
        // It follows everyone, but also the bell, a cough at 7 s and a stranger at 25 s.
        let mut events = robot(&[
            (2.5, 40.0),
            (7.0, 180.0),
            (10.5, 120.0),
            (12.8, 40.0),
            (20.5, 300.0),
            (25.0, 220.0),
        ]);
        events.extend(doas(&[(2.4, 41.0), (10.4, 119.0), (12.9, 40.5)]));
        let m = score(&scenario(), &events);
        assert_eq!(m.unnecessary, 3, "{m:?}");
        assert!(m.p1_unnecessary_turns <= 0.0 + 1e-9);
        assert!(m.uei < 8.0, "{m:?}");
    }

    #[test]
    fn facing_a_bystander_is_a_wrong_person() {
        let events = robot(&[(2.5, 220.0)]);
        let m = score(&scenario(), &events);
        assert_eq!(m.wrong_person, 1);
        assert_eq!(m.accurate, 0);
    }
}
