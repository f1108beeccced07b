//! irland: take-off, tracking and landing of a small UAV on a moving carrier vehicle,
//! guided by a PixArt IR camera watching four LEDs.
//!
//! Stages of the data flow, one module each: [`estimate`] (spots → pose).

pub mod estimate;
