//! Register-level emulator of the PixArt sensor, an `embedded_hal::i2c::I2c` device.
//!
//! It behaves as the driver sees the chip: writes go to auto-incrementing registers, a
//! one-byte write sets the read pointer, data reads are all `0xFF` (or, as the sources
//! leave open, `0x00`: [`MockPixArtHandle::set_unconfigured_fill`]) until CONTROL holds
//! `0x08`, the MODE register selects basic/extended/full output, and reads from 0x36 start
//! with a header byte. Configuration registers read back as written, or — for a chip whose
//! registers are write-only, which the sources do not rule out — as zeros. A [`MockPixArtHandle`] lets a test or the simulator set the blobs
//! and inject faults while the driver owns the bus.

use std::sync::{Arc, Mutex, MutexGuard};

use embedded_hal::i2c::{ErrorKind, ErrorType, I2c, NoAcknowledgeSource, Operation};

use super::pixart::{encode_extended, Register, ADDRESS, CONTROL_RUN};
use super::Blob;

#[derive(Debug)]
struct State {
    registers: [u8; 256],
    pointer: u8,
    blobs: [Option<Blob>; 4],
    /// Blobs before the last update, for torn reads.
    previous_blobs: [Option<Blob>; 4],
    nack_transactions: u32,
    bus_error_transactions: u32,
    torn_reads: u32,
    stuck: bool,
    transactions: u64,
    /// What data reads give while the sensor is not running.
    unconfigured_fill: u8,
    write_only_registers: bool,
}

impl Default for State {
    fn default() -> Self {
        State {
            registers: [0; 256],
            pointer: 0,
            blobs: [None; 4],
            previous_blobs: [None; 4],
            nack_transactions: 0,
            bus_error_transactions: 0,
            torn_reads: 0,
            stuck: false,
            transactions: 0,
            unconfigured_fill: 0xFF,
            write_only_registers: false,
        }
    }
}

impl State {
    /// Object data as the sensor lays it out for the current mode.
    fn data(&self, blobs: &[Option<Blob>; 4]) -> Vec<u8> {
        if self.registers[Register::CONTROL as usize] != CONTROL_RUN {
            return vec![self.unconfigured_fill; 36];
        }
        match self.registers[Register::MODE as usize] & 0x0F {
            0x01 => {
                let mut out = Vec::with_capacity(10);
                for pair in blobs.chunks(2) {
                    let rec = |b: &Option<Blob>| b.map(|b| (b.u_px, b.v_px)).unwrap_or((1023, 1023));
                    let (x1, y1) = rec(&pair[0]);
                    let (x2, y2) = rec(&pair[1]);
                    out.push((x1 & 0xFF) as u8);
                    out.push((y1 & 0xFF) as u8);
                    out.push(
                        (((y1 >> 8) as u8 & 3) << 6)
                            | (((x1 >> 8) as u8 & 3) << 4)
                            | (((y2 >> 8) as u8 & 3) << 2)
                            | ((x2 >> 8) as u8 & 3),
                    );
                    out.push((x2 & 0xFF) as u8);
                    out.push((y2 & 0xFF) as u8);
                }
                out
            }
            0x05 => {
                let ext = encode_extended(blobs);
                let mut out = Vec::with_capacity(36);
                for (i, rec) in ext.chunks(3).enumerate() {
                    out.extend_from_slice(rec);
                    if blobs[i].is_some() {
                        out.extend_from_slice(&[0, 0, 0x7F, 0x5F, 0, 0x80]);
                    } else {
                        out.extend_from_slice(&[0xFF; 6]);
                    }
                }
                out
            }
            _ => encode_extended(blobs).to_vec(),
        }
    }

    fn read(&mut self, buf: &mut [u8]) {
        let torn = self.torn_reads > 0;
        if torn {
            self.torn_reads -= 1;
        }
        let data = self.data(&self.blobs);
        let old = if torn { self.data(&self.previous_blobs) } else { Vec::new() };
        for (i, out) in buf.iter_mut().enumerate() {
            let reg = self.pointer.wrapping_add(i as u8);
            *out = if (Register::DATA + 1..=Register::DATA + 36).contains(&reg) {
                let k = (reg - Register::DATA - 1) as usize;
                // A torn read: the sensor refreshed half-way, so one half of the bytes
                // is from the old frame. Successive torn reads tear at alternate halves,
                // as a sensor updating during every read would.
                let old_half = if self.torn_reads.is_multiple_of(2) { k < 6 } else { k >= 6 };
                let src = if torn && old_half { &old } else { &data };
                src.get(k).copied().unwrap_or(0xFF)
            } else if reg == Register::DATA || self.write_only_registers {
                0x00
            } else {
                self.registers[reg as usize]
            };
        }
        self.pointer = self.pointer.wrapping_add(buf.len() as u8);
    }

