//! The simulated world and Monte-Carlo flights (`irland sim`).

pub mod bench;
pub mod camera;
pub mod carrier;
pub mod flight;
pub mod metrics;
pub mod montecarlo;
pub mod quad;
pub mod realtime;
pub mod scenario;
pub mod synthetic;
pub mod truth;
pub mod world;
