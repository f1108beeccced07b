//! Controllers: position PIDs (roll/pitch with a second-derivative term, their gain
//! lowered by the limit-cycle guard while they oscillate), a height PID around the
//! adaptive hover thrust, a yaw PID keeping the nose on the pattern, the pan/tilt loop
//! and the one safety clamp. (The setpoint ramps belong to the mission,
//! which plans the path; the controllers only follow it.)

pub mod limit_cycle;
pub mod pan_tilt;
pub mod pid;
pub mod safety;
pub mod thrust;

use irland_hal::asctec::codec::{ctrl, CtrlInput};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::estimate::geometry::wrap_angle;
use crate::estimate::motion::{frame_acceleration, MotionState};
use crate::invalid::{require_within, InvalidValue};
use crate::mission::Flight;
use limit_cycle::LimitCycleGuard;
use pid::{Pid, PidGains};
use safety::STICK_PER_DEG;
use thrust::{GroundEffectConfig, HoverThrust, HoverThrustConfig};

pub const GRAVITY_MPS2: f64 = 9.81;
/// The most a position step's thrust may be scaled by (below 1 it is the landing's thrust
/// cut, above 1 a go-around stopping the descent).
const MAX_THRUST_SCALE: f64 = 1.25;

/// Stick scaling and sign of the autopilot's inputs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StickConfig {
    /// Yaw-rate stick units per degree per second (AscTec: 1000/120).
    pub yaw_stick_per_dps: f64,
    /// Flip a stick's sign to match the autopilot's convention (see docs/conventions.md).
    pub invert_pitch: bool,
    pub invert_roll: bool,
    pub invert_yaw: bool,
    /// Trims added to every command, stick units.
    pub trim_pitch: i16,
    pub trim_roll: i16,
    pub trim_yaw: i16,
}

impl Default for StickConfig {
    fn default() -> Self {
        StickConfig {
            yaw_stick_per_dps: 1000.0 / 120.0,
            invert_pitch: false,
            invert_roll: false,
            invert_yaw: false,
            trim_pitch: 0,
            trim_roll: 0,
            trim_yaw: 0,
        }
    }
}

/// Controller tunables (config section `[control]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Horizontal position → acceleration (m → m/s²).
    pub xy: PidGains,
    /// Height → thrust stick units around the hover thrust.
    pub z: PidGains,
    /// Yaw error → yaw rate (rad → rad/s).
    pub yaw: PidGains,
    pub hover: HoverThrustConfig,
    /// Near the deck the thrust is divided by the rotors' ground-effect ratio, so that the
    /// hover thrust learnt higher up does not float the landing on the deck's air cushion.
    pub ground_effect: GroundEffectConfig,
    /// Use the motion filter's velocity and carrier acceleration (feed-forward); off
    /// flies the paper's pure feedback on the raw estimate.
    pub feed_forward: bool,
    /// Added to the thrust that lifted the vehicle off the deck to make the first hover
    /// estimate, stick units (lift-off happens in the deck's ground effect).
    pub takeoff_boost: f64,
    /// Time from a frame's sample to the autopilot acting on the command, seconds.
    pub latency_s: f64,
    /// The xy loop's output is multiplied by this in the approach and the landing: close
    /// to the pattern the estimate is at its best, and near the deck its downwash pushes
    /// the UAV sideways (docs/simulation-findings.md). Not everywhere: a stiff loop overshoots
    /// when it recovers from a blind spell.
    pub landing_xy_gain: f64,
    /// Lower the xy loop's gain while its tilt command swings between its limits (a
    /// vehicle whose attitude loop is slower than the gains were set for; `limit_cycle`).
    pub limit_cycle_guard: bool,
    pub sticks: StickConfig,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            // kdd: acceleration feedback, so an outside push (a spin-up, the deck's downwash)
            // is resisted as it starts (docs/simulation-findings.md).
            xy: PidGains { kp: 9.0, ki: 1.5, kd: 4.5, kdd: 0.3, i_limit: 1.5, out_limit: 3.5, d_filter_s: 0.0 },
            z: PidGains { kp: 1100.0, ki: 0.0, kd: 450.0, kdd: 0.0, i_limit: 0.0, out_limit: 900.0, d_filter_s: 0.0 },
            yaw: PidGains { kp: 2.5, ki: 0.8, kd: 0.0, kdd: 0.0, i_limit: 1.2, out_limit: 2.5, d_filter_s: 0.0 },
            hover: HoverThrustConfig::default(),
            ground_effect: GroundEffectConfig::default(),
            feed_forward: true,
            takeoff_boost: 150.0,
            latency_s: 0.02,
            landing_xy_gain: 1.5,
            limit_cycle_guard: true,
            sticks: StickConfig::default(),
        }
    }
}

