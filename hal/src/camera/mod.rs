//! The PixArt IR camera (Wii remote sensor) and its frames.

pub mod mock;
pub mod pixart;
pub mod thread;

use crate::time::Seconds;

/// Image width and height of the sensor's output coordinates.
pub const IMAGE_WIDTH_PX: u16 = 1024;
/// Height of the sensor's output coordinates.
pub const IMAGE_HEIGHT_PX: u16 = 768;

/// One tracked blob in image convention (u right, v down), in output pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Blob {
    /// Column, 0…1023.
    pub u_px: u16,
    /// Row, 0…767.
    pub v_px: u16,
    /// Blob size as the sensor reports it (0–15; 0 in basic mode).
    pub size: u8,
}

/// One frame of the camera: its four slots in the sensor's (arbitrary) order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IrFrame {
    /// When the frame was read (the middle of the I²C transaction).
    pub t_sample_s: Seconds,
    /// Up to four blobs, `None` for an empty slot.
    pub slots: [Option<Blob>; 4],
    /// The same bytes as the previous frame: the sensor had not updated yet.
    pub repeated: bool,
    /// Pan and tilt of the camera mount when the source knows them (a simulated camera
    /// streamed from the bench); `None` for a real sensor, whose mount angles come from
    /// the servo feedback.
    pub mount_rad: Option<(f64, f64)>,
}

impl IrFrame {
    /// Blobs in the frame.
    pub fn visible(&self) -> usize {
        self.slots.iter().flatten().count()
    }
}

/// How the sensor is mounted relative to the image convention.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AxisFlips {
    /// Mirror u.
    pub flip_u: bool,
    /// Mirror v.
    pub flip_v: bool,
}

impl AxisFlips {
    /// Maps a raw sensor blob into the image convention.
    pub fn apply(&self, b: Blob) -> Blob {
        Blob {
            u_px: if self.flip_u { IMAGE_WIDTH_PX - 1 - b.u_px } else { b.u_px },
            v_px: if self.flip_v { IMAGE_HEIGHT_PX - 1 - b.v_px } else { b.v_px },
            size: b.size,
        }
    }
}

/// A source of IR frames.
pub trait IrCamera {
    /// The source's error.
    type Error: std::error::Error + Send + Sync + 'static;
    /// Writes the initialisation sequence with the configured sensitivity.
    fn configure(&mut self) -> Result<(), Self::Error>;
    /// Reads one frame, stamping it with `now_s`.
    fn read_frame(&mut self, now_s: Seconds) -> Result<IrFrame, Self::Error>;
}
