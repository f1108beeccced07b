//! The fault matrix of `docs/safety.md`, flown closed-loop in the simulator through the
//! real HAL code (PixArt driver on the register-level emulator, the AscTec codec and
//! command scheduler against the byte-level emulator). Every row passes only if the
//! world saw no motor stop and no thrust cut while the skids were clear of the deck, no
//! motors left running on the deck unannounced, and the row's documented outcome.

use irland::config::Config;
use irland::mission::State;
use irland::sim::flight::{run_flight, FlightOptions, FlightResult};
use irland::sim::quad::QuadParams;
use irland::sim::scenario::{GestureFirmwareScenario, Scenario};

/// Mission timeline of the built-in scenarios (seconds): departure 2.3–5.3, tracking
/// 5.4–15.4, approach 15.4–18.3, landing 18.3–20.4.
const IN_DEPARTURE_S: f64 = 3.5;
const IN_TRACKING_S: f64 = 9.0;
const IN_APPROACH_S: f64 = 16.5;
const IN_LANDING_S: f64 = 18.6;

fn scenario(name: &str, edit: impl FnOnce(&mut Scenario)) -> Scenario {
    let mut s = Scenario::built_in(name).expect("built in");
    edit(&mut s);
    s
}

fn fly(s: &Scenario, seed: u64) -> FlightResult {
    run_flight(s, &Config::default(), seed, FlightOptions { max_time_s: 60.0, ..FlightOptions::default() })
}

fn reasons(r: &FlightResult) -> Vec<String> {
    r.transitions.iter().map(|t| format!("{} → {}: {}", t.from, t.to, t.reason)).collect()
}

/// The pass condition every row shares.
fn assert_no_drop(r: &FlightResult) {
    assert!(r.safety.clean(), "no-drop rule broken: {:?}\n{:#?}", r.safety, reasons(r));
}

fn assert_landed(r: &FlightResult) {
    assert_no_drop(r);
    assert!(r.success, "{:?}\n{:#?}", r.failure, reasons(r));
}

fn assert_released(r: &FlightResult, why: &str) {
    assert_no_drop(r);
    let t = r.transitions.last().expect("transitions");
    assert_eq!(t.to, State::Manual, "{:#?}", reasons(r));
    assert!(t.reason.contains(why) && t.alarm, "{t:?}");
}

#[test]
fn restart_in_flight_takes_over_in_every_phase() {
    // A one-second gap (a watchdog restart) while the RC pilot holds the height: on the
    // circle the new process takes over whenever the pattern is still in view. Over the
    // gap the UAV drifts on at its last speed (0.35 m/s on the approach), so now and then
    // the pattern has left the still camera's view, and the new process rightly leaves the
    // vehicle to the pilot. The world's occlusion is held nominal: a new process that
    // starts while an LED is hidden has no track to pick a three-spot pose by (the rotate
    // case below); that is not the row under test.
    for (phase, at) in [
        ("departure", IN_DEPARTURE_S),
        ("tracking", IN_TRACKING_S),
        ("approach", IN_APPROACH_S),
        ("landing", IN_LANDING_S),
    ] {
        let s = scenario("circle-cw", |s| {
            s.faults.restart_at_s = at;
            s.world.rc_pilot_holds_hover = true;
            s.world.nominal.occlusion = true;
        });
        let mut taken_over = 0;
        for seed in 1..=8 {
            let r = fly(&s, seed);
            assert_eq!(r.restarts, 1);
            let resumed = r.transitions.iter().find(|t| t.at_s > at && t.from == State::Idle).expect("the new process");
            if resumed.reason.contains("taking over at tracking") {
                assert_landed(&r);
                taken_over += 1;
            } else {
                assert_released(&r, "pattern not in view: released to the RC pilot");
            }
        }
        assert!(taken_over >= 4, "restarted in {phase}: {taken_over} of 8 taken over");
    }
    // On the turning carrier the pattern turns out of the still camera's view during the
    // gap in most flights: the new process announces that the pilot keeps the vehicle.
    let s = scenario("rotate-ccw", |s| {
        s.faults.restart_at_s = IN_TRACKING_S;
        s.world.rc_pilot_holds_hover = true;
    });
    let mut released = 0;
    for seed in 1..=8 {
        let r = fly(&s, seed);
        assert_no_drop(&r);
        let resumed =
            r.transitions.iter().find(|t| t.at_s > IN_TRACKING_S && t.from == State::Idle).expect("the new process");
        if resumed.to == State::Manual {
            assert!(
                resumed.reason.contains("pattern not in view: released to the RC pilot") && resumed.alarm,
                "{resumed:?}"
            );
            released += 1;
        }
    }
    assert!(released >= 4, "{released} of 8 released");
}

