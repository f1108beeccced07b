//! Driver for the PixArt multi-object IR tracker at I²C address 0x58, generic over
//! `embedded_hal::i2c::I2c` and `embedded_hal::delay::DelayNs`.
//!
//! Protocol facts (register map, sequences, decode) are from the hobbyist
//! reverse-engineering collected in `docs/hardware.md`; no datasheet exists.

use embedded_hal::delay::DelayNs;
use embedded_hal::i2c::{Error as _, ErrorKind, I2c};

use super::{AxisFlips, Blob, IrCamera, IrFrame, IMAGE_HEIGHT_PX};
use crate::time::Seconds;

/// 7-bit I²C address of the sensor.
pub const ADDRESS: u8 = 0x58;

/// Register map (as far as it is known).
pub struct Register;
impl Register {
    /// Start of sensitivity block 1 (9 bytes, 0x00–0x08).
    pub const BLOCK1: u8 = 0x00;
    /// Start of sensitivity block 2 (2 bytes, 0x1A–0x1B).
    pub const BLOCK2: u8 = 0x1A;
    /// Control: 0x01 before configuring, 0x08 to run.
    pub const CONTROL: u8 = 0x30;
    /// Output format: 1 basic, 3 extended, 5 full.
    pub const MODE: u8 = 0x33;
    /// Read pointer for object data; the first byte read back is a header.
    pub const DATA: u8 = 0x36;
}

/// Control register value while configuring.
pub const CONTROL_CONFIGURE: u8 = 0x01;
/// Control register value to start tracking.
pub const CONTROL_RUN: u8 = 0x08;
/// Extended mode (12 bytes of blob data).
pub const MODE_EXTENDED: u8 = 0x03;

/// Header byte plus four 3-byte extended records.
pub const EXTENDED_READ_LEN: usize = 13;

/// Consecutive failed reads after which the initialisation is run again.
pub const REINIT_AFTER_ERRORS: u32 = 5;

/// Empty or implausible frames for this long: the sensor is configured again. A sensor
/// that browned out keeps acknowledging but has lost its registers, and returns either
/// nothing (0xFF) or zeros that decode as blobs at (0, 0).
pub const REINIT_AFTER_SUSPECT_S: f64 = 0.5;

/// The configuration registers are read back this often, where the sensor reads them back
/// at all (the sources do not say it does: it is probed after each initialisation).
pub const VERIFY_EVERY_S: f64 = 1.0;

/// Reads of one poll before giving up on a torn frame.
const MAX_READS_PER_POLL: usize = 4;

/// Sensitivity settings: the well-known presets or raw blocks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sensitivity {
    /// Wii system levels 1 (least sensitive) to 5 (most sensitive).
    WiiLevel(u8),
    /// Marcan's published setting.
    Marcan,
    /// Inio's published setting.
    Inio,
    /// Kestrel's published setting.
    Kestrel,
    /// Any two sensitivity blocks.
    Custom {
        /// Sensitivity block 1 (registers 0x00–0x08).
        block1: [u8; 9],
        /// Sensitivity block 2 (registers 0x1A–0x1B).
        block2: [u8; 2],
    },
}

