//! p1-p5, UEI and what the remote attendee sees (docs/design.md section 8), from a run's event
//! log against the scenario's truth. Pure: events and a scenario in, scores out.
//!
//! Definitions (the README repeats them):
//! - **Conversation**: utterances each starting less than `GAP_S` (2 s) after the previous one
//!   ended (overlaps included).
//! - **Episode**: a span of the truth with one target. A conversation whose people all fit in
//!   the camera's view together (their spread at most the HFOV less `FIT_MARGIN_DEG`) is one
//!   episode aimed at their circular middle; one whose people do not fit has no view of all of
//!   them, and is an episode per change of speaker, each aimed at that speaker.
//! - **Necessary turn** (N): an episode whose target is more than `NEW_TARGET_DEG` (10°) from
//!   the previous episode's target (the first: from the start heading).
//! - **Turn** (T): a `turn_command` whose target is more than 3° from the heading at the time.
//!   Its final heading is the heading just before the next turn command, or 4 s later.
//! - **Unnecessary** (p1): a turn with no utterance starting in the 4 s before it (noise, or
//!   nothing); one that ends within 15° of a noise that just sounded and not within 15° of
//!   anyone speaking; or one made while every active speaker was inside the view (with a
//!   `VIEW_MARGIN_DEG` margin) before it and stays inside after it, unless it brings the
//!   episode's target (a speaker, or an exchange's or group's middle) from more than
//!   `CENTERED_DEG` off the heading to within it.
//! - **Missed** (p2): a necessary episode whose target the heading does not come within 10° of
//!   in the 5 s after it starts.
//! - **Accurate** (p3): a turn whose final heading is within ±5° of its episode's target, or of a
//!   participant speaking in the 3 s after the turn. A turn's episode is the one under way, or
//!   one beginning within `ANTICIPATE_S` after it, whichever it aims at (a turn to someone
//!   still speaking as another replies answers the first).
//! - **Wrong person** (p4): a turn during an episode that ends within 10° of someone who is not
//!   taking part, and not within 10° of the episode's target.
//! - **Unreacted** (p5): an utterance of at least 1 s with no DOA within 20° of its speaker
//!   during it (or 0.5 s after).
//!
//! Scores: p1 = 10·(1 − min(1, unnecessary / max(N, 1))); p2 = 10·(1 − missed / max(N, 1));
//! p3 = 10·(accurate / T), or with T = 0: 10 when N = 0 (nothing needed, nothing done) and 0
//! when N > 0; p4 = 10·(1 − wrong / max(T, 1)); p5 = 10·(1 − unreacted / max(Q, 1)); UEI =
//! their mean.
//!
//! What the remote attendee sees, sampled every `SAMPLE_S` over the speech time (instants at
//! which someone speaks): `view_share`, the share in which every active speaker is inside the
//! view; `centered_share`, the share in which the episode's target is within `CENTERED_DEG` of
//! the heading; `turns_per_min` and `rotation_deg_per_min`, beside the ideal's (one turn per
//! necessary episode, straight to its target); `reaction_s`, from the onset of each necessary
//! episode to the first turn command within `REACT_DEG` of its target (median and p95 over the
//! episodes that got one; the others count in p2).

use crate::angles::{arc_spread, circular_mean, wrap_delta};
use crate::messages::events::{Event, EventKind};
use crate::sim::scenario::Scenario;
use crate::sim::video::HFOV_DEG;