#[test]
fn camera_brown_out_is_recovered_whatever_the_sensor_reads() {
    for fill in [0xFF, 0x00] {
        let s = scenario("circle-cw", |s| {
            s.faults.camera_brownout_at_s = IN_TRACKING_S;
            s.faults.camera_brownout_fill = fill;
        });
        // Found by the configuration read-back or after 0.5 s of empty or implausible
        // frames; the stack coasts or holds meanwhile.
        assert_landed(&fly(&s, 4));
    }
}

/// A blind spell in tracking over `seeds` flights, each in its own drawn world: every
/// flight ends safely (landed, or released to the pilot with an alarm, the no-drop rule
/// kept) and most recover. Returns the flights that landed.
fn blind_spell_ends_safely(s: &Scenario, seeds: std::ops::Range<u64>, min_landed: usize) -> Vec<FlightResult> {
    let flights: Vec<FlightResult> = seeds.map(|seed| fly(s, seed)).collect();
    for r in &flights {
        assert_no_drop(r);
        if !r.success {
            let t = r.transitions.last().expect("transitions");
            assert!(t.to == State::Manual && t.alarm, "seed {}: {:?}\n{:#?}", r.seed, r.failure, reasons(r));
        }
    }
    let landed: Vec<FlightResult> = flights.into_iter().filter(|r| r.success).collect();
    assert!(landed.len() >= min_landed, "{} landed", landed.len());
    landed
}

#[test]
fn a_stuck_camera_is_a_lost_pattern_held_until_it_moves_again() {
    let s = scenario("circle-cw", |s| {
        s.faults.camera_stuck_at_s = IN_TRACKING_S;
        s.faults.camera_stuck_s = 2.0;
    });
    // 55–66 % recover (100 flights, seeds 1 and 7): of 20, 6 or more but for 1 % of
    // worlds.
    for r in blind_spell_ends_safely(&s, 1..21, 6) {
        let lost = r.transitions.iter().find(|t| t.to == State::Lost).expect("lost");
        assert!(lost.at_s - IN_TRACKING_S < 1.0, "{lost:?}");
    }
}

#[test]
fn an_i2c_nack_storm_is_coasted_and_recovered() {
    let s = scenario("circle-cw", |s| {
        s.faults.i2c_nack_at_s = IN_TRACKING_S;
        s.faults.i2c_nack_s = 1.5;
    });
    for r in blind_spell_ends_safely(&s, 1..11, 7) {
        assert!(reasons(&r).iter().any(|t| t.contains("pattern reacquired")), "{:#?}", reasons(&r));
    }
}

#[test]
fn stale_servo_feedback_and_servo_power_loss_never_drop_the_vehicle() {
    for stale in [true, false] {
        let s = scenario("circle-cw", |s| {
            if stale {
                s.faults.servo_feedback_stale_at_s = IN_TRACKING_S;
            } else {
                s.faults.servo_power_off_at_s = IN_TRACKING_S;
            }
        });
        let r = fly(&s, 7);
        assert_no_drop(&r);
        // Either it lands, or the pattern leaves the frozen view and the pilot gets it.
        let last = r.transitions.last().expect("transitions");
        assert!(r.success || last.to == State::Manual, "{:?} {:#?}", r.failure, reasons(&r));
    }
}