impl Sensitivity {
    /// The two register blocks written for this setting.
    pub fn blocks(self) -> Option<([u8; 9], [u8; 2])> {
        Some(match self {
            Sensitivity::WiiLevel(1) => ([0x02, 0x00, 0x00, 0x71, 0x01, 0x00, 0x64, 0x00, 0xFE], [0xFD, 0x05]),
            Sensitivity::WiiLevel(2) => ([0x02, 0x00, 0x00, 0x71, 0x01, 0x00, 0x96, 0x00, 0xB4], [0xB3, 0x04]),
            Sensitivity::WiiLevel(3) => ([0x02, 0x00, 0x00, 0x71, 0x01, 0x00, 0xAA, 0x00, 0x64], [0x63, 0x03]),
            Sensitivity::WiiLevel(4) => ([0x02, 0x00, 0x00, 0x71, 0x01, 0x00, 0xC8, 0x00, 0x36], [0x35, 0x03]),
            Sensitivity::WiiLevel(5) => ([0x07, 0x00, 0x00, 0x71, 0x01, 0x00, 0x72, 0x00, 0x20], [0x1F, 0x03]),
            Sensitivity::WiiLevel(_) => return None,
            Sensitivity::Marcan => ([0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x90, 0x00, 0xC0], [0x40, 0x00]),
            Sensitivity::Inio => ([0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x90, 0x00, 0x41], [0x40, 0x00]),
            Sensitivity::Kestrel => ([0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xFF, 0x00, 0x0C], [0x00, 0x00]),
            Sensitivity::Custom { block1, block2 } => (block1, block2),
        })
    }

    /// Parses a config name: `wii1`…`wii5`, `marcan`, `inio`, `kestrel`.
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "wii1" => Sensitivity::WiiLevel(1),
            "wii2" => Sensitivity::WiiLevel(2),
            "wii3" => Sensitivity::WiiLevel(3),
            "wii4" => Sensitivity::WiiLevel(4),
            "wii5" => Sensitivity::WiiLevel(5),
            "marcan" => Sensitivity::Marcan,
            "inio" => Sensitivity::Inio,
            "kestrel" => Sensitivity::Kestrel,
            _ => return None,
        })
    }

    /// Checks the documented constraint GAINLIMIT < GAIN (else the sensor sees nothing).
    pub fn validate(self) -> Result<(), &'static str> {
        let (b1, b2) = self.blocks().ok_or("Wii sensitivity levels are 1 to 5")?;
        if b2[0] >= b1[8] && !(b1[8] == 0x0C && b2[0] == 0x00) {
            return Err("block2[0] (GAINLIMIT) must be below block1[8] (GAIN)");
        }
        if b1[8] < 0x0C {
            return Err("GAIN below 0x0C detects nothing");
        }
        Ok(())
    }
}

/// Errors of the PixArt driver; the bus error is kept (see [`PixArtError::inner`]).
#[derive(Debug, thiserror::Error)]
pub enum PixArtError<E: core::fmt::Debug> {
    #[error("PixArt camera at 0x58 did not acknowledge ({0:?}): not connected or not powered")]
    /// The sensor did not acknowledge.
    NoAcknowledge(E),
    #[error("I²C bus error talking to the PixArt camera: {0:?}")]
    /// Another bus error.
    Bus(E),
    #[error("camera data did not settle over {0} reads (torn frames)")]
    /// Reads kept changing under the driver.
    Torn(usize),
}

impl<E: core::fmt::Debug> PixArtError<E> {
    /// The bus error, if the error came from the bus.
    pub fn inner(&self) -> Option<&E> {
        match self {
            PixArtError::NoAcknowledge(e) | PixArtError::Bus(e) => Some(e),
            PixArtError::Torn(_) => None,
        }
    }
}

/// Decodes the 12 data bytes of an extended-mode read (after the header byte).
///
/// A slot holds a blob iff its Y ≤ 767 and the record is not `FF FF FF`; a torn record
/// that decodes to Y 768–1023 is dropped by the same test.
pub fn decode_extended(data: &[u8; 12]) -> [Option<Blob>; 4] {
    let mut out = [None; 4];
    for (i, rec) in data.chunks_exact(3).enumerate() {
        if rec == [0xFF, 0xFF, 0xFF] {
            continue;
        }
        let x = rec[0] as u16 | (((rec[2] & 0x30) as u16) << 4);
        let y = rec[1] as u16 | (((rec[2] & 0xC0) as u16) << 2);
        if y < IMAGE_HEIGHT_PX {
            out[i] = Some(Blob { u_px: x, v_px: y, size: rec[2] & 0x0F });
        }
    }
    out
}

