//! The flight state machine: idle → start → departure → tracking → approach → landing →
//! landed, with explicit handling of a lost pattern, aborts, the RC switch and disarm; a
//! landing drifting off the pad low over the deck goes around (back to approach).
//!
//! Pure and synchronous: `step(input) -> output`, time passed in. Every transition
//! carries its reason; the daemon and the simulator log them.

pub mod ramp;

use nalgebra::Vector3;

use crate::invalid::{require_within, InvalidValue};
use ramp::SetpointRamp;
use serde::{Deserialize, Serialize};

/// Mission states (the paper's, plus the failure handling).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum State {
    /// On the deck, motors off, the RC pilot in charge.
    Idle,
    /// Motors starting and lifting off.
    Start,
    Departure,
    Tracking,
    Approach,
    Landing,
    /// Motors off on the deck.
    Landed,
    /// Pattern lost in flight: coasting, then hold/retry/sink per the strictness.
    Lost,
    /// The pilot switched serial control off; the daemon only watches.
    Manual,
}

impl State {
    /// Every state, in the order of their mode numbers.
    pub const ALL: [State; 9] = [
        State::Idle,
        State::Start,
        State::Departure,
        State::Tracking,
        State::Approach,
        State::Landing,
        State::Landed,
        State::Lost,
        State::Manual,
    ];

    pub fn name(self) -> &'static str {
        match self {
            State::Idle => "idle",
            State::Start => "start",
            State::Departure => "departure",
            State::Tracking => "tracking",
            State::Approach => "approach",
            State::Landing => "landing",
            State::Landed => "landed",
            State::Lost => "lost",
            State::Manual => "manual",
        }
    }

    pub fn airborne(self) -> bool {
        matches!(
            self,
            State::Start | State::Departure | State::Tracking | State::Approach | State::Landing | State::Lost
        )
    }
}

impl std::fmt::Display for State {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Operator commands (ground station or RC).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Command {
    Takeoff,
    Approach,
    /// Back to tracking from departure, approach or landing (above the blind cut-off).
    Abort,
    /// Motors off on the deck; in the air the vehicle is released to the RC pilot instead.
    Disarm,
    /// Stay at the tracking position: like `Abort`, and the automatic approach waits for
    /// an `Approach` command.
    Hold,
}

impl Command {
    pub fn name(self) -> &'static str {
        match self {
            Command::Takeoff => "take-off",
            Command::Approach => "approach",
            Command::Abort => "abort",
            Command::Disarm => "disarm",
            Command::Hold => "hold",
        }
    }

    /// The command [`Command::name`] names.
    pub fn from_name(name: &str) -> Option<Command> {
        [Command::Takeoff, Command::Approach, Command::Abort, Command::Disarm, Command::Hold]
            .into_iter()
            .find(|c| c.name() == name)
    }
}

/// A command the mission did not carry out, and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Refusal {
    pub command: Command,
    pub reason: &'static str,
    /// The state is right but a condition is not (pattern out of view, switch off): the
    /// same command may succeed later. Otherwise the command makes no sense in this state.
    pub retry_later: bool,
}

/// What to do when the pattern stays lost past the coasting time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LostStrictness {
    /// Hover level on the adaptive hover thrust and wait for the pattern.
    #[default]
    HoldAndReacquire,
    /// Climb for a while to widen the view, up to `max_retries` times, then sink.
    ClimbAndRetry,
    /// Sink slowly and stop the motors.
    Sink,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MissionConfig {
    /// Start automatically (simulation and bench) instead of waiting for a command.
    pub auto_takeoff: bool,
    /// Flipping the RC's serial switch on while idle on the deck starts the take-off (the
    /// paper's trigger).
    pub takeoff_on_switch: bool,
    /// Start the approach this long after reaching the tracking position; negative: never.
    pub auto_approach_s: f64,
    /// Landing pad centre, metres from the pattern along x.
    pub landing_x_m: f64,
    /// Tracking position T, metres from the pattern along x.
    pub tracking_x_m: f64,
    /// Approach waypoint W this high above the landing position.
    pub approach_height_m: f64,
    /// Take-off climbs this high above the deck.
    pub takeoff_height_m: f64,
    /// LED plane above the deck surface.
    pub pattern_height_above_deck_m: f64,
    /// Camera above the bottom of the skids.
    pub camera_height_above_skids_m: f64,
    /// Setpoint ramp speed for departure and approach.
    pub ramp_speed_mps: f64,
    /// The ramp speeds up and slows down at this rate.
    pub ramp_accel_mps2: f64,
    /// Descent speed of the landing setpoint.
    pub landing_descent_mps: f64,
    /// The descent pauses while the estimate is farther than this from the pad centre,
    /// and goes on once it is back within half of it (near the deck its downwash and the
    /// ground effect at the deck's edges push an off-centre UAV farther off); 0: never
    /// pauses. Not below `thrust_cut_below_m`, where the touchdown is under way.
    pub landing_max_offset_m: f64,
    /// The pauses last this long in all; then the descent goes on wherever the UAV is.
    pub landing_pause_max_s: f64,
    /// With the skids below this height, a landing heading for a touchdown farther than
    /// `landing_go_around_offset_m` from the pad centre (where it is, carried on at its
    /// velocity until the descent reaches the deck, at most 0.25 s ahead; not below 6 cm,
    /// where the descent cannot be stopped short of the deck, and not once the skids have
    /// touched it) is given up: the deck's ground effect
    /// and downwash, strongest there, push a drifting UAV farther off. The UAV climbs
    /// back to the waypoint W and lands again, at most `landing_go_arounds` times (0: never).
    pub landing_go_around_below_m: f64,
    pub landing_go_around_offset_m: f64,
    pub landing_go_arounds: u32,
    /// A goal counts as reached within this distance.
    pub reached_tolerance_m: f64,
    /// Below this height above the deck a lost pattern no longer stops the landing.
    pub blind_landing_below_m: f64,
    /// Touchdown: the skids estimated below this height for `touchdown_confirm_s`; only
    /// then is the thrust cut stepwise.
    pub thrust_cut_below_m: f64,
    pub touchdown_confirm_s: f64,
    /// Pattern lost: coast on the motion estimate this long before reacting (in the
    /// take-off's climb, the departure, the approach and the landing).
    pub lost_coast_s: f64,
    /// Pattern lost in the tracking: the coast there, shorter, because the prediction
    /// carries the roll swing of the moment and flies the UAV off sideways. Near the deck a
    /// short blind spell is better ridden through.
    pub lost_coast_tracking_s: f64,
    pub lost_strictness: LostStrictness,
    /// Lost over the deck (in the approach or the landing) with `hold-and-reacquire`: climb
    /// this long at `lost_climb_thrust_stick` before holding. A hold a few centimetres over
    /// a moving deck drifts onto it (0: hold at once).
    pub lost_over_deck_climb_s: f64,
    pub max_retries: u32,
    /// Lost this long in total: serial control is released to the RC pilot (the motors
    /// are never stopped in the air). Formerly `lost_motors_off_s`, still read.
    #[serde(alias = "lost_motors_off_s")]
    pub lost_release_s: f64,
    /// The skids count as on the deck below this height (a vehicle found with running
    /// motors there may be stopped; anywhere else it is not).
    pub on_deck_below_m: f64,
    /// Motors found running (a restart in flight): wait this long for the pattern before
    /// announcing the RC pilot has the vehicle (it has it meanwhile).
    pub resume_wait_s: f64,
    /// Motors running this long without the pattern in view to search the thrust with:
    /// stopped on the deck (released to the pilot where the deck is not seen).
    pub start_timeout_s: f64,
    /// Take-off thrust search, in fractions of the configured hover thrust
    /// (`control.hover.initial`): the thrust ramps from `takeoff_search_from` at
    /// `takeoff_search_rate_per_s` until lift-off is seen…
    pub takeoff_search_from: f64,
    pub takeoff_search_rate_per_s: f64,
    /// …up to this ceiling, held `takeoff_ceiling_hold_s`; then once more up to the
    /// retry ceiling before the motors are stopped (a battery too tired to fly).
    pub takeoff_ceiling: f64,
    pub takeoff_retry_ceiling: f64,
    pub takeoff_ceiling_hold_s: f64,
    /// Lifted off: the camera this far above where it sat on the deck.
    pub liftoff_detect_m: f64,
    /// The take-off counts as lifted off above this fraction of `takeoff_height_m`.
    pub liftoff_height_fraction: f64,
    /// The tracking position counts as reached after staying within tolerance this long.
    pub departure_settle_s: f64,
    /// The approach waypoint counts as reached after staying within tolerance this long.
    pub approach_settle_s: f64,
    /// The landing setpoint descends this far below the pad, so the UAV presses on.
    pub landing_overshoot_m: f64,
    /// Below `thrust_cut_below_m` the thrust drops by this fraction every
    /// `thrust_cut_step_s`…
    pub thrust_cut_step_fraction: f64,
    pub thrust_cut_step_s: f64,
    /// …and the motors stop once it is at or below this fraction.
    pub motors_off_thrust_fraction: f64,
    /// Climb-and-retry: climb this long per retry, with this much thrust above hover.
    pub lost_climb_per_retry_s: f64,
    pub lost_climb_thrust_stick: f64,
    /// Sinking: this much thrust below hover.
    pub lost_sink_thrust_stick: f64,
    /// No take-off below this battery voltage (at rest, motors off); 0: no check.
    pub battery_takeoff_min_v: f64,
    /// In flight, the battery below this voltage (under load) for `battery_low_s`: the
    /// mission approaches and lands; 0: no check.
    pub battery_land_v: f64,
    pub battery_low_s: f64,
}

impl Default for MissionConfig {
    fn default() -> Self {
        MissionConfig {
            auto_takeoff: false,
            takeoff_on_switch: false,
            auto_approach_s: 10.0,
            landing_x_m: 0.60,
            tracking_x_m: 1.20,
            approach_height_m: 0.15,
            takeoff_height_m: 0.25,
            pattern_height_above_deck_m: 0.10,
            camera_height_above_skids_m: 0.08,
            ramp_speed_mps: 0.35,
            ramp_accel_mps2: 0.4,
            landing_descent_mps: 0.25,
            landing_max_offset_m: 0.05,
            landing_pause_max_s: 3.0,
            landing_go_around_below_m: 0.10,
            landing_go_around_offset_m: 0.09,
            landing_go_arounds: 2,
            reached_tolerance_m: 0.08,
            blind_landing_below_m: 0.10,
            thrust_cut_below_m: 0.03,
            touchdown_confirm_s: 0.15,
            lost_coast_s: 0.4,
            lost_coast_tracking_s: 0.2,
            lost_strictness: LostStrictness::HoldAndReacquire,
            lost_over_deck_climb_s: 0.5,
            max_retries: 2,
            lost_release_s: 10.0,
            on_deck_below_m: 0.04,
            resume_wait_s: 1.0,
            start_timeout_s: 6.0,
            takeoff_search_from: 0.65,
            takeoff_search_rate_per_s: 0.3,
            takeoff_ceiling: 1.3,
            takeoff_retry_ceiling: 1.6,
            takeoff_ceiling_hold_s: 1.0,
            liftoff_detect_m: 0.02,
            liftoff_height_fraction: 0.8,
            departure_settle_s: 0.5,
            approach_settle_s: 0.3,
            landing_overshoot_m: 0.10,
            thrust_cut_step_fraction: 0.1,
            thrust_cut_step_s: 0.1,
            motors_off_thrust_fraction: 0.4,
            lost_climb_per_retry_s: 1.5,
            lost_climb_thrust_stick: 120.0,
            lost_sink_thrust_stick: 150.0,
            // A 3S LiPo: 3.6 V per cell at rest, 3.5 V per cell under load.
            battery_takeoff_min_v: 10.8,
            battery_land_v: 10.5,
            battery_low_s: 1.0,
        }
    }
}

impl MissionConfig {
    /// Camera height (pattern z) when the skids touch the deck.
    pub fn landed_camera_z_m(&self) -> f64 {
        self.camera_height_above_skids_m - self.pattern_height_above_deck_m
    }

    /// Height of the skids above the deck for a camera height in the pattern frame.
    pub fn skid_height_m(&self, camera_z_m: f64) -> f64 {
        camera_z_m - self.landed_camera_z_m()
    }

    pub fn landing_position(&self) -> Vector3<f64> {
        Vector3::new(self.landing_x_m, 0.0, self.landed_camera_z_m())
    }

    pub fn tracking_position(&self) -> Vector3<f64> {
        Vector3::new(self.tracking_x_m, 0.0, self.landed_camera_z_m() + self.takeoff_height_m)
    }

    pub fn approach_waypoint(&self) -> Vector3<f64> {
        self.landing_position() + Vector3::new(0.0, 0.0, self.approach_height_m)
    }

