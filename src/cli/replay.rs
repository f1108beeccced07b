//! `irland replay`: re-fly a recorded run at CPU speed and compare the commands.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use crate::record::replay::{replay, replay_config, ReplayReport};

#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// A run folder of the flight recorder (`record.dir`/run-*).
    #[arg(long)]
    pub log: PathBuf,
    /// Fly with this config instead of the run's own `config.toml`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override a config key, the value written as in the TOML file
    /// (`--set control.xy.kp=2.0`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Write the comparison as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

fn print(report: &ReplayReport, wall_s: f64) {
    println!(
        "{} steps ({:.1} s of flight) replayed in {:.3} s: {}",
        report.steps,
        report.flight_s,
        wall_s,
        if report.identical { "identical" } else { "diverged" }
    );
    if let Some(d) = &report.first_divergence {
        println!("first divergence at step {} (t {:.3} s, {}):", d.step, d.t_s, d.state);
        println!("  recorded: {}", d.recorded);
        println!("  replayed: {}", d.replayed);
        println!(
            "{} steps differ ({} in kind); stick differences, max / RMS:",
            report.differing_steps, report.differing_kind
        );
        for (name, a) in
            [("pitch", report.pitch), ("roll", report.roll), ("yaw", report.yaw), ("thrust", report.thrust)]
        {
            println!("  {name:<6} {:>5} / {:.1}", a.max_abs, a.rms);
        }
    }
    for p in &report.refused_params {
        println!("recorded parameter change refused: {p}");
    }
}

/// Exit 0: identical; 1: diverged; 2: the run cannot be read.
pub fn run(args: &ReplayArgs) -> ExitCode {
    let started = std::time::Instant::now();
    let result =
        replay_config(&args.log, args.config.as_deref(), &args.overrides).and_then(|cfg| replay(&args.log, &cfg));
    let report = match result {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    print(&report, started.elapsed().as_secs_f64());
    if let Some(path) = &args.json {
        let written = serde_json::to_string_pretty(&report)
            .map_err(anyhow::Error::from)
            .and_then(|t| std::fs::write(path, t + "\n").with_context(|| format!("writing {}", path.display())));
        if let Err(e) = written {
            eprintln!("error: {e:#}");
            return ExitCode::from(2);
        }
    }
    if report.identical {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}
