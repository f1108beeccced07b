//! A register-level emulator of the TI ADS1115 (datasheet SBAS444, §8.5 and §9.6), as an
//! `embedded_hal::i2c::I2c` device, written from the datasheet rather than from the
//! driver: a pointer register selects one of four 16-bit registers (conversion, config,
//! low and high threshold); writing the config with OS = 1 in single-shot mode starts one
//! conversion, during which OS reads 0; a conversion takes one data-rate period on the
//! emulator's clock; continuous mode (MODE = 0) converts back to back. Results are the
//! input voltage over the PGA's full scale as two's complement, clipped at the rails;
//! single-ended inputs cannot go below ground (the ESD diodes), so they read ≥ 0.

use std::sync::Arc;
use std::time::Instant;

use embedded_hal::i2c::{ErrorKind, ErrorType, I2c, NoAcknowledgeSource, Operation};

/// Register pointers (datasheet Table 8-3).
pub mod reg {
    /// Conversion result.
    pub const CONVERSION: u8 = 0x00;
    /// Configuration.
    pub const CONFIG: u8 = 0x01;
    /// Comparator low threshold.
    pub const LO_THRESH: u8 = 0x02;
    /// Comparator high threshold.
    pub const HI_THRESH: u8 = 0x03;
}

/// The config register after power-up (datasheet Table 8-8).
pub const CONFIG_RESET: u16 = 0x8583;

const OS: u16 = 1 << 15;
const MODE_SINGLE_SHOT: u16 = 1 << 8;

/// Samples per second for the DR field (bits 7:5).
const DATA_RATES_SPS: [f64; 8] = [8.0, 16.0, 32.0, 64.0, 128.0, 250.0, 475.0, 860.0];
/// Full-scale range in volts for the PGA field (bits 11:9).
const FULL_SCALE_V: [f64; 8] = [6.144, 4.096, 2.048, 1.024, 0.512, 0.256, 0.256, 0.256];

/// The voltages on AIN0…AIN3 (volts against GND) when a conversion samples them.
pub type AnalogInputs = Arc<dyn Fn() -> [f64; 4] + Send + Sync>;

/// Faults the emulator can show.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Ads1115Faults {
    /// No acknowledge at the address (unpowered, wrong ADDR strap).
    pub absent: bool,
    /// A started conversion never completes (OS stays 0).
    pub stuck_conversion: bool,
}

/// The emulated ADS1115 at one address.
pub struct Ads1115Emulator {
    address: u8,
    inputs: AnalogInputs,
    clock: Arc<dyn Fn() -> f64 + Send + Sync>,
    pointer: u8,
    config: u16,
    lo_thresh: u16,
    hi_thresh: u16,
    conversion: i16,
    /// A conversion under way: its end time and its (sampled) result.
    pending: Option<(f64, i16)>,
    /// Continuous mode: when the running conversion ends.
    next_continuous_s: Option<f64>,
    /// Faults shown from now on.
    pub faults: Ads1115Faults,
    /// Conversions started.
    pub conversions_started: u64,
}

impl Ads1115Emulator {
    /// An ADS1115 at `address` (0x48 with ADDR to GND) reading `inputs`, timed by the
    /// process's monotonic clock.
    pub fn new(address: u8, inputs: AnalogInputs) -> Self {
        let origin = Instant::now();
        Ads1115Emulator {
            address,
            inputs,
            clock: Arc::new(move || origin.elapsed().as_secs_f64()),
            pointer: reg::CONVERSION,
            config: CONFIG_RESET,
            lo_thresh: 0x8000,
            hi_thresh: 0x7FFF,
            conversion: 0,
            pending: None,
            next_continuous_s: None,
            faults: Ads1115Faults::default(),
            conversions_started: 0,
        }
    }

    /// Times conversions by `clock` (seconds) instead of the process's clock.
    pub fn with_clock(mut self, clock: Arc<dyn Fn() -> f64 + Send + Sync>) -> Self {
        self.clock = clock;
        self
    }

    /// The configured data rate, samples per second.
    pub fn data_rate_sps(&self) -> f64 {
        DATA_RATES_SPS[((self.config >> 5) & 0x7) as usize]
    }