#[test]
fn a_serial_unplug_falls_back_to_the_pilot_and_the_mission_continues_when_replugged() {
    let s = scenario("rotate-ccw", |s| {
        s.faults.serial_unplug_at_s = IN_TRACKING_S;
        s.faults.serial_unplug_s = 1.0;
        s.world.rc_pilot_holds_hover = true;
    });
    assert_landed(&fly(&s, 8));
}

#[test]
fn autopilot_emergency_height_mode_and_the_serial_switch_release_to_the_pilot() {
    let emergency = scenario("circle-cw", |s| s.faults.rc_link_lost_at_s = IN_TRACKING_S);
    assert_released(&fly(&emergency, 9), "autopilot emergency");
    let height = scenario("circle-cw", |s| s.faults.height_mode_at_s = IN_TRACKING_S);
    assert_released(&fly(&height, 9), "left attitude mode");
    let switch = scenario("circle-cw", |s| s.faults.rc_switch_off_at_s = IN_TRACKING_S);
    let r = fly(&switch, 9);
    assert_no_drop(&r);
    assert_eq!(r.transitions.last().map(|t| t.to), Some(State::Manual));
}

#[test]
fn a_critical_battery_lands_from_tracking() {
    let s = scenario("circle-cw", |s| s.world.battery_start = 0.06);
    let r = fly(&s, 10);
    assert_landed(&r);
    assert!(reasons(&r).iter().any(|t| t.contains("battery low")), "{:#?}", reasons(&r));
}

/// The take-off mass that hovers at `fraction` of the configured hover thrust.
fn mass_for(fraction: f64) -> f64 {
    let cfg = Config::default();
    QuadParams::mass_for_hover_stick(fraction * cfg.control.hover.initial, QuadParams::default().max_thrust_n)
}

#[test]
fn the_takeoff_finds_its_thrust_from_minus_25_to_plus_35_percent_of_the_configured_hover() {
    for fraction in [0.75, 0.85, 1.0, 1.15, 1.25, 1.35] {
        for (name, seed) in [("circle-cw", 11), ("rotate-ccw", 12)] {
            let s = scenario(name, |s| s.world.mass_kg = mass_for(fraction));
            assert_landed(&fly(&s, seed));
        }
    }
    // Heavier still: the first ceiling is not enough, the retry finds it.
    let s = scenario("circle-cw", |s| s.world.mass_kg = mass_for(1.45));
    for seed in 1..=3 {
        let r = fly(&s, seed);
        assert_landed(&r);
        assert!(reasons(&r).iter().any(|t| t.contains("trying up to 160 %")), "{:#?}", reasons(&r));
    }
}

#[test]
fn a_vehicle_that_lifts_only_in_ground_effect_lands_back() {
    // At 160 % of the configured hover the thrust lifts some of the drawn worlds off the
    // deck, but only the deck's ground effect holds them there: the climb stalls short of
    // the departure height. The rest barely lift or not at all. None leaves, none is
    // dropped, and they land back on the deck (one of six skids to its edge while the
    // thrust search pushes it about in its own downwash).
    let s = scenario("circle-cw", |s| s.world.mass_kg = mass_for(1.6));
    let (mut stalled, mut landed_back) = (0, 0);
    for seed in 1..=6 {
        let r = fly(&s, seed);
        assert_no_drop(&r);
        let reasons = reasons(&r);
        assert!(!reasons.iter().any(|t| t.contains("departure")), "{reasons:#?}");
        landed_back += usize::from(reasons.last().is_some_and(|t| t == "landing → landed: motors off on the deck"));
        stalled += usize::from(reasons.iter().any(|t| t.contains("no climb out of the deck's ground effect")));
    }
    assert!(landed_back >= 5, "{landed_back} of 6 landed back");
    assert!(stalled >= 1, "no climb stalled in ground effect");
}

#[test]
fn a_vehicle_too_heavy_to_lift_stops_its_motors_on_the_deck() {
    let s = scenario("circle-cw", |s| s.world.mass_kg = mass_for(1.85));
    let r = fly(&s, 13);
    assert_no_drop(&r);
    let t = r.transitions.iter().find(|t| t.reason.contains("no lift-off at 160 %")).expect("given up");
    assert!(t.to == State::Landing && t.alarm, "{:#?}", reasons(&r));
    assert_eq!(reasons(&r).last().map(String::as_str), Some("landing → landed: motors off on the deck"));
    assert!(r.contacts.is_empty(), "never left the deck");
    assert!(!r.success, "a take-off that never left is no mission");
}