impl ControlConfig {
    /// The paper's configuration: pure feedback with the second-derivative term. Its
    /// gains are not published; the paper says the integral gains are the smallest and
    /// the derivative gains the largest, which these keep (kd > kp > ki).
    pub fn paper() -> Self {
        let d = ControlConfig::default();
        ControlConfig {
            xy: PidGains { kp: 6.0, ki: 1.0, kd: 6.5, kdd: 0.15, i_limit: 1.5, out_limit: 3.5, d_filter_s: 0.06 },
            z: PidGains { d_filter_s: 0.06, ..d.z },
            feed_forward: false,
            // The paper flies its PIDs around the adaptive hover thrust alone.
            ground_effect: GroundEffectConfig::OFF,
            // The paper's PIDs have one set of gains for every phase.
            landing_xy_gain: 1.0,
            // Its differenced derivative swings the output between the limits on noise.
            limit_cycle_guard: false,
            ..d
        }
    }

    pub fn validate(&self) -> Result<(), InvalidValue> {
        for (k, g) in [("xy", &self.xy), ("z", &self.z), ("yaw", &self.yaw)] {
            g.validate().map_err(|(field, e)| InvalidValue::new(format!("control.{k}.{field}"), e))?;
        }
        self.ground_effect.validate()?;
        require_within("control.latency_s", self.latency_s, 0.0, 0.5)?;
        require_within("control.landing_xy_gain", self.landing_xy_gain, 0.5, 3.0)?;
        if !(self.hover.min < self.hover.initial && self.hover.initial < self.hover.max) {
            return Err(InvalidValue::new("control.hover.initial", "need min < initial < max"));
        }
        Ok(())
    }
}

/// What the controller knows this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlInput {
    pub now_s: f64,
    /// Relative motion (filtered or raw), pattern frame.
    pub motion: Option<MotionState>,
    /// UAV yaw in the pattern frame.
    pub yaw_rad: Option<f64>,
    /// The carrier's turn rate (yaw feed-forward: keeping the nose on a turning pattern
    /// means turning with it).
    pub carrier_turn_rate_rps: f64,
    /// Its angular acceleration (the feed-forward of a carrier spinning up).
    pub carrier_turn_accel_rps2: f64,
    /// The autopilot's height rate (up, m/s): without the pattern, the only height
    /// feedback there is.
    pub climb_mps: Option<f64>,
    /// The mission is airborne and above the deck (hover thrust may adapt).
    pub adapt_hover: bool,
    /// Multiplies the xy loop's output (`landing_xy_gain` in approach and landing, else 1).
    pub xy_gain: f64,
    /// The skids' height above the deck while approaching and landing on it (the deck's
    /// ground effect is compensated); `None` elsewhere.
    pub skid_height_over_deck_m: Option<f64>,
    pub flight: Flight,
}

/// Converts the mission's flight request into stick commands.
#[derive(Debug, Clone)]
pub struct FlightController {
    cfg: ControlConfig,
    pid_x: Pid,
    pid_y: Pid,
    pid_z: Pid,
    pid_yaw: Pid,
    hover: HoverThrust,
    /// The thrust of the last `Liftoff` step, to start the hover estimate from.
    liftoff_thrust: Option<f64>,
    /// Holding level without the pattern, on the autopilot's height rate.
    blind_hold: Option<BlindHold>,
    limit_cycle: LimitCycleGuard,
    /// A word for the operator from the last step (a lowered gain).
    notice: Option<String>,
}

/// What a blind hold keeps of the autopilot's height rate.
#[derive(Debug, Clone, Copy)]
struct BlindHold {
    last_s: f64,
    /// Height climbed since the hold began.
    climbed_m: f64,
    /// The last reading and since when it has not changed: a fused, noisy rate that
    /// stays exactly the same is a frozen sensor, not a vehicle.
    last_mps: f64,
    unchanged_since_s: f64,
}