/// Drops records no real blob makes: all-zero records (an unconfigured sensor that reads
/// zeros) and repeats of an earlier slot's record. Returns how many were dropped.
pub fn reject_implausible(data: &[u8; 12], slots: &mut [Option<Blob>; 4]) -> usize {
    let mut dropped = 0;
    for i in 0..4 {
        let rec = &data[3 * i..3 * i + 3];
        let zero = rec == [0, 0, 0];
        let repeat = slots[i].is_some() && (0..i).any(|j| slots[j].is_some() && &data[3 * j..3 * j + 3] == rec);
        if slots[i].is_some() && (zero || repeat) {
            slots[i] = None;
            dropped += 1;
        }
    }
    dropped
}

/// Encodes blobs as the sensor would (the inverse of [`decode_extended`]).
pub fn encode_extended(slots: &[Option<Blob>; 4]) -> [u8; 12] {
    let mut out = [0xFF; 12];
    for (i, s) in slots.iter().enumerate() {
        if let Some(b) = s {
            out[3 * i] = (b.u_px & 0xFF) as u8;
            out[3 * i + 1] = (b.v_px & 0xFF) as u8;
            out[3 * i + 2] =
                (((b.v_px >> 8) as u8 & 0x03) << 6) | (((b.u_px >> 8) as u8 & 0x03) << 4) | (b.size & 0x0F);
        }
    }
    out
}

/// The PixArt driver. Takes the bus by value; [`PixArt::destroy`] gives it back.
pub struct PixArt<I2C, D> {
    i2c: I2C,
    delay: D,
    sensitivity: Sensitivity,
    flips: AxisFlips,
    /// Data bytes of the last accepted frame, to mark repeats.
    last: Option<[u8; 12]>,
    consecutive_errors: u32,
    configured: bool,
    /// Delay after each initialisation write, milliseconds.
    write_delay_ms: u32,
    /// Since when frames have been empty or implausible.
    suspect_since_s: Option<f64>,
    /// The sensor reads its configuration registers back (probed after initialising).
    reads_back: Option<bool>,
    last_verified_s: f64,
    reinits: u64,
}

impl<I2C: I2c, D: DelayNs> PixArt<I2C, D> {
    /// A driver for the sensor on `i2c`; it configures itself on the first read.
    pub fn new(i2c: I2C, delay: D, sensitivity: Sensitivity, flips: AxisFlips) -> Self {
        PixArt {
            i2c,
            delay,
            sensitivity,
            flips,
            last: None,
            consecutive_errors: 0,
            configured: false,
            write_delay_ms: 10,
            suspect_since_s: None,
            reads_back: None,
            last_verified_s: 0.0,
            reinits: 0,
        }
    }

    /// Sets the pause after each initialisation write (default 10 ms; 0 for emulators).
    pub fn with_write_delay_ms(mut self, ms: u32) -> Self {
        self.write_delay_ms = ms;
        self
    }

    /// Gives the bus back.
    pub fn destroy(self) -> I2C {
        self.i2c
    }

    fn map_err(e: I2C::Error) -> PixArtError<I2C::Error> {
        match e.kind() {
            ErrorKind::NoAcknowledge(_) => PixArtError::NoAcknowledge(e),
            _ => PixArtError::Bus(e),
        }
    }

    fn write(&mut self, bytes: &[u8]) -> Result<(), PixArtError<I2C::Error>> {
        self.i2c.write(ADDRESS, bytes).map_err(Self::map_err)?;
        self.delay.delay_ms(self.write_delay_ms);
        Ok(())
    }