pub const GAP_S: f64 = 2.0;
pub const NEW_TARGET_DEG: f64 = 10.0;
/// A middle aim frames people whose spread is at most the HFOV less this.
pub const FIT_MARGIN_DEG: f64 = 10.0;
/// Inside the view, for a turn's necessity: within HFOV / 2 less this.
pub const VIEW_MARGIN_DEG: f64 = 5.0;
pub const CENTERED_DEG: f64 = 10.0;
const SAMPLE_S: f64 = 0.1;
const TURN_MIN_DEG: f64 = 3.0;
const FINAL_AFTER_S: f64 = 4.0;
const CAUSE_WINDOW_S: f64 = 4.0;
const NOISE_TOLERANCE_DEG: f64 = 15.0;
const FACED_DEG: f64 = 10.0;
/// A turn may come this long before the onset of the episode it answers (a DOA window).
const ANTICIPATE_S: f64 = 0.5;
const FACE_WITHIN_S: f64 = 5.0;
const ACCURATE_DEG: f64 = 5.0;
const REACT_DEG: f64 = 20.0;
/// Someone is an active speaker from an utterance's start to this long after its end.
const ACTIVE_AFTER_S: f64 = 1.0;

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Metrics {
    pub scenario: String,
    pub p1_unnecessary_turns: f64,
    pub p2_missed_turns: f64,
    pub p3_turn_accuracy: f64,
    pub p4_misjudged: f64,
    pub p5_missed_detections: f64,
    pub uei: f64,
    pub view_share: f64,
    pub centered_share: f64,
    pub turns_per_min: f64,
    pub ideal_turns_per_min: f64,
    pub rotation_deg_per_min: f64,
    pub ideal_rotation_deg_per_min: f64,
    /// Median and 95th percentile; absent when no necessary episode got a turn.
    pub reaction_median_s: Option<f64>,
    pub reaction_p95_s: Option<f64>,
    pub necessary_turns: usize,
    pub turns: usize,
    pub unnecessary: usize,
    pub missed: usize,
    pub accurate: usize,
    pub wrong_person: usize,
    pub utterances: usize,
    pub unreacted: usize,
    pub duration_s: f64,
    /// What the shares and rates pool over when scenarios are summed.
    #[serde(skip)]
    pub totals: ViewTotals,
}

/// Sums behind the view metrics, kept so that an overall figure weighs every scenario by its
/// speech time, minutes and episodes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ViewTotals {
    pub speech_s: f64,
    pub in_view_s: f64,
    pub centered_s: f64,
    pub rotation_deg: f64,
    pub ideal_rotation_deg: f64,
    pub reactions_s: Vec<f64>,
}

/// One span of the ground truth with one target, in the room frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    pub start: f64,
    pub end: f64,
    pub participants: Vec<usize>,
    pub target_deg: f64,
}

/// The episodes of a scenario (see the module's documentation), in time order.
pub fn episodes(s: &Scenario) -> Vec<Episode> {
    let mut utt: Vec<_> = s.utterances.iter().collect();
    utt.sort_by(|a, b| a.start_s.total_cmp(&b.start_s));
    let dir = |p: usize| s.room_azimuth(s.people[p].azimuth_deg);
    let mut conversations: Vec<Vec<&crate::sim::scenario::Utterance>> = Vec::new();
    let mut end = f64::NEG_INFINITY;
    for u in utt {
        let u_end = u.start_s + u.duration_s;
        match conversations.last_mut() {
            Some(c) if u.start_s - end < GAP_S => {
                c.push(u);
                end = end.max(u_end);
            }
            _ => {
                conversations.push(vec![u]);
                end = u_end;
            }
        }
    }
    let mut out = Vec::new();
    for c in conversations {
        let mut people: Vec<usize> = Vec::new();
        for u in &c {
            if !people.contains(&u.who) {
                people.push(u.who);
            }
        }
        let end = c
            .iter()
            .map(|u| u.start_s + u.duration_s)
            .fold(f64::NEG_INFINITY, f64::max);
        if arc_spread(people.iter().map(|&p| dir(p))) <= HFOV_DEG - FIT_MARGIN_DEG {
            out.push(Episode {
                start: c[0].start_s,
                end,
                target_deg: circular_mean(people.iter().map(|&p| dir(p))).unwrap_or(dir(people[0])),
                participants: people,
            });
            continue;
        }
        // No view of all of them: follow whoever speaks.
        let first = out.len();
        for u in &c {
            if out.len() > first
                && out
                    .last()
                    .is_some_and(|e: &Episode| e.participants[0] == u.who)
            {
                continue;
            }
            if let Some(previous) = out[first..].last_mut() {
                previous.end = u.start_s;
            }
            out.push(Episode {
                start: u.start_s,
                end,
                participants: vec![u.who],
                target_deg: dir(u.who),
            });
        }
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

/// The counts behind p1-p5.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Counts {
    pub necessary: usize,
    pub turns: usize,
    pub unnecessary: usize,
    pub missed: usize,
    pub accurate: usize,
    pub wrong: usize,
    pub utterances: usize,
    pub unreacted: usize,
}

/// The value at quantile `q` of sorted `v` (nearest rank).
fn quantile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    Some(v[i])
}