impl FlightController {
    pub fn new(cfg: ControlConfig) -> Self {
        FlightController {
            pid_x: Pid::new(cfg.xy),
            pid_y: Pid::new(cfg.xy),
            pid_z: Pid::new(cfg.z),
            pid_yaw: Pid::new(cfg.yaw),
            hover: HoverThrust::new(cfg.hover),
            liftoff_thrust: None,
            blind_hold: None,
            limit_cycle: LimitCycleGuard::default(),
            notice: None,
            cfg,
        }
    }

    pub fn hover_thrust(&self) -> f64 {
        self.hover.value()
    }

    /// New tunables in flight: the PIDs take the new gains and keep their integrators and
    /// derivative state, the hover estimate keeps what it learnt.
    pub fn set_config(&mut self, cfg: ControlConfig) {
        self.pid_x.gains = cfg.xy;
        self.pid_y.gains = cfg.xy;
        self.pid_z.gains = cfg.z;
        self.pid_yaw.gains = cfg.yaw;
        self.hover.set_config(cfg.hover);
        self.cfg = cfg;
    }

    /// Resets integrators and the hover estimate (motors off).
    pub fn reset(&mut self) {
        for p in [&mut self.pid_x, &mut self.pid_y, &mut self.pid_z, &mut self.pid_yaw] {
            p.reset();
        }
        self.hover = HoverThrust::new(self.cfg.hover);
        self.liftoff_thrust = None;
        self.blind_hold = None;
        self.limit_cycle = LimitCycleGuard::default();
    }

    /// The controller's word to the operator since the last call, if any.
    pub fn take_notice(&mut self) -> Option<String> {
        self.notice.take()
    }

    fn sticks(&self, pitch_deg: f64, roll_deg: f64, yaw_dps: f64, thrust: f64) -> CtrlInput {
        let s = &self.cfg.sticks;
        let sign = |inv: bool| if inv { -1.0 } else { 1.0 };
        let to_i16 = |v: f64| v.round().clamp(-32768.0, 32767.0) as i16;
        CtrlInput {
            pitch: to_i16(sign(s.invert_pitch) * pitch_deg * STICK_PER_DEG).saturating_add(s.trim_pitch),
            roll: to_i16(sign(s.invert_roll) * roll_deg * STICK_PER_DEG).saturating_add(s.trim_roll),
            yaw: to_i16(sign(s.invert_yaw) * yaw_dps * s.yaw_stick_per_dps).saturating_add(s.trim_yaw),
            thrust: to_i16(thrust.clamp(0.0, 4095.0)),
            ctrl: ctrl::ALL_AXES,
        }
    }