    /// The initialisation: `30←01`, block 1 (9 bytes), block 2 (2 bytes), `33←03`,
    /// `30←08`, then 100 ms before the first poll. This order (run last) is the one the
    /// Wii firmware, the Linux kernel and most direct-I²C drivers use; the whole blocks
    /// are written so that no register keeps an unknown power-on value.
    fn initialise(&mut self) -> Result<(), PixArtError<I2C::Error>> {
        let (b1, b2) = self.sensitivity.blocks().unwrap_or(([0x02, 0, 0, 0x71, 0x01, 0, 0xAA, 0, 0x64], [0x63, 0x03]));
        self.write(&[Register::CONTROL, CONTROL_CONFIGURE])?;
        let mut block1 = [0u8; 10];
        block1[0] = Register::BLOCK1;
        block1[1..].copy_from_slice(&b1);
        self.write(&block1)?;
        self.write(&[Register::BLOCK2, b2[0], b2[1]])?;
        self.write(&[Register::MODE, MODE_EXTENDED])?;
        self.write(&[Register::CONTROL, CONTROL_RUN])?;
        self.delay.delay_ms(100u32.saturating_sub(self.write_delay_ms));
        if self.reads_back.is_none() {
            let reads_back = self.registers_as_written()?;
            if !reads_back {
                tracing::info!("PixArt camera does not read its registers back: configuration checks off");
            }
            self.reads_back = Some(reads_back);
        }
        self.configured = true;
        self.last = None;
        self.suspect_since_s = None;
        Ok(())
    }

    /// CONTROL and MODE read back as the initialisation wrote them.
    fn registers_as_written(&mut self) -> Result<bool, PixArtError<I2C::Error>> {
        let mut control = [0u8; 1];
        let mut mode = [0u8; 1];
        self.i2c.write_read(ADDRESS, &[Register::CONTROL], &mut control).map_err(Self::map_err)?;
        self.i2c.write_read(ADDRESS, &[Register::MODE], &mut mode).map_err(Self::map_err)?;
        Ok(control[0] == CONTROL_RUN && mode[0] == MODE_EXTENDED)
    }

    /// Starts over at the next read, saying why.
    fn reinitialise(&mut self, why: &str) {
        self.reinits += 1;
        tracing::warn!(count = self.reinits, "PixArt camera: {why}: initialising again");
        self.configured = false;
    }

    /// Initialisations repeated after a fault (errors, implausible frames, lost registers).
    pub fn reinits(&self) -> u64 {
        self.reinits
    }

    fn read_raw(&mut self) -> Result<[u8; 12], PixArtError<I2C::Error>> {
        let mut buf = [0u8; EXTENDED_READ_LEN];
        self.i2c.write_read(ADDRESS, &[Register::DATA], &mut buf).map_err(Self::map_err)?;
        let mut data = [0u8; 12];
        data.copy_from_slice(&buf[1..]);
        Ok(data)
    }

    /// Reads until two consecutive reads agree (the sensor may refresh mid-read).
    fn read_coherent(&mut self) -> Result<[u8; 12], PixArtError<I2C::Error>> {
        let mut previous = self.read_raw()?;
        for _ in 1..MAX_READS_PER_POLL {
            let current = self.read_raw()?;
            if current == previous {
                return Ok(current);
            }
            previous = current;
        }
        Err(PixArtError::Torn(MAX_READS_PER_POLL))
    }

    fn track_error<T>(&mut self, r: Result<T, PixArtError<I2C::Error>>) -> Result<T, PixArtError<I2C::Error>> {
        match &r {
            Ok(_) => self.consecutive_errors = 0,
            Err(_) => {
                self.consecutive_errors += 1;
                if self.consecutive_errors >= REINIT_AFTER_ERRORS {
                    // The camera holds no state worth keeping: start over on the next poll.
                    self.reinitialise("read errors in a row");
                    self.consecutive_errors = 0;
                }
            }
        }
        r
    }

    /// The initialisation sequence has been written.
    pub fn is_configured(&self) -> bool {
        self.configured
    }
}

