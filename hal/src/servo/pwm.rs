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
        // A fresh export belongs to root until udev's rule hands it to the gpio group.
        retry_while_denied(UDEV_PERMISSION_WAIT, || pwm.write("period", SERVO_PERIOD.as_nanos() as u64))?;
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

/// How long a freshly exported channel may stay unwritable before udev fixes it.
const UDEV_PERMISSION_WAIT: Duration = Duration::from_secs(2);

/// Runs `op` until it succeeds or fails with anything but a permission error, retrying
/// every 20 ms for at most `wait`.
fn retry_while_denied(wait: Duration, mut op: impl FnMut() -> Result<(), ServoError>) -> Result<(), ServoError> {
    let start = std::time::Instant::now();
    loop {
        match op() {
            Err(ServoError::Pwm { source, .. })
                if source.kind() == std::io::ErrorKind::PermissionDenied && start.elapsed() < wait =>
            {
                std::thread::sleep(Duration::from_millis(20));
            }
            r => return r,
        }
    }
}

/// Hardware PWM on a Raspberry Pi through rppal (GPIO 12/18 = PWM0, 13/19 = PWM1).
pub struct RppalPwm {
    pwm: rppal::pwm::Pwm,
}

impl RppalPwm {
    /// Opens hardware PWM `channel` at the pulse `initial`; `pwmchip` names the chip where
    /// rppal's choice for the board is wrong (a Pi 5 on some kernels).
    pub fn open(pwmchip: Option<u8>, channel: u8, initial: Duration) -> Result<Self, ServoError> {
        let fail = |e: rppal::pwm::Error| ServoError::Pwm {
            channel: format!("rppal pwmchip{} pwm{channel}", pwmchip.map_or("(board)".into(), |c| c.to_string())),
            source: std::io::Error::other(e),
        };
        if let Some(chip) = pwmchip {
            let pwm = rppal::pwm::Pwm::with_pwmchip(chip, channel).map_err(fail)?;
            pwm.set_period(SERVO_PERIOD).map_err(fail)?;
            pwm.set_pulse_width(initial).map_err(fail)?;
            pwm.set_polarity(rppal::pwm::Polarity::Normal).map_err(fail)?;
            pwm.enable().map_err(fail)?;
            return Ok(RppalPwm { pwm });
        }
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
    fn a_permission_error_is_waited_out_for_udev_and_then_reported() {
        let denied =
            || ServoError::Pwm { channel: "pwm0/period".into(), source: std::io::ErrorKind::PermissionDenied.into() };
        let mut tries = 0;
        let r = retry_while_denied(Duration::from_secs(1), || {
            tries += 1;
            if tries < 4 {
                Err(denied())
            } else {
                Ok(())
            }
        });
        assert!(r.is_ok() && tries == 4, "udev fixed it on the fourth try");
        let start = std::time::Instant::now();
        let r = retry_while_denied(Duration::from_millis(100), || Err(denied()));
        assert!(matches!(r, Err(ServoError::Pwm { .. })) && start.elapsed() >= Duration::from_millis(100));
        let mut tries = 0;
        let r = retry_while_denied(Duration::from_secs(1), || {
            tries += 1;
            Err(ServoError::Pwm { channel: "x".into(), source: std::io::ErrorKind::NotFound.into() })
        });
        assert!(r.is_err() && tries == 1, "other errors are not retried");
    }

    #[test]
    fn an_rppal_chip_override_that_does_not_exist_is_named_in_the_error() {
        let e = RppalPwm::open(Some(97), 0, Duration::from_micros(1500)).err().expect("no pwmchip97 here");
        assert!(e.to_string().contains("pwmchip97"), "{e}");
    }

    #[test]
    fn missing_chip_is_a_clear_error() {
        let root = tempfile::tempdir().unwrap();
        let e = SysfsPwm::open(root.path(), 3, 0).unwrap_err();
        assert!(e.to_string().contains("pwmchip3"), "{e}");
    }
}