    fn write(&mut self, bytes: &[u8]) {
        if let Some((&reg, values)) = bytes.split_first() {
            self.pointer = reg;
            for &v in values {
                self.registers[self.pointer as usize] = v;
                self.pointer = self.pointer.wrapping_add(1);
            }
        }
    }
}

/// The emulated chip. Clone the handle before moving the device into a driver.
#[derive(Debug, Clone, Default)]
pub struct MockPixArt {
    state: Arc<Mutex<State>>,
}

/// Control side of a [`MockPixArt`].
#[derive(Debug, Clone)]
pub struct MockPixArtHandle {
    state: Arc<Mutex<State>>,
}

impl MockPixArt {
    /// A sensor at power-up: all registers zero.
    pub fn new() -> Self {
        MockPixArt::default()
    }

    /// A handle for the test or world that drives the scene.
    pub fn handle(&self) -> MockPixArtHandle {
        MockPixArtHandle { state: self.state.clone() }
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl MockPixArtHandle {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Sets the blobs the sensor tracks (unless it is stuck).
    pub fn set_blobs(&self, blobs: [Option<Blob>; 4]) {
        let mut s = self.lock();
        if !s.stuck {
            s.previous_blobs = s.blobs;
            s.blobs = blobs;
        }
    }

    /// The next `n` transactions are not acknowledged.
    pub fn inject_nack(&self, n: u32) {
        self.lock().nack_transactions = n;
    }

    /// The next `n` transactions fail with a bus error.
    pub fn inject_bus_error(&self, n: u32) {
        self.lock().bus_error_transactions = n;
    }

    /// The next `n` reads are torn between the previous and the current frame.
    pub fn inject_torn_reads(&self, n: u32) {
        self.lock().torn_reads = n;
    }

    /// Freezes the output: later `set_blobs` calls are ignored.
    pub fn set_stuck(&self, stuck: bool) {
        self.lock().stuck = stuck;
    }

    /// The value of register `reg`.
    pub fn register(&self, reg: u8) -> u8 {
        self.lock().registers[reg as usize]
    }

    /// Overwrites register `reg` (a glitch that corrupts one setting).
    pub fn set_register(&self, reg: u8, value: u8) {
        self.lock().registers[reg as usize] = value;
    }

    /// Simulates a power cycle or a brown-out: all registers return to zero (the sensor
    /// stops, still acknowledging).
    pub fn power_cycle(&self) {
        let mut s = self.lock();
        s.registers = [0u8; 256];
        s.pointer = 0;
    }

    /// What data reads return while the sensor is not running: `0xFF` (the default) or
    /// `0x00`, which decodes as blobs at (0, 0).
    pub fn set_unconfigured_fill(&self, fill: u8) {
        self.lock().unconfigured_fill = fill;
    }

    /// Configuration registers read as zeros instead of what was written.
    pub fn set_write_only_registers(&self, write_only: bool) {
        self.lock().write_only_registers = write_only;
    }

    /// I²C transactions served.
    pub fn transactions(&self) -> u64 {
        self.lock().transactions
    }
}

/// A delay that returns at once, for drivers talking to an emulator.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoDelay;

impl embedded_hal::delay::DelayNs for NoDelay {
    fn delay_ns(&mut self, _ns: u32) {}
}

impl ErrorType for MockPixArt {
    type Error = ErrorKind;
}

impl I2c for MockPixArt {
    fn transaction(&mut self, address: u8, operations: &mut [Operation<'_>]) -> Result<(), Self::Error> {
        let mut s = self.lock();
        s.transactions += 1;
        if address != ADDRESS {
            return Err(ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address));
        }
        if s.nack_transactions > 0 {
            s.nack_transactions -= 1;
            return Err(ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address));
        }
        if s.bus_error_transactions > 0 {
            s.bus_error_transactions -= 1;
            return Err(ErrorKind::Bus);
        }
        for op in operations {
            match op {
                Operation::Write(bytes) => s.write(bytes),
                Operation::Read(buf) => s.read(buf),
            }
        }
        Ok(())
    }
}