impl<I2C, D> IrCamera for PixArt<I2C, D>
where
    I2C: I2c,
    I2C::Error: Send + Sync + 'static,
    D: DelayNs,
{
    type Error = PixArtError<I2C::Error>;

    fn configure(&mut self) -> Result<(), Self::Error> {
        let r = self.initialise();
        self.track_error(r)
    }

    fn read_frame(&mut self, now_s: Seconds) -> Result<IrFrame, Self::Error> {
        if self.configured && self.reads_back == Some(true) && now_s - self.last_verified_s >= VERIFY_EVERY_S {
            self.last_verified_s = now_s;
            let r = self.registers_as_written();
            if !self.track_error(r)? {
                self.reinitialise("configuration registers lost");
            }
        }
        if !self.configured {
            self.configure()?;
            self.last_verified_s = now_s;
        }
        let r = self.read_coherent();
        let data = self.track_error(r)?;
        let repeated = self.last == Some(data);
        self.last = Some(data);
        let mut slots = decode_extended(&data);
        let dropped = reject_implausible(&data, &mut slots);
        if dropped > 0 || slots.iter().all(Option::is_none) {
            let since = *self.suspect_since_s.get_or_insert(now_s);
            if now_s - since >= REINIT_AFTER_SUSPECT_S {
                self.suspect_since_s = None;
                self.reinitialise("no plausible frame for 0.5 s");
            }
        } else {
            self.suspect_since_s = None;
        }
        let slots = slots.map(|s| s.map(|b| self.flips.apply(b)));
        Ok(IrFrame { t_sample_s: now_s, slots, repeated, mount_rad: None })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace().map(|b| u8::from_str_radix(b, 16).unwrap()).collect()
    }

    #[test]
    fn decodes_the_reference_vector() {
        let raw = hex("00 2C 2D 73 69 B2 82 FF 80 55 FF FF FF 00 00 00");
        let mut data = [0u8; 12];
        data.copy_from_slice(&raw[1..13]);
        let s = decode_extended(&data);
        assert_eq!(s[0], Some(Blob { u_px: 812, v_px: 301, size: 3 }));
        assert_eq!(s[1], Some(Blob { u_px: 105, v_px: 690, size: 2 }));
        assert_eq!(s[2], Some(Blob { u_px: 511, v_px: 384, size: 5 }));
        assert_eq!(s[3], None);
        assert_eq!(encode_extended(&s), data);
    }

    #[test]
    fn torn_record_with_out_of_range_y_is_dropped() {
        // old 58 00 22, new FF FF FF, torn 58 00 FF → Y = 768.
        let mut data = [0xFF; 12];
        data[..3].copy_from_slice(&[0x58, 0x00, 0xFF]);
        assert_eq!(decode_extended(&data)[0], None);
    }

    #[test]
    fn zero_and_repeated_records_are_dropped() {
        let mut data = encode_extended(&[
            Some(Blob { u_px: 300, v_px: 200, size: 2 }),
            Some(Blob { u_px: 300, v_px: 200, size: 2 }),
            None,
            Some(Blob { u_px: 600, v_px: 200, size: 2 }),
        ]);
        data[6..9].copy_from_slice(&[0, 0, 0]);
        let mut slots = decode_extended(&data);
        assert_eq!(slots.iter().flatten().count(), 4, "all four decode");
        assert_eq!(reject_implausible(&data, &mut slots), 2);
        assert_eq!(slots.map(|s| s.map(|b| b.u_px)), [Some(300), None, None, Some(600)]);
        let mut zeros = decode_extended(&[0; 12]);
        assert_eq!(reject_implausible(&[0; 12], &mut zeros), 4);
    }

    #[test]
    fn presets_satisfy_the_gain_constraint() {
        for s in ["wii1", "wii2", "wii3", "wii4", "wii5", "marcan", "inio", "kestrel"] {
            Sensitivity::from_name(s).unwrap().validate().unwrap();
        }
        let bad = Sensitivity::Custom { block1: [0, 0, 0, 0, 0, 0, 0x90, 0, 0x40], block2: [0x41, 0] };
        assert!(bad.validate().is_err());
        assert!(Sensitivity::WiiLevel(6).validate().is_err());
    }
}