    pub fn validate(&self) -> Result<(), InvalidValue> {
        let positive = [
            ("landing_x_m", self.landing_x_m),
            ("tracking_x_m", self.tracking_x_m),
            ("takeoff_height_m", self.takeoff_height_m),
            ("ramp_speed_mps", self.ramp_speed_mps),
            ("ramp_accel_mps2", self.ramp_accel_mps2),
            ("landing_descent_mps", self.landing_descent_mps),
            ("reached_tolerance_m", self.reached_tolerance_m),
            ("lost_coast_s", self.lost_coast_s),
            ("lost_coast_tracking_s", self.lost_coast_tracking_s),
            ("liftoff_height_fraction", self.liftoff_height_fraction),
            ("thrust_cut_step_fraction", self.thrust_cut_step_fraction),
            ("thrust_cut_step_s", self.thrust_cut_step_s),
            ("lost_climb_per_retry_s", self.lost_climb_per_retry_s),
            ("takeoff_search_from", self.takeoff_search_from),
            ("takeoff_search_rate_per_s", self.takeoff_search_rate_per_s),
            ("liftoff_detect_m", self.liftoff_detect_m),
            ("landing_go_around_offset_m", self.landing_go_around_offset_m),
        ];
        crate::invalid::require_positive("mission", &positive)?;
        for (k, v) in [
            ("departure_settle_s", self.departure_settle_s),
            ("approach_settle_s", self.approach_settle_s),
            ("landing_overshoot_m", self.landing_overshoot_m),
            ("landing_max_offset_m", self.landing_max_offset_m),
            ("landing_pause_max_s", self.landing_pause_max_s),
            ("landing_go_around_below_m", self.landing_go_around_below_m),
            ("lost_over_deck_climb_s", self.lost_over_deck_climb_s),
            ("on_deck_below_m", self.on_deck_below_m),
            ("resume_wait_s", self.resume_wait_s),
            ("touchdown_confirm_s", self.touchdown_confirm_s),
            ("battery_takeoff_min_v", self.battery_takeoff_min_v),
            ("battery_land_v", self.battery_land_v),
            ("battery_low_s", self.battery_low_s),
            ("lost_climb_thrust_stick", self.lost_climb_thrust_stick),
            ("lost_sink_thrust_stick", self.lost_sink_thrust_stick),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(InvalidValue::new(format!("mission.{k}"), format!("must not be negative (got {v})")));
            }
        }
        for (k, v) in [
            ("liftoff_height_fraction", self.liftoff_height_fraction),
            ("thrust_cut_step_fraction", self.thrust_cut_step_fraction),
            ("motors_off_thrust_fraction", self.motors_off_thrust_fraction),
        ] {
            require_within(&format!("mission.{k}"), v, 0.0, 1.0)?;
        }
        if !(self.takeoff_search_from < self.takeoff_ceiling
            && self.takeoff_ceiling <= self.takeoff_retry_ceiling
            && self.takeoff_retry_ceiling <= 2.0)
        {
            return Err(InvalidValue::new(
                "mission.takeoff_ceiling",
                "need takeoff_search_from < takeoff_ceiling <= takeoff_retry_ceiling <= 2",
            ));
        }
        if self.tracking_x_m > 2.5 {
            return Err(InvalidValue::new(
                "mission.tracking_x_m",
                format!("{} is beyond the camera's 2.5 m range", self.tracking_x_m),
            ));
        }
        if self.tracking_x_m <= self.landing_x_m {
            return Err(InvalidValue::new(
                "mission.tracking_x_m",
                "must be farther from the pattern than mission.landing_x_m",
            ));
        }
        Ok(())
    }
}

/// How the controller flies this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Flight {
    /// Motors off; serial control released to the RC.
    Off,
    /// Run the motor start gesture.
    StartMotors,
    /// Run the motor stop gesture.
    StopMotors,
    /// Position control on the setpoint moving at `velocity` and speeding up at
    /// `acceleration` (fed forward); thrust scaled by `thrust_scale` (1 = normal, below 1
    /// the landing's thrust cut, above 1 a go-around's stop).
    Position { setpoint: Vector3<f64>, velocity: Vector3<f64>, acceleration: Vector3<f64>, thrust_scale: f64 },
    /// The landing's last centimetres with the pattern out of view: the height loop flies
    /// on to `setpoint` at `velocity`; sideways no feedback, only the carrier's turning
    /// frame and the trim the position loop had learnt. Blind, the motion filter carries on
    /// a velocity made of the last frames' pose noise and a push that was the downwash of a
    /// moment ago; flown on, they tilted the UAV the wrong way for 0.3 s and slid it off
    /// the pad.
    BlindDescent { setpoint: Vector3<f64>, velocity: Vector3<f64>, thrust_scale: f64 },
    /// No position information: level attitude, hover thrust plus `thrust_offset`.
    Level { thrust_offset: f64 },
    /// On the deck, searching the lift-off thrust: level, this fraction of the
    /// configured hover thrust. The first `Position` after it starts from the thrust that
    /// lifted the vehicle.
    Liftoff { thrust_fraction: f64 },
    /// Hand control back to the RC pilot and keep out of the way.
    Release,
}

/// What the autopilot's LL_STATUS flightMode word says about serial control
/// (`ref/asctec-hl-protocol.md` §4.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AutopilotStatus {
    /// A status word has arrived.
    pub known: bool,
    /// Attitude mode: the sticks are angles and thrust (in height or GPS mode they are
    /// rates and velocities, which the controllers do not fly).
    pub attitude_mode: bool,
    /// Serial commands reach the low level (0x40).
    pub serial_active: bool,
    /// RC link lost: the low level runs its emergency procedure, serial disabled (0x80).
    pub emergency: bool,
}

impl AutopilotStatus {
    /// All well (for a firmware whose status word is not read).
    pub const READY: AutopilotStatus =
        AutopilotStatus { known: true, attitude_mode: true, serial_active: true, emergency: false };

    /// The bits of a flightMode word; the low three bits read as ETH reads them
    /// (0x01 attitude, 0x03 height, 0x07 GPS).
    pub fn from_flight_mode(mode: u16) -> Self {
        AutopilotStatus {
            known: true,
            attitude_mode: mode & 0x07 == 0x01,
            serial_active: mode & 0x40 != 0,
            emergency: mode & 0x80 != 0,
        }
    }

    /// Why a take-off cannot start now.
    fn not_ready(&self) -> Option<&'static str> {
        if !self.known {
            Some("no status from the autopilot")
        } else if self.emergency {
            Some("autopilot in emergency mode (RC link lost)")
        } else if !self.attitude_mode {
            Some("autopilot not in attitude mode (flight-mode switch)")
        } else if !self.serial_active {
            Some("autopilot serial interface not active")
        } else {
            None
        }
    }

    /// Why serial control in the air must end: the low level no longer flies what the
    /// stack sends.
    fn lost_in_air(&self) -> Option<&'static str> {
        if self.emergency {
            Some("autopilot emergency (RC link lost): released to its emergency procedure and the RC pilot")
        } else if self.known && !self.attitude_mode {
            Some("flight-mode switch left attitude mode: released to the RC pilot")
        } else {
            None
        }
    }
}

/// One step's input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionInput {
    pub now_s: f64,
    /// Estimated camera position (filtered, at `now_s`), if the pattern is tracked.
    pub position_m: Option<Vector3<f64>>,
    /// Its velocity, where the stack filters one.
    pub velocity_mps: Option<Vector3<f64>>,
    /// Motors running (LL_STATUS).
    pub flying: bool,
    pub serial_switch_on: bool,
    pub autopilot: AutopilotStatus,
    /// The link gave up a motor gesture since the last step (every attempt failed).
    pub gesture_given_up: bool,
    /// Main battery voltage (LL_STATUS), if known.
    pub battery_v: Option<f64>,
    pub command: Option<Command>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    pub at_s: f64,
    pub from: State,
    pub to: State,
    pub reason: String,
    /// The operator must act (motors the daemon could not stop, a vehicle handed over
    /// unasked): the ground station raises it as critical.
    pub alarm: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct MissionOutput {
    pub state: State,
    pub flight: Flight,
    pub transition: Option<Transition>,
    /// A command that was refused in this state, with why.
    pub refused: Option<Refusal>,
    /// Something the operator should hear of that changes no state (a paused descent).
    pub notice: Option<String>,
}

/// What the mission knows in each state, beside what it always knows.
#[derive(Debug, Clone)]
enum Phase {
    Idle,
    /// Motors starting; once they run, `search` finds the lift-off thrust, then `climb`
    /// lifts off the deck: where it started and the ramp up to the take-off height.
    Start {
        search: Option<ThrustSearch>,
        climb: Option<Climb>,
    },
    Departure {
        ramp: SetpointRamp,
        reached_since_s: Option<f64>,
    },
    Tracking {
        ramp: SetpointRamp,
    },
    /// `stop_until_s`: a go-around's stop of the descent, under way until then at the
    /// latest.
    Approach {
        ramp: SetpointRamp,
        reached_since_s: Option<f64>,
        stop_until_s: Option<f64>,
    },
    /// `setpoint_z_m` descends unless `pause` holds it; `last_z_m` is the last height seen
    /// (or held); the skids are low since `low_since_s` (and were once if `touched`); the
    /// thrust cut starts at `cut_started_s` and stands at `thrust_scale`. The UAV has sat
    /// still at the bottom of the descent since `still_since_s`; once found resting there,
    /// the deck is taken `deck_offset_m` above where the estimate puts it.
    Landing {
        setpoint_z_m: f64,
        pause: DescentPause,
        last_z_m: f64,
        low_since_s: Option<f64>,
        touched: bool,
        cut_started_s: Option<f64>,
        thrust_scale: f64,
        still_since_s: Option<f64>,
        deck_offset_m: Option<f64>,
    },
    Landed,
    /// Lost in `from` at `since_s` (when the pattern was last seen); `retries` climbs so far.
    Lost {
        from: State,
        since_s: f64,
        retries: u32,
    },
    Manual,
}

impl Phase {
    fn state(&self) -> State {
        match self {
            Phase::Idle => State::Idle,
            Phase::Start { .. } => State::Start,
            Phase::Departure { .. } => State::Departure,
            Phase::Tracking { .. } => State::Tracking,
            Phase::Approach { .. } => State::Approach,
            Phase::Landing { .. } => State::Landing,
            Phase::Landed => State::Landed,
            Phase::Lost { .. } => State::Lost,
            Phase::Manual => State::Manual,
        }
    }
}

/// The take-off's thrust search on the deck.
#[derive(Debug, Clone, Copy)]
struct ThrustSearch {
    /// Motors found running.
    since_s: f64,
    /// Thrust now, fraction of the configured hover thrust.
    fraction: f64,
    ceiling: f64,
    at_ceiling_since_s: Option<f64>,
    /// Camera height seen while the vehicle sits on the deck.
    deck: DeckHeight,
    /// Steps in a row seen above the lift-off height.
    above: u32,
    last_s: f64,
}

/// The take-off's climb from the deck after a lift-off was seen.
#[derive(Debug, Clone, Copy)]
struct Climb {
    deck_m: Vector3<f64>,
    ramp: SetpointRamp,
    since_s: f64,
    /// The highest height seen in the climb, and when it last rose by `CLIMB_PROGRESS_M`.
    top_m: f64,
    rose_s: f64,
}

/// A climb that has not risen above the deck after this long was no lift-off: the thrust
/// search goes on.
const CLIMB_CONFIRM_S: f64 = 1.0;
/// A climb short of the departure height that has not risen by `CLIMB_PROGRESS_M` for this
/// long has stalled: held up by the deck's ground effect alone (a payload or a battery the
/// thrust carries only there), the UAV lands back. A normal climb takes about a second.
const CLIMB_OUT_S: f64 = 5.0;
const CLIMB_PROGRESS_M: f64 = 0.02;

/// Mean and spread of the camera height seen on the deck, so that a lift-off is a rise
/// above the noise of this camera at this distance, not above one sample. The spread is
/// taken from the first samples (Welford); the mean then follows slow drift (the
/// estimate settling as its noise scale adapts) with `DECK_TAU_S`, which a lift-off
/// outruns.
#[derive(Debug, Clone, Copy, Default)]
struct DeckHeight {
    n: u32,
    mean_m: f64,
    m2: f64,
}

/// Time constant of the deck height's mean after its first samples.
const DECK_TAU_S: f64 = 0.5;

