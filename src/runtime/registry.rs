//! The actor kinds a run can start, handed to the runtime by its caller.
//!
//! An [`ActorKind`] pairs what the validator knows of a kind ([`KindSpec`]: ports, rates,
//! parameters) with how to build a fresh [`Behavior`] for it. A [`Registry`] is a list of them:
//! the binary hands in the robot's (`actors::REGISTRY`), tests may hand in their own, and the
//! runtime itself names no actor.

use super::behavior::Behavior;
use crate::pipeline::{ActorSpec, Diagnostics, KindSpec, PipelineSpec, SourceText};
use std::path::Path;

/// Builds a fresh behavior from a validated actor section: for the first start and every restart.
pub type BuildFn = fn(&ActorSpec) -> Result<Box<dyn Behavior>, String>;

pub struct ActorKind {
    pub spec: KindSpec,
    pub build: BuildFn,
}

#[derive(Clone, Copy)]
pub struct Registry(&'static [ActorKind]);

impl Registry {
    pub const fn new(kinds: &'static [ActorKind]) -> Self {
        Registry(kinds)
    }

    /// What the validator needs of every kind.
    pub fn kinds(&self) -> Vec<&'static KindSpec> {
        self.0.iter().map(|k| &k.spec).collect()
    }

    /// Reads and validates a pipeline file against these kinds.
    pub fn load(&self, path: &Path) -> Result<PipelineSpec, Diagnostics> {
        crate::pipeline::load(path, &self.kinds())
    }

    /// Validates pipeline text against these kinds.
    pub fn parse(&self, source: &SourceText) -> Result<PipelineSpec, Diagnostics> {
        crate::pipeline::parse(source, &self.kinds())
    }

    /// A fresh behavior for `spec`; an error is the actor's crash.
    pub fn build(&self, spec: &ActorSpec) -> Result<Box<dyn Behavior>, String> {
        let kind = self
            .0
            .iter()
            .find(|k| k.spec.name == spec.kind.name)
            .ok_or_else(|| format!("kind \"{}\" is not in this run's registry", spec.kind.name))?;
        (kind.build)(spec)
    }
}
