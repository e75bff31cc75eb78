//! Live reload: what an edit of the pipeline file changes, as a pure diff of two validated
//! specs ([`plan`]); the controller applies it (`Runtime::reload`).
//!
//! An actor whose section changed is restarted with its new configuration; added actors start,
//! removed ones stop (their motors first); an edge whose capacity or policy changed is rebuilt
//! with its queued messages, new edges are created, dropped ones removed. Everything else keeps
//! running with its state.

use crate::pipeline::{EdgeSpec, PipelineSpec};
use std::collections::HashSet;

/// What a reload changes, by name.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ReloadPlan {
    /// Actors whose section changed: stopped, then started with the new section.
    pub changed: Vec<String>,
    pub added: Vec<String>,
    pub removed: Vec<String>,
    /// Edges that are new, or whose capacity or policy changed.
    pub edges_rewired: Vec<String>,
    pub edges_removed: Vec<String>,
}

impl ReloadPlan {
    pub fn is_empty(&self) -> bool {
        *self == ReloadPlan::default()
    }
}

fn same_queue(a: &EdgeSpec, b: &EdgeSpec) -> bool {
    a.capacity == b.capacity && a.policy == b.policy
}

/// The diff from `old` to `new`, in the new file's order (removed ones in the old file's).
pub fn plan(old: &PipelineSpec, new: &PipelineSpec) -> ReloadPlan {
    let mut p = ReloadPlan::default();
    for a in &new.actors {
        match old.actor(&a.name) {
            None => p.added.push(a.name.clone()),
            Some(o) if o.fingerprint != a.fingerprint => p.changed.push(a.name.clone()),
            Some(_) => {}
        }
    }
    let new_names: HashSet<&str> = new.actors.iter().map(|a| a.name.as_str()).collect();
    p.removed = old
        .actors
        .iter()
        .filter(|a| !new_names.contains(a.name.as_str()))
        .map(|a| a.name.clone())
        .collect();
    let endpoints = |e: &EdgeSpec| (e.from.clone(), e.to.clone());
    for e in &new.edges {
        match old.edges.iter().find(|o| endpoints(o) == endpoints(e)) {
            Some(o) if same_queue(o, e) => {}
            _ => p.edges_rewired.push(e.name()),
        }
    }
    p.edges_removed = old
        .edges
        .iter()
        .filter(|o| !new.edges.iter().any(|e| endpoints(e) == endpoints(o)))
        .map(EdgeSpec::name)
        .collect();
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::schema::OverflowPolicy;
    use crate::pipeline::spec::{ActorSpec, KindSpec, PortRef};
    use std::sync::Arc;

    /// A kind with one input and one output, whose parameters are anything.
    static RELAY: KindSpec = KindSpec {
        name: "relay",
        summary: "test relay",
        inputs: &[],
        outputs: &[],
        rate: None,
        parse: |_, _| Some(Arc::new(())),
        sample_rate: None,
    };

    fn actor(name: &str, fingerprint: &str) -> ActorSpec {
        ActorSpec {
            name: name.into(),
            kind: &RELAY,
            rate_hz: 0.0,
            restart: Default::default(),
            config: Arc::new(()),
            simulated: None,
            fingerprint: fingerprint.into(),
        }
    }

    fn edge(from: &str, to: &str, capacity: usize) -> EdgeSpec {
        let port = |s: &str| {
            let (actor, port) = s.split_once('.').unwrap();
            PortRef {
                actor: actor.into(),
                port: port.into(),
            }
        };
        EdgeSpec {
            from: port(from),
            to: port(to),
            kind: crate::messages::MessageKind::Heading,
            capacity,
            policy: OverflowPolicy::DropOldest,
        }
    }

    fn spec(actors: Vec<ActorSpec>, edges: Vec<EdgeSpec>) -> PipelineSpec {
        PipelineSpec {
            path: "test.toml".into(),
            actors,
            edges,
            groups: Vec::new(),
            faults: Vec::new(),
        }
    }

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn the_same_file_changes_nothing() {
        let s = spec(
            vec![actor("a", "1"), actor("b", "1")],
            vec![edge("a.x", "b.y", 8)],
        );
        assert!(plan(&s, &s.clone()).is_empty());
    }

    #[test]
    fn added_removed_and_changed_actors_are_told_apart() {
        let old = spec(
            vec![actor("a", "1"), actor("b", "1"), actor("c", "1")],
            vec![],
        );
        let new = spec(
            vec![actor("a", "1"), actor("c", "2"), actor("d", "1")],
            vec![],
        );
        let p = plan(&old, &new);
        assert_eq!(p.added, names(&["d"]));
        assert_eq!(p.removed, names(&["b"]));
        assert_eq!(p.changed, names(&["c"]));
        assert!(p.edges_rewired.is_empty() && p.edges_removed.is_empty());
    }

    #[test]
    fn edges_are_rewired_when_new_or_resized_and_removed_when_gone() {
        let actors = || vec![actor("a", "1"), actor("b", "1")];
        let old = spec(
            actors(),
            vec![
                edge("a.x", "b.y", 8),
                edge("a.z", "b.w", 4),
                edge("b.v", "a.u", 2),
            ],
        );
        let new = spec(
            actors(),
            vec![
                edge("a.x", "b.y", 8),
                edge("a.z", "b.w", 1),
                edge("a.q", "b.r", 2),
            ],
        );
        let p = plan(&old, &new);
        assert_eq!(p.edges_rewired, names(&["a.z -> b.w", "a.q -> b.r"]));
        assert_eq!(p.edges_removed, names(&["b.v -> a.u"]));
        assert!(p.changed.is_empty() && p.added.is_empty() && p.removed.is_empty());
    }
}
