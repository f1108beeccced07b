//! A mock servo pair: the output follows the pulse at a limited slew rate, and its
//! potentiometer reads with noise. Implements both [`PwmOutput`] and [`AngleFeedback`]
//! through a shared state so the same `ServoPanTilt` code runs over it.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::{AngleFeedback, PwmOutput, ServoAngles, ServoCalibration, ServoError};
use crate::time::Seconds;

#[derive(Debug)]
struct Axis {
    cal: ServoCalibration,
    target_rad: f64,
    angle_rad: f64,
    enabled: bool,
}

#[derive(Debug)]
struct State {
    axes: [Axis; 2],
    last_s: Option<Seconds>,
    noise_rad: f64,
    /// Physical slew rate of the servo (not the commanded limit), rad/s.
    slew_rad_s: f64,
    rng: ChaCha8Rng,
    /// The servo supply is on (off: the servos stay where they are).
    powered: bool,
    /// The feedback keeps returning these angles (a stuck ADC).
    frozen_feedback: Option<(f64, f64)>,
    /// Half the dead band: the servo's amplifier stops driving once the error is below it,
    /// so the output rests that far short of the target, on the side it came from.
    half_dead_band_rad: f64,
}

impl State {
    fn advance(&mut self, now_s: Seconds) {
        let dt = self.last_s.map_or(0.0, |t| (now_s - t).max(0.0));
        self.last_s = Some(now_s);
        for a in &mut self.axes {
            let err = a.target_rad - a.angle_rad;
            if a.enabled && self.powered && err.abs() > self.half_dead_band_rad {
                let step = self.slew_rad_s * dt;
                let to_band = err - self.half_dead_band_rad.copysign(err);
                a.angle_rad += to_band.clamp(-step, step);
            }
        }
    }
}

/// The shared mock; [`MockServos::output`] gives the two PWM outputs.
#[derive(Debug, Clone)]
pub struct MockServos {
    state: Arc<Mutex<State>>,
}

/// One PWM output of the mock.
#[derive(Debug, Clone)]
pub struct MockPwm {
    state: Arc<Mutex<State>>,
    axis: usize,
}

impl MockServos {
    /// `slew_dps`: physical speed (SG90: ~600 °/s); `noise_deg`: pot noise 1σ.
    pub fn new(pan: ServoCalibration, tilt: ServoCalibration, slew_dps: f64, noise_deg: f64, seed: u64) -> Self {
        let axis = |cal| Axis { cal, target_rad: 0.0, angle_rad: 0.0, enabled: false };
        MockServos {
            state: Arc::new(Mutex::new(State {
                axes: [axis(pan), axis(tilt)],
                last_s: None,
                noise_rad: noise_deg.to_radians(),
                slew_rad_s: slew_dps.to_radians(),
                rng: ChaCha8Rng::seed_from_u64(seed),
                powered: true,
                frozen_feedback: None,
                half_dead_band_rad: 0.0,
            })),
        }
    }

    /// The PWM output of `axis` (0 pan, 1 tilt).
    pub fn output(&self, axis: usize) -> MockPwm {
        MockPwm { state: self.state.clone(), axis }
    }

    /// True angles (pan, tilt) at `now_s`, without noise.
    pub fn true_angles(&self, now_s: Seconds) -> (f64, f64) {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        s.advance(now_s);
        (s.axes[0].angle_rad, s.axes[1].angle_rad)
    }

    /// Sets the servos' dead band (SG90: 10 µs of pulse, ≈ 1.8°).
    pub fn set_dead_band_deg(&self, dead_band_deg: f64) {
        self.state.lock().unwrap_or_else(|e| e.into_inner()).half_dead_band_rad = 0.5 * dead_band_deg.to_radians();
    }

    /// Switches the servo supply (off: they stop where they are, whatever the pulses).
    pub fn set_powered(&self, powered: bool) {
        self.state.lock().unwrap_or_else(|e| e.into_inner()).powered = powered;
    }

    /// From now on the feedback returns the angles of this moment (a stuck ADC).
    pub fn freeze_feedback(&self) {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        s.frozen_feedback = Some((s.axes[0].angle_rad, s.axes[1].angle_rad));
    }

    /// Whether each output is driving (pan, tilt).
    pub fn enabled(&self) -> (bool, bool) {
        let s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        (s.axes[0].enabled, s.axes[1].enabled)
    }
}

impl PwmOutput for MockPwm {
    fn set_pulse(&mut self, pulse: Duration) -> Result<(), ServoError> {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let a = &mut s.axes[self.axis];
        a.target_rad = a.cal.angle_for(pulse);
        a.enabled = true;
        Ok(())
    }

    fn disable(&mut self) -> Result<(), ServoError> {
        self.state.lock().unwrap_or_else(|e| e.into_inner()).axes[self.axis].enabled = false;
        Ok(())
    }
}

impl AngleFeedback for MockServos {
    fn read(&mut self, _commanded: (f64, f64), now_s: Seconds) -> Result<ServoAngles, ServoError> {
        use rand_distr::{Distribution, Normal};
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        s.advance(now_s);
        let n = Normal::new(0.0, s.noise_rad.max(1e-12)).expect("positive σ");
        let (p, t) = s.frozen_feedback.unwrap_or((s.axes[0].angle_rad, s.axes[1].angle_rad));
        Ok(ServoAngles { t_sample_s: now_s, pan_rad: p + n.sample(&mut s.rng), tilt_rad: t + n.sample(&mut s.rng) })
    }
}

#[cfg(test)]
mod tests {
    use super::super::{PanTilt, ServoPanTilt};
    use super::*;

    #[test]
    fn follows_at_the_slew_rate_and_reads_back() {
        let cal = ServoCalibration::default();
        let mock = MockServos::new(cal, cal, 600.0, 0.0, 1);
        let mut pt = ServoPanTilt::new((mock.output(0), cal), (mock.output(1), cal), mock.clone(), (0.0, 0.0));
        pt.safe_pose(0.0).unwrap();
        // Commanded slew limit 400 °/s: after 0.1 s at most 40° commanded.
        for i in 1..=10 {
            let t = i as f64 * 0.01;
            mock.true_angles(t);
            pt.command(1.0, 0.0, t).unwrap();
        }
        let (pan, _) = mock.true_angles(0.2);
        assert!((pan - 40f64.to_radians()).abs() < 0.02, "{}", pan.to_degrees());
        let m = pt.measured(0.2).unwrap();
        assert!((m.pan_rad - pan).abs() < 1e-9);
    }

    #[test]
    fn a_dead_band_leaves_the_output_short_of_the_target_on_the_side_it_came_from() {
        let cal = ServoCalibration::default();
        let mock = MockServos::new(cal, cal, 600.0, 0.0, 1);
        mock.set_dead_band_deg(2.0);
        mock.true_angles(0.0);
        let mut out = mock.output(0);
        let mut go = |deg: f64, t: f64| {
            out.set_pulse(cal.pulse_for(deg.to_radians())).unwrap();
            mock.true_angles(t).0.to_degrees()
        };
        let up = go(20.0, 1.0);
        assert!((up - 19.0).abs() < 1e-3, "{up}");
        assert!((go(19.5, 2.0) - up).abs() < 1e-9, "inside the band: no motion");
        let down = go(0.0, 3.0);
        assert!((down - 1.0).abs() < 1e-3, "{down}");
    }
}
