//! `inputs.csv`: everything the control loop consumed, one row per step, so that
//! `irland replay` re-flies a run through the same loop. Numbers are written in their
//! shortest exact form, so a replayed step sees bit-for-bit the values the live one saw.
//!
//! Columns: `step,now_s,camera` (`frame|error|missing`), the frame (`t_sample_s`, the four
//! slots `x1,y1,s1…` with `1023,1023,15` for an empty slot as in `frames.csv`, `repeated`,
//! `mount_pan_rad,mount_tilt_rad`), the telemetry (`imu_t_s,roll_rad,pitch_rad,
//! heading_rad,climb_mps,flying,serial_switch,battery_v,link_ok,flight_mode,chksum_error,
//! gesture_attempts_failed,gestures_failed`), the servo feedback
//! (`servo_pan_rad,servo_tilt_rad,servo_errors`) and the ground-station requests applied
//! before the step (`requests`: `cmd:ID:NAME` and `param:NAME=VALUE`, `;`-separated).

use irland_hal::camera::{Blob, IrFrame};
use serde::{Deserialize, Serialize};

use crate::control_loop::{CameraInput, LoopInput, TelemetryInput};
use crate::groundstation::ToControl;
use crate::mission::Command;

/// File name inside a run folder.
pub const FILE: &str = "inputs.csv";

/// What the camera gave, as the `camera` column names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraKind {
    Frame,
    Error,
    Missing,
}

/// One row of `inputs.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputRecord {
    /// Step number from 0; a gap means rows were lost.
    pub step: u64,
    pub now_s: f64,
    pub camera: CameraKind,
    pub t_sample_s: Option<f64>,
    pub x1: Option<u16>,
    pub y1: Option<u16>,
    pub s1: Option<u8>,
    pub x2: Option<u16>,
    pub y2: Option<u16>,
    pub s2: Option<u8>,
    pub x3: Option<u16>,
    pub y3: Option<u16>,
    pub s3: Option<u8>,
    pub x4: Option<u16>,
    pub y4: Option<u16>,
    pub s4: Option<u8>,
    pub repeated: u8,
    pub mount_pan_rad: Option<f64>,
    pub mount_tilt_rad: Option<f64>,
    pub imu_t_s: f64,
    pub roll_rad: Option<f64>,
    pub pitch_rad: Option<f64>,
    pub heading_rad: Option<f64>,
    /// IMU_CALCDATA's height rate (absent in files written before it was recorded).
    #[serde(default)]
    pub climb_mps: Option<f64>,
    pub flying: u8,
    pub serial_switch: Option<u8>,
    pub battery_v: Option<f64>,
    pub link_ok: u8,
    /// LL_STATUS's flightMode word and `chksum_error` byte.
    #[serde(default)]
    pub flight_mode: Option<u16>,
    #[serde(default)]
    pub chksum_error: Option<u8>,
    /// The link's motor-gesture counters.
    #[serde(default)]
    pub gesture_attempts_failed: u64,
    #[serde(default)]
    pub gestures_failed: u64,
    pub servo_pan_rad: f64,
    pub servo_tilt_rad: f64,
    pub servo_errors: u64,
    pub requests: String,
}

/// A row that does not make a loop input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

const NO_BLOB: (u16, u16, u8) = (1023, 1023, 15);

impl InputRecord {
    /// A row with nothing known, at `now_s`.
    pub fn blank(now_s: f64) -> Self {
        InputRecord::new(
            0,
            &LoopInput {
                now_s,
                camera: CameraInput::Missing,
                telemetry: TelemetryInput::default(),
                servo_rad: (0.0, 0.0),
                servo_errors: 0,
                requests: Vec::new(),
            },
        )
    }