    /// Acceleration the UAV itself produces at attitude (roll, pitch) and yaw, pattern
    /// frame (for the motion filter's prediction).
    pub fn own_acceleration(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> Vector3<f64> {
        let a_fwd = -GRAVITY_MPS2 * pitch_rad.tan();
        let a_right = GRAVITY_MPS2 * roll_rad.tan();
        let (s, c) = yaw_rad.sin_cos();
        // forward = (−cos ψ, −sin ψ), right = (−sin ψ, cos ψ) in the pattern frame
        Vector3::new(-c * a_fwd - s * a_right, -s * a_fwd + c * a_right, 0.0)
    }

    /// One control step; returns the stick command before the safety clamp.
    pub fn step(&mut self, inp: &ControlInput) -> CtrlInput {
        match inp.flight {
            Flight::Position { setpoint, velocity, acceleration, thrust_scale } => {
                self.position_or_level((setpoint, velocity, acceleration, thrust_scale), Lateral::Feedback, inp)
            }
            Flight::BlindDescent { setpoint, velocity, thrust_scale } => {
                self.position_or_level((setpoint, velocity, Vector3::zeros(), thrust_scale), Lateral::Trim, inp)
            }
            Flight::Level { thrust_offset } => self.level(thrust_offset, inp),
            Flight::Liftoff { thrust_fraction } => {
                // On the deck: level, no yaw, the searched thrust; the PIDs stay at rest.
                let thrust = self.cfg.hover.initial * thrust_fraction;
                self.liftoff_thrust = Some(thrust);
                self.sticks(0.0, 0.0, 0.0, thrust)
            }
            Flight::Off | Flight::StartMotors | Flight::StopMotors | Flight::Release => {
                self.reset();
                CtrlInput::default()
            }
        }
    }

    /// Level on the hover thrust, turning with the carrier (its estimated turn rate; zero
    /// without feed-forward) so that the pattern stays where the camera looks.
    ///
    /// Without the pattern the autopilot's height rate is the only height feedback: a
    /// hover estimate a little off would otherwise build a climb or a sink over a long
    /// hold. With it the hold keeps the height it began at (the height loop's gains on the
    /// height climbed since and on the rate), and a thrust offset (climb, sink) becomes a
    /// steady rate of about offset / kd instead of a growing one. A height rate no level
    /// hold reaches is a sensor fault and ignored, so is one frozen at a value. Less thrust
    /// stays within a small share of the hover thrust: a wrong reading cannot take the
    /// lift away. More may reach a quarter of it: after a hard-banked chase the hover
    /// estimate was found 8 % low, and a hold held to 8 % then sank at 0.6 m/s into the
    /// floor with the rate seen and trusted.
    fn level(&mut self, thrust_offset: f64, inp: &ControlInput) -> CtrlInput {
        const PLAUSIBLE_CLIMB_MPS: f64 = 2.0;
        const FROZEN_AFTER_S: f64 = 0.5;
        const AUTHORITY_DOWN: f64 = 0.08;
        const AUTHORITY_UP: f64 = 0.25;
        let z = self.cfg.z;
        let down = (AUTHORITY_DOWN * self.hover.value()).min(z.out_limit);
        let up = (AUTHORITY_UP * self.hover.value()).min(z.out_limit);
        let now = inp.now_s;
        let correction = match inp.climb_mps.filter(|c| c.abs() <= PLAUSIBLE_CLIMB_MPS) {
            Some(climb) => {
                let h = self.blind_hold.get_or_insert(BlindHold {
                    last_s: now,
                    climbed_m: 0.0,
                    last_mps: climb,
                    unchanged_since_s: now,
                });
                h.climbed_m += climb * (now - h.last_s).clamp(0.0, 0.1);
                h.last_s = now;
                if climb != h.last_mps {
                    (h.last_mps, h.unchanged_since_s) = (climb, now);
                }
                if thrust_offset != 0.0 {
                    // Climbing or sinking on purpose: the hold starts where that ends.
                    h.climbed_m = 0.0;
                }
                if now - h.unchanged_since_s > FROZEN_AFTER_S {
                    0.0
                } else {
                    (-(z.kp * h.climbed_m + z.kd * climb)).clamp(-down, up)
                }
            }
            None => 0.0,
        };
        self.sticks(0.0, 0.0, inp.carrier_turn_rate_rps.to_degrees(), self.hover.value() + thrust_offset + correction)
    }

    /// The position loop on the motion state, or level without one (or without a yaw).
    fn position_or_level(
        &mut self,
        flown: (Vector3<f64>, Vector3<f64>, Vector3<f64>, f64),
        lateral: Lateral,
        inp: &ControlInput,
    ) -> CtrlInput {
        match (inp.motion, inp.yaw_rad) {
            (Some(m), Some(yaw)) => self.position(&m, yaw, flown, lateral, inp),
            _ => self.level(0.0, inp),
        }
    }

    fn position(
        &mut self,
        m: &MotionState,
        yaw: f64,
        (sp, sp_vel, sp_accel, thrust_scale): (Vector3<f64>, Vector3<f64>, Vector3<f64>, f64),
        lateral: Lateral,
        inp: &ControlInput,
    ) -> CtrlInput {
        self.blind_hold = None;
        let (now, adapt, turn_rate_rps) = (inp.now_s, inp.adapt_hover, inp.carrier_turn_rate_rps);
        let turn_accel_rps2 = inp.carrier_turn_accel_rps2;
        let e = sp - m.position_m;
        let ff = self.cfg.feed_forward;
        let mut a = match lateral {
            Lateral::Feedback => self.xy_feedback(e, sp_vel, m, inp),
            // The PIDs rest meanwhile: their integrals keep the trim for the frames to come.
            Lateral::Trim => inp.xy_gain * Vector3::new(self.pid_x.integral_term(), self.pid_y.integral_term(), 0.0),
        };
        if ff {
            // The setpoint's own acceleration, and what the turning, moving carrier takes away:
            // the frame's accelerations where the UAV is, with the Coriolis term on the
            // setpoint's velocity. On the estimated velocity its noise (≈ 0.1 m/s) times 2ω
            // would reach the tilt as 0.17 m/s² of noise at 50 °/s; the UAV's deviation from
            // the setpoint's velocity is the feedback's to correct.
            a += Vector3::new(sp_accel.x, sp_accel.y, 0.0);
            a -= frame_acceleration(turn_rate_rps, turn_accel_rps2, &m.position_m, &sp_vel);
            if lateral == Lateral::Feedback {
                a -= m.carrier_accel_mps2;
            }
        }
        // Pattern-frame acceleration → body forward/right → tilt angles.
        let (s, c) = yaw.sin_cos();
        let a_fwd = -c * a.x - s * a.y;
        let a_right = -s * a.x + c * a.y;
        let pitch = -(a_fwd / GRAVITY_MPS2).atan();
        let roll = (a_right / GRAVITY_MPS2).atan();

        if let Some(t) = self.liftoff_thrust.take() {
            // Just lifted off: the thrust that did it is the first hover estimate.
            self.hover.set(t + self.cfg.takeoff_boost);
        }
        let t_h = self.hover.step(e.z, adapt, now);
        let z_cmd = self.pid_z.step(e.z, ff.then_some(sp_vel.z - m.velocity_mps.z), now);
        // Keep the vertical component of the thrust while tilted.
        let tilt_comp = 1.0 / (roll.cos() * pitch.cos()).max(0.8);
        // The thrust command is taken as proportional to thrust, as the tilt compensation does.
        let cushion = inp.skid_height_over_deck_m.map_or(1.0, |h| self.cfg.ground_effect.thrust_ratio(h));
        let thrust = (t_h + z_cmd) * tilt_comp * thrust_scale.clamp(0.0, MAX_THRUST_SCALE) / cushion;

        // Keep the nose on the pattern: the wanted yaw is the bearing of P.
        let want = m.position_m.y.atan2(m.position_m.x);
        let yaw_rate = turn_rate_rps + self.pid_yaw.step(wrap_angle(want - yaw), None, now);
        self.sticks(pitch.to_degrees(), roll.to_degrees(), yaw_rate.to_degrees(), thrust)
    }

    /// The xy PIDs' acceleration (pattern frame) on the position error `e`, at the gain of
    /// the moment and under the limit-cycle guard.
    fn xy_feedback(
        &mut self,
        e: Vector3<f64>,
        sp_vel: Vector3<f64>,
        m: &MotionState,
        inp: &ControlInput,
    ) -> Vector3<f64> {
        let now = inp.now_s;
        let ff = self.cfg.feed_forward;
        let rate = |i: usize| ff.then_some(sp_vel[i] - m.velocity_mps[i]);
        // A moving setpoint is followed with a lag the integral must not learn as a bias:
        // it would push the UAV past the goal when the setpoint stops.
        let moving = sp_vel.x.hypot(sp_vel.y) > 1e-6;
        self.pid_x.hold_integral = moving;
        self.pid_y.hold_integral = moving;
        let (gain, limit) = (inp.xy_gain, self.cfg.xy.out_limit);
        // The guard sees the command at the configured gain: a limit cycle that a lowered
        // gain has not yet stopped still drives the PIDs to their limits.
        let configured = [gain * self.pid_x.step(e.x, rate(0), now), gain * self.pid_y.step(e.y, rate(1), now)];
        // Switched off in flight, the configured gain applies again at once.
        let modifier = if self.cfg.limit_cycle_guard {
            self.notice = self.limit_cycle.observe(now, configured, limit).or(self.notice.take());
            self.limit_cycle.modifier()
        } else {
            1.0
        };
        let feedback = |out: f64| (modifier * out).clamp(-limit, limit);
        Vector3::new(feedback(configured[0]), feedback(configured[1]), 0.0)
    }
}

/// How the position loop flies sideways.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Lateral {
    /// The xy PIDs on the motion filter's position and velocity, and its carrier
    /// acceleration fed forward.
    Feedback,
    /// Only the trim the xy integrals hold: the filter's state is a prediction not to be
    /// flown on (the landing's last centimetres, blind).
    Trim,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(p: Vector3<f64>) -> MotionState {
        MotionState {
            position_m: p,
            velocity_mps: Vector3::zeros(),
            carrier_accel_mps2: Vector3::zeros(),
            position_std_m: Vector3::repeat(0.01),
        }
    }

