//! `irland estimate`: the estimator over a CSV of recorded raw frames.
//!
//! Input columns: `t_s,x1,y1,s1,…,x4,y4,s4` then optional `pan_rad,tilt_rad,roll_rad,
//! pitch_rad`; an empty slot is `1023,1023,15`. Output: `t_s,valid,x_m,y_m,z_m,yaw_rad,
//! confidence`. A malformed line is reported with its number and skipped.

use std::io::{BufRead, Write};
use std::path::PathBuf;

use anyhow::Context;

use crate::estimate::identify::Spot;
use crate::estimate::{Estimator, EstimatorConfig, Method, Observation};

#[derive(Debug, clap::Args)]
pub struct EstimateArgs {
    #[arg(long)]
    pub input: PathBuf,
    /// Output CSV (standard output if absent).
    #[arg(long)]
    pub output: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = Method::Refined)]
    pub estimator: Method,
}

/// One parsed input row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawFrame {
    pub t_s: f64,
    pub observation: Observation,
}

/// Parses one data line; the error says what is wrong with it.
pub fn parse_line(line: &str) -> Result<RawFrame, String> {
    let fields: Vec<&str> = line.split(',').map(str::trim).collect();
    if fields.len() != 13 && fields.len() != 17 {
        return Err(format!("expected 13 or 17 columns, found {}", fields.len()));
    }
    let num = |i: usize, name: &str| -> Result<f64, String> {
        let v: f64 = fields[i].parse().map_err(|_| format!("{name} = {:?} is not a number", fields[i]))?;
        if !v.is_finite() {
            return Err(format!("{name} is not finite"));
        }
        Ok(v)
    };
    let t_s = num(0, "t_s")?;
    let mut spots = [None; 4];
    for (k, slot) in spots.iter_mut().enumerate() {
        let (x, y, s) = (
            num(1 + 3 * k, &format!("x{}", k + 1))?,
            num(2 + 3 * k, &format!("y{}", k + 1))?,
            num(3 + 3 * k, &format!("s{}", k + 1))?,
        );
        if (x, y, s) == (1023.0, 1023.0, 15.0) {
            continue;
        }
        if !(0.0..=1023.0).contains(&x) || !(0.0..=767.0).contains(&y) || !(0.0..=15.0).contains(&s) {
            return Err(format!(
                "slot {} ({x}, {y}, {s}) is outside the sensor's range (x 0–1023, y 0–767, size 0–15)",
                k + 1
            ));
        }
        *slot = Some(Spot { u_px: x, v_px: y });
    }
    let mut obs = Observation { spots, ..Observation::default() };
    if fields.len() == 17 {
        obs.pan_rad = num(13, "pan_rad")?;
        obs.tilt_rad = num(14, "tilt_rad")?;
        obs.attitude_rad = Some((num(15, "roll_rad")?, num(16, "pitch_rad")?));
    }
    Ok(RawFrame { t_s, observation: obs })
}

/// True for the header line (any line whose first field is `t_s`).
fn is_header(line: &str) -> bool {
    line.split(',').next().is_some_and(|f| f.trim() == "t_s")
}

pub fn run(args: &EstimateArgs) -> anyhow::Result<()> {
    let file = std::fs::File::open(&args.input).with_context(|| format!("cannot open {}", args.input.display()))?;
    let estimator = Estimator::new(EstimatorConfig { method: args.estimator, ..EstimatorConfig::default() });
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
        match estimator.estimate(&frame.observation) {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_rows_with_and_without_attitude() {
        let f = parse_line("0.004,400,380,3,620,382,3,510,300,3,1023,1023,15").unwrap();
        assert_eq!(f.observation.spots.iter().flatten().count(), 3);
        assert!(f.observation.attitude_rad.is_none());
        let f = parse_line("0.004,400,380,3,620,382,3,510,300,3,512,420,2,0.1,0.2,0.01,-0.02").unwrap();
        assert_eq!(f.observation.attitude_rad, Some((0.01, -0.02)));
        assert_eq!(f.observation.pan_rad, 0.1);
    }

    #[test]
    fn reports_what_is_wrong() {
        assert!(parse_line("1,2,3").unwrap_err().contains("13 or 17 columns"));
        assert!(parse_line("0,400,380,3,620,382,3,510,300,3,512,abc,2").unwrap_err().contains("y4"));
        assert!(parse_line("0,400,900,3,620,382,3,510,300,3,512,420,2")
            .unwrap_err()
            .contains("outside the sensor's range"));
        assert!(parse_line("NaN,400,380,3,620,382,3,510,300,3,512,420,2").unwrap_err().contains("t_s"));
    }
}