    /// The configured full-scale range, volts.
    pub fn full_scale_v(&self) -> f64 {
        FULL_SCALE_V[((self.config >> 9) & 0x7) as usize]
    }

    /// The input difference the MUX field (bits 14:12) selects, volts.
    fn sample(&self) -> i16 {
        let v = (self.inputs)();
        let mux = (self.config >> 12) & 0x7;
        let volts = match mux {
            0 => v[0] - v[1],
            1 => v[0] - v[3],
            2 => v[1] - v[3],
            3 => v[2] - v[3],
            n => v[(n - 4) as usize].max(0.0),
        };
        let code = (volts / self.full_scale_v() * 32768.0).round();
        code.clamp(-32768.0, 32767.0) as i16
    }

    /// Moves conversions that have ended into the conversion register.
    fn advance(&mut self) {
        let now = (self.clock)();
        if self.faults.stuck_conversion {
            return;
        }
        if let Some((end, code)) = self.pending {
            if now >= end {
                self.conversion = code;
                self.pending = None;
                self.config |= OS;
            }
        }
        if let Some(mut next) = self.next_continuous_s {
            let period = 1.0 / self.data_rate_sps();
            while now >= next {
                self.conversion = self.sample();
                next += period;
            }
            self.next_continuous_s = Some(next);
        }
    }

    fn write_register(&mut self, pointer: u8, value: u16) {
        match pointer {
            reg::CONFIG => {
                let now = (self.clock)();
                let single_shot = value & MODE_SINGLE_SHOT != 0;
                // OS reads back as "busy" only while converting; the written bit starts one.
                self.config = (value & !OS) | (self.config & OS);
                if single_shot {
                    self.next_continuous_s = None;
                    if value & OS != 0 && self.pending.is_none() {
                        self.conversions_started += 1;
                        self.pending = Some((now + 1.0 / self.data_rate_sps(), self.sample()));
                        self.config &= !OS;
                    }
                } else {
                    self.pending = None;
                    self.config &= !OS;
                    self.next_continuous_s = Some(now + 1.0 / self.data_rate_sps());
                }
            }
            reg::LO_THRESH => self.lo_thresh = value,
            reg::HI_THRESH => self.hi_thresh = value,
            _ => {} // the conversion register is read-only
        }
    }

    fn read_register(&self, pointer: u8) -> u16 {
        match pointer & 0x3 {
            reg::CONVERSION => self.conversion as u16,
            reg::CONFIG => self.config,
            reg::LO_THRESH => self.lo_thresh,
            _ => self.hi_thresh,
        }
    }
}

/// The emulator's bus error: a NACK (absent device, wrong address).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Nack;

impl embedded_hal::i2c::Error for Nack {
    fn kind(&self) -> ErrorKind {
        ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address)
    }
}

impl ErrorType for Ads1115Emulator {
    type Error = Nack;
}