    #[test]
    fn too_far_from_the_pattern_pitches_forward() {
        let mut c = FlightController::new(ControlConfig::default());
        let inp =
            ControlInput { adapt_hover: true, ..holding(Vector3::new(1.5, 0.0, 0.2), Vector3::new(1.2, 0.0, 0.2)) };
        let out = c.step(&inp);
        // Facing −x: moving towards the pattern is forward → nose down (negative pitch).
        assert!(out.pitch < 0, "{out:?}");
        assert_eq!(out.roll, 0);
    }

    #[test]
    fn left_of_the_line_rolls_right_and_below_adds_thrust() {
        let mut c = FlightController::new(ControlConfig::default());
        let inp =
            ControlInput { adapt_hover: true, ..holding(Vector3::new(1.2, -0.2, 0.1), Vector3::new(1.2, 0.0, 0.2)) };
        let out = c.step(&inp);
        // y = −0.2 is on the UAV's left (R at +y is on its right): roll right.
        assert!(out.roll > 0, "{out:?}");
        assert!(out.thrust as f64 > c.hover_thrust(), "{out:?}");
    }

    #[test]
    fn the_decks_air_cushion_takes_its_share_off_the_landing_thrust() {
        let thrust_at = |cfg: ControlConfig, skid_height_over_deck_m: Option<f64>| {
            let mut c = FlightController::new(cfg);
            let p = Vector3::new(0.6, 0.0, 0.02);
            let inp = ControlInput { skid_height_over_deck_m, ..holding(p, p) };
            c.step(&inp).thrust as f64
        };
        let cfg = ControlConfig::default();
        let free = thrust_at(cfg, None);
        let near = thrust_at(cfg, Some(0.02));
        let ratio = cfg.ground_effect.thrust_ratio(0.02);
        assert!(ratio > 1.03, "{ratio}");
        assert!((near - free / ratio).abs() <= 1.0, "{near} against {free} / {ratio}");
        // High above the deck the cushion is gone; the paper's controller has none.
        assert!(free - thrust_at(cfg, Some(1.0)) <= 2.0);
        assert_eq!(thrust_at(ControlConfig::paper(), Some(0.02)), thrust_at(ControlConfig::paper(), None));
    }

