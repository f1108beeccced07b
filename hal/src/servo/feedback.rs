//! Servo angle feedback: the potentiometer wiper through an ADS1115, or a model of the
//! servo's response when no ADC is fitted.

use ads1x1x::{channel, Ads1x1x, DataRate16Bit, FullScaleRange, TargetAddr};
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

/// Both pots on one ADS1115 (pan on AIN0, tilt on AIN1), ±4.096 V range, 860 samples/s:
/// two single-shot conversions take ~2.4 ms of the 20 ms servo tick (at the default
/// 128 SPS they took 16 ms). The status polls are bounded, so a stuck conversion is an
/// error, not a thread that spins on the camera's bus forever.
pub struct Ads1115Feedback<I2C> {
    adc: Ads1x1x<I2C, ads1x1x::ic::Ads1115, ads1x1x::ic::Resolution16Bit, ads1x1x::mode::OneShot>,
    pan: PotCalibration,
    tilt: PotCalibration,
}

const VOLTS_PER_LSB: f64 = 4.096 / 32768.0;

/// Status polls per conversion before giving up: a conversion at 860 SPS takes 1.2 ms,
/// a poll at 400 kHz ~0.1 ms.
pub const MAX_POLLS_PER_CONVERSION: u32 = 40;

impl<I2C: I2c> Ads1115Feedback<I2C> {
    /// Opens the ADC on `i2c` at its default address.
    pub fn new(i2c: I2C, pan: PotCalibration, tilt: PotCalibration) -> Result<Self, ServoError> {
        let mut adc = Ads1x1x::new_ads1115(i2c, TargetAddr::default());
        adc.set_full_scale_range(FullScaleRange::Within4_096V).map_err(|e| ServoError::Feedback(format!("{e:?}")))?;
        adc.set_data_rate(DataRate16Bit::Sps860).map_err(|e| ServoError::Feedback(format!("{e:?}")))?;
        Ok(Ads1115Feedback { adc, pan, tilt })
    }

    /// One single-shot conversion, polled at most [`MAX_POLLS_PER_CONVERSION`] times.
    fn convert<C>(&mut self, ch: impl Fn() -> C, name: &str) -> Result<i16, ServoError>
    where
        C: ads1x1x::ChannelId<Ads1x1x<I2C, ads1x1x::ic::Ads1115, ads1x1x::ic::Resolution16Bit, ads1x1x::mode::OneShot>>,
        I2C::Error: core::fmt::Debug,
    {
        for _ in 0..MAX_POLLS_PER_CONVERSION {
            match self.adc.read(ch()) {
                Ok(v) => return Ok(v),
                Err(nb::Error::WouldBlock) => continue,
                Err(nb::Error::Other(e)) => return Err(ServoError::Feedback(format!("{name}: {e:?}"))),
            }
        }
        Err(ServoError::Feedback(format!("{name}: no conversion after {MAX_POLLS_PER_CONVERSION} polls")))
    }
}

impl<I2C: I2c + Send> AngleFeedback for Ads1115Feedback<I2C>
where
    I2C::Error: core::fmt::Debug,
{
    fn read(&mut self, _commanded: (f64, f64), _now_s: Seconds) -> Result<(f64, f64), ServoError> {
        let a0 = self.convert(|| channel::SingleA0, "AIN0")?;
        let a1 = self.convert(|| channel::SingleA1, "AIN1")?;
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

    /// Starts the model from angles measured at `now_s` (so that it takes over from the
    /// last good reading when a sensor fails).
    pub fn follow(&mut self, angles: (f64, f64), now_s: Seconds) {
        self.state = Some((angles, now_s));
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
        let rate = [0x01, 0x83, 0xE3]; // 860 SPS (bits 7:5 = 111)
        let start_a0 = [0x01, 0xC3, 0xE3];
        let start_a1 = [0x01, 0xD3, 0xE3];
        let expectations = [
            Transaction::write(addr, fsr.to_vec()),
            Transaction::write(addr, rate.to_vec()),
            // AIN0: not busy → start → done → conversion
            Transaction::write_read(addr, vec![0x01], vec![0x83, 0xE3]),
            Transaction::write(addr, start_a0.to_vec()),
            Transaction::write_read(addr, vec![0x01], vec![0xC3, 0xE3]),
            Transaction::write_read(addr, vec![0x00], vec![0x40, 0x00]),
            // AIN1
            Transaction::write_read(addr, vec![0x01], vec![0xC3, 0xE3]),
            Transaction::write(addr, start_a1.to_vec()),
            Transaction::write_read(addr, vec![0x01], vec![0xD3, 0xE3]),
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

    #[test]
    fn a_conversion_that_never_finishes_is_an_error_after_bounded_polls() {
        let addr = 0x48;
        let mut expectations =
            vec![Transaction::write(addr, vec![0x01, 0x83, 0x83]), Transaction::write(addr, vec![0x01, 0x83, 0xE3])];
        // Busy (OS bit clear) on every poll.
        expectations
            .extend((0..MAX_POLLS_PER_CONVERSION).map(|_| Transaction::write_read(addr, vec![0x01], vec![0x03, 0xE3])));
        let mut i2c = Mock::new(&expectations);
        let cal = PotCalibration { volts_at_neutral: 1.65, deg_per_volt: 60.0 };
        let mut fb = Ads1115Feedback::new(i2c.clone(), cal, cal).unwrap();
        let e = fb.read((0.0, 0.0), 0.0).unwrap_err().to_string();
        assert!(e.contains("AIN0: no conversion after 40 polls"), "{e}");
        i2c.done();
    }
}
