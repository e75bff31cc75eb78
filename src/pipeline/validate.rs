//! The second pass over a pipeline file: resolve every name and check what the types cannot.
//!
//! Unknown actors, kinds and ports, edges between ports of different types, missing required
//! inputs and parameters, rates an actor cannot honour, cycles of blocking edges, and bad
//! supervision or fault entries are all reported, each at its place in the file, before anything
//! starts. [`load`] reads a file; [`parse`] checks a text.

use super::diag::{Diagnostic, Diagnostics, SourceText, did_you_mean};
use super::params::Params;
use super::schema::{
    ActorSection, FaultAction, OverflowPolicy, PipelineFile, RestartPolicy, Strategy,
};
use super::spec::{
    ActorSpec, EdgeSpec, FaultKind, FaultSpec, GroupSpec, Intensity, KindSpec, ParseContext,
    PipelineSpec, PortRef,
};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::ops::Range;
use std::path::Path;
use std::time::Duration;
use toml::Spanned;

pub const DEFAULT_CAPACITY: usize = 8;
pub const MAX_CAPACITY: usize = 65_536;
pub const DEFAULT_INTENSITY: Intensity = Intensity {
    max_restarts: 3,
    within_s: 10.0,
};

/// Reads and validates a pipeline file against the actor kinds a registry offers.
pub fn load(path: &Path, kinds: &[&'static KindSpec]) -> Result<PipelineSpec, Diagnostics> {
    let source = SourceText::read(path)?;
    parse(&source, kinds)
}

pub fn parse(
    source: &SourceText,
    kinds: &[&'static KindSpec],
) -> Result<PipelineSpec, Diagnostics> {
    let file: PipelineFile = toml::from_str(&source.text).map_err(|e| shape_error(source, &e))?;
    let mut v = Validator {
        source,
        kinds,
        errors: Vec::new(),
    };
    let actors = v.actors(&file);
    let edges = v.edges(&file, &actors);
    v.required_inputs(&file, &actors);
    v.rates_against_inputs(&file, &actors, &edges);
    v.sample_rates(&actors, &edges);
    v.blocking_cycles(&edges);
    let groups = v.groups(&file, &actors);
    let faults = v.faults(&file, &actors);
    if !v.errors.is_empty() {
        v.errors.sort_by_key(|d| d.position);
        return Err(Diagnostics(v.errors));
    }
    Ok(PipelineSpec {
        path: source.path.clone(),
        actors: actors.into_iter().map(|(_, a)| a).collect(),
        edges: edges.into_iter().map(|(_, e)| e).collect(),
        groups,
        faults,
    })
}

/// A serde error from the first pass, with a suggestion for misspelt keys and variants.
fn shape_error(source: &SourceText, e: &toml::de::Error) -> Diagnostics {
    let message = e.message().trim().to_string();
    let hint = misspelt(&message);
    let d = match e.span() {
        Some(span) => source.error(span, message),
        None => Diagnostic::whole_file(&source.path, message),
    };
    d.with_optional_hint(hint).into()
}

/// Reads serde's "unknown field `x`, expected one of `a`, `b`" (or "unknown variant") and
/// proposes the nearest expected name.
fn misspelt(message: &str) -> Option<String> {
    let rest = message
        .strip_prefix("unknown field `")
        .or_else(|| message.strip_prefix("unknown variant `"))?;
    let (wrong, expected) = rest.split_once('`')?;
    let candidates: Vec<&str> = expected.split('`').skip(1).step_by(2).collect();
    did_you_mean(wrong, candidates)
}

struct Validator<'a> {
    source: &'a SourceText,
    kinds: &'a [&'static KindSpec],
    errors: Vec<Diagnostic>,
}

fn is_identifier(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        && !name.starts_with(|c: char| c.is_ascii_digit())
}