    #[test]
    fn holding_level_turns_with_the_carrier() {
        let mut c = FlightController::new(ControlConfig::default());
        let inp =
            ControlInput { carrier_turn_rate_rps: 10f64.to_radians(), ..blind(Flight::Level { thrust_offset: 0.0 }) };
        let out = c.step(&inp);
        assert_eq!((out.pitch, out.roll), (0, 0));
        // 10°/s at 1000/120 stick units per °/s.
        assert_eq!(out.yaw, 83, "{out:?}");
    }

    #[test]
    fn in_a_turn_the_sideways_command_ignores_the_noise_of_the_radial_velocity() {
        // Holding T at 50 °/s: the frame's pull is fed forward from the setpoint's
        // velocity, so a velocity estimate 0.1 m/s off along x (its noise) leaves the roll
        // alone, while the UAV's own sideways velocity is still damped.
        let turning = |v: Vector3<f64>| {
            let mut inp = holding(Vector3::new(1.2, 0.0, 0.2), Vector3::new(1.2, 0.0, 0.2));
            inp.carrier_turn_rate_rps = -50f64.to_radians();
            inp.motion = Some(MotionState { velocity_mps: v, ..state(Vector3::new(1.2, 0.0, 0.2)) });
            FlightController::new(ControlConfig::default()).step(&inp)
        };
        let still = turning(Vector3::zeros());
        assert_eq!(turning(Vector3::new(0.1, 0.0, 0.0)).roll, still.roll);
        assert_eq!(turning(Vector3::new(-0.1, 0.0, 0.0)).roll, still.roll);
        assert_ne!(turning(Vector3::new(0.0, 0.1, 0.0)).roll, still.roll);
        // The centripetal pull is still there: the nose pitches towards the axis.
        assert!(still.pitch < 0, "{still:?}");
    }

    #[test]
    fn own_acceleration_matches_the_tilt_mapping() {
        // Nose down 5° while facing −x accelerates towards −x.
        let a = FlightController::own_acceleration(0.0, -5f64.to_radians(), 0.0);
        assert!(a.x < 0.0 && a.y.abs() < 1e-12);
        let a = FlightController::own_acceleration(5f64.to_radians(), 0.0, 0.0);
        assert!(a.y > 0.0);
    }

