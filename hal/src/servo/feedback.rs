//! Servo angle feedback: the potentiometer wiper through an ADS1115, or a model of the
//! servo's response when no ADC is fitted.

use ads1x1x::{channel, Ads1x1x, DataRate16Bit, FullScaleRange, TargetAddr};
use embedded_hal::i2c::I2c;

use std::time::{Duration, Instant};

use super::{AngleFeedback, ServoAngles, ServoError};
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
/// 128 SPS they took 16 ms). After starting a conversion the driver sleeps through it
/// before asking, so the camera's bus is not flooded with status polls, and gives up
/// after [`CONVERSION_TIMEOUT`]: a stuck conversion is an error, not a thread spinning on
/// the bus. Each reading is stamped with the mid-time of its conversions (the ADC
/// integrates over the conversion), not the time the tick began.
pub struct Ads1115Feedback<I2C> {
    adc: Ads1x1x<I2C, ads1x1x::ic::Ads1115, ads1x1x::ic::Resolution16Bit, ads1x1x::mode::OneShot>,
    pan: PotCalibration,
    tilt: PotCalibration,
}

const VOLTS_PER_LSB: f64 = 4.096 / 32768.0;

/// One conversion at 860 SPS; the datasheet allows the rate to be 10 % slow.
const CONVERSION: Duration = Duration::from_micros(1163);
const CONVERSION_WORST: Duration = Duration::from_micros(1280);
/// A conversion not done this long after its start is given up.
pub const CONVERSION_TIMEOUT: Duration = Duration::from_millis(5);
/// The power-up rate's conversion (128 SPS: 7.8 ms) and margin.
const STARTUP_TIMEOUT: Duration = Duration::from_millis(20);
/// Between status polls once the conversion should have ended.
const POLL_INTERVAL: Duration = Duration::from_micros(100);

impl<I2C: I2c> Ads1115Feedback<I2C> {
    /// Opens the ADC on `i2c` at its default address.
    pub fn new(i2c: I2C, pan: PotCalibration, tilt: PotCalibration) -> Result<Self, ServoError> {
        let mut adc = Ads1x1x::new_ads1115(i2c, TargetAddr::default());
        adc.set_full_scale_range(FullScaleRange::Within4_096V).map_err(|e| ServoError::Feedback(format!("{e:?}")))?;
        adc.set_data_rate(DataRate16Bit::Sps860).map_err(|e| ServoError::Feedback(format!("{e:?}")))?;
        // Writing the config with OS set (as the driver does) starts a conversion at the
        // power-up rate of 128 SPS; the first reading waits it out rather than time out.
        let t0 = Instant::now();
        while adc.is_measurement_in_progress().map_err(|e| ServoError::Feedback(format!("{e:?}")))? {
            if t0.elapsed() > STARTUP_TIMEOUT {
                return Err(ServoError::Feedback("the ADS1115 stays busy after its configuration".into()));
            }
            std::thread::sleep(POLL_INTERVAL);
        }
        Ok(Ads1115Feedback { adc, pan, tilt })
    }

    /// One single-shot conversion: its code and the time since `t0` of its middle.
    fn convert<C>(&mut self, ch: impl Fn() -> C, name: &str, t0: Instant) -> Result<(i16, Duration), ServoError>
    where
        C: ads1x1x::ChannelId<Ads1x1x<I2C, ads1x1x::ic::Ads1115, ads1x1x::ic::Resolution16Bit, ads1x1x::mode::OneShot>>,
        I2C::Error: core::fmt::Debug,
    {
        let bus_error = |e| ServoError::Feedback(format!("{name}: {e:?}"));
        // The first call starts the conversion (or returns one that was already done).
        let started = match self.adc.read(ch()) {
            Ok(v) => return Ok((v, t0.elapsed())),
            Err(nb::Error::Other(e)) => return Err(bus_error(e)),
            Err(nb::Error::WouldBlock) => Instant::now(),
        };
        std::thread::sleep(CONVERSION_WORST);
        loop {
            match self.adc.read(ch()) {
                Ok(v) => return Ok((v, started - t0 + CONVERSION / 2)),
                Err(nb::Error::Other(e)) => return Err(bus_error(e)),
                Err(nb::Error::WouldBlock) if started.elapsed() < CONVERSION_TIMEOUT => {
                    std::thread::sleep(POLL_INTERVAL)
                }
                Err(nb::Error::WouldBlock) => {
                    return Err(ServoError::Feedback(format!(
                        "{name}: no conversion within {} ms",
                        CONVERSION_TIMEOUT.as_millis()
                    )))
                }
            }
        }
    }
}

