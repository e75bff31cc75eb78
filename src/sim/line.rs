//! An in-process serial line on simulated time, between a simulated base and the real driver.
//!
//! In a simulated meeting the driver's `SerialLink` gets a [`SimPort`], an ordinary
//! `serialport::SerialPort`, instead of a pseudo-terminal: the same Kobuki bytes go both ways,
//! but a read waits for simulated time, not the wall clock, and the controller can tell when the
//! reader has taken everything it was sent (the reader is a simulated-time participant that
//! counts as busy from the moment bytes arrive until it waits again). A pseudo-terminal's kernel
//! buffers would hide that, and simulated time could move on under bytes still in flight.

use crate::runtime::simtime::{Participant, SimTime, Woken};
use serialport::{ClearBuffer, DataBits, FlowControl, Parity, SerialPort, StopBits};
use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

/// The read timeout a port starts with (the link sets its own).
const DEFAULT_TIMEOUT: Duration = Duration::from_millis(10);

pub struct SimLine {
    time: Arc<SimTime>,
    to_base: Mutex<Vec<u8>>,
    to_driver: Mutex<VecDeque<u8>>,
    /// The driver's reading handles, told when bytes arrive.
    readers: Mutex<Vec<Weak<Participant>>>,
    hung_up: std::sync::atomic::AtomicBool,
}

impl SimLine {
    pub fn new(time: Arc<SimTime>) -> SimLine {
        SimLine {
            time,
            to_base: Mutex::new(Vec::new()),
            to_driver: Mutex::new(VecDeque::new()),
            readers: Mutex::new(Vec::new()),
            hung_up: Default::default(),
        }
    }

    /// A handle for the driver, as a serial port.
    pub fn driver_end(self: &Arc<Self>) -> Box<dyn SerialPort> {
        Box::new(SimPort {
            line: self.clone(),
            reader: Mutex::new(None),
            timeout: DEFAULT_TIMEOUT,
        })
    }

    /// What the driver wrote since the last call.
    pub fn take_from_driver(&self) -> Vec<u8> {
        std::mem::take(&mut *self.to_base.lock().unwrap_or_else(|e| e.into_inner()))
    }

    /// Bytes to the driver; its readers count as busy until they have taken them.
    pub fn send_to_driver(&self, bytes: &[u8]) {
        self.to_driver
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .extend(bytes);
        let mut readers = self.readers.lock().unwrap_or_else(|e| e.into_inner());
        readers.retain(|r| r.strong_count() > 0);
        for r in readers.iter().filter_map(Weak::upgrade) {
            r.give_input();
        }
    }

    /// The base is gone: the driver's reads and writes fail from now on.
    pub fn hang_up(&self) {
        self.hung_up
            .store(true, std::sync::atomic::Ordering::Release);
        for r in self
            .readers
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .iter()
            .filter_map(Weak::upgrade)
        {
            r.give_input();
        }
    }

    fn is_hung_up(&self) -> bool {
        self.hung_up.load(std::sync::atomic::Ordering::Acquire)
    }

    fn new_reader(&self) -> Arc<Participant> {
        let p = Arc::new(self.time.join_waiting_for_input("kobuki-line"));
        self.readers
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(Arc::downgrade(&p));
        p
    }
}

/// The driver's handle of a [`SimLine`].
pub struct SimPort {
    line: Arc<SimLine>,
    /// Made at the first read, or at once for a clone (a clone is how a reader thread gets
    /// its handle, before the thread runs).
    reader: Mutex<Option<Arc<Participant>>>,
    timeout: Duration,
}

fn hung_up() -> io::Error {
    io::Error::new(io::ErrorKind::BrokenPipe, "the simulated base hung up")
}