/// Samples on the deck before a lift-off can be told from the noise, and the most that are
/// taken (later ones could already be the slow start of the climb).
const DECK_SAMPLES: u32 = 10;
const DECK_SAMPLES_MAX: u32 = 50;
/// Steps in a row above the deck that count as a lift-off.
const LIFTOFF_STEPS: u32 = 3;
/// A paused descent stays paused through a dropped frame or two; blind for longer it goes
/// on (a blind hover near the deck drifts).
const PAUSE_BLIND_S: f64 = 0.1;
/// A go-around begun lower would not stop the landing's descent before the deck.
const GO_AROUND_ABOVE_M: f64 = 0.06;
/// A go-around stops the descent at this share of the thrust the position loop asks for
/// (+20 %: about 2 m/s², 2 cm from 0.28 m/s), for at most `GO_AROUND_STOP_S`.
const GO_AROUND_STOP_THRUST: f64 = 1.2;
const GO_AROUND_STOP_S: f64 = 0.3;
/// The land detector: the vertical speed below which the UAV is still, and how long it
/// must stay so at the bottom of the descent (ArduPilot's land detector waits 1 s too).
const RESTING_SPEED_MPS: f64 = 0.05;
const RESTING_S: f64 = 1.0;
/// ...and how high the resting skids may be estimated: the height bias of a lens and LEDs
/// twice as far off as the simulated world's tolerances is 3.5–4.5 cm. Any higher and the
/// vehicle is taken as hovering, where a cut would drop it.
const RESTING_BELOW_M: f64 = 0.06;
/// The drift is carried on at most this long (a longer view mostly adds the velocity's
/// noise: the position loop acts on the drift meanwhile).
const GO_AROUND_HORIZON_S: f64 = 0.25;
/// A thrust cut under way is withdrawn when the skids are seen this far above
/// `thrust_cut_below_m` again: a gust or the deck's air cushion has lifted the vehicle,
/// and cutting on would drop it from there. It begins again once they are low again.
const CUT_WITHDRAW_ABOVE_M: f64 = 0.005;

/// The landing's descent gate: the descent pauses while the UAV is off the pad centre
/// (near the deck, its downwash and the ground effect at the deck's edges push an
/// off-centre UAV farther off), for at most `landing_pause_max_s` in all.
#[derive(Debug, Clone, Copy, Default)]
struct DescentPause {
    paused: bool,
    paused_s: f64,
    /// The last pause's hold height: a later pause holds no higher, so that pauses
    /// cannot ratchet a UAV that bobbed up while it waited back up to the waypoint.
    held_m: Option<f64>,
}

impl DescentPause {
    /// Where a pause that begins now holds: where the UAV is rather than where the
    /// setpoint had already gone, but not above the previous pause.
    fn hold_height_m(&mut self, setpoint_z_m: f64, uav_z_m: f64) -> f64 {
        let hold = setpoint_z_m.max(uav_z_m).min(self.held_m.unwrap_or(f64::INFINITY));
        self.held_m = Some(hold);
        hold
    }

    /// One step with the estimate's distance from the pad centre (`None`: no pattern),
    /// whether the touchdown is under way and whether the pattern was seen lately.
    /// Returns what to tell the operator when the pause begins or ends.
    fn step(
        &mut self,
        cfg: &MissionConfig,
        offset_m: Option<f64>,
        touchdown: bool,
        seen_lately: bool,
        dt: f64,
    ) -> Option<String> {
        let was_paused = self.paused;
        let limit_m = if was_paused { 0.5 * cfg.landing_max_offset_m } else { cfg.landing_max_offset_m };
        self.paused = cfg.landing_max_offset_m > 0.0
            && !touchdown
            && self.paused_s < cfg.landing_pause_max_s
            && offset_m.map_or(was_paused && seen_lately, |off| off > limit_m);
        if self.paused {
            self.paused_s += dt;
        }
        let off = offset_m.map_or_else(|| "the pad not in view".into(), |o| format!("{:.1} cm off the pad", o * 100.0));
        match (was_paused, self.paused) {
            (false, true) => Some(format!("landing: descent paused, {off}")),
            (true, false) if self.paused_s >= cfg.landing_pause_max_s => {
                Some(format!("landing: pause time used up, descending {off}"))
            }
            (true, false) => Some(format!("landing: descent goes on, {off}")),
            _ => None,
        }
    }
}

impl DeckHeight {
    fn add(&mut self, z_m: f64, dt_s: f64) {
        if self.n >= DECK_SAMPLES_MAX {
            self.mean_m += (z_m - self.mean_m) * (dt_s / DECK_TAU_S).min(1.0);
            return;
        }
        self.n += 1;
        let d = z_m - self.mean_m;
        self.mean_m += d / self.n as f64;
        self.m2 += d * (z_m - self.mean_m);
    }

    /// Rise above the deck that is a lift-off: the configured height or four standard
    /// deviations of what was seen there; none before enough samples.
    fn liftoff_rise_m(&self, configured_m: f64) -> Option<f64> {
        (self.n >= DECK_SAMPLES).then(|| configured_m.max(4.0 * (self.m2 / (self.n - 1) as f64).sqrt()))
    }
}

/// The landing phase with its descent starting at height `z_m`.
fn landing_from(z_m: f64) -> Phase {
    Phase::Landing {
        setpoint_z_m: z_m,
        pause: DescentPause::default(),
        last_z_m: z_m,
        low_since_s: None,
        touched: false,
        cut_started_s: None,
        thrust_scale: 1.0,
        still_since_s: None,
        deck_offset_m: None,
    }
}

/// Adds `message` to the step's notice, after any notice already given in the step.
pub fn tell_too(notice: &mut Option<String>, message: String) {
    *notice = Some(match notice.take() {
        Some(earlier) => format!("{earlier}; {message}"),
        None => message,
    });
}

/// Position control along a ramp at `now_s`.
fn follow(ramp: &mut SetpointRamp, now_s: f64) -> Flight {
    let setpoint = ramp.step(now_s);
    Flight::Position { setpoint, velocity: ramp.velocity(), acceleration: ramp.acceleration(), thrust_scale: 1.0 }
}

/// True once `pos` has stayed within `tolerance_m` of `goal` for `dwell_s`.
fn settled(
    since_s: &mut Option<f64>,
    pos: Option<Vector3<f64>>,
    goal: Vector3<f64>,
    tolerance_m: f64,
    dwell_s: f64,
    now_s: f64,
) -> bool {
    match pos {
        Some(p) if (p - goal).norm() <= tolerance_m => now_s - *since_s.get_or_insert(now_s) >= dwell_s,
        _ => {
            *since_s = None;
            false
        }
    }
}

/// The mission.
#[derive(Debug, Clone)]
pub struct Mission {
    cfg: MissionConfig,
    phase: Phase,
    entered_s: f64,
    last_seen_s: Option<f64>,
    last_step_s: Option<f64>,
    switch_was_on: Option<bool>,
    auto_takeoff_pending: bool,
    /// Why the automatic take-off waits, as last told.
    auto_takeoff_waits_for: Option<&'static str>,
    /// The motor stop gesture runs until the motors are off (disarm, end of landing,
    /// motors running without a mission).
    stopping: bool,
    /// A `Hold` keeps the automatic approach from starting.
    approach_held: bool,
    /// Since when the battery reads below `battery_land_v`.
    battery_low_since_s: Option<f64>,
    /// Since when motors run without a mission and without the pattern in view.
    running_unseen_since_s: Option<f64>,
    /// Landings given up low and off the pad since the take-off.
    go_arounds: u32,
}

impl Mission {
    pub fn new(cfg: MissionConfig) -> Self {
        Mission {
            cfg,
            phase: Phase::Idle,
            entered_s: 0.0,
            last_seen_s: None,
            last_step_s: None,
            switch_was_on: None,
            auto_takeoff_pending: cfg.auto_takeoff,
            auto_takeoff_waits_for: None,
            stopping: false,
            approach_held: false,
            battery_low_since_s: None,
            running_unseen_since_s: None,
            go_arounds: 0,
        }
    }

    pub fn state(&self) -> State {
        self.phase.state()
    }

    /// The take-off is searching the lift-off thrust: the vehicle still sits on the deck.
    pub fn searching_liftoff_thrust(&self) -> bool {
        matches!(self.phase, Phase::Start { search: Some(_), climb: None })
    }

    pub fn config(&self) -> &MissionConfig {
        &self.cfg
    }

    /// Replaces tunables (takes effect at the next step).
    pub fn set_config(&mut self, cfg: MissionConfig) {
        self.cfg = cfg;
    }

    fn go(&mut self, to: Phase, now_s: f64, reason: impl Into<String>) -> Option<Transition> {
        let from = self.phase.state();
        self.phase = to;
        self.entered_s = now_s;
        Some(Transition { at_s: now_s, from, to: self.phase.state(), reason: reason.into(), alarm: false })
    }

    /// Hands the vehicle to the RC pilot, raising an alarm.
    fn release(&mut self, now_s: f64, reason: impl Into<String>) -> Option<Transition> {
        self.stopping = false;
        self.go(Phase::Manual, now_s, reason).map(|t| Transition { alarm: true, ..t })
    }

    /// The estimate shows the skids on the deck: the only place the motors may stop.
    fn on_the_deck(&self, inp: &MissionInput) -> bool {
        inp.position_m.is_some_and(|p| self.cfg.skid_height_m(p.z) <= self.cfg.on_deck_below_m)
    }

    fn ramp(&self, from: Vector3<f64>, to: Vector3<f64>) -> SetpointRamp {
        SetpointRamp::new(from, to, self.cfg.ramp_speed_mps, self.cfg.ramp_accel_mps2)
    }

    fn handle_command(&mut self, cmd: Command, inp: &MissionInput) -> (Option<Transition>, Option<Refusal>) {
        let now = inp.now_s;
        let state = self.state();
        let deny = |reason| Some(Refusal { command: cmd, reason, retry_later: false });
        let later = |reason| Some(Refusal { command: cmd, reason, retry_later: true });
        let high = inp.position_m.is_some_and(|p| self.cfg.skid_height_m(p.z) > self.cfg.blind_landing_below_m);
        match (cmd, state) {
            (Command::Disarm, State::Manual) => (None, deny("the RC pilot has control")),
            (Command::Disarm, _) if !inp.flying => (None, None),
            (Command::Disarm, _) if self.on_the_deck(inp) => {
                self.stopping = true;
                (None, None)
            }
            (Command::Disarm, _) => {
                (self.release(now, "disarm in the air: released to the RC pilot (motors stop only on the deck)"), None)
            }
            (Command::Takeoff, State::Idle | State::Landed) => {
                if inp.flying {
                    // Motors found running (a restart in flight): taken over, not restarted.
                    return (None, later("motors already running"));
                }
                if !inp.serial_switch_on {
                    return (None, later("serial switch on the RC is off"));
                }
                if let Some(why) = inp.autopilot.not_ready() {
                    return (None, later(why));
                }
                if inp.battery_v.is_some_and(|v| v < self.cfg.battery_takeoff_min_v) {
                    return (None, later("battery too low for a take-off"));
                }
                if inp.position_m.is_none() {
                    return (None, later("pattern not in view"));
                }
                self.stopping = false;
                self.approach_held = false;
                self.go_arounds = 0;
                (self.go(Phase::Start { search: None, climb: None }, now, "take-off commanded"), None)
            }
            (Command::Takeoff, State::Start | State::Departure | State::Tracking) => (None, None), // idempotent
            (Command::Takeoff, _) => (None, deny("not on the deck")),
            (Command::Approach, State::Tracking) => {
                self.approach_held = false;
                (self.begin_approach(inp, "approach commanded"), None)
            }
            (Command::Approach, State::Approach | State::Landing) => (None, None),
            (Command::Approach, _) => (None, deny("approach starts from tracking only")),
            (Command::Abort | Command::Hold, State::Departure | State::Approach) => {
                self.approach_held |= cmd == Command::Hold;
                (self.begin_tracking(inp, &format!("{} commanded", cmd.name())), None)
            }
            (Command::Abort | Command::Hold, State::Landing) if high => {
                self.approach_held |= cmd == Command::Hold;
                (self.begin_tracking(inp, &format!("{} commanded", cmd.name())), None)
            }
            (Command::Abort | Command::Hold, State::Landing) => {
                (None, later("below the landing cut-off: landing continues"))
            }
            (Command::Abort, State::Tracking) => (None, None),
            (Command::Hold, State::Tracking) => {
                self.approach_held = true;
                (None, None)
            }
            (Command::Abort | Command::Hold, State::Lost) => (None, later("pattern lost: recovering first")),
            (Command::Abort, _) => (None, deny("nothing to abort")),
            (Command::Hold, _) => (None, deny("not in flight")),
        }
    }

    fn begin_tracking(&mut self, inp: &MissionInput, reason: &str) -> Option<Transition> {
        let from = inp.position_m.unwrap_or(self.cfg.tracking_position());
        let ramp = self.ramp(from, self.cfg.tracking_position());
        self.go(Phase::Tracking { ramp }, inp.now_s, reason)
    }

    fn begin_approach(&mut self, inp: &MissionInput, reason: &str) -> Option<Transition> {
        let from = inp.position_m.unwrap_or(self.cfg.tracking_position());
        let ramp = self.ramp(from, self.cfg.approach_waypoint());
        self.go(Phase::Approach { ramp, reached_since_s: None, stop_until_s: None }, inp.now_s, reason)
    }

