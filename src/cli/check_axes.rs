//! `irland check-axes`: the props-off bench procedure ([`crate::bench::axes`]) on the
//! devices the config names; the findings go to the terminal and, with `--output`, to a
//! config snippet.

use std::io::IsTerminal;
use std::path::PathBuf;

use crate::bench::axes::{AxisCheck, AxisCheckOptions};
use crate::bench::{BenchError, LineOperator};
use crate::config::Config;
use crate::daemon::devices;

#[derive(Debug, clap::Args)]
pub struct CheckAxesArgs {
    /// The config whose devices and calibration to check.
    #[arg(long, default_value = "/etc/irland/irland.toml")]
    pub config: PathBuf,
    /// Override a config key, the value written as in the TOML file.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Read the answers from this file, one per line, instead of the terminal.
    #[arg(long)]
    pub answers: Option<PathBuf>,
    /// Write the findings as a config snippet to this file.
    #[arg(long)]
    pub output: Option<PathBuf>,
    /// Leave out a part: `imu`, `servos` or `sticks` (the motor steps). Repeatable.
    #[arg(long, value_name = "PART", value_parser = ["imu", "servos", "sticks"])]
    pub skip: Vec<String>,
    /// Thrust stick (0–2000 of 4095) while the motors idle for the stick steps.
    #[arg(long, default_value_t = 800, value_parser = clap::value_parser!(i16).range(0..=2000))]
    pub bench_thrust: i16,
    /// Seconds a stick step is held before its question.
    #[arg(long, default_value_t = 2.0, value_parser = parse_step_s)]
    pub step_s: f64,
}

fn parse_step_s(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.1..=10.0).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not a duration within 0.1–10 s")),
    }
}

pub fn check_axes(args: &CheckAxesArgs) -> anyhow::Result<()> {
    let cfg = Config::load(&args.config, &args.overrides)?;
    let opts = AxisCheckOptions {
        imu: !args.skip.iter().any(|s| s == "imu"),
        servos: !args.skip.iter().any(|s| s == "servos"),
        sticks: !args.skip.iter().any(|s| s == "sticks"),
        step_s: args.step_s,
        bench_thrust: args.bench_thrust,
    };
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let findings = rt.block_on(async {
        let origin = tokio::time::Instant::now();
        let dev = devices::open_bench(&cfg, origin)?;
        let check = AxisCheck::new(&dev.autopilot, &dev.servos, &cfg, origin, opts);
        let outcome = match &args.answers {
            Some(path) => {
                let file = tokio::fs::File::open(path)
                    .await
                    .map_err(|e| anyhow::anyhow!("answers file {}: {e}", path.display()))?;
                let mut op = LineOperator::new(tokio::io::BufReader::new(file), false);
                tokio::select! {
                    r = check.run(&mut op) => r,
                    _ = super::run::termination() => Err(BenchError::Aborted),
                }
            }
            None => {
                let interactive = std::io::stdin().is_terminal() && std::io::stdout().is_terminal();
                let mut op = LineOperator::new(tokio::io::BufReader::new(tokio::io::stdin()), interactive);
                tokio::select! {
                    r = check.run(&mut op) => r,
                    _ = super::run::termination() => Err(BenchError::Aborted),
                }
            }
        };
        // Whatever happened, the motors are stopped before the devices are let go.
        let safe = check.make_safe().await;
        dev.servos.stop().await;
        dev.autopilot.stop().await;
        if let Some(sim) = dev.sim {
            sim.stop();
        }
        if !safe {
            anyhow::bail!("the motors did not stop: stop them with the RC now");
        }
        Ok::<_, anyhow::Error>(outcome?)
    })?;
    let snippet = findings.snippet();
    println!("\n{snippet}");
    if let Some(path) = &args.output {
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, &snippet).and_then(|_| std::fs::rename(&tmp, path))?;
        println!("written to {}", path.display());
    }
    Ok(())
}
