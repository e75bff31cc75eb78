//! Devices a run's environment provides in place of hardware, behind one typed interface.
//!
//! An actor whose file says `source = "sim"` (or `port = "sim"`) asks the [`Env`](super::Env)
//! for the provided device of its role: the microphones, the camera, the base's serial port, the
//! loudspeaker (`sink = "sim"`).
//! Whoever starts the run installs a [`ProvidedDevices`] (the simulated meeting does), so robot
//! code never knows what provides them, as ros2_control's controllers never know whether their
//! hardware component is real or a mock.

use super::behavior::SourceSender;
use super::simtime::SimTime;
use std::sync::Arc;
use std::thread::JoinHandle;

/// The serial port a provided base answers on.
pub enum BasePort {
    /// A device path to open like any serial port (a pseudo-terminal).
    Path(String),
    /// A port already open, on simulated time.
    Open(Box<dyn serialport::SerialPort>),
}

/// Why a provided device is not there.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    #[error(
        "{role} = \"sim\" needs a simulated meeting, and this run has none (give `avatar run` a --scenario, or use `avatar demo` / `avatar eval`)"
    )]
    NoneProvided { role: &'static str },
    #[error("the simulated meeting provides no {role}")]
    NotProvided { role: &'static str },
    #[error("the provided {role} failed to start: {message}")]
    Failed { role: &'static str, message: String },
}

/// A provided loudspeaker: it plays what it is given from the provided clock's present on, and
/// never blocks.
pub trait ProvidedSpeaker: Send + Sync {
    fn play(&self, samples: &[f32], sample_rate: u32) -> Result<(), String>;
}

pub trait ProvidedDevices: Send + Sync {
    /// Starts a thread that delivers the microphones' audio in blocks of `block_s`, stamped with
    /// the provided clock, from its current time on.
    fn spawn_microphones(
        &self,
        _block_s: f64,
        _sender: SourceSender,
    ) -> Result<JoinHandle<()>, DeviceError> {
        Err(DeviceError::NotProvided {
            role: "microphones",
        })
    }

    /// Starts a thread that delivers camera frames at `fps`.
    fn spawn_camera(
        &self,
        _fps: f64,
        _sender: SourceSender,
    ) -> Result<JoinHandle<()>, DeviceError> {
        Err(DeviceError::NotProvided { role: "camera" })
    }

    /// The serial port the base answers on.
    fn base_port(&self) -> Result<BasePort, DeviceError> {
        Err(DeviceError::NotProvided { role: "base" })
    }

    /// The robot's loudspeaker.
    fn loudspeaker(&self) -> Result<Arc<dyn ProvidedSpeaker>, DeviceError> {
        Err(DeviceError::NotProvided {
            role: "loudspeaker",
        })
    }

    /// The provided devices' clock, seconds: every capture time of the run is on it.
    fn now(&self) -> f64;

    /// The simulated time the devices run on, when the run's controller steps it.
    fn sim_time(&self) -> Option<Arc<SimTime>> {
        None
    }
}
