//! The props-off bench procedure against the AscTec emulator set to each sign convention
//! and against mock servos read through an emulated ADS1115: a simulated person tilts the
//! emulated vehicle and reports what the emulated motors and servos do, and the procedure
//! must find the convention (and the potentiometers' calibration) from that alone.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use irland::bench::axes::{AxisCheck, AxisCheckOptions, Findings};
use irland::bench::{BenchError, Operator, Prompt};
use irland::config::{Config, FeedbackBackend};
use irland::daemon::devices::link_config;
use irland::daemon::servos::ServoDriver;
use irland_hal::asctec::emulator::{serve, AxisSigns, EmulatorConfig, EmulatorCore};
use irland_hal::asctec::link::{self, LinkHandle};
use irland_hal::servo::ads1115_emulator::Ads1115Emulator;
use irland_hal::servo::feedback::{Ads1115Feedback, PotCalibration};
use irland_hal::servo::mock::MockServos;
use irland_hal::servo::{AngleFeedback, ServoCalibration, ServoPanTilt};
use tokio::time::Instant;

/// The bench's truth: the firmware's convention and the servos as built.
#[derive(Debug, Clone, Copy)]
struct Bench {
    axes: AxisSigns,
    pan_reversed: bool,
    tilt_reversed: bool,
    /// The potentiometers as wired: volts at the neutral angle, degrees per volt.
    pan_pot: (f64, f64),
    tilt_pot: (f64, f64),
    /// The clockwise-spinning pair is front-rear (else left-right).
    clockwise_front_rear: bool,
}

impl Default for Bench {
    fn default() -> Self {
        Bench {
            axes: AxisSigns::default(),
            pan_reversed: false,
            tilt_reversed: false,
            pan_pot: (1.65, 60.0),
            tilt_pot: (1.65, 60.0),
            clockwise_front_rear: true,
        }
    }
}

/// How the simulated person goes wrong, if at all.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Slip {
    None,
    /// Answers `none` to the pitch step.
    SeesNothing,
    /// Does not confirm the props are off.
    KeepsProps,
    /// Walks away (end of input) during the roll step.
    WalksAway,
}

/// The person at the bench: acts on the emulated vehicle, watches the emulated motors
/// and servos, and answers as a person who knows the physics would.
struct Person {
    core: Arc<Mutex<EmulatorCore>>,
    servos: MockServos,
    origin: Instant,
    bench: Bench,
    slip: Slip,
    asked: Vec<Prompt>,
}

impl Person {
    /// The person at `rig`'s bench, whose truth is `bench`.
    fn at(rig: &Rig, bench: Bench, slip: Slip) -> Self {
        Person {
            core: rig.core.clone(),
            servos: rig.servos.clone(),
            origin: rig.origin,
            bench,
            slip,
            asked: Vec::new(),
        }
    }

    fn now(&self) -> f64 {
        self.origin.elapsed().as_secs_f64()
    }

    fn vehicle(&self, f: impl FnOnce(&mut irland_hal::asctec::emulator::VehicleState)) {
        f(&mut self.core.lock().unwrap().vehicle);
    }
}

impl Operator for Person {
    fn say(&mut self, _text: &str) {}

