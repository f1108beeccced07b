//! `irland run` and `irland check-config`.

use std::path::PathBuf;

use crate::config::Config;
use crate::daemon::{self, Exit};

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The TOML configuration file (config/irland.toml on the UAV, config/sim.toml simulated).
    #[arg(long)]
    pub config: PathBuf,
    /// Override a config key, the value written as in the TOML file
    /// (`--set camera.backend="replay"`, `--set mission.auto_takeoff=false`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
}

#[derive(Debug, clap::Args)]
pub struct CheckConfigArgs {
    pub file: PathBuf,
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
}

pub fn check_config(args: &CheckConfigArgs) -> anyhow::Result<()> {
    let cfg = Config::load(&args.file, &args.overrides)?;
    cfg.tunables().map_err(anyhow::Error::msg)?;
    println!(
        "{}: ok (camera {:?}, servos {:?}, autopilot {:?})",
        args.file.display(),
        cfg.camera.backend,
        cfg.servos.backend,
        cfg.autopilot.backend
    );
    Ok(())
}

/// Resolves when SIGTERM or SIGINT arrives.
pub async fn termination() {
    use tokio::signal::unix::{signal, SignalKind};
    match (signal(SignalKind::terminate()), signal(SignalKind::interrupt())) {
        (Ok(mut term), Ok(mut int)) => {
            tokio::select! {
                _ = term.recv() => tracing::info!("SIGTERM: safe shutdown"),
                _ = int.recv() => tracing::info!("SIGINT: safe shutdown"),
            }
        }
        _ => std::future::pending().await,
    }
}

pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let cfg = Config::load(&args.config, &args.overrides)?;
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let report = rt.block_on(daemon::run(cfg, termination()))?;
    eprintln!("performance: {}", report.performance);
    match report.exit {
        Exit::Landed => {
            match report.touchdown_m {
                Some((x, y)) => println!(
                    "landed: touchdown error x {:+.1} cm, y {:+.1} cm (radial {:.1} cm)",
                    x * 100.0,
                    y * 100.0,
                    (x * x + y * y).sqrt() * 100.0
                ),
                None => println!("landed"),
            }
            Ok(())
        }
        Exit::Signal => {
            println!("stopped in state {}", report.final_state);
            Ok(())
        }
        Exit::Timeout => anyhow::bail!("run time limit reached in state {}", report.final_state),
    }
}
