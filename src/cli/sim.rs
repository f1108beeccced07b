//! `irland sim`: Monte-Carlo flights with the paper's table layout.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;

use anyhow::Context;

use crate::config::Config;
use crate::estimate::Method;
use crate::sim::montecarlo;
use crate::sim::scenario::Scenario;

#[derive(Debug, clap::Args)]
pub struct SimArgs {
    /// Built-in scenario (circle-cw, circle-ccw, rotate-cw, rotate-ccw) or a TOML file.
    #[arg(long, default_value = "circle-cw")]
    pub scenario: String,
    /// Number of flights; each draws its own world from the scenario.
    #[arg(long, default_value_t = 200)]
    pub flights: usize,
    /// Seed of the flights' draws: the same seed flies the same worlds.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// `refined` or `paper`; `paper` also flies the paper's pure feedback (no feed-forward).
    #[arg(long, default_value_t = Method::Refined)]
    pub estimator: Method,
    /// The stack's configuration to fly (its estimator, mission and control sections;
    /// the devices are the simulator's). Without it, the built-in defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override a config key, the value written as in the TOML file
    /// (`--set control.xy.kp=7.0`); applied after `--estimator paper`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Write the summary as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write one CSV log per flight into this folder.
    #[arg(long)]
    pub log_dir: Option<PathBuf>,
}

pub fn run(args: &SimArgs) -> anyhow::Result<()> {
    let scenario = Scenario::load(&args.scenario)?;
    if args.flights == 0 {
        anyhow::bail!("--flights must be at least 1");
    }
    let (text, path) = match &args.config {
        Some(p) => {
            (std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?, p.display().to_string())
        }
        None => (String::new(), "the default configuration".to_string()),
    };
    let paper = args.estimator == Method::Paper;
    let cfg = Config::parse_adjusted(&text, &path, &args.overrides, |c| {
        if paper {
            c.fly_paper_mode();
        }
    })?;
    let tty = std::io::stderr().is_terminal();
    let total = args.flights;
    let step = (total / 20).max(1);
    let progress = move |done: usize, ok: usize| {
        if tty {
            eprint!("\r{done}/{total} flights, {ok} succeeded");
            let _ = std::io::stderr().flush();
        } else if done.is_multiple_of(step) || done == total {
            eprintln!("{done}/{total} flights, {ok} succeeded");
        }
    };
    let (summary, results) = montecarlo::run(&scenario, &cfg, args.flights, args.seed, &progress);
    if tty {
        eprintln!();
    }
    print!("{}", montecarlo::table(&summary));
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&summary)?;
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(dir) = &args.log_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        for (i, r) in results.iter().enumerate() {
            let r = crate::sim::flight::run_flight(
                &scenario,
                &cfg,
                r.seed,
                crate::sim::flight::FlightOptions { record: true, ..Default::default() },
            );
            let path = dir.join(format!("flight-{i:04}.csv"));
            crate::sim::flight::write_log(&path, &r.log).with_context(|| format!("writing {}", path.display()))?;
        }
    }
    Ok(())
}
