//! The simulated meeting room's devices: a clock, and a Kobuki base on a pseudo-terminal.

pub mod clock;
pub mod kobuki;
pub mod room;