    async fn ask(
        &mut self,
        prompt: Prompt,
        _text: &str,
        live: &(dyn Fn() -> String + Sync),
    ) -> Result<String, BenchError> {
        assert!(!live().is_empty());
        self.asked.push(prompt);
        // A person takes a moment to act and to look.
        tokio::time::sleep(Duration::from_millis(700)).await;
        let tilt = 25f64.to_radians();
        let sticks = self.core.lock().unwrap().effective_sticks(self.now());
        let answer = match prompt {
            Prompt::Level => {
                self.vehicle(|v| (v.roll_rad, v.pitch_rad) = (0.0, 0.0));
                ""
            }
            Prompt::RollRightDown => {
                self.vehicle(|v| v.roll_rad = tilt);
                ""
            }
            Prompt::NoseUp => {
                self.vehicle(|v| v.pitch_rad = tilt);
                ""
            }
            Prompt::TurnLeft => {
                self.vehicle(|v| v.yaw_rad += 90f64.to_radians());
                ""
            }
            Prompt::PanDirection => {
                if self.servos.true_angles(self.now()).0 > 0.0 {
                    "left"
                } else {
                    "right"
                }
            }
            Prompt::TiltDirection => {
                if self.servos.true_angles(self.now()).1 > 0.0 {
                    "down"
                } else {
                    "up"
                }
            }
            Prompt::PropsOff if self.slip == Slip::KeepsProps => "yes",
            Prompt::PropsOff => "props off",
            Prompt::PitchResponse if self.slip == Slip::SeesNothing => "none",
            // Nose up needs the front motor's thrust.
            Prompt::PitchResponse if sticks.pitch > 0 => "front",
            Prompt::PitchResponse if sticks.pitch < 0 => "rear",
            Prompt::RollResponse if self.slip == Slip::WalksAway => return Err(BenchError::Aborted),
            // Right side down needs the left motor's thrust.
            Prompt::RollResponse if sticks.roll > 0 => "left",
            Prompt::RollResponse if sticks.roll < 0 => "right",
            Prompt::ClockwisePair if self.bench.clockwise_front_rear => "front-rear",
            Prompt::ClockwisePair => "left-right",
            // A counter-clockwise turn needs the clockwise pair's drag.
            Prompt::YawResponse if (sticks.yaw > 0) == self.bench.clockwise_front_rear && sticks.yaw != 0 => {
                "front-rear"
            }
            Prompt::YawResponse if sticks.yaw != 0 => "left-right",
            _ => "none",
        };
        Ok(answer.to_string())
    }
}

struct Rig {
    core: Arc<Mutex<EmulatorCore>>,
    servos: MockServos,
    link: LinkHandle,
    driver: ServoDriver,
    cfg: Config,
    origin: Instant,
}

/// The emulated autopilot behind the real link task, and the mock servos behind the real
/// servo driver, read through an ADS1115 emulator when `adc`.
fn rig(bench: Bench, adc: bool) -> Rig {
    let origin = Instant::now();
    let mut cfg = Config::default();
    cfg.servos.feedback = if adc { FeedbackBackend::Ads1115 } else { FeedbackBackend::Sim };
    let core = Arc::new(Mutex::new(EmulatorCore::new(EmulatorConfig { axes: bench.axes, ..Default::default() }, 1)));
    let c = core.clone();
    let link = link::spawn(
        move || {
            let core = c.clone();
            async move {
                let (host, vehicle) = tokio::io::duplex(4096);
                tokio::spawn(async move {
                    let _ = serve(vehicle, core, origin).await;
                });
                Ok(host)
            }
        },
        link_config(&cfg),
        origin,
    );
    let truth = |reversed| ServoCalibration { reversed, ..ServoCalibration::default() };
    let servos = MockServos::new(truth(bench.pan_reversed), truth(bench.tilt_reversed), 600.0, 0.0, 3);
    let feedback: Box<dyn AngleFeedback> = if adc {
        let mock = servos.clone();
        let volts = move || {
            let (pan, tilt) = mock.true_angles(origin.elapsed().as_secs_f64());
            let wiper = |(v0, k): (f64, f64), a: f64| v0 + a.to_degrees() / k;
            [wiper(bench.pan_pot, pan), wiper(bench.tilt_pot, tilt), 0.0, 0.0]
        };
        let pot = |c: &irland::config::ServoCalibrationConfig| PotCalibration {
            volts_at_neutral: c.pot_volts_at_neutral,
            deg_per_volt: c.pot_deg_per_volt,
        };
        let adc = Ads1115Emulator::new(0x48, Arc::new(volts));
        Box::new(Ads1115Feedback::new(adc, pot(&cfg.servos.pan), pot(&cfg.servos.tilt)).unwrap())
    } else {
        Box::new(servos.clone())
    };
    let pair = ServoPanTilt::new(
        (servos.output(0), cfg.servos.pan.calibration()),
        (servos.output(1), cfg.servos.tilt.calibration()),
        feedback,
        (0.0, 0.0),
    );
    let driver = ServoDriver::spawn_task(Box::new(pair), cfg.servos.rate_hz, origin);
    Rig { core, servos, link, driver, cfg, origin }
}

