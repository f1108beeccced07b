//! `irland estimate`: the estimator over a CSV of recorded raw frames.
//!
//! Input columns: `t_s,x1,y1,s1,…,x4,y4,s4` then optional `pan_rad,tilt_rad,roll_rad,
//! pitch_rad`; an empty slot is `1023,1023,15`. Output: `t_s,valid,x_m,y_m,z_m,yaw_rad,
//! confidence`. A malformed line is reported with its number and skipped.

use std::io::{BufRead, Write};
use std::path::PathBuf;

use anyhow::Context;

use crate::estimate::noise::NoiseScale;
use crate::estimate::{Estimator, EstimatorConfig, Method};
use crate::record::frames::{is_header, parse_line};

/// What the output's columns mean; `irland estimate --help` shows it.
pub const OUTPUT_HELP: &str = "\
Output columns: t_s,valid,x_m,y_m,z_m,yaw_rad,confidence
  valid       1 when the frame gave a pose: at least three spots identified as the LEDs,
              the fit inside its chi-square gate, 0.1-3 m in front of the pattern and a
              confidence of 50 or more (`estimator.min_confidence`); 0 otherwise, every
              other column empty
  x_m,y_m,z_m the pan/tilt axes in the pattern frame (the camera is 0.025 m ahead of them)
  yaw_rad     the UAV's heading in the pattern frame
  confidence  the paper's score of how well the spots fit the pattern's shape, 0-100
              (100 a perfect fit); a shape score, not a probability
The pixel noise is found over the file, as the daemon finds it in flight.";

/// The options of `irland estimate`; its output columns are in [`OUTPUT_HELP`].
#[derive(Debug, clap::Args)]
pub struct EstimateArgs {
    /// Raw-frame CSV: `t_s,x1,y1,s1,…,x4,y4,s4` then optional `pan_rad,tilt_rad,roll_rad,
    /// pitch_rad`; an empty slot is `1023,1023,15`.
    #[arg(long)]
    pub input: PathBuf,
    /// Output CSV (standard output if absent).
    #[arg(long)]
    pub output: Option<PathBuf>,
    /// `refined` (P3P + Gauss–Newton with the IMU prior) or `paper` (the closed form).
    #[arg(long, default_value_t = Method::Refined)]
    pub estimator: Method,
}

pub fn run(args: &EstimateArgs) -> anyhow::Result<()> {
    let file = std::fs::File::open(&args.input).with_context(|| format!("cannot open {}", args.input.display()))?;
    let estimator = Estimator::new(EstimatorConfig { method: args.estimator, ..EstimatorConfig::default() });
    let mut noise = NoiseScale::default();
    let mut out: Box<dyn Write> = match &args.output {
        Some(p) => Box::new(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("cannot create {}", p.display()))?,
        )),
        None => Box::new(std::io::BufWriter::new(std::io::stdout().lock())),
    };
    writeln!(out, "t_s,valid,x_m,y_m,z_m,yaw_rad,confidence")?;
    let mut bad = 0usize;
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| format!("{}: reading line {}", args.input.display(), i + 1))?;
        if line.trim().is_empty() || (i == 0 && is_header(&line)) {
            continue;
        }
        let frame = match parse_line(&line) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("{}:{}: {e}; line skipped", args.input.display(), i + 1);
                bad += 1;
                continue;
            }
        };
        let result = estimator.estimate_with_noise(&frame.observation(), noise.factor());
        noise.observe_result(&result);
        match result {
            Ok(e) => writeln!(
                out,
                "{},1,{:.4},{:.4},{:.4},{:.4},{:.1}",
                frame.t_s, e.position_m.x, e.position_m.y, e.position_m.z, e.yaw_rad, e.confidence
            )?,
            Err(_) => writeln!(out, "{},0,,,,,", frame.t_s)?,
        }
    }
    out.flush()?;
    if bad > 0 {
        anyhow::bail!("{bad} malformed line(s) in {} were skipped", args.input.display());
    }
    Ok(())
}
