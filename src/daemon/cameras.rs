//! Camera backends beyond the PixArt driver: a recorded CSV replayed in real time, and
//! frames streamed over UDP by the hardware-in-the-loop bench. Both speak the raw-frame
//! CSV format of [`crate::record::frames`].

use std::net::UdpSocket;
use std::path::Path;

use irland_hal::camera::{IrCamera, IrFrame};
use irland_hal::time::Seconds;

use crate::record::frames::{is_header, parse_line, RawFrame};

#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("cannot read replay file {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("{path}:{line}: {message}")]
    Bad { path: String, line: usize, message: String },
    #[error("replay file {0} holds no frames")]
    Empty(String),
    #[error("replay finished")]
    Finished,
    #[error("UDP camera socket: {0}")]
    Socket(#[from] std::io::Error),
}

/// Replays recorded frames at their recorded pace, starting with the first read.
#[derive(Debug)]
pub struct ReplayCamera {
    frames: Vec<RawFrame>,
    next: usize,
    start: Option<(Seconds, Seconds)>,
    last: Option<usize>,
}

impl ReplayCamera {
    /// Loads and checks the whole file; a torn last line (a recorder killed mid-write)
    /// is dropped, any other bad line is an error naming it.
    pub fn open(path: &Path) -> Result<Self, SourceError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| SourceError::Read { path: p.clone(), source })?;
        let lines: Vec<&str> = text.lines().collect();
        let mut frames = Vec::new();
        for (i, line) in lines.iter().enumerate() {
            if line.trim().is_empty() || (i == 0 && is_header(line)) {
                continue;
            }
            match parse_line(line) {
                Ok(f) => frames.push(f),
                Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => {
                    tracing::warn!("{p}:{}: torn last line ignored", i + 1);
                }
                Err(message) => return Err(SourceError::Bad { path: p, line: i + 1, message }),
            }
        }
        if frames.is_empty() {
            return Err(SourceError::Empty(p));
        }
        Ok(ReplayCamera { frames, next: 0, start: None, last: None })
    }
}

impl IrCamera for ReplayCamera {
    type Error = SourceError;

    fn configure(&mut self) -> Result<(), SourceError> {
        Ok(())
    }

    fn read_frame(&mut self, now_s: Seconds) -> Result<IrFrame, SourceError> {
        let (t0_rec, t0_now) = *self.start.get_or_insert((self.frames[0].t_s, now_s));
        let rec_now = t0_rec + (now_s - t0_now);
        while self.next < self.frames.len() && self.frames[self.next].t_s <= rec_now {
            self.next += 1;
        }
        if self.next >= self.frames.len() && self.last == Some(self.frames.len() - 1) {
            return Err(SourceError::Finished);
        }
        let idx = self.next.saturating_sub(1);
        let repeated = self.last == Some(idx);
        self.last = Some(idx);
        Ok(IrFrame { t_sample_s: now_s, slots: self.frames[idx].slots, repeated, mount_rad: None })
    }
}

/// Receives frames as CSV lines in UDP datagrams; the latest one is the current frame.
#[derive(Debug)]
pub struct UdpCamera {
    socket: UdpSocket,
    latest: Option<RawFrame>,
    fresh: bool,
    pub bad_datagrams: u64,
}

impl UdpCamera {
    pub fn bind(addr: &str) -> Result<Self, SourceError> {
        let socket = UdpSocket::bind(addr)?;
        socket.set_nonblocking(true)?;
        Ok(UdpCamera { socket, latest: None, fresh: false, bad_datagrams: 0 })
    }

    pub fn local_addr(&self) -> std::io::Result<std::net::SocketAddr> {
        self.socket.local_addr()
    }
}

impl IrCamera for UdpCamera {
    type Error = SourceError;

    fn configure(&mut self) -> Result<(), SourceError> {
        Ok(())
    }

    fn read_frame(&mut self, now_s: Seconds) -> Result<IrFrame, SourceError> {
        let mut buf = [0u8; 512];
        loop {
            match self.socket.recv(&mut buf) {
                Ok(n) => {
                    match std::str::from_utf8(&buf[..n]).map_err(|e| e.to_string()).and_then(|s| parse_line(s.trim())) {
                        Ok(f) => {
                            self.latest = Some(f);
                            self.fresh = true;
                        }
                        Err(_) => self.bad_datagrams += 1,
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) => return Err(e.into()),
            }
        }
        let repeated = !std::mem::take(&mut self.fresh);
        Ok(IrFrame {
            t_sample_s: now_s,
            slots: self.latest.map(|f| f.slots).unwrap_or([None; 4]),
            repeated,
            // The bench sends the simulated mount angles with every frame.
            mount_rad: self.latest.filter(|f| f.attitude_rad.is_some()).map(|f| (f.pan_rad, f.tilt_rad)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replays_at_the_recorded_pace_and_ends() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.csv");
        std::fs::write(
            &p,
            "t_s,x1\n10.000,1,2,3,4,5,6,7,8,9,1023,1023,15\n10.010,2,2,3,4,5,6,7,8,9,1023,1023,15\n10.02",
        )
        .unwrap();
        let mut c = ReplayCamera::open(&p).unwrap();
        let a = c.read_frame(100.0).unwrap();
        assert_eq!(a.slots[0].unwrap().u_px, 1);
        assert!(c.read_frame(100.004).unwrap().repeated);
        assert_eq!(c.read_frame(100.011).unwrap().slots[0].unwrap().u_px, 2);
        assert!(matches!(c.read_frame(100.5), Err(SourceError::Finished)));
    }

    #[test]
    fn bad_line_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.csv");
        std::fs::write(&p, "1,2,3\n0.0,1,2,3,4,5,6,7,8,9,1023,1023,15\n").unwrap();
        let e = ReplayCamera::open(&p).unwrap_err().to_string();
        assert!(e.contains("f.csv:1"), "{e}");
    }

    #[test]
    fn udp_frames_arrive_and_repeat() {
        let mut cam = UdpCamera::bind("127.0.0.1:0").unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        tx.send_to(b"0.0,1,2,3,4,5,6,7,8,9,1023,1023,15", cam.local_addr().unwrap()).unwrap();
        tx.send_to(b"garbage", cam.local_addr().unwrap()).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(50));
        let f = cam.read_frame(1.0).unwrap();
        assert!(!f.repeated);
        assert_eq!(f.slots[0].unwrap().u_px, 1);
        assert!(cam.read_frame(1.1).unwrap().repeated);
        assert_eq!(cam.bad_datagrams, 1);
    }
}
