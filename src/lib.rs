//! irland: take-off, tracking and landing of a small UAV on a moving carrier vehicle,
//! guided by a PixArt IR camera watching four LEDs.
//!
//! Stages of the data flow, one module each: [`estimate`] (spots → pose, relative
//! motion), [`mission`] (the flight state machine), [`control`] (PIDs, hover thrust,
//! pan/tilt, safety clamp), [`stack`] (the per-frame flight stack), [`control_loop`] (the
//! loop around it that the daemon, the simulator, replay and the tests all drive), [`sim`]
//! (the simulated world).

pub mod bench;
pub mod cli;
pub mod config;
pub mod control;
pub mod control_loop;
pub mod daemon;
pub mod estimate;
pub mod groundstation;
pub mod invalid;
pub mod mission;
pub mod record;
pub mod sim;
pub mod stack;