/// Scores from counts and view sums (one scenario's, or several scenarios' summed).
pub fn from_counts(scenario: String, c: Counts, mut v: ViewTotals, duration_s: f64) -> Metrics {
    let p1 = 10.0 * (1.0 - (c.unnecessary as f64 / c.necessary.max(1) as f64).min(1.0));
    let p2 = 10.0 * (1.0 - c.missed as f64 / c.necessary.max(1) as f64);
    let p3 = match (c.turns, c.necessary) {
        (0, 0) => 10.0,
        (0, _) => 0.0,
        (t, _) => 10.0 * c.accurate as f64 / t as f64,
    };
    let p4 = 10.0 * (1.0 - c.wrong as f64 / c.turns.max(1) as f64);
    let p5 = 10.0 * (1.0 - c.unreacted as f64 / c.utterances.max(1) as f64);
    let minutes = (duration_s / 60.0).max(1e-9);
    let share = |x: f64| {
        if v.speech_s > 0.0 {
            x / v.speech_s
        } else {
            1.0
        }
    };
    v.reactions_s.sort_by(f64::total_cmp);
    Metrics {
        scenario,
        p1_unnecessary_turns: p1,
        p2_missed_turns: p2,
        p3_turn_accuracy: p3,
        p4_misjudged: p4,
        p5_missed_detections: p5,
        uei: (p1 + p2 + p3 + p4 + p5) / 5.0,
        view_share: share(v.in_view_s),
        centered_share: share(v.centered_s),
        turns_per_min: c.turns as f64 / minutes,
        ideal_turns_per_min: c.necessary as f64 / minutes,
        rotation_deg_per_min: v.rotation_deg / minutes,
        ideal_rotation_deg_per_min: v.ideal_rotation_deg / minutes,
        reaction_median_s: quantile(&v.reactions_s, 0.5),
        reaction_p95_s: quantile(&v.reactions_s, 0.95),
        necessary_turns: c.necessary,
        turns: c.turns,
        unnecessary: c.unnecessary,
        missed: c.missed,
        accurate: c.accurate,
        wrong_person: c.wrong,
        utterances: c.utterances,
        unreacted: c.unreacted,
        duration_s,
        totals: v,
    }
}

/// All scenarios together: scores from the summed counts, shares over the summed speech time.
pub fn overall(all: &[Metrics]) -> Metrics {
    let sum = |f: fn(&Metrics) -> usize| all.iter().map(f).sum::<usize>();
    let fsum = |f: fn(&ViewTotals) -> f64| all.iter().map(|m| f(&m.totals)).sum::<f64>();
    let counts = Counts {
        necessary: sum(|m| m.necessary_turns),
        turns: sum(|m| m.turns),
        unnecessary: sum(|m| m.unnecessary),
        missed: sum(|m| m.missed),
        accurate: sum(|m| m.accurate),
        wrong: sum(|m| m.wrong_person),
        utterances: sum(|m| m.utterances),
        unreacted: sum(|m| m.unreacted),
    };
    let totals = ViewTotals {
        speech_s: fsum(|t| t.speech_s),
        in_view_s: fsum(|t| t.in_view_s),
        centered_s: fsum(|t| t.centered_s),
        rotation_deg: fsum(|t| t.rotation_deg),
        ideal_rotation_deg: fsum(|t| t.ideal_rotation_deg),
        reactions_s: all
            .iter()
            .flat_map(|m| m.totals.reactions_s.iter().copied())
            .collect(),
    };
    from_counts(
        "overall".into(),
        counts,
        totals,
        all.iter().map(|m| m.duration_s).sum(),
    )
}