async fn check(
    bench: Bench,
    adc: bool,
    slip: Slip,
    opts: AxisCheckOptions,
) -> (Result<Findings, BenchError>, Rig, Vec<Prompt>) {
    let rig = rig(bench, adc);
    let mut person = Person::at(&rig, bench, slip);
    let check = AxisCheck::new(&rig.link, &rig.driver, &rig.cfg, rig.origin, opts);
    let outcome = check.run(&mut person).await;
    assert!(check.make_safe().await, "the motors stop");
    (outcome, rig, person.asked)
}

fn flips(n: u32) -> AxisSigns {
    AxisSigns {
        imu_roll_flipped: n & 1 != 0,
        imu_pitch_flipped: n & 2 != 0,
        imu_yaw_flipped: n & 4 != 0,
        stick_pitch_flipped: n & 8 != 0,
        stick_roll_flipped: n & 16 != 0,
        stick_yaw_flipped: n & 32 != 0,
    }
}

#[tokio::test(start_paused = true)]
async fn every_sign_convention_of_the_imu_and_the_sticks_is_found() {
    let opts = AxisCheckOptions { servos: false, ..AxisCheckOptions::default() };
    for n in 0..64 {
        let bench = Bench { axes: flips(n), clockwise_front_rear: n % 3 != 0, ..Bench::default() };
        let (outcome, rig, _) = check(bench, false, Slip::None, opts).await;
        let f = outcome.unwrap_or_else(|e| panic!("convention {:?}: {e}", bench.axes));
        let (imu, sticks) = (f.imu.unwrap(), f.sticks.unwrap());
        let a = bench.axes;
        assert_eq!(
            (imu.invert_roll, imu.invert_pitch, imu.invert_yaw),
            (a.imu_roll_flipped, a.imu_pitch_flipped, a.imu_yaw_flipped),
            "IMU of {a:?}"
        );
        assert_eq!(
            (sticks.invert_pitch, sticks.invert_roll, sticks.invert_yaw),
            (a.stick_pitch_flipped, a.stick_roll_flipped, a.stick_yaw_flipped),
            "sticks of {a:?}"
        );
        assert!(!rig.core.lock().unwrap().motors_on(), "motors off after the procedure");

        // The flags the snippet carries make the stack read and command the physical sense.
        let cfg = Config::parse("", "snippet", &f.overrides()).unwrap();
        assert_eq!(cfg.autopilot.invert_imu_roll, a.imu_roll_flipped);
        assert_eq!(cfg.control.sticks.invert_yaw, a.stick_yaw_flipped);
        rig.link.stop().await;
        rig.driver.stop().await;
    }
}

#[tokio::test(start_paused = true)]
async fn servo_directions_and_the_potentiometers_are_calibrated_through_the_adc() {
    let benches = [
        Bench::default(),
        Bench { pan_reversed: true, pan_pot: (1.80, -55.0), tilt_pot: (1.52, 64.0), ..Bench::default() },
        Bench { tilt_reversed: true, tilt_pot: (2.10, -48.0), ..Bench::default() },
    ];
    let opts = AxisCheckOptions { imu: false, sticks: false, ..AxisCheckOptions::default() };
    for bench in benches {
        let (outcome, rig, _) = check(bench, true, Slip::None, opts).await;
        let f = outcome.unwrap();
        for (name, found, reversed, (v0, k)) in [
            ("pan", f.pan.unwrap(), bench.pan_reversed, bench.pan_pot),
            ("tilt", f.tilt.unwrap(), bench.tilt_reversed, bench.tilt_pot),
        ] {
            assert_eq!(found.reversed, reversed, "{name} of {bench:?}");
            let (fv0, fk) = found.pot.unwrap_or_else(|| panic!("{name}: no pot calibration"));
            assert!((fv0 - v0).abs() < 0.01, "{name}: {fv0} V at neutral, truth {v0}");
            assert!((fk / k - 1.0).abs() < 0.02, "{name}: {fk} °/V, truth {k}");
        }
        rig.link.stop().await;
        rig.driver.stop().await;
    }
}

