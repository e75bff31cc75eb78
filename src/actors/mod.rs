//! Actor shells, one file per actor: each is a [`crate::runtime::behavior::Behavior`] over a
//! pure core, plus its registry entry ([`KindSpec`]): ports, rates, parameters.

pub mod attention_fsm;
pub mod base_driver;
pub mod camera_capture;
pub mod clusterer;
pub mod face_detector;
pub mod lip_detector;
pub mod mic_capture;
pub mod rule_gate;
pub mod tdoa;
pub mod vad;

use crate::pipeline::spec::KindSpec;

/// Every actor kind a pipeline file may name.
pub static KINDS: &[KindSpec] = &[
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
];