    /// One step of the state machine.
    pub fn step(&mut self, inp: &MissionInput) -> MissionOutput {
        let now = inp.now_s;
        let dt = self.last_step_s.map_or(0.0, |t| (now - t).clamp(0.0, 0.1));
        self.last_step_s = Some(now);
        if inp.position_m.is_some() {
            self.last_seen_s = Some(now);
        }
        let mut transition = None;
        let mut refused = None;

        // The pilot's switch overrides everything.
        let state = self.state();
        if !inp.serial_switch_on && state != State::Manual && (state.airborne() || inp.flying) {
            transition = self.go(Phase::Manual, now, "RC serial switch turned off: pilot has control");
        }
        let state = self.state();
        if let Some(why) = inp.autopilot.lost_in_air() {
            if state != State::Manual && (state.airborne() || inp.flying) {
                transition = self.release(now, why);
            }
        }
        if self.state() == State::Manual && inp.serial_switch_on && !inp.flying && inp.autopilot.not_ready().is_none() {
            transition = self.go(Phase::Idle, now, "serial switch on with motors off");
        }

        let switched_on = self.switch_was_on == Some(false) && inp.serial_switch_on;
        self.switch_was_on = Some(inp.serial_switch_on);
        let on_deck = matches!(self.state(), State::Idle | State::Landed);
        let switch_takeoff = switched_on && self.cfg.takeoff_on_switch && on_deck;
        let auto_takeoff = inp.command.is_none()
            && !switch_takeoff
            && self.auto_takeoff_pending
            && self.state() == State::Idle
            && !inp.flying
            && inp.position_m.is_some()
            && inp.serial_switch_on;
        let command = inp.command.or((switch_takeoff || auto_takeoff).then_some(Command::Takeoff));
        let mut notice = None;
        if let Some(cmd) = command {
            let (t, r) = self.handle_command(cmd, inp);
            transition = t.or(transition);
            if auto_takeoff {
                // Nobody asked, so nobody is answered: a condition that passes (the
                // autopilot's first status word not yet in, one lost to a byte error)
                // holds the take-off back until it clears, and is told once.
                match r {
                    Some(r) if r.retry_later => {
                        if self.auto_takeoff_waits_for != Some(r.reason) {
                            notice = Some(format!("automatic take-off waits: {}", r.reason));
                        }
                        self.auto_takeoff_waits_for = Some(r.reason);
                    }
                    _ => self.auto_takeoff_pending = false,
                }
            } else {
                refused = r;
            }
        }
        if self.state() == State::Start {
            // One take-off per start, whoever asked for it.
            self.auto_takeoff_pending = false;
        }

        if self.stopping && inp.flying && inp.gesture_given_up {
            // Never leave the motors running silently.
            transition = self.release(
                now,
                "motors could not be stopped (every gesture failed): released to the RC pilot, stop them from the RC",
            );
        }
        if self.stopping {
            if inp.flying {
                return MissionOutput {
                    state: self.state(),
                    flight: Flight::StopMotors,
                    transition,
                    refused,
                    notice: None,
                };
            }
            self.stopping = false;
            match self.state() {
                State::Idle | State::Landed => {}
                State::Landing => transition = self.go(Phase::Landed, now, "motors off on the deck"),
                _ => transition = self.go(Phase::Idle, now, "disarmed"),
            }
        }

        // Pattern loss in flight (landing below the cut-off continues blind).
        let lost_for = self.last_seen_s.map_or(f64::INFINITY, |t| now - t);
        let blind_ok = matches!(self.phase, Phase::Landing { last_z_m, .. }
            if self.cfg.skid_height_m(last_z_m) < self.cfg.blind_landing_below_m);
        let state = self.state();
        let climbing = matches!(self.phase, Phase::Start { climb: Some(_), .. });
        let coast_s = if state == State::Tracking { self.cfg.lost_coast_tracking_s } else { self.cfg.lost_coast_s };
        if (climbing || matches!(state, State::Departure | State::Tracking | State::Approach | State::Landing))
            && lost_for > coast_s
            && !blind_ok
        {
            let lost = Phase::Lost { from: state, since_s: self.last_seen_s.unwrap_or(now), retries: 0 };
            transition = self.go(lost, now, format!("pattern lost for {lost_for:.1} s"));
        }

        // A tired battery in flight: land while there is thrust to do it well.
        let low = inp.battery_v.is_some_and(|v| v < self.cfg.battery_land_v);
        self.battery_low_since_s = if low { self.battery_low_since_s.or(Some(now)) } else { None };
        if self.battery_low_since_s.is_some_and(|t| now - t >= self.cfg.battery_low_s)
            && matches!(self.state(), State::Departure | State::Tracking)
        {
            let v = inp.battery_v.unwrap_or(0.0);
            transition = self.begin_approach(inp, &format!("battery low ({v:.2} V): landing"));
        }

        let flight = match self.phase {
            Phase::Idle | Phase::Landed => self.on_deck(inp, &mut transition),
            Phase::Manual => Flight::Release,
            Phase::Start { .. } => self.start(inp, &mut transition),
            Phase::Departure { .. } => self.departure(inp, &mut transition),
            Phase::Tracking { .. } => self.tracking(inp, &mut transition),
            Phase::Approach { .. } => self.approach(inp, &mut transition),
            Phase::Landing { .. } => self.landing(inp, dt, &mut transition, &mut notice),
            Phase::Lost { .. } => self.lost(inp, &mut transition),
        };
        MissionOutput { state: self.state(), flight, transition, refused, notice }
    }

    /// Motors off on the deck; motors running without a mission (a restart in flight, a
    /// pilot's start) are stopped only where the estimate shows the skids on the deck. In
    /// the air with the pattern in view the mission takes over at the tracking position;
    /// without it the RC pilot keeps the vehicle.
    fn on_deck(&mut self, inp: &MissionInput, transition: &mut Option<Transition>) -> Flight {
        if !inp.flying {
            self.running_unseen_since_s = None;
            return Flight::Off;
        }
        if inp.position_m.is_some() {
            self.running_unseen_since_s = None;
        }
        match inp.position_m {
            Some(p) if self.cfg.skid_height_m(p.z) <= self.cfg.on_deck_below_m => {
                self.stopping = true;
                Flight::StopMotors
            }
            Some(p) => {
                *transition = self.begin_tracking(inp, "motors running in the air: taking over at tracking");
                Flight::Position {
                    setpoint: p,
                    velocity: Vector3::zeros(),
                    acceleration: Vector3::zeros(),
                    thrust_scale: 1.0,
                }
            }
            None => {
                let since = *self.running_unseen_since_s.get_or_insert(inp.now_s);
                if inp.now_s - since >= self.cfg.resume_wait_s {
                    *transition = self
                        .release(inp.now_s, "motors running in the air, pattern not in view: released to the RC pilot");
                }
                Flight::Release
            }
        }
    }

    fn start(&mut self, inp: &MissionInput, transition: &mut Option<Transition>) -> Flight {
        let (now, cfg) = (inp.now_s, self.cfg);
        if !inp.flying {
            if inp.gesture_given_up {
                *transition = self.go(Phase::Idle, now, "motors did not start (every gesture failed)");
                return Flight::Off;
            }
            return Flight::StartMotors;
        }
        let seen = inp.position_m;
        let Phase::Start { search, climb } = &mut self.phase else { unreachable!("called in start") };
        if climb.is_none() {
            let s = search.get_or_insert(ThrustSearch {
                since_s: now,
                fraction: cfg.takeoff_search_from,
                ceiling: cfg.takeoff_ceiling,
                at_ceiling_since_s: None,
                deck: DeckHeight::default(),
                above: 0,
                last_s: now,
            });
            let dt = (now - s.last_s).clamp(0.0, 0.1);
            s.last_s = now;
            if let Some(p) = seen {
                match s.deck.liftoff_rise_m(cfg.liftoff_detect_m) {
                    Some(rise) if p.z - s.deck.mean_m > rise => s.above += 1,
                    _ => {
                        s.above = 0;
                        s.deck.add(p.z, dt);
                    }
                }
                // The thrust rises only while the pattern is in view to see the lift-off.
                s.fraction = (s.fraction + cfg.takeoff_search_rate_per_s * dt).min(s.ceiling);
            }
            if s.above >= LIFTOFF_STEPS {
                let p = seen.expect("counted on a position");
                let deck = Vector3::new(p.x, p.y, s.deck.mean_m);
                let lift = Vector3::new(p.x, p.y, deck.z + cfg.takeoff_height_m);
                let ramp = SetpointRamp::new(p, lift, cfg.ramp_speed_mps, cfg.ramp_accel_mps2);
                *climb = Some(Climb { deck_m: deck, ramp, since_s: now, top_m: p.z, rose_s: now });
                tracing::info!("lifted off at {:.0} % of the configured hover thrust", s.fraction * 100.0);
            } else {
                let fraction = s.fraction;
                if s.fraction >= s.ceiling {
                    let since = *s.at_ceiling_since_s.get_or_insert(now);
                    if now - since >= cfg.takeoff_ceiling_hold_s {
                        if s.ceiling < cfg.takeoff_retry_ceiling {
                            let reason = format!(
                                "no lift-off at {:.0} % of the hover thrust: trying up to {:.0} %",
                                s.ceiling * 100.0,
                                cfg.takeoff_retry_ceiling * 100.0
                            );
                            s.ceiling = cfg.takeoff_retry_ceiling;
                            s.at_ceiling_since_s = None;
                            let phase = Phase::Start { search: Some(*s), climb: None };
                            *transition = self.go(phase, now, reason);
                        } else {
                            let reason = format!(
                                "no lift-off at {:.0} % of the hover thrust (battery or payload?): landing back",
                                s.ceiling * 100.0
                            );
                            return self.give_up_takeoff(seen, now, transition, reason);
                        }
                    }
                } else if seen.is_none() && now - s.since_s > cfg.start_timeout_s {
                    let reason = "no pattern in view to find the lift-off thrust".to_string();
                    return self.give_up_takeoff(seen, now, transition, reason);
                }
                return Flight::Liftoff { thrust_fraction: fraction };
            }
        }
        let Phase::Start { climb: climbing, search } = &mut self.phase else { unreachable!("climbing") };
        let c = climbing.as_mut().expect("climbing");
        let (deck, flight) = (c.deck_m, follow(&mut c.ramp, now));
        if let Some(p) = seen.filter(|p| p.z > c.top_m + CLIMB_PROGRESS_M) {
            (c.top_m, c.rose_s) = (p.z, now);
        }
        let stalled = now - c.rose_s > CLIMB_OUT_S;
        if let Some(s) = search.as_mut() {
            let rise = s.deck.liftoff_rise_m(cfg.liftoff_detect_m).unwrap_or(cfg.liftoff_detect_m);
            let below = |m: f64| seen.is_some_and(|p| p.z - deck.z < m);
            // Still within the rise, or still low after the climb-out time (the estimate
            // on the deck may have settled upwards since): no lift-off after all.
            if (now - c.since_s > CLIMB_CONFIRM_S && below(rise)) || (stalled && below(2.0 * rise)) {
                tracing::warn!("no climb {:.1} s after the lift-off was seen: searching on", now - c.since_s);
                s.above = 0;
                s.last_s = now;
                *climbing = None;
                return Flight::Liftoff { thrust_fraction: s.fraction };
            }
        }
        // Depart once the climb is nearly done, so that the UAV leaves the deck's ground
        // effect upwards before it moves sideways.
        let lifted = seen.is_some_and(|p| p.z - deck.z > cfg.liftoff_height_fraction * cfg.takeoff_height_m);
        if lifted {
            let lift = Vector3::new(deck.x, deck.y, cfg.tracking_position().z);
            let ramp = self.ramp(seen.unwrap_or(lift), cfg.tracking_position());
            *transition = self.go(Phase::Departure { ramp, reached_since_s: None }, now, "lifted off the deck");
        } else if stalled {
            let landing = landing_from(seen.map_or(deck.z, |p| p.z));
            let reason = format!(
                "no climb out of the deck's ground effect for {CLIMB_OUT_S:.0} s (payload or battery?): landing back"
            );
            *transition = self.go(landing, now, reason).map(|t| Transition { alarm: true, ..t });
        }
        flight
    }

    /// The take-off found no thrust that lifts: with the pattern in view, down through the
    /// landing (the UAV may hover just off the deck in its ground effect, which the
    /// estimate cannot tell from sitting on it: the landing's staged thrust cut settles it
    /// before the motors stop); without it, the RC pilot takes the vehicle.
    fn give_up_takeoff(
        &mut self,
        seen: Option<Vector3<f64>>,
        now_s: f64,
        transition: &mut Option<Transition>,
        reason: String,
    ) -> Flight {
        match seen {
            Some(p) => {
                *transition = self.go(landing_from(p.z), now_s, reason).map(|t| Transition { alarm: true, ..t });
                let pad = self.cfg.landing_position();
                Flight::Position {
                    setpoint: Vector3::new(pad.x, pad.y, p.z),
                    velocity: Vector3::zeros(),
                    acceleration: Vector3::zeros(),
                    thrust_scale: 1.0,
                }
            }
            None => {
                *transition = self.release(now_s, format!("{reason}; deck not seen: released to the RC pilot"));
                Flight::Release
            }
        }
    }

