//! The pipeline file as written: strict serde types, every name kept with its position.
//!
//! This is the first pass. It only checks the shape of the file (no unknown keys, right value
//! types); what the names refer to is checked by `validate`. Example:
//!
//! ```toml
//! [supervisor]
//! strategy = "one_for_one"
//! max_restarts = 3
//! within_s = 10.0
//!
//! [actor.vad]
//! kind = "vad"
//! rate_hz = 50
//! restart = "permanent"
//! [actor.vad.params]
//! hangover_s = 0.3
//!
//! [[edge]]
//! from = "mic.audio"
//! to = "vad.audio"
//! capacity = 16
//! policy = "drop_oldest"
//!
//! [[fault]]
//! action = "kill"
//! actor = "vad"
//! at_s = 5.0
//! ```

use serde::Deserialize;
use std::collections::BTreeMap;
use toml::Spanned;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineFile {
    #[serde(default)]
    pub supervisor: Option<Spanned<SupervisorSection>>,
    #[serde(default)]
    pub group: Vec<Spanned<GroupSection>>,
    #[serde(default)]
    pub actor: BTreeMap<Spanned<String>, Spanned<ActorSection>>,
    #[serde(default)]
    pub edge: Vec<Spanned<EdgeSection>>,
    #[serde(default)]
    pub fault: Vec<Spanned<FaultSection>>,
}

/// Restart intensity and strategy for actors that are in no `[[group]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorSection {
    pub strategy: Option<Spanned<Strategy>>,
    pub max_restarts: Option<Spanned<i64>>,
    pub within_s: Option<Spanned<f64>>,
}

/// A supervision group; `members` in start order (rest_for_one restarts the ones after).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroupSection {
    pub name: Spanned<String>,
    pub strategy: Spanned<Strategy>,
    pub members: Vec<Spanned<String>>,
    pub max_restarts: Option<Spanned<i64>>,
    pub within_s: Option<Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActorSection {
    pub kind: Spanned<String>,
    pub rate_hz: Option<Spanned<f64>>,
    pub restart: Option<Spanned<RestartPolicy>>,
    #[serde(default)]
    pub params: Option<Spanned<BTreeMap<Spanned<String>, Spanned<toml::Value>>>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EdgeSection {
    pub from: Spanned<String>,
    pub to: Spanned<String>,
    pub capacity: Option<Spanned<i64>>,
    pub policy: Option<Spanned<OverflowPolicy>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSection {
    pub action: Spanned<FaultAction>,
    pub actor: Spanned<String>,
    pub at_s: Spanned<f64>,
    pub duration_s: Option<Spanned<f64>>,
}

/// Erlang/OTP restart policies.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RestartPolicy {
    /// Always restarted.
    #[default]
    Permanent,
    /// Restarted only after a crash, not after a normal stop.
    Transient,
    /// Never restarted.
    Temporary,
}

#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Strategy {
    /// Restart only the actor that crashed.
    #[default]
    OneForOne,
    /// Restart the crashed actor and every group member after it.
    RestForOne,
}

#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OverflowPolicy {
    /// A full mailbox evicts its oldest message to take the new one.
    #[default]
    DropOldest,
    /// A full mailbox refuses the new message.
    DropNewest,
    /// The sender waits for room.
    Block,
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultAction {
    Kill,
    Panic,
    Stall,
}
