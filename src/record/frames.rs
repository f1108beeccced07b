//! The raw-frame CSV format shared by `irland estimate`, the recorder and the replay
//! camera: `t_s,x1,y1,s1,…,x4,y4,s4[,pan_rad,tilt_rad,roll_rad,pitch_rad]`, an empty slot
//! written `1023,1023,15` (the sensor's own "no blob").

use irland_hal::camera::Blob;

use crate::estimate::Observation;

pub const HEADER: &str = "t_s,x1,y1,s1,x2,y2,s2,x3,y3,s3,x4,y4,s4,pan_rad,tilt_rad,roll_rad,pitch_rad";

/// One parsed row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawFrame {
    pub t_s: f64,
    pub slots: [Option<Blob>; 4],
    pub pan_rad: f64,
    pub tilt_rad: f64,
    pub attitude_rad: Option<(f64, f64)>,
}

impl RawFrame {
    pub fn observation(&self) -> Observation {
        Observation {
            pan_rad: self.pan_rad,
            tilt_rad: self.tilt_rad,
            attitude_rad: self.attitude_rad,
            ..Observation::from_slots(self.slots)
        }
    }

    pub fn to_line(&self) -> String {
        self.to_string()
    }
}

/// The CSV line, written without intermediate allocations.
impl std::fmt::Display for RawFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.4}", self.t_s)?;
        for slot in &self.slots {
            match slot {
                Some(b) => write!(f, ",{},{},{}", b.u_px, b.v_px, b.size)?,
                None => f.write_str(",1023,1023,15")?,
            }
        }
        if let Some((roll, pitch)) = self.attitude_rad {
            write!(f, ",{:.5},{:.5},{roll:.5},{pitch:.5}", self.pan_rad, self.tilt_rad)?;
        }
        Ok(())
    }
}

/// True for a header line (first field `t_s`).
pub fn is_header(line: &str) -> bool {
    line.split(',').next().is_some_and(|f| f.trim() == "t_s")
}

/// Parses one data line; the error says what is wrong.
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
    let mut slots = [None; 4];
    for (k, slot) in slots.iter_mut().enumerate() {
        let x = num(1 + 3 * k, &format!("x{}", k + 1))?;
        let y = num(2 + 3 * k, &format!("y{}", k + 1))?;
        let s = num(3 + 3 * k, &format!("s{}", k + 1))?;
        if (x, y, s) == (1023.0, 1023.0, 15.0) {
            continue;
        }
        let integral = x.fract() == 0.0 && y.fract() == 0.0 && s.fract() == 0.0;
        if !integral || !(0.0..=1023.0).contains(&x) || !(0.0..=767.0).contains(&y) || !(0.0..=15.0).contains(&s) {
            return Err(format!(
                "slot {} ({x}, {y}, {s}) is outside the sensor's range (integers: x 0–1023, y 0–767, size 0–15)",
                k + 1
            ));
        }
        *slot = Some(Blob { u_px: x as u16, v_px: y as u16, size: s as u8 });
    }
    let mut frame = RawFrame { t_s, slots, pan_rad: 0.0, tilt_rad: 0.0, attitude_rad: None };
    if fields.len() == 17 {
        frame.pan_rad = num(13, "pan_rad")?;
        frame.tilt_rad = num(14, "tilt_rad")?;
        frame.attitude_rad = Some((num(15, "roll_rad")?, num(16, "pitch_rad")?));
    }
    Ok(frame)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_rows_with_and_without_attitude() {
        let f = parse_line("0.004,400,380,3,620,382,3,510,300,3,1023,1023,15").unwrap();
        assert_eq!(f.slots.iter().flatten().count(), 3);
        assert!(f.attitude_rad.is_none());
        let f = parse_line("0.004,400,380,3,620,382,3,510,300,3,512,420,2,0.1,0.2,0.01,-0.02").unwrap();
        assert_eq!(f.attitude_rad, Some((0.01, -0.02)));
        assert_eq!(f.pan_rad, 0.1);
        assert_eq!(parse_line(&f.to_line()).unwrap(), f);
    }

    #[test]
    fn reports_what_is_wrong() {
        assert!(parse_line("1,2,3").unwrap_err().contains("13 or 17 columns"));
        assert!(parse_line("0,400,380,3,620,382,3,510,300,3,512,abc,2").unwrap_err().contains("y4"));
        assert!(parse_line("0,400,900,3,620,382,3,510,300,3,512,420,2")
            .unwrap_err()
            .contains("outside the sensor's range"));
        assert!(parse_line("0,400.5,380,3,620,382,3,510,300,3,512,420,2")
            .unwrap_err()
            .contains("outside the sensor's range"));
        assert!(parse_line("NaN,400,380,3,620,382,3,510,300,3,512,420,2").unwrap_err().contains("t_s"));
    }
}
