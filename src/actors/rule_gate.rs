//! RuleGate: the paper's rules turn clustered DOAs into qualified DOAs (or reject them).
//! Every decision is a `qualified_doa` event with its rule, qualified or not.

use crate::attention::rules::{RuleConfig, RuleGate as Core};
use crate::messages::events::EventKind;
use crate::messages::{Message, MessageKind};
use crate::pipeline::params::Params;
use crate::pipeline::spec::{ActorConfig, ActorSpec, KindSpec, ParseContext, PortSpec};
use crate::runtime::ActorKind;
use crate::runtime::behavior::{Behavior, Outbox};
use std::sync::Arc;

pub const KIND: ActorKind = ActorKind {
    spec: KindSpec {
        name: "rule_gate",
        summary: "rules 1-4: which DOAs qualify a turn, and to where",
        inputs: &[PortSpec {
            name: "clustered",
            kind: MessageKind::ClusteredDoa,
            required: true,
        }],
        outputs: &[PortSpec {
            name: "qualified",
            kind: MessageKind::QualifiedDoa,
            required: false,
        }],
        rate: None,
        parse,
        sample_rate: None,
    },
    build,
};

fn parse(p: &mut Params<'_>, _ctx: &ParseContext<'_>) -> Option<ActorConfig> {
    let d = RuleConfig::default();
    Some(Arc::new(RuleConfig {
        min_turn_deg: p.or("min_turn_deg", d.min_turn_deg),
        gap_s: p.or("gap_s", d.gap_s),
        min_confidence: p.or("min_confidence", d.min_confidence),
        fit_spread_deg: p.or("fit_spread_deg", d.fit_spread_deg),
    }))
}

fn build(spec: &ActorSpec) -> Result<Box<dyn Behavior>, String> {
    Ok(Box::new(RuleGate(Core::new(*spec.config::<RuleConfig>()))))
}

pub struct RuleGate(Core);

impl Behavior for RuleGate {
    fn handle(&mut self, msg: Message, out: &mut Outbox<'_>) -> Result<(), String> {
        let Message::ClusteredDoa(c) = msg else {
            return Ok(());
        };
        let r = self.0.handle_doa(&c);
        out.event(
            c.doa.t,
            EventKind::QualifiedDoa {
                rule: r.verdict,
                qualified: r.qualified.is_some(),
                kind: r.qualified.map(|q| q.kind),
                doa_deg: c.doa.room_azimuth_deg,
                aim_deg: r.aim_deg,
                cluster: c.cluster.id,
                people: c.cluster.people,
                speech_activity: c.doa.speech_activity,
            },
        );
        if let Some(q) = r.qualified {
            out.send(Message::QualifiedDoa(Box::new(q)));
        }
        Ok(())
    }
}
