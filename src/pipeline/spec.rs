//! The validated pipeline: what the runtime starts, every reference resolved.
//!
//! [`KindSpec`] describes an actor kind to the validator: its ports, the rates it can honour, and
//! how to read its parameters (the runtime's registry pairs it with how to build the actor). A
//! [`PipelineSpec`] only exists once the second pass (`validate`) has accepted a file, so the
//! runtime never meets a dangling name.

use super::params::Params;
use super::schema::{OverflowPolicy, RestartPolicy, Strategy};
use crate::messages::MessageKind;
use std::any::Any;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

/// A kind's typed configuration, produced by its `parse` and read back by its `build`.
pub type ActorConfig = Arc<dyn Any + Send + Sync>;

pub struct PortSpec {
    pub name: &'static str,
    pub kind: MessageKind,
    /// The actor cannot work unless an edge feeds this input.
    pub required: bool,
}

/// Rates an actor can honour. `rate_hz` means what `meaning` says (audio blocks per second,
/// frames per second, ...).
pub struct RateSpec {
    pub default_hz: f64,
    pub min_hz: f64,
    pub max_hz: f64,
    pub meaning: &'static str,
    /// The actor processes what this input brings, so it cannot run faster than its producer.
    pub bounded_by_input: Option<&'static str>,
}

/// What the parameter reader of a kind may know besides the parameters.
pub struct ParseContext<'a> {
    /// Directory of the pipeline file: relative paths in parameters are relative to it.
    pub base_dir: &'a Path,
    /// The actor's rate (0 for event-driven kinds).
    pub rate_hz: f64,
    /// Set by a kind whose parameters ask for a simulated device (`source = "sim"`).
    pub simulated: std::cell::Cell<Option<SimulatedDevice>>,
}

/// A device a simulation provides in place of hardware.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimulatedDevice {
    /// The microphones or the camera: what they capture is a simulated meeting.
    Capture,
    /// The base alone: a simulated Kobuki, which needs no meeting.
    Base,
}

impl ParseContext<'_> {
    /// The actor needs this device from a simulation: the run must provide it.
    pub fn uses_simulated(&self, device: SimulatedDevice) {
        self.simulated.set(Some(device));
    }

    pub fn resolve(&self, path: &str) -> PathBuf {
        let p = Path::new(path);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }
}

pub struct KindSpec {
    pub name: &'static str,
    pub summary: &'static str,
    pub inputs: &'static [PortSpec],
    pub outputs: &'static [PortSpec],
    /// `None` for actors that handle each message as it comes (no `rate_hz`).
    pub rate: Option<RateSpec>,
    /// Reads the `params` table; `None` when an error was reported through `Params`.
    pub parse: fn(&mut Params<'_>, &ParseContext<'_>) -> Option<ActorConfig>,
    /// The sample rate of the audio a port (by name) takes or makes, where the actor's
    /// configuration fixes it: the validator checks that the two ends of an edge agree.
    pub sample_rate: Option<fn(&ActorConfig, &str) -> Option<u32>>,
}

impl KindSpec {
    pub fn input(&self, name: &str) -> Option<&PortSpec> {
        self.inputs.iter().find(|p| p.name == name)
    }

    pub fn output(&self, name: &str) -> Option<&PortSpec> {
        self.outputs.iter().find(|p| p.name == name)
    }
}

impl fmt::Debug for KindSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name)
    }
}

#[derive(Clone)]
pub struct ActorSpec {
    pub name: String,
    pub kind: &'static KindSpec,
    pub rate_hz: f64,
    pub restart: RestartPolicy,
    pub config: ActorConfig,
    /// The actor reads or drives a device a simulation provides.
    pub simulated: Option<SimulatedDevice>,
    /// Everything the file said about the actor, normalised: reload restarts an actor only when
    /// this changes.
    pub fingerprint: String,
}

impl ActorSpec {
    /// The typed configuration `kind.parse` made.
    pub fn config<T: 'static>(&self) -> &T {
        self.config.downcast_ref::<T>().unwrap_or_else(|| {
            panic!(
                "actor {}: configuration of the wrong type for kind {}",
                self.name, self.kind.name
            )
        })
    }
}

impl fmt::Debug for ActorSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ({}, {} Hz, {:?})",
            self.name, self.kind.name, self.rate_hz, self.restart
        )
    }
}

#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct PortRef {
    pub actor: String,
    pub port: String,
}

impl fmt::Display for PortRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.actor, self.port)
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct EdgeSpec {
    pub from: PortRef,
    pub to: PortRef,
    pub kind: MessageKind,
    pub capacity: usize,
    pub policy: OverflowPolicy,
}

impl EdgeSpec {
    pub fn name(&self) -> String {
        format!("{} -> {}", self.from, self.to)
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FaultKind {
    Kill,
    Panic,
    Stall(Duration),
}

/// A fault to inject into `actor` once the pipeline's capture time reaches `at_s`.
#[derive(Clone, Debug, PartialEq)]
pub struct FaultSpec {
    pub actor: String,
    pub at_s: f64,
    pub kind: FaultKind,
}

impl fmt::Display for FaultSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.kind {
            FaultKind::Kill => write!(f, "kill:{}@{}s", self.actor, self.at_s),
            FaultKind::Panic => write!(f, "panic:{}@{}s", self.actor, self.at_s),
            FaultKind::Stall(d) => write!(
                f,
                "stall:{}@{}s+{}s",
                self.actor,
                self.at_s,
                d.as_secs_f64()
            ),
        }
    }
}

