//! Servo angle feedback: the potentiometer wiper through an ADS1115, or a model of the
//! servo's response when no ADC is fitted.

use ads1x1x::{channel, Ads1x1x, FullScaleRange, TargetAddr};
use embedded_hal::i2c::I2c;

use super::{AngleFeedback, ServoError};
use crate::time::Seconds;

/// Linear voltage → angle map of one potentiometer: angle = (v − v_neutral)·deg_per_volt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PotCalibration {
    /// Volts at the neutral angle.
    pub volts_at_neutral: f64,
    /// Degrees per volt.
    pub deg_per_volt: f64,
}

impl PotCalibration {
    /// The angle at `volts`.
    pub fn angle_rad(&self, volts: f64) -> f64 {
        ((volts - self.volts_at_neutral) * self.deg_per_volt).to_radians()
    }
}

/// Both pots on one ADS1115 (pan on AIN0, tilt on AIN1), ±4.096 V range.
pub struct Ads1115Feedback<I2C> {
    adc: Ads1x1x<I2C, ads1x1x::ic::Ads1115, ads1x1x::ic::Resolution16Bit, ads1x1x::mode::OneShot>,
    pan: PotCalibration,
    tilt: PotCalibration,
}

const VOLTS_PER_LSB: f64 = 4.096 / 32768.0;

impl<I2C: I2c> Ads1115Feedback<I2C> {
    /// Opens the ADC on `i2c` at its default address.
    pub fn new(i2c: I2C, pan: PotCalibration, tilt: PotCalibration) -> Result<Self, ServoError> {
        let mut adc = Ads1x1x::new_ads1115(i2c, TargetAddr::default());
        adc.set_full_scale_range(FullScaleRange::Within4_096V).map_err(|e| ServoError::Feedback(format!("{e:?}")))?;
        Ok(Ads1115Feedback { adc, pan, tilt })
    }
}

impl<I2C: I2c + Send> AngleFeedback for Ads1115Feedback<I2C>
where
    I2C::Error: core::fmt::Debug,
{
    fn read(&mut self, _commanded: (f64, f64), _now_s: Seconds) -> Result<(f64, f64), ServoError> {
        let a0 =
            nb::block!(self.adc.read(channel::SingleA0)).map_err(|e| ServoError::Feedback(format!("AIN0: {e:?}")))?;
        let a1 =
            nb::block!(self.adc.read(channel::SingleA1)).map_err(|e| ServoError::Feedback(format!("AIN1: {e:?}")))?;
        Ok((self.pan.angle_rad(a0 as f64 * VOLTS_PER_LSB), self.tilt.angle_rad(a1 as f64 * VOLTS_PER_LSB)))
    }
}

/// Without a sensor: the angle follows the command through a first-order lag.
#[derive(Debug, Clone)]
pub struct ModelFeedback {
    time_constant_s: f64,
    state: Option<((f64, f64), Seconds)>,
}

impl ModelFeedback {
    /// 15 ms: the short lag of a hobby servo after its slew limit.
    pub fn new(time_constant_s: f64) -> Self {
        ModelFeedback { time_constant_s, state: None }
    }
}

impl AngleFeedback for ModelFeedback {
    fn read(&mut self, commanded: (f64, f64), now_s: Seconds) -> Result<(f64, f64), ServoError> {
        let next = match self.state {
            None => commanded,
            Some(((p, t), t0)) => {
                let a = 1.0 - (-(now_s - t0).max(0.0) / self.time_constant_s).exp();
                (p + a * (commanded.0 - p), t + a * (commanded.1 - t))
            }
        };
        self.state = Some((next, now_s));
        Ok(next)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_hal_mock::eh1::i2c::{Mock, Transaction};

    #[test]
    fn model_lags_then_settles_on_the_command() {
        let mut m = ModelFeedback::new(0.015);
        m.read((0.0, 0.0), 0.0).unwrap();
        let (p, _) = m.read((1.0, 0.0), 0.015).unwrap();
        assert!((p - 0.632).abs() < 0.01, "{p}");
        let (p, _) = m.read((1.0, 0.0), 0.2).unwrap();
        assert!((p - 1.0).abs() < 1e-3);
    }

    #[test]
    fn ads1115_reads_both_pots() {
        // Config register 0x01: the full-scale range, then per channel a status read, a
        // one-shot start, a status poll (conversion done) and the conversion register 0x00.
        let addr = 0x48;
        let fsr = [0x01, 0x83, 0x83]; // PGA ±4.096 V (bits 11:9 = 001) on the default config
        let start_a0 = [0x01, 0xC3, 0x83];
        let start_a1 = [0x01, 0xD3, 0x83];
        let expectations = [
            Transaction::write(addr, fsr.to_vec()),
            // AIN0: not busy → start → done → conversion
            Transaction::write_read(addr, vec![0x01], vec![0x83, 0x83]),
            Transaction::write(addr, start_a0.to_vec()),
            Transaction::write_read(addr, vec![0x01], vec![0xC3, 0x83]),
            Transaction::write_read(addr, vec![0x00], vec![0x40, 0x00]),
            // AIN1
            Transaction::write_read(addr, vec![0x01], vec![0xC3, 0x83]),
            Transaction::write(addr, start_a1.to_vec()),
            Transaction::write_read(addr, vec![0x01], vec![0xD3, 0x83]),
            Transaction::write_read(addr, vec![0x00], vec![0x20, 0x00]),
        ];
        let mut i2c = Mock::new(&expectations);
        let cal = PotCalibration { volts_at_neutral: 1.65, deg_per_volt: 60.0 };
        let mut fb = Ads1115Feedback::new(i2c.clone(), cal, cal).unwrap();
        let (pan, tilt) = fb.read((0.0, 0.0), 0.0).unwrap();
        // 0x4000 = 2.048 V, 0x2000 = 1.024 V
        assert!((pan - ((2.048 - 1.65) * 60.0f64).to_radians()).abs() < 1e-6);
        assert!((tilt - ((1.024 - 1.65) * 60.0f64).to_radians()).abs() < 1e-6);
        i2c.done();
    }
}