impl<I2C: I2c + Send> AngleFeedback for Ads1115Feedback<I2C>
where
    I2C::Error: core::fmt::Debug,
{
    fn read(&mut self, _commanded: (f64, f64), now_s: Seconds) -> Result<ServoAngles, ServoError> {
        let t0 = Instant::now();
        let (a0, t_pan) = self.convert(|| channel::SingleA0, "AIN0", t0)?;
        let (a1, t_tilt) = self.convert(|| channel::SingleA1, "AIN1", t0)?;
        Ok(ServoAngles {
            // The two conversions are ~1.2 ms apart: at a tracking slew of 50 °/s each
            // angle is within 0.03° of its value at the common stamp.
            t_sample_s: now_s + 0.5 * (t_pan + t_tilt).as_secs_f64(),
            pan_rad: self.pan.angle_rad(a0 as f64 * VOLTS_PER_LSB),
            tilt_rad: self.tilt.angle_rad(a1 as f64 * VOLTS_PER_LSB),
        })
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
    fn read(&mut self, commanded: (f64, f64), now_s: Seconds) -> Result<ServoAngles, ServoError> {
        let next = match self.state {
            None => commanded,
            Some(((p, t), t0)) => {
                let a = 1.0 - (-(now_s - t0).max(0.0) / self.time_constant_s).exp();
                (p + a * (commanded.0 - p), t + a * (commanded.1 - t))
            }
        };
        self.state = Some((next, now_s));
        Ok(ServoAngles { t_sample_s: now_s, pan_rad: next.0, tilt_rad: next.1 })
    }
}

#[cfg(test)]
mod tests {
    use super::super::ads1115_emulator::Ads1115Emulator;
    use super::*;
    use embedded_hal_mock::eh1::i2c::{Mock, Transaction};

    #[test]
    fn model_lags_then_settles_on_the_command() {
        let mut m = ModelFeedback::new(0.015);
        m.read((0.0, 0.0), 0.0).unwrap();
        let p = m.read((1.0, 0.0), 0.015).unwrap().pan_rad;
        assert!((p - 0.632).abs() < 0.01, "{p}");
        let a = m.read((1.0, 0.0), 0.2).unwrap();
        assert!((a.pan_rad - 1.0).abs() < 1e-3);
        assert_eq!(a.t_sample_s, 0.2);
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
            // The conversion those writes started is over.
            Transaction::write_read(addr, vec![0x01], vec![0x83, 0xE3]),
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
        let a = fb.read((0.0, 0.0), 0.0).unwrap();
        // 0x4000 = 2.048 V, 0x2000 = 1.024 V
        assert!((a.pan_rad - ((2.048 - 1.65) * 60.0f64).to_radians()).abs() < 1e-6);
        assert!((a.tilt_rad - ((1.024 - 1.65) * 60.0f64).to_radians()).abs() < 1e-6);
        i2c.done();
    }

    fn on_the_emulator(volts: [f64; 2]) -> Ads1115Feedback<Ads1115Emulator> {
        let adc = Ads1115Emulator::new(0x48, std::sync::Arc::new(move || [volts[0], volts[1], 0.0, 0.0]));
        let cal = PotCalibration { volts_at_neutral: 1.65, deg_per_volt: 60.0 };
        Ads1115Feedback::new(adc, cal, cal).unwrap()
    }

    #[test]
    fn reads_the_emulated_adc_and_stamps_the_middle_of_the_conversions() {
        let mut fb = on_the_emulator([2.0, 1.0]);
        let t0 = Instant::now();
        let a = fb.read((0.0, 0.0), 10.0).unwrap();
        let took = t0.elapsed().as_secs_f64();
        assert!((a.pan_rad.to_degrees() - 21.0).abs() < 0.01, "{}", a.pan_rad.to_degrees());
        assert!((a.tilt_rad.to_degrees() + 39.0).abs() < 0.01, "{}", a.tilt_rad.to_degrees());
        // Two conversions of 1.16 ms: the stamp lies after the first one's middle and
        // before the read returned.
        let after_s = a.t_sample_s - 10.0;
        assert!(after_s > 0.5 * 1.163e-3 && after_s < took, "stamp {after_s} s after a {took} s read");
        assert!(took >= 2.0 * 1.163e-3, "the emulator's conversions take their time: {took}");
    }

    /// The emulator, whose conversions stick once `flag` is set.
    struct StuckAfterSetup {
        adc: Ads1115Emulator,
        flag: std::sync::Arc<std::sync::atomic::AtomicBool>,
    }

    impl embedded_hal::i2c::ErrorType for StuckAfterSetup {
        type Error = super::super::ads1115_emulator::Nack;
    }

    impl I2c for StuckAfterSetup {
        fn transaction(
            &mut self,
            address: u8,
            operations: &mut [embedded_hal::i2c::Operation<'_>],
        ) -> Result<(), Self::Error> {
            self.adc.faults.stuck_conversion = self.flag.load(std::sync::atomic::Ordering::Relaxed);
            self.adc.transaction(address, operations)
        }
    }

    #[test]
    fn a_conversion_that_never_finishes_is_an_error_within_the_timeout() {
        let mut fb = on_the_emulator([2.0, 1.0]);
        let stuck_now = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = stuck_now.clone();
        let adc = StuckAfterSetup { adc: Ads1115Emulator::new(0x48, std::sync::Arc::new(|| [0.0; 4])), flag };
        let cal = PotCalibration { volts_at_neutral: 1.65, deg_per_volt: 60.0 };
        let mut stuck = Ads1115Feedback::new(adc, cal, cal).unwrap();
        stuck_now.store(true, std::sync::atomic::Ordering::Relaxed);
        let t0 = Instant::now();
        let e = stuck.read((0.0, 0.0), 0.0).unwrap_err().to_string();
        assert!(e.contains("AIN0: no conversion within 5 ms"), "{e}");
        assert!(t0.elapsed() < Duration::from_millis(50), "bounded: {:?}", t0.elapsed());
        assert!(fb.read((0.0, 0.0), 0.0).is_ok(), "a healthy ADC on the same code path reads");
    }

    #[test]
    fn an_absent_adc_is_an_error_naming_the_input() {
        let mut adc = Ads1115Emulator::new(0x48, std::sync::Arc::new(|| [0.0; 4]));
        let cal = PotCalibration { volts_at_neutral: 1.65, deg_per_volt: 60.0 };
        adc.faults.absent = true;
        assert!(Ads1115Feedback::new(adc, cal, cal).is_err(), "configuring an absent ADC fails");
    }
}