    fn departure(&mut self, inp: &MissionInput, transition: &mut Option<Transition>) -> Flight {
        let (now, cfg) = (inp.now_s, self.cfg);
        let Phase::Departure { ramp, reached_since_s } = &mut self.phase else { unreachable!("called in departure") };
        let flight = follow(ramp, now);
        let goal = cfg.tracking_position();
        if ramp.reached()
            && settled(reached_since_s, inp.position_m, goal, cfg.reached_tolerance_m, cfg.departure_settle_s, now)
        {
            let ramp = *ramp;
            *transition = self.go(Phase::Tracking { ramp }, now, "tracking position reached");
        }
        flight
    }

    fn tracking(&mut self, inp: &MissionInput, transition: &mut Option<Transition>) -> Flight {
        let (now, cfg) = (inp.now_s, self.cfg);
        let Phase::Tracking { ramp } = &mut self.phase else { unreachable!("called in tracking") };
        let flight = follow(ramp, now);
        let auto = cfg.auto_approach_s >= 0.0 && !self.approach_held;
        if auto && now - self.entered_s >= cfg.auto_approach_s && transition.is_none() {
            *transition = self.begin_approach(inp, "automatic approach");
        }
        flight
    }

    fn approach(&mut self, inp: &MissionInput, transition: &mut Option<Transition>) -> Flight {
        let (now, cfg) = (inp.now_s, self.cfg);
        let w = cfg.approach_waypoint();
        let Phase::Approach { ramp, reached_since_s, stop_until_s } = &mut self.phase else {
            unreachable!("called in approach")
        };
        let mut flight = follow(ramp, now);
        // A go-around stops the landing's descent with more thrust than the height loop
        // alone gives (its damping stops 0.25 m/s in ~6 cm, most of the height there is).
        let sinking = inp.velocity_mps.is_some_and(|v| v.z < 0.0);
        match (*stop_until_s, &mut flight) {
            (Some(until), Flight::Position { thrust_scale, .. }) if sinking && now < until => {
                *thrust_scale = GO_AROUND_STOP_THRUST;
            }
            _ => *stop_until_s = None,
        }
        if ramp.reached()
            && settled(reached_since_s, inp.position_m, w, cfg.reached_tolerance_m, cfg.approach_settle_s, now)
        {
            *transition = self.go(landing_from(w.z), now, "waypoint W reached");
        }
        flight
    }

    fn landing(
        &mut self,
        inp: &MissionInput,
        dt: f64,
        transition: &mut Option<Transition>,
        notice: &mut Option<String>,
    ) -> Flight {
        let (now, cfg) = (inp.now_s, self.cfg);
        let pad = cfg.landing_position();
        let floor = pad.z - cfg.landing_overshoot_m;
        let seen_lately = self.last_seen_s.is_some_and(|t| now - t <= PAUSE_BLIND_S);
        let Phase::Landing {
            setpoint_z_m,
            pause,
            last_z_m,
            low_since_s,
            touched,
            cut_started_s,
            thrust_scale,
            still_since_s,
            deck_offset_m,
        } = &mut self.phase
        else {
            unreachable!("called in landing")
        };
        *last_z_m = inp.position_m.map_or(*last_z_m, |p| p.z);
        let estimated_skid_height_m = cfg.skid_height_m(*last_z_m);
        // Resting on the deck, as a land detector sees it: the descent has gone as far as it
        // goes, and the UAV, pushed down by the height loop, has stopped moving vertically
        // near the deck. A height estimate biased high (a lens a few per cent off) would
        // otherwise never come below the thrust-cut height, and the motors would run on
        // with the vehicle sitting on the deck.
        let still = deck_offset_m.is_none()
            && inp.velocity_mps.is_some_and(|v| v.z.abs() < RESTING_SPEED_MPS)
            && *setpoint_z_m <= floor
            && estimated_skid_height_m < RESTING_BELOW_M;
        let mut rested = None;
        if !still {
            *still_since_s = None;
        } else if now - *still_since_s.get_or_insert(now) >= RESTING_S {
            *deck_offset_m = Some(estimated_skid_height_m.max(0.0));
            *touched = true;
            rested = Some(format!(
                "landing: resting with the skids estimated {:.1} cm above the deck; the deck is taken as there",
                estimated_skid_height_m * 100.0
            ));
        }
        let skid_height_m = estimated_skid_height_m - deck_offset_m.unwrap_or(0.0);
        let low = skid_height_m < cfg.thrust_cut_below_m;
        let offset_m = inp.position_m.map(|p| (p.xy() - pad.xy()).norm());
        // Where the descent would put the skids on the deck.
        let headed_m = inp.position_m.zip(inp.velocity_mps).map(|(p, v)| {
            let down_s = (skid_height_m.max(0.0) / cfg.landing_descent_mps).min(GO_AROUND_HORIZON_S);
            (p.xy() + v.xy() * down_s - pad.xy()).norm()
        });
        // A go-around needs the height to stop the descent in, and none after a touch (a
        // bounce is the touchdown going on).
        *touched |= low;
        let go_around = !*touched
            && skid_height_m > GO_AROUND_ABOVE_M
            && skid_height_m < cfg.landing_go_around_below_m
            && self.go_arounds < cfg.landing_go_arounds
            && headed_m.is_some_and(|off| off > cfg.landing_go_around_offset_m);
        if let (true, Some(off)) = (go_around, headed_m) {
            self.go_arounds += 1;
            let reason = format!(
                "go-around: heading {:.1} cm off the pad, the skids {:.1} cm above the deck",
                off * 100.0,
                skid_height_m * 100.0
            );
            *transition = self.begin_approach(inp, &reason);
            let Phase::Approach { stop_until_s, .. } = &mut self.phase else { unreachable!("going around") };
            *stop_until_s = Some(now + GO_AROUND_STOP_S);
            return self.approach(inp, transition);
        }
        let was_paused = pause.paused;
        *notice = pause.step(&cfg, offset_m, low, seen_lately, dt);
        if let Some(rested) = rested {
            tell_too(notice, rested);
        }
        // Unseen above the blind-landing height, the descent waits for the pattern: carried
        // on through the coast it brought the lost hold that follows down to the deck.
        let blind_high = inp.position_m.is_none() && skid_height_m >= cfg.blind_landing_below_m;
        let descending = !pause.paused && !blind_high;
        if descending {
            *setpoint_z_m = (*setpoint_z_m - cfg.landing_descent_mps * dt).max(floor);
        } else if pause.paused && !was_paused {
            *setpoint_z_m = pause.hold_height_m(*setpoint_z_m, *last_z_m);
        }
        if low {
            let since = *low_since_s.get_or_insert(now);
            if cut_started_s.is_none() && now - since >= cfg.touchdown_confirm_s {
                *cut_started_s = Some(now);
            }
        } else {
            *low_since_s = None;
            if cut_started_s.is_some() && skid_height_m > cfg.thrust_cut_below_m + CUT_WITHDRAW_ABOVE_M {
                *cut_started_s = None;
                *thrust_scale = 1.0;
                let withdrawn =
                    format!("landing: thrust cut withdrawn, the skids {:.1} cm above the deck", skid_height_m * 100.0);
                // A pause that begins in the same step is told too.
                tell_too(notice, withdrawn);
            }
        }
        if let Some(t0) = *cut_started_s {
            // The thrust is reduced stepwise.
            let steps = ((now - t0) / cfg.thrust_cut_step_s).floor();
            *thrust_scale = (1.0 - cfg.thrust_cut_step_fraction * steps).max(0.0);
        }
        if *thrust_scale <= cfg.motors_off_thrust_fraction {
            self.stopping = true;
            return Flight::StopMotors;
        }
        let descending = descending && *setpoint_z_m > floor;
        let setpoint = Vector3::new(pad.x, pad.y, *setpoint_z_m);
        let velocity = Vector3::new(0.0, 0.0, if descending { -cfg.landing_descent_mps } else { 0.0 });
        let thrust_scale = *thrust_scale;
        if inp.position_m.is_none() && !blind_high {
            return Flight::BlindDescent { setpoint, velocity, thrust_scale };
        }
        Flight::Position { setpoint, velocity, acceleration: Vector3::zeros(), thrust_scale }
    }

