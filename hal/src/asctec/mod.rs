//! The AscTec AutoPilot over its stock serial protocol.

pub mod codec;
pub mod emulator;
pub mod link;

use codec::{CtrlInput, DecodeStats, ImuCalcData, LlStatus, RcData};

/// What the flight stack asks of the autopilot; the default is the safe one, `Release`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AutopilotRequest {
    /// Stick command for the axes selected in `ctrl`.
    Sticks(CtrlInput),
    /// Run the motor start gesture until the motors run.
    StartMotors,
    /// Run the motor stop gesture until the motors stop.
    StopMotors,
    /// Clear all serial control bits: the RC pilot flies.
    #[default]
    Release,
}

/// The autopilot as the flight stack sees it: requests go out at the link's own rate,
/// telemetry is the latest received.
pub trait Autopilot {
    /// Hands over a request made at `now_s` (a request that is not renewed goes stale);
    /// `sample_s` is the sample time of the fresh camera frame it was made from, if any:
    /// such a request goes out at once.
    fn request(&self, request: AutopilotRequest, now_s: f64, sample_s: Option<f64>);
    /// The latest telemetry and link statistics.
    fn telemetry(&self) -> AutopilotTelemetry;
}

/// The latest telemetry and link statistics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AutopilotTelemetry {
    pub connected: bool,
    /// Telemetry arrived within the timeout.
    pub link_ok: bool,
    pub ll_status: Option<LlStatus>,
    pub imu: Option<ImuCalcData>,
    /// Sample time of `imu`.
    pub imu_t_s: f64,
    pub rc: Option<RcData>,
    pub last_rx_s: f64,
    pub last_command: Option<CtrlInput>,
    pub commands_sent: u64,
    /// Commands sent for a fresh camera frame.
    pub fresh_commands: u64,
    /// For the last of those: from the frame's sample time to the command's last byte on
    /// the wire (the UART modelled at the configured baud).
    pub sample_to_wire_s: Option<f64>,
    pub acks: u64,
    pub reconnects: u64,
    pub gestures_failed: u64,
    pub decode: DecodeStats,
}
