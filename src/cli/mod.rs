//! The command-line interface: one module per subcommand; `main.rs` only parses and
//! dispatches.

pub mod check_axes;
pub mod doctor;
pub mod estimate;
pub mod gcs;
pub mod hil;
pub mod plot;
pub mod replay;
pub mod run;
pub mod sim;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "irland",
    version,
    about = "Take-off, tracking and landing of a UAV on a moving carrier, guided by a PixArt IR camera"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// The daemon: fly missions with the devices named in the config.
    Run(run::RunArgs),
    /// Validate a config file.
    CheckConfig(run::CheckConfigArgs),
    /// Check what the board provides for the config (devices, permissions, the unit, the
    /// user); one line per check with the fix; exit 0 only when nothing is missing.
    Doctor(doctor::DoctorArgs),
    /// The props-off bench procedure: tilt and turn the vehicle, watch the servos and the
    /// motors, and get the IMU and stick sign flags and the servo calibration as a config
    /// snippet.
    CheckAxes(check_axes::CheckAxesArgs),
    /// Monte-Carlo flights in simulated time.
    Sim(sim::SimArgs),
    /// Run the pose estimator over recorded raw frames.
    #[command(after_help = estimate::OUTPUT_HELP)]
    Estimate(estimate::EstimateArgs),
    /// Re-fly a recorded run through the control loop; exit 0 when the recorded commands
    /// are reproduced, 1 on a divergence, 2 when the log cannot be read.
    Replay(replay::ReplayArgs),
    /// Draw a flight log (the paper's Fig. 10).
    Plot(plot::PlotArgs),
    /// A small ground station: status, commands and parameters over MAVLink.
    Gcs(gcs::GcsArgs),
    /// The bench side of hardware-in-the-loop: the simulated UAV behind a real serial port.
    Hil(hil::HilArgs),
}
