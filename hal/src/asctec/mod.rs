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
    /// A transport to the autopilot is open.
    pub connected: bool,
    /// Telemetry arrived within the timeout.
    pub link_ok: bool,
    /// The latest LL_STATUS.
    pub ll_status: Option<LlStatus>,
    /// The latest IMU_CALCDATA.
    pub imu: Option<ImuCalcData>,
    /// Sample time of `imu`.
    pub imu_t_s: f64,
    /// The latest RC_DATA.
    pub rc: Option<RcData>,
    /// When the last frame arrived.
    pub last_rx_s: f64,
    /// The last CTRL_INPUT written.
    pub last_command: Option<CtrlInput>,
    /// CTRL_INPUT frames written.
    pub commands_sent: u64,
    /// Commands sent for a fresh camera frame.
    pub fresh_commands: u64,
    /// For the last of those: from the frame's sample time to the command's last byte on
    /// the wire (the UART modelled at the configured baud).
    pub sample_to_wire_s: Option<f64>,
    /// Acknowledgements received.
    pub acks: u64,
    /// Times the transport was reopened.
    pub reconnects: u64,
    /// Motor gesture attempts that did not change the motor state.
    pub gesture_attempts_failed: u64,
    /// Motor gestures given up after every attempt.
    pub gestures_failed: u64,
    /// Decoder counters over all connections.
    pub decode: DecodeStats,
}
