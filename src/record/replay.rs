//! Re-flies a recorded run through the control loop at CPU speed: the inputs of
//! `inputs.csv` step a fresh [`ControlLoop`] built from the run's `config.toml` (or another
//! config, with overrides), and each step's autopilot request is compared with the one
//! `flight.csv` recorded. Unchanged settings reproduce the recorded commands exactly; a
//! changed setting shows where and how much the commands would have differed.

use std::path::{Path, PathBuf};

use irland_hal::asctec::AutopilotRequest;
use serde::Serialize;

use super::inputs::{InputRecord, Request, FILE as INPUTS_FILE};
use super::FlightRecord;
use crate::config::{Config, ConfigError};
use crate::control_loop::{ControlLoop, LoopConfig};
use crate::groundstation::params::{Tunables, PARAMS};
use crate::groundstation::ToControl;

/// The effective config a run was flown with, inside its folder.
pub const CONFIG_FILE: &str = "config.toml";

/// Why a run folder cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("{0} is not a run folder (no {1})")]
    Missing(PathBuf, &'static str),
    #[error(
        "{path} has no {INPUTS_FILE}: it was recorded by an irland without replay support; \
         only runs recorded since can be re-flown"
    )]
    NoInputs { path: PathBuf },
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("{path}: {message}")]
    Bad { path: PathBuf, message: String },
}

/// How one stick axis differed over the replay.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct AxisDiff {
    pub max_abs: i32,
    pub rms: f64,
}

/// The first step whose request differed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Divergence {
    pub step: u64,
    pub t_s: f64,
    pub state: String,
    pub recorded: String,
    pub replayed: String,
}

/// What `irland replay` prints and writes as JSON.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplayReport {
    pub steps: u64,
    pub flight_s: f64,
    pub identical: bool,
    pub first_divergence: Option<Divergence>,
    /// Steps whose request differed.
    pub differing_steps: u64,
    /// Steps where one side sent sticks and the other a gesture or a release.
    pub differing_kind: u64,
    pub pitch: AxisDiff,
    pub roll: AxisDiff,
    pub yaw: AxisDiff,
    pub thrust: AxisDiff,
    /// Recorded parameter changes the replay's table refused (they conflict with the
    /// replay's settings).
    pub refused_params: Vec<String>,
}

fn describe(r: AutopilotRequest) -> String {
    match r {
        AutopilotRequest::Sticks(c) => {
            format!("sticks pitch {} roll {} yaw {} thrust {} ctrl {:#04x}", c.pitch, c.roll, c.yaw, c.thrust, c.ctrl)
        }
        AutopilotRequest::StartMotors => "start motors".into(),
        AutopilotRequest::StopMotors => "stop motors".into(),
        AutopilotRequest::Release => "release".into(),
    }
}

/// Reads every row of a CSV file; a torn last row (a recorder killed mid-write) is dropped,
/// any other bad row is an error naming it.
fn read_rows<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Vec<T>, ReplayError> {
    let bad = |message: String| ReplayError::Bad { path: path.to_path_buf(), message };
    let mut reader = csv::Reader::from_path(path).map_err(|e| bad(e.to_string()))?;
    let mut rows = Vec::new();
    let mut failed: Option<String> = None;
    for row in reader.deserialize() {
        if let Some(e) = failed.take() {
            return Err(bad(e));
        }
        match row {
            Ok(r) => rows.push(r),
            Err(e) => failed = Some(e.to_string()),
        }
    }
    Ok(rows)
}

/// The config to replay with: `config` or the run's own, with `overrides`. The parameter
/// file is not applied again: the run's config already holds the values it flew.
pub fn replay_config(run_dir: &Path, config: Option<&Path>, overrides: &[String]) -> Result<Config, ReplayError> {
    let path = match config {
        Some(p) => p.to_path_buf(),
        None => {
            let p = run_dir.join(CONFIG_FILE);
            if !p.exists() {
                return Err(ReplayError::Missing(run_dir.to_path_buf(), CONFIG_FILE));
            }
            p
        }
    };
    let mut cfg = Config::load(&path, overrides)?;
    cfg.groundstation.param_file = None;
    Ok(cfg)
}