    /// A step with nothing known but the flight request.
    fn blind(flight: Flight) -> ControlInput {
        ControlInput {
            now_s: 0.0,
            motion: None,
            yaw_rad: None,
            carrier_turn_rate_rps: 0.0,
            carrier_turn_accel_rps2: 0.0,
            climb_mps: None,
            adapt_hover: false,
            xy_gain: 1.0,
            skid_height_over_deck_m: None,
            flight,
        }
    }

    /// A step holding a still `setpoint`, the UAV at `p` facing the pattern.
    #[test]
    fn a_lateral_limit_cycle_lowers_the_gain_with_a_notice_unless_the_guard_is_off() {
        let setpoint = Vector3::new(0.6, 0.0, 0.3);
        // Two seconds of the UAV thrown from side to side, 45 cm each way, at 2 Hz: the
        // roll command slams between its limits.
        let swing = |c: &mut FlightController| {
            let mut told = Vec::new();
            for i in 0..500 {
                let side = if (i / 62) % 2 == 0 { 0.45 } else { -0.45 };
                let inp = ControlInput { now_s: i as f64 * 0.004, ..holding(setpoint + Vector3::y() * side, setpoint) };
                c.step(&inp);
                told.extend(c.take_notice());
            }
            told
        };
        // Then 10 cm off to the side, short of the limits.
        let roll_after = |c: &mut FlightController| {
            let inp = ControlInput { now_s: 2.0, ..holding(setpoint + Vector3::y() * 0.1, setpoint) };
            c.step(&inp).roll
        };
        let full = roll_after(&mut FlightController::new(ControlConfig::default()));

        let mut guarded = FlightController::new(ControlConfig::default());
        let told = swing(&mut guarded);
        assert!(!told.is_empty() && told[0].contains("lateral gain lowered to 75 %"), "{told:?}");
        let lowered = roll_after(&mut guarded);
        assert!(lowered.abs() < full.abs() * 3 / 4 + 10 && lowered.abs() > full.abs() / 2 - 10, "{lowered} of {full}");
        guarded.reset();
        assert_eq!(roll_after(&mut guarded), full, "a new flight starts at the configured gain");

        let mut off = FlightController::new(ControlConfig { limit_cycle_guard: false, ..ControlConfig::default() });
        assert_eq!(swing(&mut off), Vec::<String>::new());
        assert_eq!(roll_after(&mut off), full);

        // Switched off in flight after it lowered the gain: the configured gain at once.
        let mut switched = FlightController::new(ControlConfig::default());
        swing(&mut switched);
        switched.set_config(ControlConfig { limit_cycle_guard: false, ..ControlConfig::default() });
        let inp = ControlInput { now_s: 2.0, ..holding(setpoint + Vector3::y() * 0.1, setpoint) };
        let mut fresh = FlightController::new(ControlConfig::default());
        swing(&mut fresh);
        assert!(switched.step(&inp).roll.abs() > fresh.step(&inp).roll.abs(), "the gain is back");
    }

    #[test]
    fn a_thrust_scale_above_one_adds_thrust_up_to_its_cap() {
        let thrust = |scale: f64| {
            let mut inp = holding(Vector3::new(0.6, 0.0, 0.1), Vector3::new(0.6, 0.0, 0.1));
            if let Flight::Position { thrust_scale, .. } = &mut inp.flight {
                *thrust_scale = scale;
            }
            FlightController::new(ControlConfig::default()).step(&inp).thrust as f64
        };
        let normal = thrust(1.0);
        assert!((thrust(1.2) / normal - 1.2).abs() < 0.01, "{} against {normal}", thrust(1.2));
        assert_eq!(thrust(3.0), thrust(MAX_THRUST_SCALE));
        assert!(thrust(0.5) < normal);
    }

    fn holding(p: Vector3<f64>, setpoint: Vector3<f64>) -> ControlInput {
        ControlInput {
            motion: Some(state(p)),
            yaw_rad: Some(0.0),
            ..blind(Flight::Position {
                setpoint,
                velocity: Vector3::zeros(),
                acceleration: Vector3::zeros(),
                thrust_scale: 1.0,
            })
        }
    }