#[test]
fn every_motor_gesture_firmware_starts_and_stops_the_motors() {
    for firmware in [
        GestureFirmwareScenario::Directional,
        GestureFirmwareScenario::ToggleLeft,
        GestureFirmwareScenario::ToggleRight,
        GestureFirmwareScenario::ToggleEither,
    ] {
        let s = scenario("rotate-ccw", |s| s.world.gesture_firmware = firmware);
        let r = fly(&s, 14);
        assert_landed(&r);
    }
}

#[test]
fn a_firmware_that_ignores_the_gesture_leaves_the_motors_off_and_says_so() {
    let s = scenario("rotate-ccw", |s| s.world.gesture_firmware = GestureFirmwareScenario::Disabled);
    let r = fly(&s, 15);
    assert_no_drop(&r);
    let t = r.transitions.iter().find(|t| t.to == State::Idle).expect("back to idle");
    assert!(t.reason.contains("motors did not start"), "{:#?}", reasons(&r));
}

#[test]
fn a_takeoff_command_is_accepted_whenever_the_pattern_is_in_view() {
    use irland::groundstation::ToControl;
    use irland::mission::Command;
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
    let mut refused = Vec::new();
    let flights = 100;
    for i in 0..flights {
        // Noisy frames with reflections and dropouts, a parked (static) start or a moving one.
        let s = scenario(irland::sim::scenario::BUILT_IN[i % 4], |s| {
            s.camera.pixel_noise_px = 0.5;
            s.camera.spurious_blob_rate = 0.05;
            s.camera.blob_dropout_rate = 0.01;
        });
        let at = rng.random_range(0.3..3.0);
        let takeoff = ToControl::Command { id: i as u64, command: Command::Takeoff };
        let opts = FlightOptions {
            max_time_s: 6.0,
            requests: vec![(at, takeoff)],
            commanded_takeoff: true,
            ..Default::default()
        };
        let r = run_flight(&s, &Config::default(), i as u64, opts);
        refused.extend(r.refusals.iter().copied());
        assert!(
            r.transitions.first().is_some_and(|t| t.to == State::Start && t.at_s - at < 0.01),
            "{:#?}",
            reasons(&r)
        );
    }
    assert!(refused.is_empty(), "{} of {flights} refused: {refused:?}", refused.len());
}

/// Without the pattern the hold keeps its height on the autopilot's height rate, even
/// on a hover estimate that is off: here its adaptation is all but off, so the estimate
/// stays near the lift-off thrust of a vehicle 15 % heavier than configured.
#[test]
fn a_blind_hold_keeps_its_height_on_the_autopilots_height_rate() {
    let s = scenario("circle-cw", |s| {
        s.world.mass_kg = mass_for(1.15);
        s.faults.camera_stall_at_s = IN_TRACKING_S;
        s.faults.camera_stall_s = 4.0;
    });
    let mut cfg = Config::default();
    cfg.control.hover.rate_per_m_s = 1.0;
    for seed in 1..5 {
        let moved = blind_hold_height_change_m(&s, &cfg, seed);
        assert!(moved < 0.5, "seed {seed}: the hold moved {moved:.2} m in height");
    }
}

/// Flies `s` (which must lose the pattern in flight) and returns how far the height
/// moved from where the hold began; the no-drop rule is checked on the way.
fn blind_hold_height_change_m(s: &Scenario, cfg: &Config, seed: u64) -> f64 {
    let opts = FlightOptions { max_time_s: 60.0, record: true, ..FlightOptions::default() };
    let r = run_flight(s, cfg, seed, opts);
    assert_no_drop(&r);
    let lost: Vec<_> = r.log.iter().filter(|l| l.state == "lost").collect();
    assert!(lost.len() > 100, "seed {seed}: the stall makes a hold");
    let start = lost[0].true_z_m;
    lost.iter().map(|l| (l.true_z_m - start).abs()).fold(0.0, f64::max)
}

