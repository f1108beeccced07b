//! PWM backends: Linux sysfs (`/sys/class/pwm`, any board) and rppal (Raspberry Pi).

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Duration;

use super::{PwmOutput, ServoError, SERVO_PERIOD};

/// One channel of a sysfs PWM chip: `<root>/pwmchipN/pwmM/{period,duty_cycle,enable}`.
///
/// The root is configurable so tests can point it at a temporary tree. The channel is
/// exported if needed; writes go period → duty → enable, in nanoseconds.
#[derive(Debug)]
pub struct SysfsPwm {
    dir: PathBuf,
    name: String,
}

impl SysfsPwm {
    /// Exports and enables `pwm{channel}` of `pwmchip{chip}` under `root`.
    pub fn open(root: &Path, chip: u32, channel: u32) -> Result<Self, ServoError> {
        let chip_dir = root.join(format!("pwmchip{chip}"));
        let dir = chip_dir.join(format!("pwm{channel}"));
        let name = dir.display().to_string();
        let err = |source| ServoError::Pwm { channel: name.clone(), source };
        if !dir.exists() {
            fs::write(chip_dir.join("export"), channel.to_string()).map_err(err)?;
            // The kernel creates the directory asynchronously; udev then fixes permissions.
            for _ in 0..50 {
                if dir.join("period").exists() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        let mut pwm = SysfsPwm { dir, name };
        pwm.write("period", SERVO_PERIOD.as_nanos() as u64)?;
        Ok(pwm)
    }

    fn write(&mut self, attr: &str, value: u64) -> Result<(), ServoError> {
        fs::write(self.dir.join(attr), value.to_string())
            .map_err(|source| ServoError::Pwm { channel: format!("{}/{attr}", self.name), source })
    }
}

impl PwmOutput for SysfsPwm {
    fn set_pulse(&mut self, pulse: Duration) -> Result<(), ServoError> {
        self.write("duty_cycle", pulse.as_nanos() as u64)?;
        self.write("enable", 1)
    }

    fn disable(&mut self) -> Result<(), ServoError> {
        self.write("enable", 0)
    }
}

/// Hardware PWM on a Raspberry Pi through rppal (GPIO 12/18 = PWM0, 13/19 = PWM1).
pub struct RppalPwm {
    pwm: rppal::pwm::Pwm,
}

impl RppalPwm {
    /// Opens hardware PWM `channel` at the pulse `initial`.
    pub fn open(channel: u8, initial: Duration) -> Result<Self, ServoError> {
        let ch = match channel {
            0 => rppal::pwm::Channel::Pwm0,
            1 => rppal::pwm::Channel::Pwm1,
            2 => rppal::pwm::Channel::Pwm2,
            3 => rppal::pwm::Channel::Pwm3,
            _ => {
                return Err(ServoError::Pwm {
                    channel: format!("rppal pwm{channel}"),
                    source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "channel must be 0–3"),
                })
            }
        };
        let pwm = rppal::pwm::Pwm::with_period(ch, SERVO_PERIOD, initial, rppal::pwm::Polarity::Normal, true).map_err(
            |e| ServoError::Pwm { channel: format!("rppal pwm{channel}"), source: std::io::Error::other(e) },
        )?;
        Ok(RppalPwm { pwm })
    }
}

impl PwmOutput for RppalPwm {
    fn set_pulse(&mut self, pulse: Duration) -> Result<(), ServoError> {
        self.pwm
            .set_pulse_width(pulse)
            .map_err(|e| ServoError::Pwm { channel: "rppal".into(), source: std::io::Error::other(e) })
    }

    fn disable(&mut self) -> Result<(), ServoError> {
        self.pwm.disable().map_err(|e| ServoError::Pwm { channel: "rppal".into(), source: std::io::Error::other(e) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sysfs_channel_writes_period_duty_and_enable() {
        let root = tempfile::tempdir().unwrap();
        let chan = root.path().join("pwmchip0/pwm1");
        fs::create_dir_all(&chan).unwrap();
        for f in ["period", "duty_cycle", "enable"] {
            fs::write(chan.join(f), "0").unwrap();
        }
        let mut p = SysfsPwm::open(root.path(), 0, 1).unwrap();
        p.set_pulse(Duration::from_micros(1500)).unwrap();
        assert_eq!(fs::read_to_string(chan.join("period")).unwrap(), "20000000");
        assert_eq!(fs::read_to_string(chan.join("duty_cycle")).unwrap(), "1500000");
        assert_eq!(fs::read_to_string(chan.join("enable")).unwrap(), "1");
        p.disable().unwrap();
        assert_eq!(fs::read_to_string(chan.join("enable")).unwrap(), "0");
    }

    #[test]
    fn missing_chip_is_a_clear_error() {
        let root = tempfile::tempdir().unwrap();
        let e = SysfsPwm::open(root.path(), 3, 0).unwrap_err();
        assert!(e.to_string().contains("pwmchip3"), "{e}");
    }
}