/// Whether a direction is inside the camera's view from `heading`, less `margin`.
fn in_view(dir: f64, heading: f64, margin: f64) -> bool {
    wrap_delta(dir, heading).abs() <= HFOV_DEG / 2.0 - margin
}

pub fn score(s: &Scenario, events: &[Event]) -> Metrics {
    let eps = episodes(s);
    let track = heading_track(events);
    let person_dir = |p: usize| s.room_azimuth(s.people[p].azimuth_deg);
    let active_at = |t: f64| -> Vec<usize> {
        let mut who: Vec<usize> = s
            .utterances
            .iter()
            .filter(|u| u.start_s <= t && u.start_s + u.duration_s + ACTIVE_AFTER_S >= t)
            .map(|u| u.who)
            .collect();
        who.sort_unstable();
        who.dedup();
        who
    };
    // The episodes a turn at `t` may answer: the latest begun by `t`, if it has not long
    // ended, and one about to begin (a turn may anticipate its onset by the length of a DOA
    // window), first.
    let episodes_at = |t: f64| {
        let begun = eps
            .iter()
            .rev()
            .find(|e| t >= e.start)
            .filter(|e| t <= e.end + GAP_S);
        let beginning = eps
            .iter()
            .find(|e| e.start > t && t >= e.start - ANTICIPATE_S);
        [beginning, begun].into_iter().flatten()
    };

    let mut necessary = Vec::new();
    let mut previous = 0.0;
    let mut ideal_rotation_deg = 0.0;
    for e in &eps {
        let step = wrap_delta(e.target_deg, previous).abs();
        if step > NEW_TARGET_DEG {
            necessary.push(e);
            ideal_rotation_deg += step;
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
    let reactions_s: Vec<f64> = necessary
        .iter()
        .filter_map(|e| {
            commands
                .iter()
                .find(|&&(t, target)| {
                    t >= e.start
                        && t <= e.start + FACE_WITHIN_S
                        && wrap_delta(target, e.target_deg).abs() <= REACT_DEG
                })
                .map(|&(t, _)| t - e.start)
        })
        .collect();
    let mut turns = 0;
    let (mut unnecessary, mut accurate, mut wrong) = (0, 0, 0);
    for (i, &(t, target)) in commands.iter().enumerate() {
        let before = heading_at(&track, t);
        if wrap_delta(target, before).abs() <= TURN_MIN_DEG {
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
            n.starts()
                .any(|start| start <= t && start >= t - CAUSE_WINDOW_S)
                && wrap_delta(final_heading, s.room_azimuth(n.azimuth_deg)).abs()
                    <= NOISE_TOLERANCE_DEG
        });
        let aims_at = |e: &Episode| {
            wrap_delta(final_heading, e.target_deg).abs() <= ACCURATE_DEG
                || e.participants.iter().any(|&p| {
                    speaking.contains(&p)
                        && wrap_delta(final_heading, person_dir(p)).abs() <= ACCURATE_DEG
                })
        };
        // A turn answers the episode it aims at: a reply starting just after it does not make
        // a turn to the one still speaking a miss, nor the other way round.
        let episode = episodes_at(t)
            .find(|e| aims_at(e))
            .or_else(|| episodes_at(t).next());
        let active = active_at(t);
        let all_in_view = |h: f64| {
            !active.is_empty()
                && active
                    .iter()
                    .all(|&p| in_view(person_dir(p), h, VIEW_MARGIN_DEG))
        };
        let centers = episode.is_some_and(|e| {
            wrap_delta(e.target_deg, before).abs() > CENTERED_DEG
                && wrap_delta(e.target_deg, final_heading).abs() <= CENTERED_DEG
        });
        let needless_swing = all_in_view(before) && all_in_view(final_heading) && !centers;
        if !caused || (toward_noise && !near_speaker) || needless_swing {
            unnecessary += 1;
        }
        if let Some(e) = episode {
            if aims_at(e) {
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

    let mut totals = ViewTotals {
        ideal_rotation_deg,
        reactions_s,
        ..ViewTotals::default()
    };
    let samples = (s.duration_s / SAMPLE_S).floor() as usize;
    let mut last_heading: Option<f64> = None;
    for k in 0..samples {
        let t = k as f64 * SAMPLE_S;
        let h = heading_at(&track, t);
        if let Some(p) = last_heading {
            totals.rotation_deg += wrap_delta(h, p).abs();
        }
        last_heading = Some(h);
        let speakers: Vec<usize> = s
            .utterances
            .iter()
            .filter(|u| u.start_s <= t && t < u.start_s + u.duration_s)
            .map(|u| u.who)
            .collect();
        if speakers.is_empty() {
            continue;
        }
        totals.speech_s += SAMPLE_S;
        if speakers.iter().all(|&p| in_view(person_dir(p), h, 0.0)) {
            totals.in_view_s += SAMPLE_S;
        }
        let target = eps
            .iter()
            .rev()
            .find(|e| e.start <= t && t <= e.end)
            .map(|e| e.target_deg);
        if target.is_some_and(|d| wrap_delta(d, h).abs() <= CENTERED_DEG) {
            totals.centered_s += SAMPLE_S;
        }
    }

    from_counts(
        s.name.clone(),
        Counts {
            necessary: necessary.len(),
            turns,
            unnecessary,
            missed,
            accurate,
            wrong,
            utterances: long.len(),
            unreacted,
        },
        totals,
        s.duration_s,
    )
}

/// The per-scenario table of `avatar eval` and `avatar demo`: p1-p5 and UEI, the counts behind
/// them, then what the remote attendee sees (turns and rotation per minute beside the ideal's).
pub fn table(rows: &[Metrics]) -> String {
    let width = rows
        .iter()
        .map(|m| m.scenario.len())
        .max()
        .unwrap_or(8)
        .max(8);
    let mut s = format!(
        "{:<width$} {:>5} {:>5} {:>5} {:>5} {:>5} {:>5}   {:>3} {:>3} {:>4} {:>4} {:>4} {:>4} {:>4}   {:>5} {:>5} {:>11} {:>11} {:>6} {:>6}\n",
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
        "unre",
        "view",
        "ctr",
        "turns/min",
        "deg/min",
        "react",
        "p95",
    );
    let secs = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.2}"));
    for m in rows {
        s.push_str(&format!(
            "{:<width$} {:>5.1} {:>5.1} {:>5.1} {:>5.1} {:>5.1} {:>5.2}   {:>3} {:>3} {:>4} {:>4} {:>4} {:>4} {:>4}   {:>5.2} {:>5.2} {:>11} {:>11} {:>6} {:>6}\n",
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
            m.unreacted,
            m.view_share,
            m.centered_share,
            format!("{:.1} ({:.1})", m.turns_per_min, m.ideal_turns_per_min),
            format!("{:.0} ({:.0})", m.rotation_deg_per_min, m.ideal_rotation_deg_per_min),
            secs(m.reaction_median_s),
            secs(m.reaction_p95_s),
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
azimuth_deg = 70.0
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
                        source: crate::messages::TurnSource::Auto,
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
                        second: None,
                    },
                )
            })
            .collect()
    }

    /// The test scenario with `edits` applied to its text.
    fn scenario_with(edits: &[(&str, &str)]) -> Scenario {
        let mut text = SCENARIO.to_string();
        for (from, to) in edits {
            assert!(text.contains(from), "{from}");
            text = text.replacen(from, to, 1);
        }
        Scenario::parse(&SourceText::new("s.toml", &text)).unwrap()
    }

    #[test]
    fn episodes_group_quick_replies_and_aim_at_their_middle_when_they_fit_in_view() {
        let e = episodes(&scenario());
        assert_eq!(e.len(), 2);
        assert_eq!(e[0].participants, vec![0]);
        assert_eq!(e[1].participants, vec![1, 0]);
        assert!((e[1].target_deg - 55.0).abs() < 1e-9);
    }

    #[test]
    fn people_too_far_apart_to_frame_together_are_followed_one_by_one() {
        // b at 120°: 80° from a, more than the 60° view less 10° can frame.
        let s = scenario_with(&[("azimuth_deg = 70.0", "azimuth_deg = 120.0")]);
        let e = episodes(&s);
        let spans: Vec<(f64, f64, Vec<usize>, f64)> = e
            .iter()
            .map(|e| (e.start, e.end, e.participants.clone(), e.target_deg))
            .collect();
        assert_eq!(
            spans,
            vec![
                (2.0, 5.0, vec![0], 40.0),
                (10.0, 12.5, vec![1], 120.0),
                (12.5, 14.5, vec![0], 40.0)
            ]
        );
        // Looking at their middle shows neither of them: the reply is a missed turn.
        let middle = score(&s, &robot(&[(2.5, 40.0), (10.5, 80.0)]));
        assert_eq!(
            (middle.necessary_turns, middle.missed),
            (3, 2),
            "{middle:?}"
        );
        let follows = score(&s, &robot(&[(2.5, 40.0), (10.5, 120.0), (12.8, 40.0)]));
        assert_eq!((follows.missed, follows.accurate), (0, 3), "{follows:?}");
    }

    #[test]
    fn a_turn_to_the_one_still_speaking_as_a_reply_begins_is_accurate() {
        // b (120°) speaks 10-12.5 s and a (40°) replies at 12.5: a turn at 12.1 s may answer
        // either, whichever it aims at.
        let s = scenario_with(&[("azimuth_deg = 70.0", "azimuth_deg = 120.0")]);
        let to_b = score(&s, &robot(&[(2.5, 40.0), (12.1, 120.0)]));
        assert_eq!((to_b.turns, to_b.accurate), (2, 2), "{to_b:?}");
        let to_a = score(&s, &robot(&[(2.5, 40.0), (10.5, 120.0), (12.1, 40.0)]));
        assert_eq!((to_a.turns, to_a.accurate), (3, 3), "{to_a:?}");
        let to_c = score(&s, &robot(&[(2.5, 40.0), (12.1, 220.0)]));
        assert_eq!((to_c.turns, to_c.accurate), (2, 1), "{to_c:?}");
    }

    #[test]
    fn a_robot_that_does_it_right_scores_ten() {
        let mut events = robot(&[(2.5, 40.0), (10.5, 70.0), (12.8, 55.0)]);
        events.extend(doas(&[(2.4, 41.0), (10.4, 69.0), (12.9, 40.5)]));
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
        // Of 7 s of speech (70 samples): a is out of view for the first second (the heading
        // follows a command by 0.5 s); the exchange's middle (55°) is centered only once the
        // robot turned there (13.3 s to 14.5 s), and a alone from 3.0 s to 5 s.
        assert!((m.view_share - 60.0 / 70.0).abs() < 1e-9, "{m:?}");
        assert!((m.centered_share - 32.0 / 70.0).abs() < 1e-9, "{m:?}");
        assert_eq!(m.reaction_median_s, Some(0.5));
        assert!((m.turns_per_min - 6.0).abs() < 1e-9, "3 turns in 30 s");
        assert!((m.ideal_rotation_deg_per_min - 2.0 * 55.0).abs() < 1e-9);
    }

    #[test]
    fn a_robot_that_never_moves_scores_badly() {
        let m = score(&scenario(), &robot(&[]));
        assert_eq!((m.missed, m.turns, m.unreacted), (2, 0, 3));
        assert_eq!(m.p2_missed_turns, 0.0);
        assert_eq!(
            m.p3_turn_accuracy, 0.0,
            "turns were needed and none was made"
        );
        assert_eq!(m.p5_missed_detections, 0.0);
        assert!(m.uei <= 6.0, "{m:?}");
        // a at 40° and b at 70° are outside a view of ±30° round 0°.
        assert_eq!(m.view_share, 0.0);
        assert_eq!(m.centered_share, 0.0);
        assert_eq!((m.reaction_median_s, m.rotation_deg_per_min), (None, 0.0));
    }

    #[test]
    fn nothing_needed_and_nothing_done_scores_ten() {
        let s = scenario_with(&[
            ("azimuth_deg = 40.0", "azimuth_deg = 10.0"),
            ("azimuth_deg = 70.0", "azimuth_deg = 355.0"),
        ]);
        // a at 10° and b at 355°, in view from the start: no turn is needed.
        let m = score(&s, &robot(&[]));
        assert_eq!((m.necessary_turns, m.turns), (0, 0), "{m:?}");
        assert_eq!(m.p3_turn_accuracy, 10.0);
        assert_eq!(m.view_share, 1.0);
    }

    #[test]
    fn swinging_between_two_people_both_in_view_is_unnecessary() {
        // a at 40° and b at 65°: from either, the other is 25° off, inside the view (±30°, less
        // the 5° margin). Turning to b when b begins is already needless: the exchange that b's
        // reply makes of it has its middle (52.5°) 12.5° off before and after.
        let s = scenario_with(&[("azimuth_deg = 70.0", "azimuth_deg = 65.0")]);
        let events = robot(&[
            (2.5, 40.0),
            (10.5, 65.0),
            (12.8, 52.5),
            (13.5, 40.0),
            (14.2, 65.0),
        ]);
        let m = score(&s, &events);
        assert_eq!(m.unnecessary, 3, "{m:?}");
        let stays = score(&s, &robot(&[(2.5, 40.0), (12.8, 52.5)]));
        assert_eq!(
            stays.unnecessary, 0,
            "centering the exchange is needed: {stays:?}"
        );
        assert!(m.p1_unnecessary_turns < stays.p1_unnecessary_turns);
    }

    #[test]
    fn a_robot_that_turns_to_every_sound_scores_badly() {
        // It follows everyone, but also the bell, a cough at 7 s and a stranger at 25 s.
        let mut events = robot(&[
            (2.5, 40.0),
            (7.0, 180.0),
            (10.5, 70.0),
            (12.8, 55.0),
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
    fn turning_to_a_repeating_sound_as_it_sounds_again_is_unnecessary() {
        // The bell rings at 1 s and every 5 s after; b begins at 10 s, the bell again at 11 s.
        let s = scenario_with(&[("start_s = 20.0", "start_s = 1.0\nrepeat_s = 5.0")]);
        let m = score(&s, &robot(&[(2.5, 40.0), (11.5, 300.0)]));
        assert_eq!((m.turns, m.unnecessary), (2, 1), "{m:?}");
    }

    #[test]
    fn facing_a_bystander_is_a_wrong_person() {
        let events = robot(&[(2.5, 220.0)]);
        let m = score(&scenario(), &events);
        assert_eq!(m.wrong_person, 1);
        assert_eq!(m.accurate, 0);
    }
}
