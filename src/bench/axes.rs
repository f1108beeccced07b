//! `irland check-axes`: which way the autopilot counts its IMU angles and takes its sticks,
//! which way each servo turns, and the potentiometers' calibration, found on the bench
//! with the propellers off. The firmware's signs are not documented and the public
//! drivers disagree (`ref/asctec-hl-protocol.md` §9.3), so they are measured rather than
//! assumed: the operator tilts and turns the vehicle by hand and reports which way the
//! camera turned and which motors sped up. Sticks are sent raw (no invert flags), so the
//! answers give the flags outright, whatever the config says now.

use std::time::Duration;

use irland_hal::asctec::codec::{ctrl, CtrlInput};
use irland_hal::asctec::{Autopilot, AutopilotRequest};
use tokio::time::Instant;

use super::{BenchError, Operator, Prompt};
use crate::config::{Config, FeedbackBackend, ServoCalibrationConfig};
use crate::control::safety::STICK_PER_DEG;
use crate::daemon::servos::ServoDriver;
use crate::estimate::geometry::wrap_angle;

/// Which parts to run and how.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisCheckOptions {
    /// Tilt and turn the vehicle: the IMU's signs.
    pub imu: bool,
    /// Step the servos: their direction and potentiometer calibration.
    pub servos: bool,
    /// Start the motors (props off) and step the sticks: their signs.
    pub sticks: bool,
    /// A stick step is held this long before its question (and on until the answer).
    pub step_s: f64,
    /// Thrust stick while the motors idle for the stick steps (0…4095).
    pub bench_thrust: i16,
}

impl Default for AxisCheckOptions {
    fn default() -> Self {
        AxisCheckOptions { imu: true, servos: true, sticks: true, step_s: 2.0, bench_thrust: 800 }
    }
}

/// A roll or pitch step by hand counts from this much (the IMU's noise is ~0.1°).
const MIN_TILT_DEG: f64 = 8.0;
/// A turn by hand counts from this much (heading drift is ≤ 1 °/s).
const MIN_TURN_DEG: f64 = 30.0;
/// The stick steps: small enough to be harmless, large enough to hear.
const ATTITUDE_STEP_DEG: f64 = 10.0;
const YAW_STEP_DPS: f64 = 30.0;
/// The servo step, or 80 % of the travel when that is less.
const SERVO_STEP_DEG: f64 = 30.0;
/// A servo settles in this long (SG90: 0.1 s per 60° plus the dead band).
const SERVO_SETTLE_S: f64 = 1.0;
/// Readings are averaged over this long.
const SAMPLE_S: f64 = 0.5;
/// The motor start or stop gesture, all its attempts included, is over within this.
const MOTOR_SWITCH_TIMEOUT_S: f64 = 12.0;
/// A question is asked this often before the procedure gives up.
const ATTEMPTS: usize = 3;

/// The IMU's sign flags (`[autopilot] invert_imu_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImuSigns {
    pub invert_roll: bool,
    pub invert_pitch: bool,
    pub invert_yaw: bool,
}

/// The sticks' sign flags (`[control.sticks] invert_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StickSigns {
    pub invert_pitch: bool,
    pub invert_roll: bool,
    pub invert_yaw: bool,
}

/// One servo's findings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoFinding {
    pub reversed: bool,
    /// Scale corrected from an angle the operator measured.
    pub deg_per_us: f64,
    /// `pot_volts_at_neutral` and `pot_deg_per_volt`, where a potentiometer is read.
    pub pot: Option<(f64, f64)>,
}

/// What the procedure found; `None` for a part not run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Findings {
    pub imu: Option<ImuSigns>,
    pub sticks: Option<StickSigns>,
    pub pan: Option<ServoFinding>,
    pub tilt: Option<ServoFinding>,
}

