//! The flight recorder: every control step appended to CSV and flushed at least every
//! 100 ms, so a `kill -9` loses at most that; readers skip a torn last line.
//!
//! A run writes four files into its own folder: `frames.csv` (the camera columns in the
//! `irland estimate` input format, replayable with `camera.backend = "replay"`),
//! `flight.csv` (estimate, setpoint, command, telemetry, state and events per step),
//! `inputs.csv` (everything the control loop consumed, for `irland replay`) and
//! `config.toml` (the effective config the run flew).
//! Oldest run folders are deleted when the total exceeds the configured cap.

pub mod frames;
pub mod inputs;
pub mod plot;
pub mod replay;
pub mod writer;

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use irland_hal::asctec::codec::CtrlInput;
use irland_hal::asctec::AutopilotRequest;
use serde::{Deserialize, Serialize};

use crate::mission::State;

/// One recorded control step: a row of `flight.csv`. Written and read through serde, so
/// the columns are the field names and cannot drift between writer and readers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlightRecord {
    pub t_s: f64,
    pub state: State,
    /// Sample time of the frame this step used (the step's own time without one).
    pub frame_t_s: f64,
    pub spots: usize,
    /// 1 when the estimator produced a pose this step.
    pub est_valid: u8,
    pub x_m: Option<f64>,
    pub y_m: Option<f64>,
    pub z_m: Option<f64>,
    pub yaw_rad: Option<f64>,
    pub confidence: Option<f64>,
    pub set_x_m: Option<f64>,
    pub set_y_m: Option<f64>,
    pub set_z_m: Option<f64>,
    pub cmd_pitch: Option<i16>,
    pub cmd_roll: Option<i16>,
    pub cmd_yaw: Option<i16>,
    pub cmd_thrust: Option<i16>,
    pub cmd_ctrl: Option<i16>,
    /// What the autopilot was asked for: `sticks`, `start-motors`, `stop-motors`, `release`.
    pub request: RequestKind,
    /// The mount angles the stack used.
    pub pan_rad: f64,
    pub tilt_rad: f64,
    pub roll_rad: Option<f64>,
    pub pitch_rad: Option<f64>,
    pub battery_v: Option<f64>,
    pub flying: u8,
    /// State changes and parameter changes of this step.
    pub event: String,
}

/// The kind of an [`AutopilotRequest`], as `flight.csv` names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RequestKind {
    Sticks,
    StartMotors,
    StopMotors,
    Release,
}

impl FlightRecord {
    /// Sets the request columns.
    pub fn set_request(&mut self, request: AutopilotRequest) {
        let c = match request {
            AutopilotRequest::Sticks(c) => Some(c),
            _ => None,
        };
        self.request = match request {
            AutopilotRequest::Sticks(_) => RequestKind::Sticks,
            AutopilotRequest::StartMotors => RequestKind::StartMotors,
            AutopilotRequest::StopMotors => RequestKind::StopMotors,
            AutopilotRequest::Release => RequestKind::Release,
        };
        self.cmd_pitch = c.map(|c| c.pitch);
        self.cmd_roll = c.map(|c| c.roll);
        self.cmd_yaw = c.map(|c| c.yaw);
        self.cmd_thrust = c.map(|c| c.thrust);
        self.cmd_ctrl = c.map(|c| c.ctrl);
    }

    /// The request the row records.
    pub fn request(&self) -> AutopilotRequest {
        match self.request {
            RequestKind::Sticks => AutopilotRequest::Sticks(CtrlInput {
                pitch: self.cmd_pitch.unwrap_or(0),
                roll: self.cmd_roll.unwrap_or(0),
                yaw: self.cmd_yaw.unwrap_or(0),
                thrust: self.cmd_thrust.unwrap_or(0),
                ctrl: self.cmd_ctrl.unwrap_or(0),
            }),
            RequestKind::StartMotors => AutopilotRequest::StartMotors,
            RequestKind::StopMotors => AutopilotRequest::StopMotors,
            RequestKind::Release => AutopilotRequest::Release,
        }
    }
}

impl FlightRecord {
    /// A row with nothing known yet, at `t_s`.
    pub fn blank(t_s: f64) -> Self {
        FlightRecord {
            t_s,
            state: State::Idle,
            frame_t_s: t_s,
            spots: 0,
            est_valid: 0,
            x_m: None,
            y_m: None,
            z_m: None,
            yaw_rad: None,
            confidence: None,
            set_x_m: None,
            set_y_m: None,
            set_z_m: None,
            cmd_pitch: None,
            cmd_roll: None,
            cmd_yaw: None,
            cmd_thrust: None,
            cmd_ctrl: None,
            request: RequestKind::Release,
            pan_rad: 0.0,
            tilt_rad: 0.0,
            roll_rad: None,
            pitch_rad: None,
            battery_v: None,
            flying: 0,
            event: String::new(),
        }
    }
}

/// What the recorder keeps of one step: the loop's input (for `irland replay`), the new
/// camera frame if any (for `frames.csv`) and the step's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    pub input: inputs::InputRecord,
    pub frame: Option<frames::RawFrame>,
    pub flight: FlightRecord,
}

