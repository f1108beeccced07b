//! `irland-hal`: the devices of the irland UAV behind narrow domain traits.
//!
//! - [`camera`]: the PixArt IR blob tracker ([`camera::IrCamera`]), its driver generic over
//!   `embedded_hal::i2c::I2c`, the Linux backend on its own thread, and a register-level
//!   emulator ([`camera::mock::MockPixArt`]).
//! - [`servo`]: pan/tilt servos ([`servo::PanTilt`]): pulse calibration, sysfs and rppal
//!   PWM backends, ADS1115 potentiometer feedback, and a slew-limited mock.
//! - [`linux_i2c`]: `/dev/i2c-N`, with the Raspberry Pi's NACK (EREMOTEIO) reported as one.
//! - [`asctec`]: the AscTec autopilot's serial protocol ([`asctec::Autopilot`]): a sans-IO
//!   codec, an async link over `tokio-serial`, and an emulator of the autopilot's side.
//!
//! Mocks are ordinary implementations of the same traits, so the flight stack runs
//! unchanged against real devices, the simulator and tests.

#![warn(missing_docs)]

pub mod asctec;
pub mod camera;
pub mod linux_i2c;
pub mod servo;

pub mod time;
