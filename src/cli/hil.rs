//! `irland hil`: the bench side of hardware-in-the-loop.

use std::net::SocketAddr;

use crate::sim::bench::{self, BenchOptions};
use crate::sim::scenario::Scenario;

#[derive(Debug, clap::Args)]
pub struct HilArgs {
    /// Serial port wired to the daemon's autopilot port (the bench plays the autopilot).
    #[arg(long)]
    pub serial: String,
    #[arg(long, default_value_t = 57600)]
    pub baud: u32,
    /// Stream the simulated camera's frames to a daemon with `camera.backend = "udp"`.
    #[arg(long)]
    pub frames_to: Option<SocketAddr>,
    #[arg(long, default_value = "circle-cw")]
    pub scenario: String,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stop after this long (also stops on SIGINT/SIGTERM).
    #[arg(long, default_value_t = 300.0)]
    pub duration_s: f64,
}

pub fn run(args: &HilArgs) -> anyhow::Result<()> {
    let opts = BenchOptions {
        scenario: Scenario::load(&args.scenario)?,
        seed: args.seed,
        serial: args.serial.clone(),
        baud: args.baud,
        frames_to: args.frames_to,
        duration_s: args.duration_s,
    };
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let report = rt.block_on(bench::run(opts, super::run::termination()))?;
    println!(
        "bench: {:.1} s simulated, {} frames sent, motors {}",
        report.sim_time_s,
        report.frames_sent,
        if report.motors_on { "on" } else { "off" }
    );
    match report.contacts.iter().rev().find(|c| c.on_deck) {
        Some(c) => println!(
            "last deck contact: x {:+.1} cm, y {:+.1} cm from the pad, {:.2} m/s down",
            c.offset_m.x * 100.0,
            c.offset_m.y * 100.0,
            c.vertical_speed_mps
        ),
        None => println!("no deck contact"),
    }
    Ok(())
}