    #[test]
    fn a_blind_descent_tilts_by_the_learnt_trim_alone_and_keeps_it() {
        let mut c = FlightController::new(ControlConfig::default());
        let setpoint = Vector3::new(0.6, 0.0, 0.05);
        // Held 2 cm to the left of the pad for 2 s: the y integral learns a trim.
        let mut inp = holding(setpoint - Vector3::y() * 0.02, setpoint);
        for i in 0..500 {
            inp.now_s = i as f64 * 0.004;
            c.step(&inp);
        }
        let trim = c.pid_y.integral_term();
        assert!(trim > 0.05, "{trim}");
        // Then blind: the filter carries on 5 cm to the right, moving right at 0.3 m/s and
        // pushed at 1 m/s² (all of it a prediction).
        let carried = MotionState {
            position_m: setpoint + Vector3::y() * 0.05,
            velocity_mps: Vector3::y() * 0.3,
            carrier_accel_mps2: Vector3::y(),
            position_std_m: Vector3::repeat(0.02),
        };
        let flight = Flight::BlindDescent { setpoint, velocity: -Vector3::z() * 0.25, thrust_scale: 1.0 };
        let blind = ControlInput { now_s: 2.0, motion: Some(carried), flight, ..inp };
        let out = c.step(&blind);
        let want = (trim / GRAVITY_MPS2).atan().to_degrees() * STICK_PER_DEG;
        assert!((out.roll as f64 - want).abs() <= 1.0, "roll {} against the trim's {want}", out.roll);
        assert_eq!(out.pitch, 0, "no x trim learnt");
        assert_eq!(c.pid_y.integral_term(), trim, "the trim is kept for the frames to come");
        // Flown as a position, the same prediction rolls hard the other way.
        let seen = ControlInput { flight: inp.flight, ..blind };
        assert!(c.step(&seen).roll < -100, "the prediction flown on");
    }

    #[test]
    fn a_blind_hold_holds_its_height_on_the_height_rate() {
        let mut c = FlightController::new(ControlConfig::default());
        let hover = c.hover_thrust();
        let mut inp = blind(Flight::Level { thrust_offset: 0.0 });
        assert_eq!(c.step(&inp).thrust as f64, hover, "no height rate: the hover estimate");
        // Climbing at about 0.1 m/s for a second (a noisy reading): less thrust, for the
        // rate and the 0.1 m climbed.
        let mut thrust = 0;
        for i in 0..=250 {
            inp.now_s = i as f64 * 0.004;
            inp.climb_mps = Some(0.1 + if i % 2 == 0 { 0.001 } else { -0.001 });
            thrust = c.step(&inp).thrust;
        }
        let z = ControlConfig::default().z;
        let want = hover - z.kp * 0.1 - z.kd * 0.1;
        assert!((thrust as f64 - want).abs() < 3.0, "{thrust} against {want}");
        // Sinking on purpose: only the rate is damped, the height is not held.
        inp.flight = Flight::Level { thrust_offset: -100.0 };
        inp.climb_mps = Some(-0.1);
        inp.now_s += 0.004;
        let sink = c.step(&inp).thrust as f64;
        assert!((sink - (hover - 100.0 + z.kd * 0.1)).abs() < 1.0, "{sink}");
        // A fast climb is corrected within 8 % of the hover thrust; a rate no hold
        // reaches is a faulty sensor and changes nothing.
        inp.flight = Flight::Level { thrust_offset: 0.0 };
        inp.climb_mps = Some(1.5);
        inp.now_s += 0.004;
        assert_eq!(c.step(&inp).thrust, (hover * 0.92).round() as i16);
        inp.climb_mps = Some(25.0);
        inp.now_s += 0.004;
        assert_eq!(c.step(&inp).thrust as f64, hover);
        // A reading frozen at one value for more than half a second is a dead sensor: the
        // hold goes back to the hover estimate.
        for _ in 0..200 {
            inp.now_s += 0.004;
            thrust = c.step(&inp).thrust;
            inp.climb_mps = Some(1.5);
        }
        assert_eq!(thrust as f64, hover);
        // A fast sink is stopped with up to a quarter more than the hover estimate.
        let mut c = FlightController::new(ControlConfig::default());
        let mut inp = blind(Flight::Level { thrust_offset: 0.0 });
        inp.climb_mps = Some(-1.5);
        assert_eq!(c.step(&inp).thrust, (hover * 1.25).round() as i16);
    }

    #[test]
    fn off_resets_and_commands_nothing() {
        let mut c = FlightController::new(ControlConfig::default());
        assert_eq!(c.step(&blind(Flight::Off)), CtrlInput::default());
    }
}
