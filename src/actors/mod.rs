//! Actor shells, one file per actor: each is a [`crate::runtime::behavior::Behavior`] over a
//! pure core, plus its registry entry ([`KindSpec`]): ports, rates, parameters.

pub mod base_driver;
pub mod mic_capture;

use crate::pipeline::spec::KindSpec;

/// Every actor kind a pipeline file may name.
pub static KINDS: &[KindSpec] = &[mic_capture::KIND, base_driver::KIND];
