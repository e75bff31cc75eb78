//! Clusterer: groups DOAs by direction in the room frame, and says who is in each group.

use crate::attention::cluster::{ClusterConfig, Clusterer as Core};
use crate::messages::{Message, MessageKind};
use crate::pipeline::params::Params;
use crate::pipeline::spec::{ActorConfig, ActorSpec, KindSpec, ParseContext, PortSpec};
use crate::runtime::ActorKind;
use crate::runtime::behavior::{Behavior, Outbox};
use std::sync::Arc;

pub const KIND: ActorKind = ActorKind {
    spec: KindSpec {
        name: "clusterer",
        summary: "online clustering of DOAs in the room frame",
        inputs: &[PortSpec {
            name: "doa",
            kind: MessageKind::Doa,
            required: true,
        }],
        outputs: &[PortSpec {
            name: "clustered",
            kind: MessageKind::ClusteredDoa,
            required: false,
        }],
        rate: None,
        parse,
        sample_rate: None,
    },
    build,
};

fn parse(p: &mut Params<'_>, _ctx: &ParseContext<'_>) -> Option<ActorConfig> {
    let d = ClusterConfig::default();
    Some(Arc::new(ClusterConfig {
        radius_deg: p.or("radius_deg", d.radius_deg),
        forget_s: p.or("forget_s", d.forget_s),
        person_gap_deg: p.or("person_gap_deg", d.person_gap_deg),
    }))
}

fn build(spec: &ActorSpec) -> Result<Box<dyn Behavior>, String> {
    Ok(Box::new(Clusterer(Core::new(
        *spec.config::<ClusterConfig>(),
    ))))
}

pub struct Clusterer(Core);

impl Behavior for Clusterer {
    fn handle(&mut self, msg: Message, out: &mut Outbox<'_>) -> Result<(), String> {
        if let Message::Doa(doa) = msg {
            out.send(Message::ClusteredDoa(Box::new(self.0.cluster(&doa))));
        }
        Ok(())
    }
}