    /// The row of step `step`.
    pub fn new(step: u64, input: &LoopInput) -> Self {
        let frame = match input.camera {
            CameraInput::Frame(f) => Some(f),
            _ => None,
        };
        let slot = |k: usize| -> (Option<u16>, Option<u16>, Option<u8>) {
            match frame {
                None => (None, None, None),
                Some(f) => {
                    let (x, y, s) = f.slots[k].map_or(NO_BLOB, |b| (b.u_px, b.v_px, b.size));
                    (Some(x), Some(y), Some(s))
                }
            }
        };
        let (x1, y1, s1) = slot(0);
        let (x2, y2, s2) = slot(1);
        let (x3, y3, s3) = slot(2);
        let (x4, y4, s4) = slot(3);
        let t = &input.telemetry;
        let mut requests = String::new();
        for r in &input.requests {
            if !requests.is_empty() {
                requests.push(';');
            }
            match r {
                ToControl::Command { id, command } => requests.push_str(&format!("cmd:{id}:{}", command.name())),
                ToControl::Tunables { param, value, .. } => requests.push_str(&format!("param:{param}={value}")),
            }
        }
        InputRecord {
            step,
            now_s: input.now_s,
            camera: match input.camera {
                CameraInput::Frame(_) => CameraKind::Frame,
                CameraInput::Error => CameraKind::Error,
                CameraInput::Missing => CameraKind::Missing,
            },
            t_sample_s: frame.map(|f| f.t_sample_s),
            x1,
            y1,
            s1,
            x2,
            y2,
            s2,
            x3,
            y3,
            s3,
            x4,
            y4,
            s4,
            repeated: frame.is_some_and(|f| f.repeated) as u8,
            mount_pan_rad: frame.and_then(|f| f.mount_rad).map(|m| m.0),
            mount_tilt_rad: frame.and_then(|f| f.mount_rad).map(|m| m.1),
            imu_t_s: t.imu_t_s,
            roll_rad: t.attitude_rad.map(|a| a.0),
            pitch_rad: t.attitude_rad.map(|a| a.1),
            heading_rad: t.heading_rad,
            climb_mps: t.climb_mps,
            flying: t.flying as u8,
            serial_switch: t.serial_switch_on.map(u8::from),
            battery_v: t.battery_v,
            link_ok: t.link_ok as u8,
            flight_mode: t.flight_mode,
            chksum_error: t.chksum_error,
            gesture_attempts_failed: t.gesture_attempts_failed,
            gestures_failed: t.gestures_failed,
            servo_pan_rad: input.servo_rad.0,
            servo_tilt_rad: input.servo_rad.1,
            servo_errors: input.servo_errors,
            requests,
        }
    }

    /// The loop input of this row, with its ground-station requests still in writing
    /// (parameter changes need the replay's own parameter table to become tunables).
    pub fn to_input(&self) -> Result<(LoopInput, Vec<Request>), BadInput> {
        let camera = match self.camera {
            CameraKind::Error => CameraInput::Error,
            CameraKind::Missing => CameraInput::Missing,
            CameraKind::Frame => {
                let slot = |x: Option<u16>, y: Option<u16>, s: Option<u8>, k: usize| match (x, y, s) {
                    (Some(x), Some(y), Some(s)) if (x, y, s) == NO_BLOB => Ok(None),
                    (Some(x), Some(y), Some(s)) if x <= 1023 && y <= 767 && s <= 15 => {
                        Ok(Some(Blob { u_px: x, v_px: y, size: s }))
                    }
                    _ => Err(BadInput(format!("slot {k} is incomplete or outside the sensor's range"))),
                };
                CameraInput::Frame(IrFrame {
                    t_sample_s: self.t_sample_s.ok_or_else(|| BadInput("a frame without t_sample_s".into()))?,
                    slots: [
                        slot(self.x1, self.y1, self.s1, 1)?,
                        slot(self.x2, self.y2, self.s2, 2)?,
                        slot(self.x3, self.y3, self.s3, 3)?,
                        slot(self.x4, self.y4, self.s4, 4)?,
                    ],
                    repeated: self.repeated != 0,
                    mount_rad: self.mount_pan_rad.zip(self.mount_tilt_rad),
                })
            }
        };
        let requests =
            self.requests.split(';').filter(|r| !r.is_empty()).map(Request::parse).collect::<Result<Vec<_>, _>>()?;
        let input = LoopInput {
            now_s: self.now_s,
            camera,
            telemetry: TelemetryInput {
                imu_t_s: self.imu_t_s,
                attitude_rad: self.roll_rad.zip(self.pitch_rad),
                heading_rad: self.heading_rad,
                climb_mps: self.climb_mps,
                flying: self.flying != 0,
                serial_switch_on: self.serial_switch.map(|s| s != 0),
                battery_v: self.battery_v,
                link_ok: self.link_ok != 0,
                flight_mode: self.flight_mode,
                chksum_error: self.chksum_error,
                gesture_attempts_failed: self.gesture_attempts_failed,
                gestures_failed: self.gestures_failed,
            },
            servo_rad: (self.servo_pan_rad, self.servo_tilt_rad),
            servo_errors: self.servo_errors,
            requests: Vec::new(),
        };
        Ok((input, requests))
    }
}