impl Read for SimPort {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let reader = self
            .reader
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get_or_insert_with(|| self.line.new_reader())
            .clone();
        loop {
            {
                let mut q = self
                    .line
                    .to_driver
                    .lock()
                    .unwrap_or_else(|e| e.into_inner());
                if !q.is_empty() {
                    let n = buf.len().min(q.len());
                    for (slot, byte) in buf.iter_mut().zip(q.drain(..n)) {
                        *slot = byte;
                    }
                    return Ok(n);
                }
            }
            if self.line.is_hung_up() {
                return Err(hung_up());
            }
            let deadline = reader.now() + self.timeout.as_secs_f64();
            match reader.wait_input(deadline, &|| false) {
                Woken::Input => {}
                Woken::Deadline => {
                    return Err(io::Error::new(io::ErrorKind::TimedOut, "no bytes"));
                }
                Woken::Ended => return Err(hung_up()),
            }
        }
    }
}

impl Write for SimPort {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.line.is_hung_up() {
            return Err(hung_up());
        }
        self.line
            .to_base
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .extend_from_slice(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// A line in memory has no baud rate, parity or modem lines: settings are accepted and kept
/// as a real port would report them.
impl SerialPort for SimPort {
    fn name(&self) -> Option<String> {
        Some("sim".into())
    }
    fn baud_rate(&self) -> serialport::Result<u32> {
        Ok(crate::base::link::BAUD)
    }
    fn data_bits(&self) -> serialport::Result<DataBits> {
        Ok(DataBits::Eight)
    }
    fn flow_control(&self) -> serialport::Result<FlowControl> {
        Ok(FlowControl::None)
    }
    fn parity(&self) -> serialport::Result<Parity> {
        Ok(Parity::None)
    }
    fn stop_bits(&self) -> serialport::Result<StopBits> {
        Ok(StopBits::One)
    }
    fn timeout(&self) -> Duration {
        self.timeout
    }
    fn set_baud_rate(&mut self, _: u32) -> serialport::Result<()> {
        Ok(())
    }
    fn set_data_bits(&mut self, _: DataBits) -> serialport::Result<()> {
        Ok(())
    }
    fn set_flow_control(&mut self, _: FlowControl) -> serialport::Result<()> {
        Ok(())
    }
    fn set_parity(&mut self, _: Parity) -> serialport::Result<()> {
        Ok(())
    }
    fn set_stop_bits(&mut self, _: StopBits) -> serialport::Result<()> {
        Ok(())
    }
    fn set_timeout(&mut self, timeout: Duration) -> serialport::Result<()> {
        self.timeout = timeout;
        Ok(())
    }
    fn write_request_to_send(&mut self, _: bool) -> serialport::Result<()> {
        Ok(())
    }
    fn write_data_terminal_ready(&mut self, _: bool) -> serialport::Result<()> {
        Ok(())
    }
    fn read_clear_to_send(&mut self) -> serialport::Result<bool> {
        Ok(true)
    }
    fn read_data_set_ready(&mut self) -> serialport::Result<bool> {
        Ok(true)
    }
    fn read_ring_indicator(&mut self) -> serialport::Result<bool> {
        Ok(false)
    }
    fn read_carrier_detect(&mut self) -> serialport::Result<bool> {
        Ok(!self.line.is_hung_up())
    }
    fn bytes_to_read(&self) -> serialport::Result<u32> {
        Ok(self
            .line
            .to_driver
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .len() as u32)
    }
    fn bytes_to_write(&self) -> serialport::Result<u32> {
        Ok(0)
    }
    fn clear(&self, which: ClearBuffer) -> serialport::Result<()> {
        if matches!(which, ClearBuffer::Input | ClearBuffer::All) {
            self.line
                .to_driver
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .clear();
        }
        Ok(())
    }
    fn try_clone(&self) -> serialport::Result<Box<dyn SerialPort>> {
        Ok(Box::new(SimPort {
            line: self.line.clone(),
            reader: Mutex::new(Some(self.line.new_reader())),
            timeout: self.timeout,
        }))
    }
    fn set_break(&self) -> serialport::Result<()> {
        Ok(())
    }
    fn clear_break(&self) -> serialport::Result<()> {
        Ok(())
    }
}
