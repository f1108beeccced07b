//! Photon-to-wire latency of the daemon: one full simulated mission in real time
//! (`config/sim.toml`: the PixArt driver on the register-level emulator, the AscTec link
//! task against the autopilot emulator), measuring each fresh frame's sample time to the
//! last byte of the command it produced leaving the UART (modelled at the configured
//! baud), and the serial budget used. `cargo bench --bench latency` (≈ 20 s).

use irland::config::Config;

fn main() -> anyhow::Result<()> {
    let cfg = Config::load(std::path::Path::new("config/sim.toml"), &[])?;
    let (baud, cap) = (cfg.autopilot.baud, cfg.autopilot.max_command_rate_hz);
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let report = rt.block_on(irland::daemon::run(cfg, std::future::pending()))?;
    let p = &report.performance;
    let line_bps = baud as f64 / 10.0;
    let polls_bps = 30.0 * 6.0;
    let used = (p.commands_per_s * 17.0 + polls_bps) / line_bps;
    println!("mission: {:?}, {} frames", report.exit, p.frames);
    match p.sample_to_wire_ms {
        Some((p50, p99)) => println!("sample → command on the wire: p50 {p50:.2} ms, p99 {p99:.2} ms"),
        None => println!("sample → command on the wire: no fresh command measured"),
    }
    if let Some((p50, p99)) = p.latency_ms {
        println!("sample → command request: p50 {p50:.2} ms, p99 {p99:.2} ms");
    }
    println!(
        "commands {:.0}/s (cap {cap:.0} Hz): host → autopilot {:.0} % of {baud} baud",
        p.commands_per_s,
        used * 100.0
    );
    Ok(())
}