/// A recorded ground-station request.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    Command { id: u64, command: Command },
    Param { name: String, value: f64 },
}

impl Request {
    fn parse(text: &str) -> Result<Request, BadInput> {
        let bad = || BadInput(format!("request {text:?} is not cmd:ID:NAME or param:NAME=VALUE"));
        if let Some(rest) = text.strip_prefix("cmd:") {
            let (id, name) = rest.split_once(':').ok_or_else(bad)?;
            let id = id.parse().map_err(|_| bad())?;
            let command = Command::from_name(name).ok_or_else(bad)?;
            return Ok(Request::Command { id, command });
        }
        let (name, value) = text.strip_prefix("param:").and_then(|r| r.split_once('=')).ok_or_else(bad)?;
        Ok(Request::Param { name: name.to_string(), value: value.parse().map_err(|_| bad())? })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_round_trip_through_csv_exactly() {
        let input = LoopInput {
            now_s: 12.345678901234567,
            camera: CameraInput::Frame(IrFrame {
                t_sample_s: 12.3441,
                slots: [
                    Some(Blob { u_px: 400, v_px: 380, size: 3 }),
                    None,
                    None,
                    Some(Blob { u_px: 0, v_px: 0, size: 0 }),
                ],
                repeated: true,
                mount_rad: Some((0.1, -1.0 / 3.0)),
            }),
            telemetry: TelemetryInput {
                imu_t_s: 12.33,
                attitude_rad: Some((0.001, -0.2)),
                heading_rad: None,
                climb_mps: Some(-0.123),
                flying: true,
                serial_switch_on: Some(false),
                battery_v: Some(11.9),
                link_ok: true,
                flight_mode: Some(0x61),
                chksum_error: Some(3),
                gesture_attempts_failed: 2,
                gestures_failed: 1,
            },
            servo_rad: (0.2, std::f64::consts::PI / 7.0),
            servo_errors: 3,
            requests: vec![ToControl::Command { id: 9, command: Command::Takeoff }],
        };
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(InputRecord::new(5, &input)).unwrap();
        let bytes = w.into_inner().unwrap();
        let row: InputRecord = csv::Reader::from_reader(bytes.as_slice()).deserialize().next().unwrap().unwrap();
        assert_eq!(row.step, 5);
        let (back, requests) = row.to_input().unwrap();
        assert_eq!(LoopInput { requests: input.requests.clone(), ..back }, input);
        assert_eq!(requests, [Request::Command { id: 9, command: Command::Takeoff }]);
    }

    #[test]
    fn files_from_before_the_height_rate_column_still_read() {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(InputRecord::blank(2.0)).unwrap();
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        let mut lines = text.lines().map(|l| l.split(',').collect::<Vec<_>>());
        let (header, row) = (lines.next().unwrap(), lines.next().unwrap());
        let k = header.iter().position(|h| *h == "climb_mps").unwrap();
        let drop =
            |v: &[&str]| v.iter().enumerate().filter(|(i, _)| *i != k).map(|(_, c)| *c).collect::<Vec<_>>().join(",");
        let old = format!("{}\n{}\n", drop(&header), drop(&row));
        let r: InputRecord = csv::Reader::from_reader(old.as_bytes()).deserialize().next().unwrap().unwrap();
        assert_eq!((r.now_s, r.climb_mps), (2.0, None));
    }

    #[test]
    fn bad_rows_say_what_is_wrong() {
        let mut r = InputRecord::blank(1.0);
        r.camera = CameraKind::Frame;
        assert!(r.to_input().unwrap_err().0.contains("t_sample_s"));
        r.t_sample_s = Some(1.0);
        assert!(r.to_input().unwrap_err().0.contains("slot 1"));
        let mut r = InputRecord::blank(1.0);
        r.requests = "cmd:x:take-off".into();
        assert!(r.to_input().unwrap_err().0.contains("cmd:ID:NAME"));
        r.requests = "param:PID_XY_P=8.5".into();
        assert_eq!(r.to_input().unwrap().1, [Request::Param { name: "PID_XY_P".into(), value: 8.5 }]);
    }
}
