//! `avatar`: the onboard runtime of a telepresence robot that attends a meeting for someone.
//!
//! The pipeline of supervised actors (see `ARCHITECTURE.md`) is declared in a pipeline file
//! (`pipeline`), started and supervised by `runtime`, and made of actor shells (`actors`) over
//! pure cores (`audio`, `attention`, `vision`, `base`). `sim` holds the simulated meeting room.

pub mod actors;
pub mod angles;
pub mod attention;
pub mod audio;
pub mod base;
pub mod bench;
pub mod eval;
pub mod fixtures;
pub mod messages;
pub mod pipeline;
pub mod runtime;
pub mod sim;
pub mod station;
pub mod vision;
