//! The Linux I²C bus (`/dev/i2c-N`) with the Raspberry Pi's NACK reported as one.
//!
//! The kernel's fault codes name a missing acknowledgement ENXIO (address) or ENODEV
//! (data), which `linux-embedded-hal` maps to [`ErrorKind::NoAcknowledge`]; the Pi's
//! `i2c-bcm2835` driver reports it as EREMOTEIO instead, which would read as an unknown
//! bus error and hide the "not connected or not powered" hint. This wrapper maps it.

use embedded_hal::i2c::{ErrorKind, ErrorType, I2c, NoAcknowledgeSource, Operation, SevenBitAddress};
use linux_embedded_hal::i2cdev::linux::LinuxI2CError;
use linux_embedded_hal::{I2CError, I2cdev};

/// EREMOTEIO: "Remote I/O error", the bcm2835 driver's NACK.
const EREMOTEIO: i32 = 121;

/// A Linux I²C bus device.
pub struct LinuxI2c(I2cdev);

impl LinuxI2c {
    /// Opens `path` (`/dev/i2c-1`).
    pub fn open(path: impl AsRef<std::path::Path>) -> Result<Self, LinuxI2CError> {
        I2cdev::new(path).map(LinuxI2c)
    }
}

/// A bus error, with the Pi's NACK read as a NACK.
#[derive(Debug, thiserror::Error)]
#[error(transparent)]
pub struct LinuxI2cError(#[from] pub I2CError);

impl LinuxI2cError {
    fn errno(&self) -> Option<i32> {
        match self.0.inner() {
            LinuxI2CError::Errno(e) => Some(*e),
            LinuxI2CError::Io(e) => e.raw_os_error(),
        }
    }
}

impl embedded_hal::i2c::Error for LinuxI2cError {
    fn kind(&self) -> ErrorKind {
        match self.errno() {
            Some(EREMOTEIO) => ErrorKind::NoAcknowledge(NoAcknowledgeSource::Unknown),
            _ => self.0.kind(),
        }
    }
}

impl ErrorType for LinuxI2c {
    type Error = LinuxI2cError;
}

impl I2c<SevenBitAddress> for LinuxI2c {
    fn transaction(&mut self, address: u8, operations: &mut [Operation<'_>]) -> Result<(), Self::Error> {
        self.0.transaction(address, operations).map_err(LinuxI2cError)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_hal::i2c::Error as _;

    #[test]
    fn the_pis_remote_io_error_is_a_nack_and_the_rest_as_the_kernel_codes_say() {
        let err = |errno| LinuxI2cError(I2CError::from(LinuxI2CError::Errno(errno)));
        assert_eq!(err(EREMOTEIO).kind(), ErrorKind::NoAcknowledge(NoAcknowledgeSource::Unknown));
        assert_eq!(err(6).kind(), ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address), "ENXIO");
        assert_eq!(err(5).kind(), ErrorKind::Bus, "EIO");
        let io = LinuxI2cError(I2CError::from(LinuxI2CError::Io(std::io::Error::from_raw_os_error(EREMOTEIO))));
        assert!(matches!(io.kind(), ErrorKind::NoAcknowledge(_)));
    }

    #[test]
    fn a_missing_bus_is_a_clear_error() {
        let e = LinuxI2c::open("/nonexistent/i2c-9").err().expect("no such bus");
        assert!(e.to_string().contains("No such file"), "{e}");
    }
}