impl Findings {
    /// The findings as `--set` overrides (`section.key=value`).
    pub fn overrides(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Some(i) = self.imu {
            out.push(format!("autopilot.invert_imu_roll={}", i.invert_roll));
            out.push(format!("autopilot.invert_imu_pitch={}", i.invert_pitch));
            out.push(format!("autopilot.invert_imu_yaw={}", i.invert_yaw));
        }
        if let Some(s) = self.sticks {
            out.push(format!("control.sticks.invert_pitch={}", s.invert_pitch));
            out.push(format!("control.sticks.invert_roll={}", s.invert_roll));
            out.push(format!("control.sticks.invert_yaw={}", s.invert_yaw));
        }
        for (name, f) in [("pan", self.pan), ("tilt", self.tilt)] {
            let Some(f) = f else { continue };
            out.push(format!("servos.{name}.reversed={}", f.reversed));
            out.push(format!("servos.{name}.deg_per_us={:.4}", f.deg_per_us));
            if let Some((v0, k)) = f.pot {
                out.push(format!("servos.{name}.pot_volts_at_neutral={v0:.4}"));
                out.push(format!("servos.{name}.pot_deg_per_volt={k:.3}"));
            }
        }
        out
    }

    /// The findings as a config snippet, one table per section.
    pub fn snippet(&self) -> String {
        let mut text = String::from(
            "# Found by `irland check-axes` on the bench. Merge these keys into the config\n\
             # (replace the same keys in the same sections), then run `irland check-config`.\n",
        );
        let mut section = String::new();
        for o in self.overrides() {
            let (key, value) = o.split_once('=').expect("key=value");
            let (sec, name) = key.rsplit_once('.').expect("section.key");
            if sec != section {
                text.push_str(&format!("\n[{sec}]\n"));
                section = sec.to_string();
            }
            text.push_str(&format!("{name} = {value}\n"));
        }
        text
    }
}

/// The procedure over the bench's devices.
pub struct AxisCheck<'a, A> {
    autopilot: &'a A,
    servos: &'a ServoDriver,
    cfg: &'a Config,
    origin: Instant,
    opts: AxisCheckOptions,
    /// This procedure asked for the motors to start: only then may it stop them (motors
    /// it did not start may be flying).
    started_motors: std::sync::atomic::AtomicBool,
}

/// Matches an answer's first word against `options` (each a list of accepted words) and
/// reads an optional number after it.
fn parse_choice(answer: &str, options: &[&[&str]]) -> Option<(usize, Option<f64>)> {
    let mut words = answer.split_whitespace();
    let first = words.next()?.to_lowercase();
    let index = options.iter().position(|o| o.contains(&first.as_str()))?;
    let number = match words.next() {
        Some(w) => Some(w.trim_end_matches('°').parse::<f64>().ok().filter(|v| v.is_finite())?),
        None => None,
    };
    Some((index, number))
}

impl<'a, A: Autopilot + Sync> AxisCheck<'a, A> {
    /// The procedure on `autopilot` and `servos`, configured by `cfg`; times are seconds
    /// since `origin`.
    pub fn new(
        autopilot: &'a A,
        servos: &'a ServoDriver,
        cfg: &'a Config,
        origin: Instant,
        opts: AxisCheckOptions,
    ) -> Self {
        AxisCheck { autopilot, servos, cfg, origin, opts, started_motors: Default::default() }
    }

    fn now(&self) -> f64 {
        self.origin.elapsed().as_secs_f64()
    }

    /// The readings an operator watches: the raw IMU angles, the motors, the servos.
    fn live(&self) -> String {
        let t = self.autopilot.telemetry();
        let imu = match (t.attitude_rad(), t.heading_rad()) {
            (Some((r, p)), Some(h)) => {
                format!(
                    "IMU roll {:+6.1}°  pitch {:+6.1}°  heading {:5.1}°",
                    r.to_degrees(),
                    p.to_degrees(),
                    h.to_degrees()
                )
            }
            _ => "IMU: no data".into(),
        };
        let motors = match t.motors_running() {
            Some(true) => "motors ON",
            Some(false) => "motors off",
            None => "motors ?",
        };
        let s = self.servos.measured();
        format!("{imu}  |  {motors}  |  pan {:+5.1}°  tilt {:+5.1}°", s.pan_rad.to_degrees(), s.tilt_rad.to_degrees())
    }

