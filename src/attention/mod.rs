//! Attention cores: DOA clustering, the paper's rules, and the state model. Pure: timestamps in,
//! decisions out; no clock, no I/O, no actix.

pub mod cluster;
pub mod fsm;
pub mod rules;
