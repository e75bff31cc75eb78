//! Actor shells, one file per actor: each is a [`crate::runtime::behavior::Behavior`] over a
//! pure core, plus its registry entry (a [`crate::runtime::ActorKind`]: ports, rates, parameters, and how to
//! build it). [`REGISTRY`] is every kind a pipeline file may name; the binary hands it to the
//! runtime.

pub mod attention_fsm;
pub mod base_driver;
pub mod camera_capture;
pub mod clusterer;
pub mod face_detector;
pub mod lip_detector;
pub mod loudspeaker;
pub mod mic_capture;
pub mod remote_station;
pub mod rule_gate;
pub mod tdoa;
pub mod vad;

use crate::runtime::Registry;

/// Every actor kind a pipeline file may name.
pub static REGISTRY: Registry = Registry::new(&[
    mic_capture::KIND,
    vad::KIND,
    tdoa::KIND,
    clusterer::KIND,
    rule_gate::KIND,
    camera_capture::KIND,
    face_detector::KIND,
    lip_detector::KIND,
    attention_fsm::KIND,
    base_driver::KIND,
    remote_station::KIND,
    loudspeaker::KIND,
]);
