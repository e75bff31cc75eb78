//! The simulated meeting room: scenarios, room acoustics, and the devices the pipeline drives in
//! it (microphones, a Kobuki base on a pseudo-terminal), all on one simulated clock.

pub mod audio;
pub mod clock;
pub mod generate;
pub mod kobuki;
pub mod line;
pub mod room;
pub mod scenario;
pub mod sounds;
pub mod video;
pub mod world;