    /// Runs `work` while sending `request` every 20 ms (a stick request not renewed goes
    /// stale and the link hands control back to the RC).
    async fn holding<T>(&self, request: AutopilotRequest, work: impl std::future::Future<Output = T>) -> T {
        let keep = async {
            loop {
                self.autopilot.request(request, self.now(), None);
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        };
        tokio::select! {
            out = work => out,
            never = keep => never,
        }
    }

    /// Asks until the answer is one of `options` (or gives up).
    async fn choose<O: Operator>(
        &self,
        op: &mut O,
        prompt: Prompt,
        text: &str,
        options: &[&[&str]],
    ) -> Result<(usize, Option<f64>), BenchError> {
        let accepted: Vec<&str> = options.iter().map(|o| o[0]).collect();
        for _ in 0..ATTEMPTS {
            let answer = op.ask(prompt, text, &|| self.live()).await?;
            match parse_choice(&answer, options) {
                Some(choice) => return Ok(choice),
                None => op.say(&format!("  {answer:?} is not one of: {}", accepted.join(", "))),
            }
        }
        Err(BenchError::Failed(format!("no usable answer to {prompt:?} after {ATTEMPTS} tries")))
    }

    /// Fails unless the autopilot's telemetry arrives.
    async fn wait_for_telemetry(&self) -> Result<(), BenchError> {
        let deadline = self.now() + 3.0;
        while self.now() < deadline {
            let t = self.autopilot.telemetry();
            if t.link_ok && t.imu.is_some() && t.ll_status.is_some() {
                return Ok(());
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        Err(BenchError::Failed(format!(
            "no telemetry from the autopilot on {} at {} baud: check the cable (TX to RX), the baud rate \
             and that the low-level processor is powered; `irland doctor` checks the port",
            self.cfg.autopilot.port, self.cfg.autopilot.baud
        )))
    }

    /// The raw IMU angles averaged over [`SAMPLE_S`]: roll, pitch, heading in degrees.
    async fn imu_mean_deg(&self) -> Result<(f64, f64, f64), BenchError> {
        let (mut n, mut roll, mut pitch, mut s, mut c) = (0, 0.0, 0.0, 0.0, 0.0);
        let mut last_t = f64::NEG_INFINITY;
        let end = self.now() + SAMPLE_S;
        while self.now() < end {
            let t = self.autopilot.telemetry();
            if let (Some((r, p)), Some(h)) = (t.attitude_rad(), t.heading_rad()) {
                if t.imu_t_s > last_t {
                    last_t = t.imu_t_s;
                    n += 1;
                    roll += r.to_degrees();
                    pitch += p.to_degrees();
                    (s, c) = (s + h.sin(), c + h.cos());
                }
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        if n < 3 {
            return Err(BenchError::Failed("the IMU telemetry stalled while it was read".into()));
        }
        Ok((roll / n as f64, pitch / n as f64, s.atan2(c).to_degrees()))
    }

    /// Runs the parts `opts` selects; the motors are stopped before it returns, also on an
    /// error.
    pub async fn run<O: Operator>(&self, op: &mut O) -> Result<Findings, BenchError> {
        self.wait_for_telemetry().await?;
        let mut findings = Findings::default();
        if self.opts.imu {
            findings.imu = Some(self.imu_signs(op).await?);
        }
        if self.opts.servos {
            findings.pan = Some(self.servo(op, true).await?);
            findings.tilt = Some(self.servo(op, false).await?);
        }
        if self.opts.sticks {
            findings.sticks = Some(self.stick_signs(op).await?);
        }
        Ok(findings)
    }

    /// A level reference, then a hand tilt or turn; the change in degrees (roll, pitch,
    /// heading) once it exceeds `min_deg` on the axis `pick` selects.
    async fn by_hand<O: Operator>(
        &self,
        op: &mut O,
        prompt: Prompt,
        text: &str,
        pick: fn((f64, f64, f64)) -> f64,
        min_deg: f64,
    ) -> Result<(f64, f64, f64), BenchError> {
        for _ in 0..ATTEMPTS {
            op.ask(Prompt::Level, "Put the vehicle level and still, then press Enter.", &|| self.live()).await?;
            let (r0, p0, h0) = self.imu_mean_deg().await?;
            op.ask(prompt, text, &|| self.live()).await?;
            let (r1, p1, h1) = self.imu_mean_deg().await?;
            let d = (r1 - r0, p1 - p0, wrap_angle((h1 - h0).to_radians()).to_degrees());
            if pick(d).abs() >= min_deg {
                return Ok(d);
            }
            op.say(&format!(
                "  the IMU changed by only {:.1}° (at least {min_deg}° needed): once more, further",
                pick(d).abs()
            ));
        }
        Err(BenchError::Failed(format!(
            "the IMU did not follow the hand ({prompt:?}): is IMU_CALCDATA fresh, the autopilot fixed to the frame?"
        )))
    }

    async fn imu_signs<O: Operator>(&self, op: &mut O) -> Result<ImuSigns, BenchError> {
        op.say("== IMU signs: tilt and turn the vehicle by hand; the autopilot's raw angles are shown.");
        let swapped = |what: &str| {
            BenchError::Failed(format!(
                "the IMU's {what} changed more than the axis tilted: its axes are swapped or the autopilot \
                 is mounted turned by 90° (irland can flip signs, not swap axes)"
            ))
        };
        let roll = self
            .by_hand(
                op,
                Prompt::RollRightDown,
                "Tilt the vehicle RIGHT side down by 20–30° (lift the left side), hold it, press Enter.",
                |d| d.0,
                MIN_TILT_DEG,
            )
            .await?;
        if roll.1.abs() > roll.0.abs() {
            return Err(swapped("pitch"));
        }
        let pitch = self
            .by_hand(op, Prompt::NoseUp, "Lift the NOSE by 20–30°, hold it, press Enter.", |d| d.1, MIN_TILT_DEG)
            .await?;
        if pitch.0.abs() > pitch.1.abs() {
            return Err(swapped("roll"));
        }
        let yaw = self
            .by_hand(
                op,
                Prompt::TurnLeft,
                "Turn the vehicle about 90° COUNTER-CLOCKWISE seen from above (nose to the left), keep it \
                 level, press Enter.",
                |d| d.2,
                MIN_TURN_DEG,
            )
            .await?;
        let signs = ImuSigns { invert_roll: roll.0 < 0.0, invert_pitch: pitch.1 < 0.0, invert_yaw: yaw.2 < 0.0 };
        op.say(&format!(
            "  roll {:+.1}°, pitch {:+.1}°, heading {:+.1}° for right down, nose up, left turn: {signs:?}",
            roll.0, pitch.1, yaw.2
        ));
        Ok(signs)
    }

    /// The servos' mean measured angles over [`SAMPLE_S`] after they settled at `angles`.
    async fn servo_settled(&self, angles: (f64, f64)) -> (f64, f64) {
        self.servos.command(angles);
        tokio::time::sleep(Duration::from_secs_f64(SERVO_SETTLE_S)).await;
        let (mut n, mut pan, mut tilt) = (0.0, 0.0, 0.0);
        let end = self.now() + SAMPLE_S;
        while self.now() < end {
            let m = self.servos.measured();
            (n, pan, tilt) = (n + 1.0, pan + m.pan_rad, tilt + m.tilt_rad);
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        (pan / n, tilt / n)
    }

    /// One servo: its direction (and scale, if the operator measures the angle), then the
    /// potentiometer's voltage against the angle at −step, 0 and +step.
    async fn servo<O: Operator>(&self, op: &mut O, pan: bool) -> Result<ServoFinding, BenchError> {
        let (name, c): (&str, &ServoCalibrationConfig) =
            if pan { ("pan", &self.cfg.servos.pan) } else { ("tilt", &self.cfg.servos.tilt) };
        let (lo, hi) = c.calibration().range_rad();
        let step_deg = SERVO_STEP_DEG.min(0.8 * hi.to_degrees()).min(-0.8 * lo.to_degrees());
        if step_deg < 5.0 {
            return Err(BenchError::Failed(format!("servos.{name}: the pulse range leaves no room for a 5° step")));
        }
        let at = |deg: f64| {
            let a = deg.to_radians();
            if pan {
                (a, 0.0)
            } else {
                (0.0, a)
            }
        };
        op.say(&format!("== Servo {name}: a {step_deg:.0}° step from straight ahead."));
        let plus = self.servo_settled(at(step_deg)).await;
        let (text, expected, options): (String, usize, &[&[&str]]) = if pan {
            (
                format!(
                    "The camera panned by {step_deg:.0}°. Which way does it look, left or right of the nose? \
                     (add the angle if you measured it, e.g. `left 28`)"
                ),
                0,
                &[&["left", "l"], &["right", "r"]],
            )
        } else {
            (
                format!(
                    "The camera tilted by {step_deg:.0}°. Does it look up or down? (add the angle if you \
                     measured it, e.g. `down 28`)"
                ),
                1,
                &[&["up", "u"], &["down", "d"]],
            )
        };
        let prompt = if pan { Prompt::PanDirection } else { Prompt::TiltDirection };
        let (answer, measured_deg) = self.choose(op, prompt, &text, options).await?;
        let direction = if answer == expected { 1.0 } else { -1.0 };
        let scale = match measured_deg {
            Some(m) if (0.5..=2.0).contains(&(m.abs() / step_deg)) => m.abs() / step_deg,
            Some(m) => {
                return Err(BenchError::Failed(format!(
                    "servos.{name}: {m}° measured for a {step_deg:.0}° step is too far off to be a scale error: \
                     check the servo horn and servos.{name}.deg_per_us"
                )))
            }
            None => 1.0,
        };
        let reversed = c.reversed != (direction < 0.0);
        let pot = if self.cfg.servos.feedback == FeedbackBackend::Ads1115 {
            let minus = self.servo_settled(at(-step_deg)).await;
            let zero = self.servo_settled(at(0.0)).await;
            let reading = |m: (f64, f64)| if pan { m.0 } else { m.1 };
            // Back from the angle the config's pot calibration gave to the wiper's volts.
            let volts = |m: (f64, f64)| reading(m).to_degrees() / c.pot_deg_per_volt + c.pot_volts_at_neutral;
            let points = [(-step_deg, volts(minus)), (0.0, volts(zero)), (step_deg, volts(plus))]
                .map(|(cmd, v)| (direction * scale * cmd, v));
            let mean = |f: fn(&(f64, f64)) -> f64| points.iter().map(f).sum::<f64>() / 3.0;
            let (ma, mv) = (mean(|p| p.0), mean(|p| p.1));
            let sxy: f64 = points.iter().map(|p| (p.0 - ma) * (p.1 - mv)).sum();
            let sxx: f64 = points.iter().map(|p| (p.0 - ma).powi(2)).sum();
            let volts_per_deg = sxy / sxx;
            let swing_v = volts_per_deg * 2.0 * step_deg * scale;
            if swing_v.abs() < 0.05 {
                op.say(&format!(
                    "  the potentiometer moved by only {:.3} V over the sweep: check its wiper on AIN{}; \
                     its calibration is left as it is",
                    swing_v.abs(),
                    if pan { 0 } else { 1 }
                ));
                None
            } else {
                Some((mv - volts_per_deg * ma, 1.0 / volts_per_deg))
            }
        } else {
            op.say(&format!(
                "  servos.feedback = \"{}\": no potentiometer to calibrate",
                format!("{:?}", self.cfg.servos.feedback).to_lowercase()
            ));
            self.servos.command((0.0, 0.0));
            None
        };
        let finding = ServoFinding { reversed, deg_per_us: c.deg_per_us * scale, pot };
        op.say(&format!("  {name}: {finding:?}"));
        Ok(finding)
    }

    async fn stick_signs<O: Operator>(&self, op: &mut O) -> Result<StickSigns, BenchError> {
        op.say("== Sticks: the motors run at idle thrust while the sticks step. PROPELLERS OFF.");
        let answer = op
            .ask(
                Prompt::PropsOff,
                "Propellers removed and the vehicle held down? Type `props off` to start the motors:",
                &|| self.live(),
            )
            .await?;
        if !answer.eq_ignore_ascii_case("props off") {
            return Err(BenchError::Failed("not confirmed: the motors were not started".into()));
        }
        let t = self.autopilot.telemetry();
        if t.motors_running() != Some(false) {
            return Err(BenchError::Failed(
                "the motors already run (or the status is unknown): stop them with the RC first".into(),
            ));
        }
        if t.serial_switch_on() == Some(false) {
            return Err(BenchError::Failed(
                "the RC's serial switch is off, so the autopilot ignores serial commands: switch it on".into(),
            ));
        }
        if !self.switch_motors(true).await {
            self.switch_motors(false).await;
            return Err(BenchError::Failed(
                "the motors did not start: check autopilot.motor_gesture and that the firmware allows \
                 switching by stick"
                    .into(),
            ));
        }
        let steps = self.stick_steps(op).await;
        let stopped = self.switch_motors(false).await;
        self.holding(AutopilotRequest::Release, tokio::time::sleep(Duration::from_millis(200))).await;
        if !stopped {
            return Err(BenchError::Failed("the motors did not stop: stop them with the RC now".into()));
        }
        steps
    }

    /// Stops the motors this procedure started if they still run (a procedure cut short),
    /// never motors it found running; false if its motors still run.
    pub async fn make_safe(&self) -> bool {
        let ours = self.started_motors.load(std::sync::atomic::Ordering::Relaxed);
        let stopped =
            !ours || self.autopilot.telemetry().motors_running() != Some(true) || self.switch_motors(false).await;
        self.holding(AutopilotRequest::Release, tokio::time::sleep(Duration::from_millis(200))).await;
        stopped
    }

    /// Runs the start or stop gesture until LL_STATUS shows the motors so.
    async fn switch_motors(&self, on: bool) -> bool {
        if on {
            self.started_motors.store(true, std::sync::atomic::Ordering::Relaxed);
        }
        let request = if on { AutopilotRequest::StartMotors } else { AutopilotRequest::StopMotors };
        let wait = async {
            let deadline = self.now() + MOTOR_SWITCH_TIMEOUT_S;
            while self.now() < deadline {
                if self.autopilot.telemetry().motors_running() == Some(on) {
                    return true;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            false
        };
        self.holding(request, wait).await
    }

    /// Holds `sticks` and asks, after the step time, which of `options` ran faster; the
    /// last option is "none", which fails the procedure.
    async fn stick_step<O: Operator>(
        &self,
        op: &mut O,
        sticks: CtrlInput,
        (prompt, text, options): (Prompt, &str, &[&[&str]]),
        axis: &str,
    ) -> Result<usize, BenchError> {
        let ask = async {
            tokio::time::sleep(Duration::from_secs_f64(self.opts.step_s)).await;
            self.choose(op, prompt, text, options).await
        };
        let (answer, _) = self.holding(AutopilotRequest::Sticks(sticks), ask).await?;
        if answer == options.len() - 1 {
            return Err(BenchError::Failed(format!(
                "no motor changed speed on the {axis} step: is the serial interface in control (switch on, \
                 attitude mode) and the thrust high enough to idle?"
            )));
        }
        Ok(answer)
    }

    async fn stick_steps<O: Operator>(&self, op: &mut O) -> Result<StickSigns, BenchError> {
        let idle = CtrlInput { thrust: self.opts.bench_thrust, ctrl: ctrl::ALL_AXES, ..Default::default() };
        let settle = || self.holding(AutopilotRequest::Sticks(idle), tokio::time::sleep(Duration::from_secs(1)));
        let attitude = (ATTITUDE_STEP_DEG * STICK_PER_DEG).round() as i16;
        let yaw = (YAW_STEP_DPS * self.cfg.control.sticks.yaw_stick_per_dps).round() as i16;

        settle().await;
        let pitch = CtrlInput { pitch: attitude, ..idle };
        let question = "A pitch step is held now. Which motor runs faster: front, rear or none?";
        let front_rear: &[&[&str]] = &[&["front", "f"], &["rear", "back", "r", "b"], &["none", "n"]];
        let pitch = self.stick_step(op, pitch, (Prompt::PitchResponse, question, front_rear), "pitch").await?;

        settle().await;
        let roll = CtrlInput { roll: attitude, ..idle };
        let question = "A roll step is held now. Which motor runs faster: left, right or none?";
        let left_right: &[&[&str]] = &[&["left", "l"], &["right", "r"], &["none", "n"]];
        let roll = self.stick_step(op, roll, (Prompt::RollResponse, question, left_right), "roll").await?;

        let pairs: &[&[&str]] = &[&["front-rear", "fr", "front"], &["left-right", "lr", "left"], &["none", "n"]];
        let ask = self.choose(
            op,
            Prompt::ClockwisePair,
            "The motors idle. Which pair spins CLOCKWISE seen from above: front-rear or left-right?",
            &pairs[..2],
        );
        let (clockwise, _) = self.holding(AutopilotRequest::Sticks(idle), ask).await?;
        let question = "A yaw step is held now. Which pair runs faster: front-rear, left-right or none?";
        let yaw_pair =
            self.stick_step(op, CtrlInput { yaw, ..idle }, (Prompt::YawResponse, question, pairs), "yaw").await?;
        settle().await;

        // irland's positive sticks: nose up (the front motor speeds up), right side down
        // (the left one does), counter-clockwise (the clockwise pair does: its drag turns
        // the frame the other way).
        let signs = StickSigns { invert_pitch: pitch != 0, invert_roll: roll != 0, invert_yaw: yaw_pair != clockwise };
        op.say(&format!("  {signs:?}"));
        Ok(signs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_parse_with_synonyms_and_an_optional_angle() {
        let opts: &[&[&str]] = &[&["left", "l"], &["right", "r"]];
        assert_eq!(parse_choice("Left", opts), Some((0, None)));
        assert_eq!(parse_choice("  r 28.5 ", opts), Some((1, Some(28.5))));
        assert_eq!(parse_choice("left 30°", opts), Some((0, Some(30.0))));
        assert_eq!(parse_choice("up", opts), None);
        assert_eq!(parse_choice("left abc", opts), None, "a number that is not one is no answer");
        assert_eq!(parse_choice("", opts), None);
    }

    #[test]
    fn findings_become_a_snippet_the_config_accepts() {
        let f = Findings {
            imu: Some(ImuSigns { invert_roll: true, invert_pitch: false, invert_yaw: true }),
            sticks: Some(StickSigns { invert_pitch: true, invert_roll: false, invert_yaw: false }),
            pan: Some(ServoFinding { reversed: true, deg_per_us: 0.17, pot: Some((1.7, -58.0)) }),
            tilt: None,
        };
        let snippet = f.snippet();
        assert!(snippet.contains("[autopilot]\ninvert_imu_roll = true\n"), "{snippet}");
        assert!(snippet.contains("[servos.pan]\nreversed = true\n"), "{snippet}");
        let cfg = Config::parse(&snippet, "snippet", &[]).expect("the snippet parses as a config");
        assert!(cfg.autopilot.invert_imu_roll && !cfg.autopilot.invert_imu_pitch && cfg.autopilot.invert_imu_yaw);
        assert!(cfg.control.sticks.invert_pitch);
        assert!(cfg.servos.pan.reversed && (cfg.servos.pan.pot_deg_per_volt + 58.0).abs() < 1e-9);
    }
}