impl Validator<'_> {
    fn error(&mut self, span: Range<usize>, message: impl Into<String>) -> &mut Diagnostic {
        self.errors.push(self.source.error(span, message));
        self.errors.last_mut().expect("just pushed")
    }

    fn actors(&mut self, file: &PipelineFile) -> Vec<(Range<usize>, ActorSpec)> {
        let mut sections: Vec<(&Spanned<String>, &Spanned<ActorSection>)> =
            file.actor.iter().collect();
        sections.sort_by_key(|(name, _)| name.span().start);
        let base_dir = self
            .source
            .path
            .parent()
            .unwrap_or(Path::new("."))
            .to_path_buf();
        let mut out = Vec::new();
        for (name, section) in sections {
            if !is_identifier(name.get_ref()) {
                self.error(
                    name.span(),
                    format!(
                        "actor name \"{}\" must be lowercase letters, digits and _",
                        name.get_ref()
                    ),
                )
                .hint = Some("a dot separates actor and port in edges".into());
                continue;
            }
            if let Some(spec) = self.actor(name, section, &base_dir) {
                out.push((section.span(), spec));
            }
        }
        out
    }

    fn actor(
        &mut self,
        name: &Spanned<String>,
        section: &Spanned<ActorSection>,
        base_dir: &Path,
    ) -> Option<ActorSpec> {
        let s = section.get_ref();
        let Some(&kind) = self.kinds.iter().find(|k| k.name == s.kind.get_ref()) else {
            let hint = did_you_mean(s.kind.get_ref(), self.kinds.iter().map(|k| k.name))
                .unwrap_or_else(|| {
                    format!(
                        "known kinds: {}",
                        self.kinds
                            .iter()
                            .map(|k| k.name)
                            .collect::<Vec<_>>()
                            .join(", ")
                    )
                });
            self.error(
                s.kind.span(),
                format!(
                    "actor \"{}\" has unknown kind \"{}\"",
                    name.get_ref(),
                    s.kind.get_ref()
                ),
            )
            .hint = Some(hint);
            return None;
        };
        let mut rate_ok = true;
        let rate_hz = match (&kind.rate, &s.rate_hz) {
            (None, None) => 0.0,
            (None, Some(r)) => {
                self.error(
                    r.span(),
                    format!(
                        "actor \"{}\" ({}) handles each message as it comes and takes no rate_hz",
                        name.get_ref(),
                        kind.name
                    ),
                )
                .hint = Some("remove rate_hz".into());
                0.0
            }
            (Some(spec), None) => spec.default_hz,
            (Some(spec), Some(r)) => {
                let hz = *r.get_ref();
                if !(hz.is_finite() && hz >= spec.min_hz && hz <= spec.max_hz) {
                    rate_ok = false;
                    let limit = if hz > spec.max_hz {
                        format!(
                            "more than actor \"{}\" can honour: at most {} Hz",
                            name.get_ref(),
                            spec.max_hz
                        )
                    } else {
                        format!(
                            "less than actor \"{}\" can honour: at least {} Hz",
                            name.get_ref(),
                            spec.min_hz
                        )
                    };
                    self.error(r.span(), format!("rate_hz = {hz} is {limit}"))
                        .hint = Some(format!("{} rate_hz counts {}", kind.name, spec.meaning));
                }
                hz
            }
        };
        let restart = s
            .restart
            .as_ref()
            .map_or(RestartPolicy::Permanent, |r| *r.get_ref());
        // A rate already reported as out of range is not held against the parameters too.
        let parse_rate = if rate_ok {
            rate_hz
        } else {
            kind.rate.as_ref().map_or(0.0, |r| r.default_hz)
        };
        let ctx = ParseContext {
            base_dir,
            rate_hz: parse_rate,
            simulated: Default::default(),
        };
        let table_span = s.params.as_ref().map_or(name.span(), |p| p.span());
        let rate_span = s.rate_hz.as_ref().map(|r| r.span());
        let mut params = Params::new(
            self.source,
            name.get_ref(),
            table_span,
            s.params.as_ref().map(|p| p.get_ref()),
            rate_span,
        );
        let config = (kind.parse)(&mut params, &ctx);
        let param_errors = params.finish();
        let ok = param_errors.is_empty();
        self.errors.extend(param_errors);
        let normalised: BTreeMap<&str, &toml::Value> = s
            .params
            .iter()
            .flat_map(|p| p.get_ref().iter())
            .map(|(k, v)| (k.get_ref().as_str(), v.get_ref()))
            .collect();
        let fingerprint = format!("{}|{}|{:?}|{:?}", kind.name, rate_hz, restart, normalised);
        match config {
            Some(config) if ok && rate_ok => Some(ActorSpec {
                name: name.get_ref().clone(),
                kind,
                rate_hz,
                restart,
                config,
                simulated: ctx.simulated.get(),
                fingerprint,
            }),
            _ => None,
        }
    }

    /// Splits `"actor.port"`; an error names what was expected.
    fn port_ref(&mut self, text: &Spanned<String>, end: &str) -> Option<PortRef> {
        match text.get_ref().split_once('.') {
            Some((a, p)) if !a.is_empty() && !p.is_empty() && !p.contains('.') => Some(PortRef {
                actor: a.to_string(),
                port: p.to_string(),
            }),
            _ => {
                self.error(
                    text.span(),
                    format!(
                        "edge {end} \"{}\" is not of the form \"actor.port\"",
                        text.get_ref()
                    ),
                );
                None
            }
        }
    }

    fn edges(
        &mut self,
        file: &PipelineFile,
        actors: &[(Range<usize>, ActorSpec)],
    ) -> Vec<(Range<usize>, EdgeSpec)> {
        let by_name: HashMap<&str, &ActorSpec> =
            actors.iter().map(|(_, a)| (a.name.as_str(), a)).collect();
        let declared: Vec<&str> = file.actor.keys().map(|k| k.get_ref().as_str()).collect();
        let mut seen: HashMap<(PortRef, PortRef), Range<usize>> = HashMap::new();
        let mut out = Vec::new();
        for edge in &file.edge {
            let e = edge.get_ref();
            let from = self.port_ref(&e.from, "from");
            let to = self.port_ref(&e.to, "to");
            let from_port = from
                .as_ref()
                .and_then(|r| self.resolve_port(r, &e.from, &by_name, &declared, true));
            let to_port = to
                .as_ref()
                .and_then(|r| self.resolve_port(r, &e.to, &by_name, &declared, false));
            let capacity = match &e.capacity {
                None => DEFAULT_CAPACITY,
                Some(c) => {
                    let n = *c.get_ref();
                    if n < 1 || n > MAX_CAPACITY as i64 {
                        self.error(
                            c.span(),
                            format!(
                                "edge capacity {n} is out of range: expected 1 to {MAX_CAPACITY}"
                            ),
                        );
                    }
                    n.clamp(1, MAX_CAPACITY as i64) as usize
                }
            };
            let policy = e
                .policy
                .as_ref()
                .map_or(OverflowPolicy::DropOldest, |p| *p.get_ref());
            let (Some(from), Some(to), Some(fk), Some(tk)) = (from, to, from_port, to_port) else {
                continue;
            };
            if fk != tk {
                self.error(
                    e.to.span(),
                    format!("edge connects output \"{from}\" ({fk}) to input \"{to}\" ({tk}): the types differ"),
                );
                continue;
            }
            if let Some(first) = seen.get(&(from.clone(), to.clone())) {
                let (line, _) = self.source.line_col(first.start);
                self.error(
                    edge.span(),
                    format!("edge {from} -> {to} is declared twice (first at line {line})"),
                );
                continue;
            }
            seen.insert((from.clone(), to.clone()), edge.span());
            out.push((
                edge.span(),
                EdgeSpec {
                    from,
                    to,
                    kind: fk,
                    capacity,
                    policy,
                },
            ));
        }
        out
    }

    fn resolve_port(
        &mut self,
        r: &PortRef,
        text: &Spanned<String>,
        by_name: &HashMap<&str, &ActorSpec>,
        declared: &[&str],
        output: bool,
    ) -> Option<crate::messages::MessageKind> {
        let Some(actor) = by_name.get(r.actor.as_str()) else {
            // An actor that failed its own checks was reported already.
            if !declared.contains(&r.actor.as_str()) {
                let hint = did_you_mean(&r.actor, declared.iter().copied());
                self.error(
                    text.span(),
                    format!("edge refers to unknown actor \"{}\"", r.actor),
                )
                .hint = hint;
            }
            return None;
        };
        let (ports, what) = if output {
            (actor.kind.outputs, "output")
        } else {
            (actor.kind.inputs, "input")
        };
        match ports.iter().find(|p| p.name == r.port) {
            Some(p) => Some(p.kind),
            None => {
                let names: Vec<&str> = ports.iter().map(|p| p.name).collect();
                let hint = did_you_mean(&r.port, names.iter().copied()).unwrap_or_else(|| {
                    if names.is_empty() {
                        format!("{} has no {what}s", actor.kind.name)
                    } else {
                        format!("{what}s of {}: {}", actor.kind.name, names.join(", "))
                    }
                });
                self.error(
                    text.span(),
                    format!(
                        "edge refers to unknown {what} \"{}\" of actor \"{}\" ({})",
                        r.port, r.actor, actor.kind.name
                    ),
                )
                .hint = Some(hint);
                None
            }
        }
    }

    fn required_inputs(&mut self, file: &PipelineFile, actors: &[(Range<usize>, ActorSpec)]) {
        for (_, a) in actors {
            for port in a.kind.inputs.iter().filter(|p| p.required) {
                // Any edge naming the input counts: if that edge is wrong, it was reported.
                let target = format!("{}.{}", a.name, port.name);
                if !file
                    .edge
                    .iter()
                    .any(|e| e.get_ref().to.get_ref() == &target)
                {
                    let span = actor_name_span(file, &a.name);
                    self.error(
                        span,
                        format!(
                            "input \"{}.{}\" ({}) is not connected",
                            a.name, port.name, port.kind
                        ),
                    )
                    .hint = Some(format!(
                        "{} cannot work without it: add an [[edge]] with to = \"{}.{}\"",
                        a.kind.name, a.name, port.name
                    ));
                }
            }
        }
    }

    fn rates_against_inputs(
        &mut self,
        file: &PipelineFile,
        actors: &[(Range<usize>, ActorSpec)],
        edges: &[(Range<usize>, EdgeSpec)],
    ) {
        let rate_of: HashMap<&str, f64> = actors
            .iter()
            .filter(|(_, a)| a.kind.rate.is_some())
            .map(|(_, a)| (a.name.as_str(), a.rate_hz))
            .collect();
        for (_, a) in actors {
            let Some(port) = a.kind.rate.as_ref().and_then(|r| r.bounded_by_input) else {
                continue;
            };
            for (_, e) in edges
                .iter()
                .filter(|(_, e)| e.to.actor == a.name && e.to.port == port)
            {
                let Some(&upstream) = rate_of.get(e.from.actor.as_str()) else {
                    continue;
                };
                if a.rate_hz > upstream + 1e-9 {
                    let span = file
                        .actor
                        .iter()
                        .find(|(k, _)| k.get_ref() == &a.name)
                        .and_then(|(_, s)| s.get_ref().rate_hz.as_ref().map(|r| r.span()))
                        .unwrap_or_else(|| actor_name_span(file, &a.name));
                    self.error(
                        span,
                        format!(
                            "actor \"{}\" cannot honour {} Hz: its input \"{port}\" comes from \"{}\" at {upstream} Hz",
                            a.name, a.rate_hz, e.from.actor
                        ),
                    )
                    .hint = Some(format!("set rate_hz to {upstream} or less"));
                }
            }
        }
    }

    /// Audio made at one sample rate and taken at another would be played or analysed at the
    /// wrong speed: both ends of an edge must agree where their configurations fix a rate.
    fn sample_rates(
        &mut self,
        actors: &[(Range<usize>, ActorSpec)],
        edges: &[(Range<usize>, EdgeSpec)],
    ) {
        let rate_of = |r: &PortRef| {
            let (_, a) = actors.iter().find(|(_, a)| a.name == r.actor)?;
            a.kind.sample_rate.and_then(|f| f(&a.config, &r.port))
        };
        for (span, e) in edges {
            let (Some(made), Some(taken)) = (rate_of(&e.from), rate_of(&e.to)) else {
                continue;
            };
            if made != taken {
                self.error(
                    span.clone(),
                    format!(
                        "edge {} -> {} carries {made} Hz audio to an input set to {taken} Hz",
                        e.from, e.to
                    ),
                )
                .hint = Some(format!(
                    "give \"{}\" and \"{}\" the same sample rate",
                    e.from.actor, e.to.actor
                ));
            }
        }
    }

    fn blocking_cycles(&mut self, edges: &[(Range<usize>, EdgeSpec)]) {
        let blocking: Vec<&(Range<usize>, EdgeSpec)> = edges
            .iter()
            .filter(|(_, e)| e.policy == OverflowPolicy::Block)
            .collect();
        let mut reported: HashSet<Vec<String>> = HashSet::new();
        for start in &blocking {
            // Depth-first search from this edge's target back to its source over blocking edges.
            let mut stack = vec![(
                start.1.to.actor.clone(),
                vec![start.1.from.actor.clone(), start.1.to.actor.clone()],
            )];
            let mut visited = HashSet::new();
            while let Some((node, path)) = stack.pop() {
                if node == start.1.from.actor {
                    let mut key = path.clone();
                    key.pop();
                    key.sort();
                    if reported.insert(key) {
                        self.error(
                            start.0.clone(),
                            format!("edges with policy \"block\" form a cycle ({}): full mailboxes would deadlock it", path.join(" -> ")),
                        )
                        .hint = Some("make one edge of the cycle drop_oldest or drop_newest".into());
                    }
                    continue;
                }
                if !visited.insert(node.clone()) {
                    continue;
                }
                for (_, next) in blocking.iter().filter(|(_, n)| n.from.actor == node) {
                    let mut p = path.clone();
                    p.push(next.to.actor.clone());
                    stack.push((next.to.actor.clone(), p));
                }
            }
        }
    }

    fn intensity(
        &mut self,
        max: &Option<Spanned<i64>>,
        within: &Option<Spanned<f64>>,
        default: Intensity,
    ) -> Intensity {
        let mut i = default;
        if let Some(m) = max {
            if *m.get_ref() < 0 || *m.get_ref() > 1000 {
                self.error(
                    m.span(),
                    format!(
                        "max_restarts = {} is out of range: expected 0 to 1000",
                        m.get_ref()
                    ),
                );
            } else {
                i.max_restarts = *m.get_ref() as u32;
            }
        }
        if let Some(w) = within {
            if !(w.get_ref().is_finite() && *w.get_ref() > 0.0) {
                self.error(
                    w.span(),
                    format!(
                        "within_s = {} must be a positive number of seconds",
                        w.get_ref()
                    ),
                );
            } else {
                i.within_s = *w.get_ref();
            }
        }
        i
    }

    fn groups(
        &mut self,
        file: &PipelineFile,
        actors: &[(Range<usize>, ActorSpec)],
    ) -> Vec<GroupSpec> {
        let (strategy, top) = match &file.supervisor {
            None => (Strategy::OneForOne, DEFAULT_INTENSITY),
            Some(s) => {
                let s = s.get_ref();
                let strategy = s
                    .strategy
                    .as_ref()
                    .map_or(Strategy::OneForOne, |x| *x.get_ref());
                (
                    strategy,
                    self.intensity(&s.max_restarts, &s.within_s, DEFAULT_INTENSITY),
                )
            }
        };
        let declared: Vec<&str> = file.actor.keys().map(|k| k.get_ref().as_str()).collect();
        let mut owner: HashMap<String, String> = HashMap::new();
        let mut groups = Vec::new();
        for g in &file.group {
            let g = g.get_ref();
            if g.name.get_ref() == "default"
                || groups
                    .iter()
                    .any(|x: &GroupSpec| &x.name == g.name.get_ref())
            {
                self.error(
                    g.name.span(),
                    format!("group name \"{}\" is taken", g.name.get_ref()),
                );
                continue;
            }
            let intensity = self.intensity(&g.max_restarts, &g.within_s, top);
            let mut members = Vec::new();
            for m in &g.members {
                if !declared.contains(&m.get_ref().as_str()) {
                    let hint = did_you_mean(m.get_ref(), declared.iter().copied());
                    self.error(
                        m.span(),
                        format!(
                            "group \"{}\" lists unknown actor \"{}\"",
                            g.name.get_ref(),
                            m.get_ref()
                        ),
                    )
                    .hint = hint;
                } else if let Some(other) =
                    owner.insert(m.get_ref().clone(), g.name.get_ref().clone())
                {
                    self.error(
                        m.span(),
                        format!("actor \"{}\" is already in group \"{other}\"", m.get_ref()),
                    );
                } else {
                    members.push(m.get_ref().clone());
                }
            }
            groups.push(GroupSpec {
                name: g.name.get_ref().clone(),
                strategy: *g.strategy.get_ref(),
                members,
                intensity,
            });
        }
        let rest: Vec<String> = actors
            .iter()
            .map(|(_, a)| a.name.clone())
            .filter(|n| !owner.contains_key(n))
            .collect();
        if !rest.is_empty() {
            groups.push(GroupSpec {
                name: "default".into(),
                strategy,
                members: rest,
                intensity: top,
            });
        }
        groups
    }

    fn faults(
        &mut self,
        file: &PipelineFile,
        actors: &[(Range<usize>, ActorSpec)],
    ) -> Vec<FaultSpec> {
        let mut out = Vec::new();
        for f in &file.fault {
            let f = f.get_ref();
            let name = f.actor.get_ref();
            if !actors.iter().any(|(_, a)| &a.name == name) {
                let hint = did_you_mean(name, actors.iter().map(|(_, a)| a.name.as_str()));
                self.error(
                    f.actor.span(),
                    format!("fault refers to unknown actor \"{name}\""),
                )
                .hint = hint;
                continue;
            }
            let at_s = *f.at_s.get_ref();
            if !(at_s.is_finite() && at_s >= 0.0) {
                self.error(
                    f.at_s.span(),
                    format!("fault at_s = {at_s} must be zero or more seconds"),
                );
                continue;
            }
            let kind = match (f.action.get_ref(), &f.duration_s) {
                (FaultAction::Stall, Some(d)) if d.get_ref().is_finite() && *d.get_ref() > 0.0 => {
                    FaultKind::Stall(Duration::from_secs_f64(*d.get_ref()))
                }
                (FaultAction::Stall, Some(d)) => {
                    self.error(
                        d.span(),
                        format!(
                            "duration_s = {} must be a positive number of seconds",
                            d.get_ref()
                        ),
                    );
                    continue;
                }
                (FaultAction::Stall, None) => {
                    self.error(
                        f.action.span(),
                        "a stall fault needs duration_s (how long the handler blocks)",
                    );
                    continue;
                }
                (_, Some(d)) => {
                    self.error(d.span(), "duration_s only applies to action = \"stall\"");
                    continue;
                }
                (FaultAction::Kill, None) => FaultKind::Kill,
                (FaultAction::Panic, None) => FaultKind::Panic,
            };
            out.push(FaultSpec {
                actor: name.clone(),
                at_s,
                kind,
            });
        }
        out
    }
}

fn actor_name_span(file: &PipelineFile, name: &str) -> Range<usize> {
    file.actor
        .keys()
        .find(|k| k.get_ref() == name)
        .map_or(0..0, |k| k.span())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn serde_messages_get_a_suggestion() {
        assert_eq!(
            misspelt("unknown field `capcity`, expected one of `from`, `to`, `capacity`, `policy`")
                .as_deref(),
            Some("did you mean \"capacity\"?")
        );
        assert_eq!(
            misspelt(
                "unknown variant `drop_olde`, expected one of `drop_oldest`, `drop_newest`, `block`"
            )
            .as_deref(),
            Some("did you mean \"drop_oldest\"?")
        );
        assert_eq!(
            misspelt("invalid type: integer `3`, expected a string"),
            None
        );
    }

    #[test]
    fn identifiers_are_lowercase_words() {
        assert!(is_identifier("vad"));
        assert!(is_identifier("mic_2"));
        assert!(!is_identifier("Vad"));
        assert!(!is_identifier("mic.audio"));
        assert!(!is_identifier("2mic"));
    }
}