/// Re-flies the run in `run_dir` with `cfg`.
pub fn replay(run_dir: &Path, cfg: &Config) -> Result<ReplayReport, ReplayError> {
    let inputs_path = run_dir.join(INPUTS_FILE);
    let flight_path = run_dir.join("flight.csv");
    if !flight_path.exists() {
        return Err(ReplayError::Missing(run_dir.to_path_buf(), "flight.csv"));
    }
    if !inputs_path.exists() {
        return Err(ReplayError::NoInputs { path: run_dir.to_path_buf() });
    }
    let inputs: Vec<InputRecord> = read_rows(&inputs_path)?;
    let flight: Vec<FlightRecord> = read_rows(&flight_path)?;
    let mut tunables: Tunables =
        cfg.tunables().map_err(|message| ReplayError::Bad { path: run_dir.into(), message })?;
    let mut control = ControlLoop::new(tunables.stack, LoopConfig::of(cfg));
    let mut report = ReplayReport {
        steps: 0,
        flight_s: 0.0,
        identical: true,
        first_divergence: None,
        differing_steps: 0,
        differing_kind: 0,
        pitch: AxisDiff::default(),
        roll: AxisDiff::default(),
        yaw: AxisDiff::default(),
        thrust: AxisDiff::default(),
        refused_params: Vec::new(),
    };
    let mut sums = [0.0f64; 4];
    let mut compared_sticks = 0u64;
    for (i, (row, recorded)) in inputs.iter().zip(&flight).enumerate() {
        if row.step != i as u64 {
            return Err(ReplayError::Bad {
                path: inputs_path,
                message: format!("step {i} is missing (rows were lost while recording); the run cannot be re-flown"),
            });
        }
        let (mut input, requests) = row
            .to_input()
            .map_err(|e| ReplayError::Bad { path: inputs_path.clone(), message: format!("step {i}: {e}") })?;
        for r in requests {
            match r {
                Request::Command { id, command } => input.requests.push(ToControl::Command { id, command }),
                Request::Param { name, value } => match tunables.set(&name, value) {
                    Ok(index) => input.requests.push(ToControl::Tunables {
                        stack: Box::new(tunables.stack),
                        param: PARAMS[index].name,
                        value,
                        note: format!("param {name} = {value}"),
                    }),
                    Err(e) => report.refused_params.push(format!("step {i}: {e}")),
                },
            }
        }
        let out = control.step(input);
        let want = recorded.request();
        report.steps += 1;
        report.flight_s = row.now_s;
        if out.request == want {
            if let AutopilotRequest::Sticks(_) = want {
                compared_sticks += 1;
            }
            continue;
        }
        report.identical = false;
        report.differing_steps += 1;
        if report.first_divergence.is_none() {
            report.first_divergence = Some(Divergence {
                step: i as u64,
                t_s: row.now_s,
                state: recorded.state.name().to_string(),
                recorded: describe(want),
                replayed: describe(out.request),
            });
        }
        match (want, out.request) {
            (AutopilotRequest::Sticks(a), AutopilotRequest::Sticks(b)) => {
                compared_sticks += 1;
                let d = [b.pitch, b.roll, b.yaw, b.thrust].map(i32::from);
                let d0 = [a.pitch, a.roll, a.yaw, a.thrust].map(i32::from);
                for (k, axis) in
                    [&mut report.pitch, &mut report.roll, &mut report.yaw, &mut report.thrust].into_iter().enumerate()
                {
                    let diff = d[k] - d0[k];
                    axis.max_abs = axis.max_abs.max(diff.abs());
                    sums[k] += (diff as f64).powi(2);
                }
            }
            _ => report.differing_kind += 1,
        }
    }
    if report.steps == 0 {
        return Err(ReplayError::Bad { path: inputs_path, message: "no steps recorded".into() });
    }
    let n = compared_sticks.max(1) as f64;
    for (k, axis) in [&mut report.pitch, &mut report.roll, &mut report.yaw, &mut report.thrust].into_iter().enumerate()
    {
        axis.rms = (sums[k] / n).sqrt();
    }
    Ok(report)
}
