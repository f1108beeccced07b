//! The flight recorder: every control step appended to CSV and flushed at least every
//! 100 ms, so a `kill -9` loses at most that; readers skip a torn last line.
//!
//! A run writes two files into its own folder: `frames.csv` (the camera columns in the
//! `irland estimate` input format, replayable with `camera.backend = "replay"`) and
//! `flight.csv` (estimate, setpoint, command, telemetry, state and events per step).
//! Oldest run folders are deleted when the total exceeds the configured cap.

pub mod frames;
pub mod plot;
pub mod writer;

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Header of `flight.csv`.
pub const FLIGHT_HEADER: &str = "t_s,state,frame_t_s,spots,est_valid,x_m,y_m,z_m,yaw_rad,confidence,\
set_x_m,set_y_m,set_z_m,cmd_pitch,cmd_roll,cmd_yaw,cmd_thrust,cmd_ctrl,pan_rad,tilt_rad,roll_rad,pitch_rad,battery_v,flying,event";

/// One recorded control step.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightRecord {
    pub t_s: f64,
    pub state: &'static str,
    /// The new camera frame of this step (repeats are not written to `frames.csv`).
    pub frame: Option<frames::RawFrame>,
    pub frame_t_s: f64,
    pub spots: usize,
    pub estimate: Option<(nalgebra::Vector3<f64>, f64, f64)>,
    pub setpoint: Option<nalgebra::Vector3<f64>>,
    pub command: Option<irland_hal::asctec::codec::CtrlInput>,
    pub pan_tilt_rad: (f64, f64),
    pub attitude_rad: Option<(f64, f64)>,
    pub battery_v: Option<f64>,
    pub flying: bool,
    pub event: String,
}

/// An optional number with fixed decimals; empty when absent.
struct Opt(Option<f64>, usize);

impl std::fmt::Display for Opt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            Some(v) => write!(f, "{v:.*}", self.1),
            None => Ok(()),
        }
    }
}

/// An optional integer; empty when absent.
struct OptInt(Option<i16>);

impl std::fmt::Display for OptInt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            Some(v) => write!(f, "{v}"),
            None => Ok(()),
        }
    }
}

/// The `flight.csv` row, written without intermediate allocations (the recorder runs on
/// the control path).
impl std::fmt::Display for FlightRecord {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (valid, x, y, z, yaw, conf) = match self.estimate {
            Some((p, yaw, c)) => ("1", Some(p.x), Some(p.y), Some(p.z), Some(yaw), Some(c)),
            None => ("0", None, None, None, None, None),
        };
        let c = self.command;
        let sp = self.setpoint;
        write!(
            f,
            "{:.4},{},{:.4},{},{},{},{},{},{},{},{},{},{},",
            self.t_s,
            self.state,
            self.frame_t_s,
            self.spots,
            valid,
            Opt(x, 4),
            Opt(y, 4),
            Opt(z, 4),
            Opt(yaw, 4),
            Opt(conf, 1),
            Opt(sp.map(|s| s.x), 4),
            Opt(sp.map(|s| s.y), 4),
            Opt(sp.map(|s| s.z), 4),
        )?;
        write!(
            f,
            "{},{},{},{},{},{:.4},{:.4},{},{},{},{},",
            OptInt(c.map(|c| c.pitch)),
            OptInt(c.map(|c| c.roll)),
            OptInt(c.map(|c| c.yaw)),
            OptInt(c.map(|c| c.thrust)),
            OptInt(c.map(|c| c.ctrl)),
            self.pan_tilt_rad.0,
            self.pan_tilt_rad.1,
            Opt(self.attitude_rad.map(|a| a.0), 4),
            Opt(self.attitude_rad.map(|a| a.1), 4),
            Opt(self.battery_v, 2),
            self.flying as u8,
        )?;
        for ch in self.event.chars() {
            std::fmt::Write::write_char(f, if ch == ',' { ';' } else { ch })?;
        }
        Ok(())
    }
}

/// Appends records; call [`Recorder::flush`] on a timer.
pub struct Recorder {
    dir: PathBuf,
    frames: BufWriter<File>,
    flight: BufWriter<File>,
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
        let mut flight = BufWriter::new(File::create(dir.join("flight.csv"))?);
        writeln!(flight, "{FLIGHT_HEADER}")?;
        Ok(Recorder { dir, frames, flight })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn append(&mut self, r: &FlightRecord) -> std::io::Result<()> {
        if let Some(frame) = &r.frame {
            writeln!(self.frames, "{frame}")?;
        }
        writeln!(self.flight, "{r}")
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.frames.flush()?;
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
        let rec = FlightRecord {
            t_s: 1.0,
            state: "tracking",
            frame: Some(frames::parse_line("1.0000,1,2,3,4,5,6,7,8,9,1023,1023,15").unwrap()),
            frame_t_s: 0.99,
            spots: 3,
            estimate: Some((nalgebra::Vector3::new(1.2, 0.0, 0.2), 0.01, 90.0)),
            setpoint: None,
            command: None,
            pan_tilt_rad: (0.0, 0.1),
            attitude_rad: None,
            battery_v: Some(12.1),
            flying: true,
            event: "state: tracking, reached".into(),
        };
        r.append(&rec).unwrap();
        r.flush().unwrap();
        let text = fs::read_to_string(r.dir().join("flight.csv")).unwrap();
        let row = text.lines().nth(1).unwrap();
        assert_eq!(row.split(',').count(), FLIGHT_HEADER.split(',').count(), "{row}");
        assert!(row.ends_with("state: tracking; reached"));
    }
}