impl I2c for Ads1115Emulator {
    fn transaction(&mut self, address: u8, operations: &mut [Operation<'_>]) -> Result<(), Nack> {
        if address != self.address || self.faults.absent {
            return Err(Nack);
        }
        self.advance();
        for op in operations {
            match op {
                Operation::Write(bytes) => {
                    if let Some((&p, rest)) = bytes.split_first() {
                        self.pointer = p & 0x3;
                        if let [msb, lsb, ..] = rest {
                            self.write_register(self.pointer, u16::from_be_bytes([*msb, *lsb]));
                        }
                    }
                }
                Operation::Read(buf) => {
                    // The register repeats while the master keeps clocking.
                    let value = self.read_register(self.pointer).to_be_bytes();
                    for (i, b) in buf.iter_mut().enumerate() {
                        *b = value[i % 2];
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    fn emulator(clock: Arc<Mutex<f64>>) -> Ads1115Emulator {
        let c = clock.clone();
        Ads1115Emulator::new(0x48, Arc::new(|| [1.0, 2.0, 3.0, -0.5])).with_clock(Arc::new(move || *c.lock().unwrap()))
    }

    fn read(e: &mut Ads1115Emulator, pointer: u8) -> u16 {
        let mut b = [0u8; 2];
        e.write_read(0x48, &[pointer], &mut b).unwrap();
        u16::from_be_bytes(b)
    }

    #[test]
    fn resets_to_the_datasheet_config_and_nacks_other_addresses() {
        let mut e = emulator(Arc::new(Mutex::new(0.0)));
        assert_eq!(read(&mut e, reg::CONFIG), 0x8583);
        assert_eq!(read(&mut e, reg::LO_THRESH), 0x8000);
        assert_eq!(read(&mut e, reg::HI_THRESH), 0x7FFF);
        assert_eq!(e.write(0x49, &[0x01]), Err(Nack));
        e.faults.absent = true;
        assert_eq!(e.write(0x48, &[0x01]), Err(Nack));
    }

    #[test]
    fn a_single_shot_conversion_is_busy_for_one_period_then_holds_the_result() {
        let clock = Arc::new(Mutex::new(0.0));
        let mut e = emulator(clock.clone());
        // AIN1 single-ended (MUX 101), ±4.096 V (PGA 001), single shot, 860 SPS, start.
        e.write(0x48, &[0x01, 0xD3, 0xE3]).unwrap();
        assert_eq!(read(&mut e, reg::CONFIG) & OS, 0, "busy");
        *clock.lock().unwrap() = 1.0 / 860.0 - 1e-5;
        assert_eq!(read(&mut e, reg::CONFIG) & OS, 0, "still busy just before the period ends");
        *clock.lock().unwrap() = 1.0 / 860.0 + 1e-6;
        assert_eq!(read(&mut e, reg::CONFIG), 0xD3E3, "done: OS back to 1");
        assert_eq!(read(&mut e, reg::CONVERSION), 16000, "2.0 V of 4.096 V full scale");
        assert_eq!(e.conversions_started, 1);
    }

    #[test]
    fn single_ended_inputs_read_no_lower_than_ground_and_clip_at_full_scale() {
        let clock = Arc::new(Mutex::new(0.0));
        let mut e = emulator(clock.clone());
        // AIN3 (−0.5 V) single-ended at the default 128 SPS.
        e.write(0x48, &[0x01, 0xF3, 0x83]).unwrap();
        *clock.lock().unwrap() = 0.01;
        assert_eq!(read(&mut e, reg::CONVERSION), 0);
        // AIN2 (3 V) against ±2.048 V: clipped.
        e.write(0x48, &[0x01, 0xE5, 0x83]).unwrap();
        *clock.lock().unwrap() = 0.02;
        assert_eq!(read(&mut e, reg::CONVERSION), 0x7FFF);
        // AIN0 − AIN1 differential (MUX 000): −1 V.
        e.write(0x48, &[0x01, 0x83, 0x83]).unwrap();
        *clock.lock().unwrap() = 0.03;
        assert_eq!(read(&mut e, reg::CONVERSION) as i16, -8000);
    }

    #[test]
    fn continuous_mode_updates_the_result_every_period() {
        let clock = Arc::new(Mutex::new(0.0));
        let value = Arc::new(Mutex::new(1.0));
        let v = value.clone();
        let c = clock.clone();
        let mut e = Ads1115Emulator::new(0x48, Arc::new(move || [*v.lock().unwrap(), 0.0, 0.0, 0.0]))
            .with_clock(Arc::new(move || *c.lock().unwrap()));
        e.write(0x48, &[0x01, 0xC2, 0xE3]).unwrap(); // AIN0, ±4.096 V, continuous, 860 SPS
        *clock.lock().unwrap() = 0.0015;
        assert_eq!(read(&mut e, reg::CONVERSION), 8000);
        *value.lock().unwrap() = 2.0;
        *clock.lock().unwrap() = 0.0040;
        assert_eq!(read(&mut e, reg::CONVERSION), 16000);
    }

    #[test]
    fn a_stuck_conversion_stays_busy() {
        let clock = Arc::new(Mutex::new(0.0));
        let mut e = emulator(clock.clone());
        e.faults.stuck_conversion = true;
        e.write(0x48, &[0x01, 0xC3, 0xE3]).unwrap();
        *clock.lock().unwrap() = 1.0;
        assert_eq!(read(&mut e, reg::CONFIG) & OS, 0);
    }
}