/// A firmware that counts the height downwards (the protocol gives no sign) must not
/// turn the hold's height feedback around: its rate disagrees with the camera's, so the
/// hold goes without it.
#[test]
fn a_height_rate_counted_downwards_is_not_used_for_a_hold() {
    let s = scenario("circle-cw", |s| {
        s.world.height_counts_down = true;
        s.faults.camera_stall_at_s = IN_TRACKING_S;
        s.faults.camera_stall_s = 4.0;
    });
    for seed in 1..5 {
        let moved = blind_hold_height_change_m(&s, &Config::default(), seed);
        assert!(moved < 0.6, "seed {seed}: the hold moved {moved:.2} m in height");
    }
}

/// Eight circle-cw flights (seeds 1–8) with `cfg`, each given a minute.
fn circle_flights(cfg: &Config) -> impl Iterator<Item = FlightResult> + '_ {
    let s = scenario("circle-cw", |_| {});
    (1..=8).map(move |seed| run_flight(&s, cfg, seed, FlightOptions { max_time_s: 60.0, ..FlightOptions::default() }))
}

/// Landings that pause again and again (a 1.5 cm gate, so that the realistic world's
/// downwash trips it) still end on the deck, within the pause time, never dropping the
/// vehicle: a pause is only ever a held height above the touchdown.
#[test]
fn landings_that_pause_again_and_again_still_land_on_the_deck() {
    let mut cfg = Config::default();
    cfg.mission.landing_max_offset_m = 0.015;
    let mut paused_flights = 0;
    for r in circle_flights(&cfg) {
        let pauses = r.notices.iter().filter(|(_, n)| n.contains("descent paused")).count();
        // The last landing: a go-around (see the next test) begins a new one.
        let landing_s = r.transitions.iter().rev().find(|t| t.to == State::Landing).map(|t| t.at_s);
        let landed_s = r.transitions.iter().find(|t| t.to == State::Landed).map(|t| t.at_s);
        assert_landed(&r);
        let go_arounds = r.transitions.iter().filter(|t| t.reason.starts_with("go-around")).count();
        assert!(go_arounds <= cfg.mission.landing_go_arounds as usize, "{go_arounds} go-arounds");
        let took = landed_s.unwrap() - landing_s.unwrap();
        // An unpaused landing takes about 2 s (descent, touchdown, stepwise thrust cut);
        // the pauses add their time, and each restarts the descent where the UAV was,
        // which the deck's ground effect may have lifted by up to 8 cm while it waited
        // (a pause never holds higher than the one before).
        assert!(took < 4.5 + cfg.mission.landing_pause_max_s, "the landing took {took:.1} s");
        paused_flights += usize::from(pauses > 0);
    }
    assert!(paused_flights >= 6, "only {paused_flights} of 8 landings paused");
}

/// Landings that go around (a 2 cm gate, so that the realistic world's drift near the
/// deck trips it) climb back to W, use up no more go-arounds than allowed, and still end
/// on the deck without ever dropping the vehicle.
#[test]
fn landings_that_go_around_climb_away_and_land_again() {
    let mut cfg = Config::default();
    cfg.mission.landing_go_around_offset_m = 0.02;
    let mut went_around = 0;
    for r in circle_flights(&cfg) {
        assert_landed(&r);
        let arounds: Vec<_> = r.transitions.iter().filter(|t| t.reason.starts_with("go-around")).collect();
        assert!(arounds.len() <= cfg.mission.landing_go_arounds as usize, "{:#?}", reasons(&r));
        for t in &arounds {
            assert_eq!((t.from, t.to), (State::Landing, State::Approach));
            // The approach that follows reaches W again before the next landing.
            let next = r.transitions.iter().find(|n| n.at_s > t.at_s).expect("a transition after it");
            assert_eq!((next.to, next.reason.as_str()), (State::Landing, "waypoint W reached"));
        }
        went_around += usize::from(!arounds.is_empty());
    }
    assert!(went_around >= 4, "only {went_around} of 8 landings went around");
}