    fn lost(&mut self, inp: &MissionInput, transition: &mut Option<Transition>) -> Flight {
        let (now, cfg) = (inp.now_s, self.cfg);
        let Phase::Lost { from, since_s, retries } = &mut self.phase else { unreachable!("called in lost") };
        if let Some(p) = inp.position_m {
            *transition = match *from {
                State::Start | State::Departure => {
                    let ramp = self.ramp(p, cfg.tracking_position());
                    self.go(Phase::Departure { ramp, reached_since_s: None }, now, "pattern reacquired")
                }
                _ => self.begin_tracking(inp, "pattern reacquired"),
            };
            return Flight::Position {
                setpoint: p,
                velocity: Vector3::zeros(),
                acceleration: Vector3::zeros(),
                thrust_scale: 1.0,
            };
        }
        let lost_for = now - *since_s;
        if lost_for > cfg.lost_release_s {
            // The motors are never stopped in the air: the RC pilot takes the vehicle.
            let reason = format!("pattern lost for {lost_for:.0} s: released to the RC pilot");
            // The pilot must take over now: a critical alarm.
            *transition = self.release(now, reason);
            return Flight::Release;
        }
        let in_state = now - self.entered_s;
        let sink = Flight::Level { thrust_offset: -cfg.lost_sink_thrust_stick };
        match cfg.lost_strictness {
            // Over the deck, clear of it first: a hold that drifts there touches it.
            LostStrictness::HoldAndReacquire
                if matches!(*from, State::Approach | State::Landing) && in_state < cfg.lost_over_deck_climb_s =>
            {
                Flight::Level { thrust_offset: cfg.lost_climb_thrust_stick }
            }
            LostStrictness::HoldAndReacquire => Flight::Level { thrust_offset: 0.0 },
            LostStrictness::Sink => sink,
            LostStrictness::ClimbAndRetry if *retries < cfg.max_retries => {
                // Climb for a while per retry, then hold; out of retries: sink.
                if in_state > cfg.lost_climb_per_retry_s * (*retries + 1) as f64 {
                    *retries += 1;
                }
                Flight::Level { thrust_offset: cfg.lost_climb_thrust_stick }
            }
            LostStrictness::ClimbAndRetry => sink,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(now: f64, pos: Option<Vector3<f64>>, flying: bool) -> MissionInput {
        MissionInput {
            now_s: now,
            position_m: pos,
            velocity_mps: None,
            flying,
            serial_switch_on: true,
            autopilot: AutopilotStatus::READY,
            gesture_given_up: false,
            battery_v: Some(12.0),
            command: None,
        }
    }

    fn cfg() -> MissionConfig {
        MissionConfig { auto_takeoff: true, ..MissionConfig::default() }
    }

    #[test]
    fn takes_off_when_commanded_and_the_pattern_is_seen() {
        let mut m = Mission::new(MissionConfig::default());
        let pad = Some(m.config().landing_position());
        let mut i = input(0.0, None, false);
        i.command = Some(Command::Takeoff);
        assert_eq!(m.step(&i).refused.map(|r| (r.reason, r.retry_later)), Some(("pattern not in view", true)));
        let mut i = input(0.1, pad, false);
        i.command = Some(Command::Takeoff);
        let out = m.step(&i);
        assert_eq!(out.state, State::Start);
        assert_eq!(out.transition.unwrap().reason, "take-off commanded");
        assert_eq!(m.step(&input(0.2, pad, false)).flight, Flight::StartMotors);
        let out = m.step(&input(0.3, pad, true));
        assert_eq!(out.flight, Flight::Liftoff { thrust_fraction: 0.65 }, "the thrust search starts low");
    }

    /// A mission with the default configuration, the take-off just commanded on the pad.
    fn takeoff_commanded_on_the_pad() -> (Mission, Vector3<f64>) {
        let c = MissionConfig::default();
        let pad = c.landing_position();
        let mut m = Mission::new(c);
        let mut i = input(0.0, Some(pad), false);
        i.command = Some(Command::Takeoff);
        m.step(&i);
        (m, pad)
    }

    #[test]
    fn a_drifting_deck_estimate_is_no_liftoff_and_a_climb_that_never_rises_searches_on() {
        let (mut m, pad) = takeoff_commanded_on_the_pad();
        // The estimate on the deck settles 3 cm upwards over 1.5 s (its noise scale adapting).
        let mut t = 0.0;
        while t < 1.5 {
            t += 0.004;
            let drifted = pad + Vector3::new(0.0, 0.0, 0.02 * t);
            let out = m.step(&input(t, Some(drifted), true));
            assert!(matches!(out.flight, Flight::Liftoff { .. }), "at {t:.2} s: {:?}", out.flight);
        }
        // A jump that is not followed by a climb: after a second the search goes on.
        let jumped = pad + Vector3::new(0.0, 0.0, 0.03 + 0.04);
        for _ in 0..LIFTOFF_STEPS {
            t += 0.004;
            m.step(&input(t, Some(jumped), true));
        }
        assert!(matches!(m.step(&input(t + 0.004, Some(jumped), true)).flight, Flight::Position { .. }));
        let settled = pad + Vector3::new(0.0, 0.0, 0.03);
        let mut flights = Vec::new();
        while t < 3.5 {
            t += 0.004;
            flights.push(m.step(&input(t, Some(settled), true)).flight);
        }
        assert!(matches!(flights.last(), Some(Flight::Liftoff { .. })), "{:?}", flights.last());
        assert_eq!(m.state(), State::Start);
    }

    #[test]
    fn a_climb_held_in_ground_effect_lands_back() {
        let (mut m, pad) = takeoff_commanded_on_the_pad();
        let mut t = 0.0;
        while t < 1.0 {
            t += 0.004;
            m.step(&input(t, Some(pad), true));
        }
        // Lifted 10 cm off the deck, and no higher: short of the departure height.
        let hovering = pad + Vector3::new(0.0, 0.0, 0.10);
        let mut back = None;
        while t < 12.0 && back.is_none() {
            t += 0.004;
            back = m.step(&input(t, Some(hovering), true)).transition.filter(|t| t.to == State::Landing);
        }
        let back = back.expect("lands back");
        assert!(back.alarm && back.reason.contains("ground effect"), "{back:?}");
        assert!(t - 1.0 > CLIMB_OUT_S && t - 1.0 < CLIMB_OUT_S + 1.0, "after {t} s");
        assert_eq!(m.state(), State::Landing);
    }

    #[test]
    fn the_takeoff_searches_its_thrust_then_climbs_or_gives_up_on_the_deck() {
        let c = MissionConfig::default();
        let pad = c.landing_position();
        let start = |m: &mut Mission| {
            let mut i = input(0.0, Some(pad), false);
            i.command = Some(Command::Takeoff);
            m.step(&i);
        };
        // Lift-off at 100 % of the configured hover: seen three steps above 2 cm.
        let mut m = Mission::new(c);
        start(&mut m);
        let mut t = 0.0;
        let mut fraction = 0.0;
        while fraction < 1.0 {
            t += 0.004;
            match m.step(&input(t, Some(pad), true)).flight {
                Flight::Liftoff { thrust_fraction } => fraction = thrust_fraction,
                f => panic!("{f:?}"),
            }
        }
        assert!((t - 0.35 / 0.3).abs() < 0.02, "ramped at 0.3/s: {t}");
        let up = pad + Vector3::new(0.0, 0.0, 0.03);
        for k in 1..LIFTOFF_STEPS {
            let out = m.step(&input(t + 0.004 * k as f64, Some(up), true));
            assert!(matches!(out.flight, Flight::Liftoff { .. }), "{k} steps up are noise");
        }
        let out = m.step(&input(t + 0.004 * LIFTOFF_STEPS as f64, Some(up), true));
        assert!(matches!(out.flight, Flight::Position { .. }));
        assert_eq!(m.state(), State::Start, "climbing");

        // Never lifts: the ceiling, the retry ceiling, then the motors stop on the deck.
        let mut m = Mission::new(c);
        start(&mut m);
        let (mut t, mut reasons, mut top) = (0.0, Vec::new(), 0.0f64);
        let last = loop {
            t += 0.004;
            let out = m.step(&input(t, Some(pad), true));
            reasons.extend(out.transition.as_ref().map(|t| t.reason.clone()));
            if let Flight::Liftoff { thrust_fraction } = out.flight {
                top = top.max(thrust_fraction);
            } else {
                break out;
            }
            assert!(t < 30.0);
        };
        assert_eq!(last.state, State::Landing, "down through the landing's staged thrust cut");
        assert!(last.transition.is_some_and(|t| t.alarm), "announced");
        assert_eq!(top, 1.6);
        assert!(reasons[0].contains("trying up to 160 %"), "{reasons:?}");
        assert!(reasons[1].contains("no lift-off at 160 %"), "{reasons:?}");
        // Seen on the deck, the landing stops the motors there; the gesture keeps going
        // until they are off.
        let stop = (1..1000)
            .map(|k| t + 0.004 * k as f64)
            .find(|&at| m.step(&input(at, Some(pad), true)).flight == Flight::StopMotors);
        let stop = stop.expect("motors stopped on the deck");
        assert_eq!(m.step(&input(stop + 0.1, Some(pad), true)).flight, Flight::StopMotors);
        assert_eq!(m.step(&input(stop + 0.2, Some(pad), false)).flight, Flight::Off);
        assert_eq!(m.state(), State::Landed);
    }

    #[test]
    fn an_automatic_takeoff_held_back_by_a_passing_condition_starts_once_it_clears() {
        let pad = Some(cfg().landing_position());
        let mut m = Mission::new(cfg());
        // The pattern is in view before the autopilot's first status word has arrived
        // (or while one was lost to a byte error), then the battery reads low for a moment.
        let mut i = input(0.0, pad, false);
        i.autopilot = AutopilotStatus::default();
        let out = m.step(&i);
        assert_eq!(out.state, State::Idle);
        assert!(out.notice.is_some_and(|n| n.contains("no status from the autopilot")), "told why it waits");
        let mut i = input(0.1, pad, false);
        i.battery_v = Some(5.0);
        let out = m.step(&i);
        assert_eq!(out.state, State::Idle);
        assert!(out.notice.is_some_and(|n| n.contains("battery too low")), "told the new reason");
        assert_eq!(m.step(&input(0.2, pad, false)).state, State::Start, "taken off once all is well");
        // One take-off per start: after the landing it waits for a command.
        let mut m = Mission::new(cfg());
        assert_eq!(m.step(&input(0.0, pad, false)).state, State::Start);
        assert!(!m.auto_takeoff_pending);
        // A take-off commanded before the automatic one could start counts as it: back on
        // the deck (the pilot took over, then handed back with the motors off), none follows.
        let mut m = Mission::new(cfg());
        let mut i = input(0.0, None, false);
        i.command = Some(Command::Takeoff);
        i.position_m = pad;
        i.autopilot = AutopilotStatus::default();
        assert!(m.step(&i).refused.is_some());
        let mut i = input(0.1, pad, false);
        i.command = Some(Command::Takeoff);
        assert_eq!(m.step(&i).state, State::Start);
        let mut off = input(0.2, pad, true);
        off.serial_switch_on = false;
        assert_eq!(m.step(&off).state, State::Manual);
        assert_eq!(m.step(&input(0.3, pad, false)).state, State::Idle);
        assert_eq!(m.step(&input(0.4, pad, false)).state, State::Idle, "no second take-off");
    }

    #[test]
    fn the_autopilot_status_gates_the_takeoff_and_releases_in_the_air() {
        let c = cfg();
        let pad = Some(c.landing_position());
        for (status, why) in [
            (AutopilotStatus::default(), "no status from the autopilot"),
            (AutopilotStatus::from_flight_mode(0x63), "autopilot not in attitude mode (flight-mode switch)"),
            (AutopilotStatus::from_flight_mode(0x21), "autopilot serial interface not active"),
            (AutopilotStatus::from_flight_mode(0xA1), "autopilot in emergency mode (RC link lost)"),
        ] {
            let mut m = Mission::new(MissionConfig::default());
            let mut i = input(0.0, pad, false);
            i.autopilot = status;
            i.command = Some(Command::Takeoff);
            assert_eq!(m.step(&i).refused.map(|r| (r.reason, r.retry_later)), Some((why, true)));
        }
        assert_eq!(AutopilotStatus::from_flight_mode(0x61), AutopilotStatus::READY);
        for mode in [0xE1, 0x63, 0x67] {
            let mut m = Mission::new(c);
            let t0 = fly_to_tracking(&mut m);
            let mut i = input(t0 + 0.1, Some(c.tracking_position()), true);
            i.autopilot = AutopilotStatus::from_flight_mode(mode);
            let out = m.step(&i);
            assert_eq!((out.state, out.flight), (State::Manual, Flight::Release), "{mode:#x}");
            assert!(out.transition.unwrap().alarm);
        }
    }

    #[test]
    fn motors_that_cannot_be_stopped_are_handed_to_the_pilot_with_an_alarm() {
        let c = MissionConfig::default();
        let mut m = Mission::new(c);
        let pad = Some(c.landing_position());
        assert_eq!(m.step(&input(0.0, pad, true)).flight, Flight::StopMotors, "found running on the deck");
        let mut i = input(6.0, pad, true);
        i.gesture_given_up = true;
        let out = m.step(&i);
        assert_eq!((out.state, out.flight), (State::Manual, Flight::Release));
        let t = out.transition.unwrap();
        assert!(t.alarm && t.reason.contains("motors could not be stopped"), "{t:?}");
        // And a start that never takes ends in idle, motors off.
        let mut m = Mission::new(c);
        let mut i = input(0.0, pad, false);
        i.command = Some(Command::Takeoff);
        m.step(&i);
        let mut i = input(6.0, pad, false);
        i.gesture_given_up = true;
        let out = m.step(&i);
        assert_eq!((out.state, out.flight), (State::Idle, Flight::Off));
    }

    #[test]
    fn refuses_takeoff_with_the_serial_switch_off() {
        let mut m = Mission::new(MissionConfig::default());
        let mut i = input(0.0, Some(Vector3::new(0.6, 0.0, -0.02)), false);
        i.serial_switch_on = false;
        i.command = Some(Command::Takeoff);
        assert_eq!(m.step(&i).refused.map(|r| r.reason), Some("serial switch on the RC is off"));
    }

    fn fly_to_tracking(m: &mut Mission) -> f64 {
        let c = *m.config();
        let mut t = 0.0;
        m.step(&input(t, Some(c.landing_position()), false));
        // Sitting on the deck long enough to know its height.
        for _ in 0..DECK_SAMPLES {
            t += 0.004;
            m.step(&input(t, Some(c.landing_position()), true));
        }
        let mut pos = c.landing_position() + Vector3::new(0.0, 0.0, 0.2);
        while m.state() != State::Tracking {
            t += 0.004;
            let out = m.step(&input(t, Some(pos), true));
            if let Flight::Position { setpoint, .. } = out.flight {
                pos = setpoint; // a perfect follower
            }
            assert!(t < 20.0, "stuck in {}", m.state());
        }
        t
    }

    #[test]
    fn flies_the_whole_mission_with_a_perfect_follower() {
        let mut m = Mission::new(cfg());
        let mut t = fly_to_tracking(&mut m);
        let mut states = vec![m.state()];
        let mut pos = m.config().tracking_position();
        let mut flying = true;
        while m.state() != State::Landed {
            t += 0.004;
            let out = m.step(&input(t, Some(pos), flying));
            match out.flight {
                Flight::Position { setpoint, .. } => pos = setpoint,
                Flight::StopMotors => flying = false,
                _ => {}
            }
            if states.last() != Some(&m.state()) {
                states.push(m.state());
            }
            assert!(t < 60.0, "stuck in {}", m.state());
        }
        assert_eq!(states, vec![State::Tracking, State::Approach, State::Landing, State::Landed]);
    }

    /// Flies a perfect follower from tracking until the landing begins; returns the time.
    fn fly_to_landing(m: &mut Mission) -> f64 {
        let mut t = fly_to_tracking(m);
        let mut pos = m.config().tracking_position();
        while m.state() != State::Landing {
            t += 0.004;
            if let Flight::Position { setpoint, .. } = m.step(&input(t, Some(pos), true)).flight {
                pos = setpoint;
            }
            assert!(t < 60.0, "stuck in {}", m.state());
        }
        t
    }

    fn setpoint_z(out: &MissionOutput) -> f64 {
        match out.flight {
            Flight::Position { setpoint, .. } | Flight::BlindDescent { setpoint, .. } => setpoint.z,
            other => panic!("not a position: {other:?}"),
        }
    }

    #[test]
    fn the_descent_pauses_while_the_uav_is_off_the_pad_centre() {
        let mut m = Mission::new(cfg());
        let c = *m.config();
        let mut t = fly_to_landing(&mut m);
        let w = c.approach_waypoint();
        // 6 cm off the pad, above the touchdown height: the descent pauses where it is.
        let off = w + Vector3::new(0.0, 0.06, -0.02);
        let mut z = Vec::new();
        let mut notices = Vec::new();
        for _ in 0..250 {
            t += 0.004;
            let out = m.step(&input(t, Some(off), true));
            notices.extend(out.notice.clone());
            assert!(matches!(out.flight, Flight::Position { velocity, .. } if velocity.z == 0.0));
            z.push(setpoint_z(&out));
        }
        assert!(z.iter().all(|&v| v >= off.z && v <= w.z), "the setpoint holds: {:?}", &z[..3]);
        assert_eq!(notices, ["landing: descent paused, 6.0 cm off the pad"], "told once");
        // A dropped frame keeps the pause.
        t += 0.004;
        let out = m.step(&input(t, None, true));
        assert!(out.notice.is_none() && setpoint_z(&out) == *z.last().unwrap());
        // Back within 4 cm (not yet half of 5): still paused; within 2 cm: it descends.
        t += 0.004;
        let held = setpoint_z(&m.step(&input(t, Some(w + Vector3::new(0.0, 0.04, -0.02)), true)));
        assert_eq!(held, *z.last().unwrap());
        t += 0.004;
        let out = m.step(&input(t, Some(w + Vector3::new(0.0, 0.02, -0.02)), true));
        assert!(setpoint_z(&out) < held, "descends again");
        assert_eq!(out.notice.as_deref(), Some("landing: descent goes on, 2.0 cm off the pad"));
        assert!(matches!(out.flight, Flight::Position { velocity, .. } if velocity.z < 0.0));
    }

    #[test]
    fn a_later_pause_holds_no_higher_than_the_one_before() {
        let mut m = Mission::new(cfg());
        let c = *m.config();
        let mut t = fly_to_landing(&mut m);
        let pad = c.landing_position();
        // Off the pad 6 cm above the deck: the first pause holds there.
        let mut step = |z: f64, off: f64| {
            t += 0.004;
            setpoint_z(&m.step(&input(t, Some(pad + Vector3::new(0.0, off, z)), true)))
        };
        // Descend on the centre until the setpoint is below 6 cm over the deck.
        while step(0.06, 0.0) > pad.z + 0.05 {}
        let first = step(0.06, 0.06);
        assert!((first - (pad.z + 0.06)).abs() < 1e-9, "held where the UAV is: {first}");
        // Back on the centre, the descent goes on; then lifted to 14 cm (the deck's ground
        // effect under a waiting UAV) and pushed off again.
        let resumed = (0..50).map(|_| step(0.06, 0.0)).last().unwrap();
        assert!(resumed < first, "descends again");
        let second = step(0.14, 0.06);
        assert!(second <= first + 1e-9, "second pause at {second} above the first at {first}");
    }

    #[test]
    fn a_paused_descent_blind_near_the_deck_goes_on() {
        let mut m = Mission::new(cfg());
        let c = *m.config();
        let mut t = fly_to_landing(&mut m);
        // 6 cm off with the skids 6 cm up (below the blind-landing height): paused.
        let low_off = c.landing_position() + Vector3::new(0.0, 0.06, 0.06);
        t += 0.004;
        let held = setpoint_z(&m.step(&input(t, Some(low_off), true)));
        let mut notices = Vec::new();
        let mut z = held;
        for _ in 0..75 {
            t += 0.004;
            let out = m.step(&input(t, None, true));
            assert_eq!(out.state, State::Landing, "lands blind");
            notices.extend(out.notice.clone());
            z = setpoint_z(&out);
        }
        assert_eq!(notices, ["landing: descent goes on, the pad not in view"]);
        assert!(z < held - 0.03, "descending blind: {held} → {z}");
    }

    #[test]
    fn the_descent_goes_on_once_its_pauses_are_used_up_and_not_at_touchdown() {
        let mut m = Mission::new(cfg());
        let c = *m.config();
        let mut t = fly_to_landing(&mut m);
        let off = c.approach_waypoint() + Vector3::new(0.08, 0.0, 0.0);
        let start = t;
        // 8 cm off for good: paused until the pause budget is spent, then it descends.
        let mut notices = Vec::new();
        loop {
            let out = m.step(&input(t, Some(off), true));
            notices.extend(out.notice.clone());
            if setpoint_z(&out) < off.z - 0.01 {
                break;
            }
            t += 0.004;
            assert!(t - start < 10.0, "the descent never went on");
        }
        assert_eq!(
            notices,
            [
                "landing: descent paused, 8.0 cm off the pad",
                "landing: pause time used up, descending 8.0 cm off the pad"
            ]
        );
        let waited = t - start;
        assert!((c.landing_pause_max_s..c.landing_pause_max_s + 0.1).contains(&waited), "{waited}");

        // Off the centre with the skids at the deck: the touchdown is not paused.
        let mut m = Mission::new(cfg());
        let mut t = fly_to_landing(&mut m);
        let low = c.landing_position() + Vector3::new(0.08, 0.0, 0.01);
        while m.state() == State::Landing {
            t += 0.004;
            if m.step(&input(t, Some(low), true)).flight == Flight::StopMotors {
                break;
            }
            assert!(t < 60.0, "the touchdown never completed");
        }
    }

    /// A step seeing the UAV at `position` moving at `velocity`.
    fn moving(now: f64, position: Vector3<f64>, velocity: Vector3<f64>) -> MissionInput {
        MissionInput { velocity_mps: Some(velocity), ..input(now, Some(position), true) }
    }

    #[test]
    fn a_landing_unseen_above_the_blind_height_waits_for_the_pattern_and_below_it_goes_on() {
        let mut m = Mission::new(cfg());
        let c = *m.config();
        let mut t = fly_to_landing(&mut m);
        let at = |h: f64| Some(c.landing_position() + Vector3::new(0.0, 0.0, h));
        // Seen with the skids 12 cm up, then not: the descent holds through the coast.
        t += 0.004;
        let seen = setpoint_z(&m.step(&input(t, at(0.12), true)));
        for _ in 0..(c.lost_coast_s / 0.004 * 0.9) as usize {
            t += 0.004;
            let out = m.step(&input(t, None, true));
            assert_eq!(out.state, State::Landing, "coasting");
            assert_eq!(setpoint_z(&out), seen, "held while unseen 12 cm up");
            assert!(matches!(out.flight, Flight::Position { .. }), "the coast flies the prediction");
        }
        // Seen again: on down.
        t += 0.004;
        assert!(setpoint_z(&m.step(&input(t, at(0.12), true))) < seen);
        // Unseen below the blind-landing height: the descent goes on blind, without
        // feedback sideways; seen again, with it.
        t += 0.004;
        let low = setpoint_z(&m.step(&input(t, at(0.08), true)));
        t += 0.004;
        let blind = m.step(&input(t, None, true));
        assert!(setpoint_z(&blind) < low);
        assert!(matches!(blind.flight, Flight::BlindDescent { velocity, .. } if velocity.z < 0.0), "{blind:?}");
        t += 0.004;
        assert!(matches!(m.step(&input(t, at(0.07), true)).flight, Flight::Position { .. }));
    }

    #[test]
    fn a_landing_headed_off_the_pad_low_goes_around_and_lands_again() {
        let mut m = Mission::new(cfg());
        let c = *m.config();
        let mut t = fly_to_landing(&mut m);
        let pad = c.landing_position();
        let skids = |h: f64, off: f64| pad + Vector3::new(0.0, off, h);
        let outward = Vector3::new(0.0, 0.3, 0.0);
        // 3 cm off and still at 8 cm: it lands; drifting outward at 0.3 m/s it would be
        // 10.5 cm off in 0.25 s.
        t += 0.004;
        assert!(m.step(&moving(t, skids(0.08, 0.03), Vector3::zeros())).transition.is_none());
        for round in 1..=c.landing_go_arounds {
            t += 0.004;
            let out = m.step(&moving(t, skids(0.08, 0.03), outward));
            let back = out.transition.expect("a go-around");
            assert_eq!((back.from, back.to), (State::Landing, State::Approach), "round {round}");
            assert_eq!(back.reason, "go-around: heading 10.5 cm off the pad, the skids 8.0 cm above the deck");
            // The approach climbs from where the UAV is back to W, and lands again.
            let mut pos = skids(0.08, 0.03);
            let mut highest = pos.z;
            while m.state() != State::Landing {
                t += 0.004;
                if let Flight::Position { setpoint, .. } = m.step(&input(t, Some(pos), true)).flight {
                    pos = setpoint;
                    highest = highest.max(pos.z);
                }
                assert!(t < 120.0, "stuck in {}", m.state());
            }
            assert!((highest - c.approach_waypoint().z).abs() < 1e-6, "climbed to W: {highest}");
        }
        // Its go-arounds used up, the landing goes on (paused off the centre).
        t += 0.004;
        let out = m.step(&moving(t, skids(0.08, 0.03), outward));
        assert!(out.transition.is_none() && out.state == State::Landing);
    }

    #[test]
    fn a_uav_resting_on_the_deck_with_its_height_estimated_high_is_found_there_and_lands() {
        // The skids sit on the deck, estimated `height_m` up (above the 3 cm thrust cut).
        let rest = |velocity_z: f64, off_m: f64, for_s: f64, height_m: f64| {
            let mut m = Mission::new(cfg());
            let pad = m.config().landing_position();
            let mut t = fly_to_landing(&mut m);
            let mut notices = Vec::new();
            let start = t;
            while t < start + for_s && m.state() == State::Landing {
                t += 0.004;
                let out =
                    m.step(&moving(t, pad + Vector3::new(0.0, off_m, height_m), Vector3::new(0.0, 0.0, velocity_z)));
                notices.extend(out.notice);
                if matches!(out.flight, Flight::StopMotors) {
                    return (Some(t - start), notices);
                }
            }
            (None, notices)
        };
        let (stopped, notices) = rest(0.0, 0.0, 5.0, 0.04);
        let stopped = stopped.expect("the thrust is cut and the motors stopped");
        // The descent takes 0.5 s to its floor (12 cm at 0.25 m/s), then 1 s still.
        assert!((1.5..3.0).contains(&stopped), "motors off {stopped:.2} s into the landing");
        assert!(
            notices.iter().any(|n| n.contains("resting with the skids estimated 4.0 cm above the deck")),
            "{notices:?}"
        );
        // Still moving down: not resting.
        assert_eq!(rest(-0.1, 0.0, 5.0, 0.04).0, None);
        // Still 7 cm up: hovering, not resting (a cut there would drop it).
        assert_eq!(rest(0.0, 0.0, 5.0, 0.07).0, None);
        // Held by a pause 6 cm off the centre (at most 3 s), the descent is not at its floor.
        let (stopped, notices) = rest(0.0, 0.06, 2.5, 0.04);
        assert!(stopped.is_none() && !notices.iter().any(|n| n.contains("resting")), "{notices:?}");
    }

    #[test]
    fn a_go_around_stops_the_descent_with_more_thrust_until_the_uav_climbs() {
        let scale = |out: &MissionOutput| match out.flight {
            Flight::Position { thrust_scale, .. } => thrust_scale,
            f => panic!("{f:?}"),
        };
        let (sinking, climbing) = (Vector3::new(0.0, 0.3, -0.25), Vector3::new(0.0, 0.1, 0.02));
        let mut m = Mission::new(cfg());
        let pad = m.config().landing_position();
        let at = pad + Vector3::new(0.0, 0.03, 0.08);
        let mut t = fly_to_landing(&mut m);
        t += 0.004;
        let out = m.step(&moving(t, at, sinking));
        assert_eq!(out.state, State::Approach, "{:?}", out.transition);
        assert_eq!(scale(&out), GO_AROUND_STOP_THRUST, "the go-around's own step stops the descent");
        t += 0.004;
        assert_eq!(scale(&m.step(&moving(t, at, sinking))), GO_AROUND_STOP_THRUST);
        // Climbing: the stop is over, and a sink after it is the height loop's again.
        for v in [climbing, sinking] {
            t += 0.004;
            assert_eq!(scale(&m.step(&moving(t, at, v))), 1.0);
        }
        // Still sinking after GO_AROUND_STOP_S: the stop ends all the same.
        let mut m = Mission::new(cfg());
        let mut t = fly_to_landing(&mut m);
        let start = t + 0.004;
        let mut last = 0.0;
        while t < start + GO_AROUND_STOP_S + 0.05 {
            t += 0.004;
            last = scale(&m.step(&moving(t, at, sinking)));
            assert!(t >= start + GO_AROUND_STOP_S || last == GO_AROUND_STOP_THRUST, "at {:.3} s", t - start);
        }
        assert_eq!(last, 1.0);
    }

    #[test]
    fn no_go_around_too_low_to_stop_the_descent_or_after_a_touch() {
        let c = cfg();
        let pad = c.landing_position();
        let far_off = Vector3::new(0.0, 0.5, 0.0);
        // At 5 cm the descent cannot be stopped above the deck: the touchdown goes on.
        let mut m = Mission::new(c);
        let mut t = fly_to_landing(&mut m);
        t += 0.004;
        assert!(m.step(&moving(t, pad + Vector3::new(0.0, 0.02, 0.05), far_off)).transition.is_none());
        // Bounced back to 8 cm off the deck after touching it: no go-around either.
        let mut m = Mission::new(c);
        let mut t = fly_to_landing(&mut m);
        for h in [0.01, 0.08] {
            t += 0.004;
            let out = m.step(&moving(t, pad + Vector3::new(0.0, 0.02, h), far_off));
            assert!(out.transition.is_none(), "at {h}: {:?}", out.transition);
        }
        // Untouched at 8 cm, the same drift goes around.
        let mut m = Mission::new(c);
        let mut t = fly_to_landing(&mut m);
        t += 0.004;
        let out = m.step(&moving(t, pad + Vector3::new(0.0, 0.02, 0.08), far_off));
        assert_eq!(out.transition.map(|t| t.to), Some(State::Approach));
    }

    #[test]
    fn a_thrust_cut_is_withdrawn_when_the_skids_rise_again_and_begins_anew() {
        let mut m = Mission::new(cfg());
        let c = *m.config();
        let mut t = fly_to_landing(&mut m);
        let at = |skids_m: f64, off_m: f64| c.landing_position() + Vector3::new(off_m, 0.0, skids_m);
        let scale = |out: &MissionOutput| match out.flight {
            Flight::Position { thrust_scale, .. } => thrust_scale,
            f => panic!("{f:?}"),
        };
        let mut step = |m: &mut Mission, skids_m: f64, off_m: f64| {
            t += 0.004;
            m.step(&input(t, Some(at(skids_m, off_m)), true))
        };
        // Skids 1 cm above the deck: confirmed, then the cut steps the thrust down.
        let mut out = step(&mut m, 0.01, 0.0);
        for _ in 0..1000 {
            if scale(&out) <= 0.75 {
                break;
            }
            out = step(&mut m, 0.01, 0.0);
        }
        assert!(scale(&out) <= 0.75, "the cut never began");
        // A gust lifts the vehicle to 4 cm and 8 cm off the pad: full thrust again, the
        // descent pauses, and the operator is told both.
        let out = step(&mut m, 0.04, 0.08);
        assert_eq!(scale(&out), 1.0);
        assert_eq!(
            out.notice.as_deref(),
            Some(
                "landing: descent paused, 8.0 cm off the pad; \
                 landing: thrust cut withdrawn, the skids 4.0 cm above the deck"
            )
        );
        // Just above the cut height is within the margin: a cut that has begun again holds.
        let mut out = step(&mut m, 0.01, 0.0);
        for _ in 0..1000 {
            if scale(&out) < 1.0 {
                break;
            }
            out = step(&mut m, 0.01, 0.0);
        }
        assert!(scale(&step(&mut m, c.thrust_cut_below_m + 0.002, 0.0)) < 1.0);
        // Back low: the cut goes on to the motor stop, on the deck.
        let stopped = (0..1000).any(|_| step(&mut m, 0.005, 0.0).flight == Flight::StopMotors);
        assert!(stopped, "the cut never finished");
    }

    #[test]
    fn lost_pattern_coasts_then_holds_and_reacquires() {
        let mut m = Mission::new(cfg());
        let c = *m.config();
        assert!(c.lost_coast_tracking_s < c.lost_coast_s, "the tracking's coast is the shorter");
        let t0 = fly_to_tracking(&mut m);
        let out = m.step(&input(t0 + c.lost_coast_tracking_s * 0.9, None, true));
        assert_eq!(out.state, State::Tracking, "coasting");
        // Over the deck the coast would go on (see the landing's test); in the tracking it ends.
        let out = m.step(&input(t0 + c.lost_coast_tracking_s + 0.01, None, true));
        assert_eq!(out.state, State::Lost);
        assert_eq!(out.flight, Flight::Level { thrust_offset: 0.0 });
        let out = m.step(&input(t0 + 1.5, Some(m.config().tracking_position()), true));
        assert_eq!(out.state, State::Tracking);
        assert_eq!(out.transition.unwrap().reason, "pattern reacquired");
    }

    #[test]
    fn lost_over_the_deck_climbs_clear_of_it_before_holding() {
        let mut m = Mission::new(cfg());
        let c = *m.config();
        let mut t = fly_to_landing(&mut m);
        t += 0.004;
        m.step(&input(t, Some(c.landing_position() + Vector3::new(0.0, 0.0, 0.12)), true));
        let lost_at = t + c.lost_coast_s + 0.01;
        let out = m.step(&input(lost_at, None, true));
        assert_eq!(out.state, State::Lost);
        let climb = Flight::Level { thrust_offset: c.lost_climb_thrust_stick };
        assert_eq!(out.flight, climb);
        assert_eq!(m.step(&input(lost_at + 0.4, None, true)).flight, climb);
        let hold = Flight::Level { thrust_offset: 0.0 };
        assert_eq!(m.step(&input(lost_at + 0.6, None, true)).flight, hold);
        // Lost away from the deck: the hold at once.
        let mut m = Mission::new(cfg());
        let t0 = fly_to_tracking(&mut m);
        assert_eq!(m.step(&input(t0 + 1.0, None, true)).flight, hold);
    }

    #[test]
    fn lost_for_long_releases_to_the_pilot_and_never_stops_the_motors_in_the_air() {
        let mut m = Mission::new(MissionConfig { lost_strictness: LostStrictness::Sink, ..cfg() });
        let t0 = fly_to_tracking(&mut m);
        m.step(&input(t0 + 1.0, None, true));
        assert_eq!(m.step(&input(t0 + 2.0, None, true)).flight, Flight::Level { thrust_offset: -150.0 });
        let out = m.step(&input(t0 + 20.0, None, true));
        assert_eq!((out.state, out.flight), (State::Manual, Flight::Release));
        let t = out.transition.unwrap();
        assert!(t.reason.contains("released to the RC pilot") && t.alarm, "{t:?}");
        for i in 0..100 {
            let out = m.step(&input(t0 + 20.0 + i as f64 * 0.1, None, true));
            assert_eq!(out.flight, Flight::Release, "the pilot keeps the vehicle");
        }
        // The pilot lands and stops the motors: back to idle.
        assert_eq!(m.step(&input(t0 + 40.0, None, false)).state, State::Idle);
    }

    #[test]
    fn motors_found_running_are_stopped_only_on_the_deck() {
        let c = cfg();
        // A restart in flight with the pattern in view: take over at tracking.
        let mut m = Mission::new(MissionConfig::default());
        let out = m.step(&input(0.0, Some(c.tracking_position()), true));
        assert_eq!(out.state, State::Tracking);
        assert!(matches!(out.flight, Flight::Position { .. }), "{:?}", out.flight);
        // In the air without the pattern: the RC pilot keeps it, announced after the
        // resume wait, for as long as it lasts.
        let mut m = Mission::new(MissionConfig::default());
        let out = m.step(&input(0.0, None, true));
        assert_eq!((out.state, out.flight), (State::Idle, Flight::Release), "waiting for the pattern");
        let out = m.step(&input(1.0, None, true));
        assert_eq!((out.state, out.flight), (State::Manual, Flight::Release));
        assert!(out.transition.unwrap().reason.contains("released to the RC pilot"));
        for i in 1..500 {
            let out = m.step(&input(1.0 + i as f64 * 0.004, None, true));
            assert_eq!(out.flight, Flight::Release);
        }
        // On the deck: stop them.
        let mut m = Mission::new(MissionConfig::default());
        assert_eq!(m.step(&input(0.0, Some(c.landing_position()), true)).flight, Flight::StopMotors);
        assert_eq!(m.step(&input(0.1, Some(c.landing_position()), false)).state, State::Idle);
    }

    #[test]
    fn climb_and_retry_is_bounded() {
        let mut m =
            Mission::new(MissionConfig { lost_strictness: LostStrictness::ClimbAndRetry, max_retries: 2, ..cfg() });
        let t0 = fly_to_tracking(&mut m);
        m.step(&input(t0 + 1.0, None, true));
        assert_eq!(m.step(&input(t0 + 1.1, None, true)).flight, Flight::Level { thrust_offset: 120.0 });
        let mut last = None;
        for i in 0..50 {
            last = Some(m.step(&input(t0 + 1.2 + i as f64 * 0.1, None, true)).flight);
        }
        assert_eq!(last, Some(Flight::Level { thrust_offset: -150.0 }));
    }

    #[test]
    fn abort_returns_to_tracking_and_disarm_stops_motors_only_on_the_deck() {
        let mut m = Mission::new(MissionConfig { auto_approach_s: -1.0, ..cfg() });
        let t0 = fly_to_tracking(&mut m);
        let p = Some(m.config().tracking_position());
        let mut i = input(t0 + 1.0, p, true);
        i.command = Some(Command::Approach);
        assert_eq!(m.step(&i).state, State::Approach);
        i.now_s += 0.1;
        i.command = Some(Command::Abort);
        assert_eq!(m.step(&i).state, State::Tracking);
        i.now_s += 0.1;
        i.command = Some(Command::Disarm);
        let out = m.step(&i);
        assert_eq!((out.state, out.flight), (State::Manual, Flight::Release), "never a motor stop in the air");
        assert!(out.transition.unwrap().reason.contains("disarm in the air"));
        // On the deck, disarm stops the motors.
        let mut m = Mission::new(MissionConfig::default());
        let mut i = input(0.0, Some(m.config().landing_position()), true);
        i.command = Some(Command::Disarm);
        assert_eq!(m.step(&i).flight, Flight::StopMotors);
        i.command = None;
        i.flying = false;
        i.now_s += 0.1;
        assert_eq!(m.step(&i).state, State::Idle);
    }

    #[test]
    fn hold_returns_to_tracking_and_keeps_the_automatic_approach_waiting() {
        let mut m = Mission::new(MissionConfig { auto_approach_s: 1.0, ..cfg() });
        let t0 = fly_to_tracking(&mut m);
        let p = Some(m.config().tracking_position());
        let mut i = input(t0 + 1.5, p, true);
        assert_eq!(m.step(&i).state, State::Approach, "automatic approach");
        i.now_s += 0.1;
        i.command = Some(Command::Hold);
        assert_eq!(m.step(&i).transition.map(|t| t.reason), Some("hold commanded".to_string()));
        i.command = None;
        i.now_s += 5.0;
        assert_eq!(m.step(&i).state, State::Tracking, "held past the approach delay");
        i.command = Some(Command::Hold);
        assert_eq!(m.step(&i).refused, None, "a repeated hold is accepted");
        i.command = Some(Command::Approach);
        assert_eq!(m.step(&i).state, State::Approach);
        let mut idle = Mission::new(MissionConfig::default());
        let mut j = input(0.0, p, false);
        j.command = Some(Command::Hold);
        let r = idle.step(&j).refused.unwrap();
        assert_eq!((r.command, r.retry_later), (Command::Hold, false));
    }

    #[test]
    fn serial_switch_off_hands_over_to_the_pilot() {
        let mut m = Mission::new(cfg());
        let t0 = fly_to_tracking(&mut m);
        let mut i = input(t0 + 0.1, Some(m.config().tracking_position()), true);
        i.serial_switch_on = false;
        let out = m.step(&i);
        assert_eq!(out.state, State::Manual);
        assert_eq!(out.flight, Flight::Release);
    }

    #[test]
    fn the_rc_switch_can_trigger_the_takeoff() {
        let mut m = Mission::new(MissionConfig { takeoff_on_switch: true, ..MissionConfig::default() });
        let pad = Some(m.config().landing_position());
        let mut i = input(0.0, pad, false);
        i.serial_switch_on = false;
        assert_eq!(m.step(&i).state, State::Idle);
        i.now_s = 0.1;
        i.serial_switch_on = true;
        let out = m.step(&i);
        assert_eq!(out.state, State::Start);
        assert_eq!(out.transition.unwrap().reason, "take-off commanded");
        // Without the option, flipping the switch does nothing.
        let mut m = Mission::new(MissionConfig::default());
        i.serial_switch_on = false;
        m.step(&i);
        i.serial_switch_on = true;
        assert_eq!(m.step(&i).state, State::Idle);
    }

    #[test]
    fn a_tired_battery_refuses_the_takeoff_and_lands_from_tracking() {
        let c = cfg();
        let mut m = Mission::new(MissionConfig::default());
        let mut i = input(0.0, Some(c.landing_position()), false);
        i.battery_v = Some(10.6);
        i.command = Some(Command::Takeoff);
        assert_eq!(m.step(&i).refused.map(|r| r.reason), Some("battery too low for a take-off"));
        let mut m = Mission::new(MissionConfig { auto_approach_s: -1.0, ..c });
        let t0 = fly_to_tracking(&mut m);
        let mut i = input(t0 + 0.1, Some(c.tracking_position()), true);
        i.battery_v = Some(10.3);
        assert_eq!(m.step(&i).state, State::Tracking, "a dip under load is not enough");
        i.now_s += 1.1;
        let out = m.step(&i);
        assert_eq!(out.state, State::Approach);
        assert!(out.transition.unwrap().reason.starts_with("battery low (10.30 V)"));
    }

    #[test]
    fn validates_geometry() {
        assert!(MissionConfig { tracking_x_m: 3.0, ..MissionConfig::default() }.validate().is_err());
        assert!(MissionConfig { ramp_speed_mps: 0.0, ..MissionConfig::default() }.validate().is_err());
        assert!(MissionConfig::default().validate().is_ok());
    }
}
