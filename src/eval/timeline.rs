//! The demo's live, readable timeline: who speaks (the scenario's truth), what the robot heard
//! (DOA), which rule decided, who the camera sees speaking, the state tuple, the turn, the
//! heading where the base stopped.

use crate::runtime::events::Event;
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
        let f = |k: &str| e.get_f64(k).unwrap_or(f64::NAN);
        let line = match e.event.as_str() {
            "doa" if e.fields.get("while_turning").and_then(|v| v.as_bool()) != Some(true) => {
                Some(format!(
                    "heard    DOA {:5.1}° (confidence {:.2})",
                    f("room_deg"),
                    f("confidence")
                ))
            }
            "qualified_doa" => match e.get_str("rule") {
                Some("while_turning") | None => None,
                Some(rule @ ("rule3" | "continuing")) => Some(format!("rules    {rule}: no turn")),
                Some(rule) => Some(format!(
                    "rules    {rule}: {} toward {:.1}°",
                    e.get_str("kind").unwrap_or("?"),
                    f("aim_deg")
                )),
            },
            "state" => {
                let theta: Vec<f64> = e
                    .fields
                    .get("theta")
                    .and_then(|v| serde_json::from_value(v.clone()).ok())
                    .unwrap_or_default();
                let flags: Vec<u8> = e
                    .fields
                    .get("f")
                    .and_then(|v| serde_json::from_value(v.clone()).ok())
                    .unwrap_or_default();
                let tuple: Vec<String> = theta
                    .iter()
                    .zip(&flags)
                    .enumerate()
                    .map(|(i, (t, f))| format!("θ{}={t:.1} f{}={f}", i + 1, i + 1))
                    .collect();
                Some(format!(
                    "state    S({}): {}",
                    tuple.join(", "),
                    e.get_str("reason").unwrap_or("")
                ))
            }
            "speaking" => self.speaking_changed(e),
            "turn_command" => Some(format!(
                "turn     to {:.1}° ({})",
                f("target_deg"),
                e.get_str("reason").unwrap_or("?")
            )),
            "base_stop" => Some(format!(
                "base     stopped at {:.1}° ({})",
                f("heading_deg"),
                e.get_str("reason").unwrap_or("?")
            )),
            "crashed" | "restarted" | "escalated" => {
                Some(format!("runtime  {} {}", e.actor, e.event))
            }
            _ => None,
        };
        if let Some(l) = line {
            out.push(format!("{:6.2}  {l}", e.t));
        }
        out
    }

    fn speaking_changed(&mut self, e: &Event) -> Option<String> {
        let faces = e.fields.get("faces")?.as_array()?;
        let speakers: Vec<(u64, f64)> = faces
            .iter()
            .filter(|f| f.get("speaking").and_then(|v| v.as_bool()) == Some(true))
            .filter_map(|f| Some((f.get("id")?.as_u64()?, f.get("bearing_deg")?.as_f64()?)))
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
