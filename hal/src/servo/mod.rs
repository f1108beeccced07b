//! Pan/tilt servos: angle ↔ pulse calibration, PWM backends, and angle feedback.

pub mod ads1115_emulator;
pub mod feedback;
pub mod mock;
pub mod pwm;

use std::time::Duration;

use crate::time::Seconds;

/// Servo frame period (50 Hz).
pub const SERVO_PERIOD: Duration = Duration::from_millis(20);

/// Calibration of one servo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoCalibration {
    /// Shortest pulse accepted, µs.
    pub pulse_min_us: f64,
    /// Pulse at the neutral angle, µs.
    pub pulse_neutral_us: f64,
    /// Longest pulse accepted, µs.
    pub pulse_max_us: f64,
    /// Output angle per microsecond of pulse width.
    pub deg_per_us: f64,
    /// The servo turns the other way round.
    pub reversed: bool,
    /// Largest commanded angular speed (slew limit), degrees per second.
    pub max_slew_dps: f64,
}

impl Default for ServoCalibration {
    /// An SG90-class servo: 1000–2000 µs ≈ ±90°, 600 °/s no-load.
    fn default() -> Self {
        ServoCalibration {
            pulse_min_us: 1000.0,
            pulse_neutral_us: 1500.0,
            pulse_max_us: 2000.0,
            deg_per_us: 0.18,
            reversed: false,
            max_slew_dps: 400.0,
        }
    }
}

impl ServoCalibration {
    fn sign(&self) -> f64 {
        if self.reversed {
            -1.0
        } else {
            1.0
        }
    }

    /// Pulse width for an angle, clamped to the calibrated range.
    pub fn pulse_for(&self, angle_rad: f64) -> Duration {
        let us = self.pulse_neutral_us + self.sign() * angle_rad.to_degrees() / self.deg_per_us;
        let us = if us.is_finite() { us } else { self.pulse_neutral_us };
        Duration::from_secs_f64(us.clamp(self.pulse_min_us, self.pulse_max_us) * 1e-6)
    }

    /// Angle that a pulse width commands.
    pub fn angle_for(&self, pulse: Duration) -> f64 {
        (self.sign() * (pulse.as_secs_f64() * 1e6 - self.pulse_neutral_us) * self.deg_per_us).to_radians()
    }

    /// Angle range reachable within the pulse limits, radians.
    pub fn range_rad(&self) -> (f64, f64) {
        let a = self.angle_for(Duration::from_secs_f64(self.pulse_min_us * 1e-6));
        let b = self.angle_for(Duration::from_secs_f64(self.pulse_max_us * 1e-6));
        (a.min(b), a.max(b))
    }

    /// Checks the pulses and scale.
    pub fn validate(&self) -> Result<(), &'static str> {
        if !(self.pulse_min_us < self.pulse_neutral_us && self.pulse_neutral_us < self.pulse_max_us) {
            return Err("pulses must satisfy pulse_min_us < pulse_neutral_us < pulse_max_us");
        }
        if !(500.0..=2500.0).contains(&self.pulse_min_us) || !(500.0..=2500.0).contains(&self.pulse_max_us) {
            return Err("servo pulses must lie within 500–2500 µs");
        }
        if !(self.deg_per_us > 0.0 && self.max_slew_dps > 0.0) {
            return Err("deg_per_us and max_slew_dps must be positive");
        }
        Ok(())
    }
}

/// Measured servo angles with their sample time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ServoAngles {
    /// When the angles were measured.
    pub t_sample_s: Seconds,
    /// Pan, radians, positive to the left.
    pub pan_rad: f64,
    /// Tilt, radians, positive down.
    pub tilt_rad: f64,
}

#[derive(Debug, thiserror::Error)]
/// Errors of the servo outputs and their feedback.
pub enum ServoError {
    #[error("PWM {channel}: {source}")]
    /// A PWM write failed.
    Pwm {
        /// The channel.
        channel: String,
        #[source]
        /// The write's error.
        source: std::io::Error,
    },
    #[error("servo feedback ADC: {0}")]
    /// The ADC could not be read.
    Feedback(String),
}

/// One PWM output driving a servo.
pub trait PwmOutput: Send {
    /// Sets the pulse width.
    fn set_pulse(&mut self, pulse: Duration) -> Result<(), ServoError>;
    /// Stops the output (the servo goes limp).
    fn disable(&mut self) -> Result<(), ServoError>;
}

/// A source of measured servo angles.
pub trait AngleFeedback: Send {
    /// Measured angles, stamped when the sensor sampled them (a read that begins at
    /// `now_s` may sample later); `commanded` helps models without a sensor.
    fn read(&mut self, commanded: (f64, f64), now_s: Seconds) -> Result<ServoAngles, ServoError>;
}