/// Appends records; call [`Recorder::flush`] on a timer.
pub struct Recorder {
    dir: PathBuf,
    frames: BufWriter<File>,
    flight: csv::Writer<File>,
    inputs: csv::Writer<File>,
}

impl Recorder {
    /// Creates a new run folder under `root`, pruning old runs beyond `max_total_bytes`.
    pub fn create(root: &Path, max_total_bytes: u64) -> std::io::Result<Recorder> {
        fs::create_dir_all(root)?;
        prune(root, max_total_bytes)?;
        let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
        let mut dir = root.join(format!("run-{secs}"));
        let mut n = 1;
        while dir.exists() {
            dir = root.join(format!("run-{secs}-{n}"));
            n += 1;
        }
        fs::create_dir_all(&dir)?;
        let mut frames = BufWriter::new(File::create(dir.join("frames.csv"))?);
        writeln!(frames, "{}", frames::HEADER)?;
        let flight = csv::Writer::from_path(dir.join("flight.csv"))?;
        let inputs = csv::Writer::from_path(dir.join(inputs::FILE))?;
        Ok(Recorder { dir, frames, flight, inputs })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes the effective config of the run (what `irland replay` re-flies with).
    pub fn write_config(&self, cfg: &crate::config::Config) -> std::io::Result<()> {
        let text = toml::to_string(cfg).map_err(std::io::Error::other)?;
        fs::write(self.dir.join(replay::CONFIG_FILE), text)
    }

    pub fn append(&mut self, r: &StepRecord) -> std::io::Result<()> {
        if let Some(frame) = &r.frame {
            writeln!(self.frames, "{frame}")?;
        }
        self.inputs.serialize(&r.input).map_err(std::io::Error::other)?;
        self.flight.serialize(&r.flight).map_err(std::io::Error::other)
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.frames.flush()?;
        self.inputs.flush()?;
        self.flight.flush()
    }
}

fn dir_size(p: &Path) -> u64 {
    fs::read_dir(p).map_or(0, |rd| rd.flatten().filter_map(|e| e.metadata().ok()).map(|m| m.len()).sum())
}

/// Deletes the oldest `run-*` folders until the total is below `max_total_bytes`.
pub fn prune(root: &Path, max_total_bytes: u64) -> std::io::Result<()> {
    let mut runs: Vec<(std::time::SystemTime, PathBuf, u64)> = fs::read_dir(root)?
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("run-") && e.path().is_dir())
        .map(|e| {
            let t = e.metadata().and_then(|m| m.modified()).unwrap_or(std::time::UNIX_EPOCH);
            let p = e.path();
            let size = dir_size(&p);
            (t, p, size)
        })
        .collect();
    runs.sort();
    let mut total: u64 = runs.iter().map(|r| r.2).sum();
    for (_, p, size) in runs {
        if total <= max_total_bytes {
            break;
        }
        fs::remove_dir_all(&p)?;
        total -= size;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prunes_oldest_runs_beyond_the_cap() {
        let root = tempfile::tempdir().unwrap();
        for i in 0..3 {
            let d = root.path().join(format!("run-{i}"));
            fs::create_dir_all(&d).unwrap();
            fs::write(d.join("flight.csv"), vec![b'x'; 1000]).unwrap();
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        prune(root.path(), 2500).unwrap();
        assert!(!root.path().join("run-0").exists());
        assert!(root.path().join("run-1").exists() && root.path().join("run-2").exists());
    }

    #[test]
    fn records_are_flushed_and_readable() {
        let root = tempfile::tempdir().unwrap();
        let mut r = Recorder::create(root.path(), u64::MAX).unwrap();
        let mut flight = FlightRecord {
            state: State::Tracking,
            spots: 3,
            est_valid: 1,
            x_m: Some(1.2),
            battery_v: Some(12.1),
            flying: 1,
            event: "state: tracking, reached".into(),
            ..FlightRecord::blank(1.0)
        };
        let sticks = CtrlInput { pitch: -3, roll: 4, yaw: 5, thrust: 2100, ctrl: 15 };
        flight.set_request(AutopilotRequest::Sticks(sticks));
        let rec = StepRecord {
            input: inputs::InputRecord::blank(1.0),
            frame: Some(frames::parse_line("1.0000,1,2,3,4,5,6,7,8,9,1023,1023,15").unwrap()),
            flight: flight.clone(),
        };
        r.append(&rec).unwrap();
        r.flush().unwrap();
        let mut rd = csv::Reader::from_path(r.dir().join("flight.csv")).unwrap();
        let header: Vec<String> = rd.headers().unwrap().iter().map(str::to_string).collect();
        let back: FlightRecord = rd.deserialize().next().unwrap().unwrap();
        assert_eq!(back, flight, "the event's comma is quoted, not lost");
        assert_eq!(back.request(), AutopilotRequest::Sticks(sticks));
        for col in ["t_s", "state", "x_m", "set_x_m", "cmd_thrust", "cmd_ctrl", "request", "event"] {
            assert!(header.iter().any(|h| h == col), "{col} in {header:?}");
        }
    }
}