#[tokio::test(start_paused = true)]
async fn a_step_nobody_saw_fails_and_the_motors_stop() {
    let (outcome, rig, _) = check(Bench::default(), false, Slip::SeesNothing, AxisCheckOptions::default()).await;
    let e = outcome.unwrap_err().to_string();
    assert!(e.contains("no motor changed speed on the pitch step"), "{e}");
    assert!(!rig.core.lock().unwrap().motors_on());
}

#[tokio::test(start_paused = true)]
async fn the_motors_never_start_without_the_props_off_confirmation() {
    let (outcome, rig, asked) = check(Bench::default(), false, Slip::KeepsProps, AxisCheckOptions::default()).await;
    assert!(outcome.unwrap_err().to_string().contains("not confirmed"));
    assert_eq!(asked.last(), Some(&Prompt::PropsOff));
    let core = rig.core.lock().unwrap();
    assert!(!core.motors_on());
    assert!(core.last_command().is_none_or(|c| c.thrust == 0), "no thrust was ever sent");
}

#[tokio::test(start_paused = true)]
async fn walking_away_with_the_motors_running_ends_with_them_stopped() {
    let (outcome, rig, asked) = check(Bench::default(), false, Slip::WalksAway, AxisCheckOptions::default()).await;
    assert!(matches!(outcome, Err(BenchError::Aborted)));
    assert!(asked.contains(&Prompt::PitchResponse), "the motors ran: {asked:?}");
    assert!(!rig.core.lock().unwrap().motors_on());
}

#[tokio::test(start_paused = true)]
async fn a_silent_autopilot_is_named_with_its_port() {
    let rig = rig(Bench::default(), false);
    rig.core.lock().unwrap().faults.silent = true;
    let mut person = Person::at(&rig, Bench::default(), Slip::None);
    let check = AxisCheck::new(&rig.link, &rig.driver, &rig.cfg, rig.origin, AxisCheckOptions::default());
    let e = check.run(&mut person).await.unwrap_err().to_string();
    assert!(e.contains("no telemetry from the autopilot on /dev/ttyAMA0 at 57600 baud"), "{e}");
    assert!(person.asked.is_empty(), "nothing asked of a bench without an autopilot");
}

#[tokio::test(start_paused = true)]
async fn motors_it_did_not_start_are_neither_used_nor_stopped() {
    use irland_hal::asctec::codec::{ctrl, encode_ctrl_input, CtrlInput};
    let rig = rig(Bench::default(), false);
    {
        // Someone else started the motors (the RC pilot, a vehicle already in the air).
        let mut core = rig.core.lock().unwrap();
        for i in 0..=80 {
            let gesture = CtrlInput { yaw: -2047, thrust: 0, ctrl: ctrl::ALL_AXES, ..Default::default() };
            core.receive(&encode_ctrl_input(&gesture), i as f64 * 0.01);
        }
        assert!(core.motors_on());
    }
    let mut person = Person::at(&rig, Bench::default(), Slip::None);
    let opts = AxisCheckOptions { imu: false, servos: false, ..AxisCheckOptions::default() };
    let check = AxisCheck::new(&rig.link, &rig.driver, &rig.cfg, rig.origin, opts);
    let e = check.run(&mut person).await.unwrap_err().to_string();
    assert!(e.contains("the motors already run"), "{e}");
    assert!(check.make_safe().await);
    assert!(rig.core.lock().unwrap().motors_on(), "not stopped by a procedure that did not start them");
}