/// Reads `kill:NAME@T`, `panic:NAME@T` or `stall:NAME@T+D` (seconds, an `s` suffix allowed).
pub fn parse_fault_arg(arg: &str) -> Result<FaultSpec, String> {
    let expected =
        "expected kill:ACTOR@SECONDS, panic:ACTOR@SECONDS or stall:ACTOR@SECONDS+SECONDS";
    let (action, rest) = arg
        .split_once(':')
        .ok_or_else(|| format!("fault \"{arg}\": {expected}"))?;
    let (actor, when) = rest
        .split_once('@')
        .ok_or_else(|| format!("fault \"{arg}\": {expected}"))?;
    let seconds = |s: &str| -> Result<f64, String> {
        let v: f64 = s
            .trim_end_matches('s')
            .parse()
            .map_err(|_| format!("fault \"{arg}\": \"{s}\" is not a number of seconds"))?;
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(format!(
                "fault \"{arg}\": \"{s}\" must be zero or more seconds"
            ))
        }
    };
    if actor.is_empty() {
        return Err(format!("fault \"{arg}\": {expected}"));
    }
    let (at_s, kind) = match action {
        "kill" => (seconds(when)?, FaultKind::Kill),
        "panic" => (seconds(when)?, FaultKind::Panic),
        "stall" => {
            let (t, d) = when.split_once('+').ok_or_else(|| {
                format!("fault \"{arg}\": a stall needs a duration, as in stall:{actor}@{when}+2s")
            })?;
            (
                seconds(t)?,
                FaultKind::Stall(Duration::from_secs_f64(seconds(d)?)),
            )
        }
        other => {
            return Err(format!(
                "fault \"{arg}\": unknown action \"{other}\"; {expected}"
            ));
        }
    };
    Ok(FaultSpec {
        actor: actor.to_string(),
        at_s,
        kind,
    })
}

/// At most `max_restarts` restarts within `within_s` seconds; one more escalates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intensity {
    pub max_restarts: u32,
    pub within_s: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct GroupSpec {
    pub name: String,
    pub strategy: Strategy,
    /// Start order; rest_for_one restarts the members after the one that crashed.
    pub members: Vec<String>,
    pub intensity: Intensity,
}

/// A validated pipeline file.
#[derive(Clone, Debug)]
pub struct PipelineSpec {
    pub path: PathBuf,
    /// In file order, which is the start order.
    pub actors: Vec<ActorSpec>,
    pub edges: Vec<EdgeSpec>,
    /// Every actor is in exactly one group; ungrouped actors form the group "default".
    pub groups: Vec<GroupSpec>,
    pub faults: Vec<FaultSpec>,
}

impl PipelineSpec {
    pub fn actor(&self, name: &str) -> Option<&ActorSpec> {
        self.actors.iter().find(|a| a.name == name)
    }

    /// The same pipeline without the actors of `kind`, their edges, group places and faults;
    /// their names. Valid as long as no other actor requires an input only they feed.
    pub fn without_kind(&mut self, kind: &str) -> Vec<String> {
        let gone: Vec<String> = self
            .actors
            .iter()
            .filter(|a| a.kind.name == kind)
            .map(|a| a.name.clone())
            .collect();
        let kept = |name: &String| !gone.contains(name);
        self.actors.retain(|a| kept(&a.name));
        self.edges
            .retain(|e| kept(&e.from.actor) && kept(&e.to.actor));
        for g in &mut self.groups {
            g.members.retain(kept);
        }
        self.groups.retain(|g| !g.members.is_empty());
        self.faults.retain(|f| kept(&f.actor));
        gone
    }

    /// The simulated device the run needs most: a meeting to capture, or only a base.
    pub fn simulated(&self) -> Option<SimulatedDevice> {
        let needs = |d| self.actors.iter().any(|a| a.simulated == Some(d));
        [SimulatedDevice::Capture, SimulatedDevice::Base]
            .into_iter()
            .find(|&d| needs(d))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_arguments_read_as_the_cli_documents() {
        let check = |arg: &str, actor: &str, at_s: f64, kind: FaultKind| {
            assert_eq!(
                parse_fault_arg(arg).unwrap(),
                FaultSpec {
                    actor: actor.into(),
                    at_s,
                    kind
                },
                "{arg}"
            )
        };
        check("kill:tdoa@5s", "tdoa", 5.0, FaultKind::Kill);
        check("panic:vad@7.5s", "vad", 7.5, FaultKind::Panic);
        check("panic:vad@7.5", "vad", 7.5, FaultKind::Panic);
        check(
            "stall:vad@3s+2.5s",
            "vad",
            3.0,
            FaultKind::Stall(Duration::from_millis(2500)),
        );
    }

    #[test]
    fn malformed_fault_arguments_say_what_was_expected() {
        for (arg, needle) in [
            ("kill-tdoa@5s", "expected kill:ACTOR@SECONDS"),
            ("kill:tdoa", "expected kill:ACTOR@SECONDS"),
            ("kill:tdoa@soon", "\"soon\" is not a number of seconds"),
            ("stall:vad@3s", "a stall needs a duration"),
            ("freeze:vad@3s", "unknown action \"freeze\""),
            ("kill:vad@-1s", "must be zero or more seconds"),
        ] {
            let err = parse_fault_arg(arg).unwrap_err();
            assert!(err.contains(needle), "{arg}: {err}");
        }
    }
}