impl AngleFeedback for Box<dyn AngleFeedback> {
    fn read(&mut self, commanded: (f64, f64), now_s: Seconds) -> Result<ServoAngles, ServoError> {
        (**self).read(commanded, now_s)
    }
}

/// The pan/tilt unit as the flight stack sees it.
pub trait PanTilt: Send {
    /// Commands angles; the slew limit applies.
    fn command(&mut self, pan_rad: f64, tilt_rad: f64, now_s: Seconds) -> Result<(), ServoError>;
    /// Measured angles.
    fn measured(&mut self, now_s: Seconds) -> Result<ServoAngles, ServoError>;
    /// Moves to the safe pose (level, straight ahead) and holds it.
    fn safe_pose(&mut self, now_s: Seconds) -> Result<(), ServoError>;
}

/// Two calibrated servos on two PWM outputs plus a feedback source.
pub struct ServoPanTilt<P, F> {
    pan: (P, ServoCalibration),
    tilt: (P, ServoCalibration),
    feedback: F,
    /// Last commanded angles after the slew limit, and when.
    commanded: (f64, f64),
    last_command_s: Option<Seconds>,
    safe: (f64, f64),
}

impl<P: PwmOutput, F: AngleFeedback> ServoPanTilt<P, F> {
    /// The pair with its outputs, calibrations, feedback and safe pose (pan, tilt).
    pub fn new(
        pan: (P, ServoCalibration),
        tilt: (P, ServoCalibration),
        feedback: F,
        safe_pose_rad: (f64, f64),
    ) -> Self {
        ServoPanTilt { pan, tilt, feedback, commanded: safe_pose_rad, last_command_s: None, safe: safe_pose_rad }
    }

    fn slew(from: f64, to: f64, max_step: f64) -> f64 {
        from + (to - from).clamp(-max_step, max_step)
    }

    /// Gives back the outputs after moving to the safe pose.
    pub fn release(mut self, now_s: Seconds) -> Result<(P, P), ServoError> {
        self.safe_pose(now_s)?;
        Ok((self.pan.0, self.tilt.0))
    }
}

impl<P: PwmOutput, F: AngleFeedback> PanTilt for ServoPanTilt<P, F> {
    fn command(&mut self, pan_rad: f64, tilt_rad: f64, now_s: Seconds) -> Result<(), ServoError> {
        let dt = self.last_command_s.map_or(0.0, |t| (now_s - t).clamp(0.0, 0.1));
        self.last_command_s = Some(now_s);
        let (pr, tr) = (self.pan.1.range_rad(), self.tilt.1.range_rad());
        let pan = Self::slew(self.commanded.0, pan_rad.clamp(pr.0, pr.1), self.pan.1.max_slew_dps.to_radians() * dt);
        let tilt = Self::slew(self.commanded.1, tilt_rad.clamp(tr.0, tr.1), self.tilt.1.max_slew_dps.to_radians() * dt);
        if !(pan.is_finite() && tilt.is_finite()) {
            return Ok(());
        }
        self.commanded = (pan, tilt);
        self.pan.0.set_pulse(self.pan.1.pulse_for(pan))?;
        self.tilt.0.set_pulse(self.tilt.1.pulse_for(tilt))
    }

    fn measured(&mut self, now_s: Seconds) -> Result<ServoAngles, ServoError> {
        self.feedback.read(self.commanded, now_s)
    }

    fn safe_pose(&mut self, now_s: Seconds) -> Result<(), ServoError> {
        self.commanded = self.safe;
        self.last_command_s = Some(now_s);
        self.pan.0.set_pulse(self.pan.1.pulse_for(self.safe.0))?;
        self.tilt.0.set_pulse(self.tilt.1.pulse_for(self.safe.1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibration_round_trips_and_clamps() {
        let c = ServoCalibration::default();
        let p = c.pulse_for(30f64.to_radians());
        assert!((p.as_secs_f64() * 1e6 - (1500.0 + 30.0 / 0.18)).abs() < 1e-3);
        assert!((c.angle_for(p) - 30f64.to_radians()).abs() < 1e-5);
        assert_eq!(c.pulse_for(10.0), Duration::from_micros(2000));
        assert_eq!(c.pulse_for(f64::NAN), Duration::from_micros(1500));
        let r = ServoCalibration { reversed: true, ..c };
        assert!(r.pulse_for(0.2) < Duration::from_micros(1500));
        assert!(ServoCalibration { pulse_min_us: 1600.0, ..c }.validate().is_err());
    }
}
