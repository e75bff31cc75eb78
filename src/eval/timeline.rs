//! The demo's live, readable timeline: who speaks (the scenario's truth), what the robot heard
//! (DOA), which rule decided, who the camera sees speaking, the state tuple, the turn, the
//! heading where the base stopped.

use crate::messages::events::{Event, EventKind, FaceJudged, Verdict};
use crate::sim::scenario::Scenario;

pub struct Timeline {
    /// Truth lines not yet printed: (time, text), latest first.
    truth: Vec<(f64, String)>,
    /// The faces last seen speaking: a line is printed when the set changes.
    speaking: Vec<u64>,
}

impl Timeline {
    pub fn new(scenario: &Scenario) -> Self {
        let mut truth: Vec<(f64, String)> = scenario
            .utterances
            .iter()
            .map(|u| {
                let p = &scenario.people[u.who];
                (
                    u.start_s,
                    format!(
                        "{} speaks for {:.1} s, from {:.0}°",
                        p.name,
                        u.duration_s,
                        scenario.room_azimuth(p.azimuth_deg)
                    ),
                )
            })
            .chain(scenario.noises.iter().map(|n| {
                (
                    n.start_s,
                    format!(
                        "noise: {} from {:.0}°",
                        n.sound,
                        scenario.room_azimuth(n.azimuth_deg)
                    ),
                )
            }))
            .collect();
        truth.sort_by(|a, b| b.0.total_cmp(&a.0));
        Timeline {
            truth,
            speaking: Vec::new(),
        }
    }

    /// The lines an event adds (truth that came due first, then the event's own).
    pub fn lines(&mut self, e: &Event) -> Vec<String> {
        let mut out = Vec::new();
        while self.truth.last().is_some_and(|(t, _)| *t <= e.t) {
            let (t, text) = self.truth.pop().expect("checked");
            out.push(format!("{t:6.2}  [scene]  {text}"));
        }
        let line = match &e.kind {
            EventKind::Doa {
                room_deg,
                confidence,
                while_turning: false,
                ..
            } => Some(format!(
                "heard    DOA {room_deg:5.1}° (confidence {confidence:.2})"
            )),
            EventKind::QualifiedDoa {
                rule,
                kind,
                aim_deg,
                ..
            } => match rule {
                Verdict::WhileTurning => None,
                Verdict::Rule3 | Verdict::Continuing => {
                    Some(format!("rules    {}: no turn", wire_name(rule)))
                }
                _ => Some(format!(
                    "rules    {}: {} toward {:.1}°",
                    wire_name(rule),
                    kind.map_or("?".into(), wire_name),
                    aim_deg.unwrap_or(f64::NAN)
                )),
            },
            EventKind::State {
                theta, f, reason, ..
            } => {
                let tuple: Vec<String> = theta
                    .iter()
                    .zip(f)
                    .enumerate()
                    .map(|(i, (t, f))| format!("θ{}={t:.1} f{}={f}", i + 1, i + 1))
                    .collect();
                Some(format!("state    S({}): {reason}", tuple.join(", ")))
            }
            EventKind::Speaking { faces } => self.speaking_changed(faces),
            EventKind::TurnCommand {
                target_deg,
                reason,
                source,
            } => Some(format!(
                "turn     to {target_deg:.1}° ({}, {})",
                wire_name(reason),
                wire_name(source)
            )),
            EventKind::BaseStop {
                reason,
                heading_deg,
            } => Some(format!(
                "base     stopped at {:.1}° ({})",
                heading_deg.unwrap_or(f64::NAN),
                wire_name(reason)
            )),
            EventKind::Crashed { .. }
            | EventKind::Restarted { .. }
            | EventKind::Escalated { .. }
            | EventKind::MotorsStopped { .. } => Some(format!("runtime  {} {}", e.actor, e.name())),
            _ => None,
        };
        if let Some(l) = line {
            out.push(format!("{:6.2}  {l}", e.t));
        }
        out
    }

    fn speaking_changed(&mut self, faces: &[FaceJudged]) -> Option<String> {
        let speakers: Vec<(u64, f64)> = faces
            .iter()
            .filter(|f| f.speaking)
            .map(|f| (f.id, f.bearing_deg))
            .collect();
        let ids: Vec<u64> = speakers.iter().map(|s| s.0).collect();
        if ids == self.speaking {
            return None;
        }
        self.speaking = ids;
        if speakers.is_empty() {
            return Some(format!(
                "lips     nobody in view speaking ({} faces)",
                faces.len()
            ));
        }
        let who: Vec<String> = speakers
            .iter()
            .map(|(id, b)| format!("face {id} at {b:+.1}°"))
            .collect();
        Some(format!("lips     speaking: {}", who.join(", ")))
    }
}

/// A unit variant's name as the event log writes it.
fn wire_name(v: impl serde::Serialize) -> String {
    serde_json::to_value(v)
        .ok()
        .and_then(|v| v.as_str().map(String::from))
        .unwrap_or_default()
}
