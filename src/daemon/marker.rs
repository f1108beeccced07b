//! The airborne marker: a file in the state directory that exists while the vehicle is
//! in the air under irland's control, so that a daemon started again in flight (a crash,
//! a watchdog restart, SIGKILL) knows it was flying before any telemetry arrives. It never
//! leads to a motor stop: it only keeps the new process from taking off again on its own
//! and tells the operator what happened.

use std::path::{Path, PathBuf};

/// File name inside the state directory.
pub const FILE: &str = "airborne";

#[derive(Debug)]
pub struct AirborneMarker {
    path: PathBuf,
    set: bool,
}

impl AirborneMarker {
    /// The marker in `dir`; whether the last run left it behind (it was flying).
    pub fn open(dir: &Path) -> std::io::Result<(Self, bool)> {
        std::fs::create_dir_all(dir)?;
        let path = dir.join(FILE);
        let found = path.exists();
        Ok((AirborneMarker { path, set: found }, found))
    }

    /// Sets or clears the marker when the airborne state changes. The write (a few bytes
    /// and a rename) runs off the control task.
    pub fn update(&mut self, airborne: bool, now_s: f64) {
        if airborne == self.set {
            return;
        }
        self.set = airborne;
        let path = self.path.clone();
        tokio::task::spawn_blocking(move || {
            let r = if airborne {
                write_atomically(&path, &format!("airborne since {now_s:.3} s\n"))
            } else {
                remove(&path)
            };
            if let Err(e) = r {
                tracing::warn!(path = %path.display(), error = %e, "airborne marker not updated");
            }
        });
    }
}

fn write_atomically(path: &Path, text: &str) -> std::io::Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path)
}

fn remove(path: &Path) -> std::io::Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
        _ => Ok(()),
    }
}
