//! Closed-loop flights in the simulated world: the built-in scenarios, determinism and
//! the failsafes.

use irland::config::Config;
use irland::groundstation::ToControl;
use irland::mission::State;
use irland::sim::flight::{run_flight, FlightOptions};
use irland::sim::montecarlo;
use irland::sim::scenario::{Scenario, BUILT_IN};

#[test]
fn every_built_in_scenario_lands_on_the_pad() {
    for name in BUILT_IN {
        let s = Scenario::built_in(name).unwrap();
        for seed in 1..=3 {
            let r = run_flight(&s, &Config::default(), seed, FlightOptions::default());
            assert!(r.success, "{name} seed {seed}: {:?}", r.failure);
            let t = r.touchdown.unwrap();
            // Inside the 20 × 20 cm landing area; the spread over 200 flights is measured
            // by `irland sim` (docs/simulation.md), not by three flights.
            assert!(t.offset_m.x.abs() < 0.10 && t.offset_m.y.abs() < 0.10, "{name}: touchdown {:?}", t.offset_m);
            assert!(t.vertical_speed_mps < 0.5);
            let states: Vec<State> = r.transitions.iter().map(|t| t.to).collect();
            assert_eq!(
                states,
                [State::Start, State::Departure, State::Tracking, State::Approach, State::Landing, State::Landed],
                "{name}"
            );
        }
    }
}

#[test]
fn the_same_seed_gives_the_same_summary() {
    let s = Scenario::built_in("rotate-ccw").unwrap();
    let run = || {
        let (summary, _) = montecarlo::run(&s, &Config::default(), 4, 99, &|_, _| {});
        let mut v = serde_json::to_value(&summary).unwrap();
        v.as_object_mut().unwrap().remove("wall_time_s");
        v
    };
    assert_eq!(run(), run());
}

#[test]
fn the_commanded_tilt_is_reported_per_phase_and_stays_within_the_safety_clamp() {
    let cfg = Config::default();
    let (summary, _) = montecarlo::run(&Scenario::built_in("circle-ccw").unwrap(), &cfg, 4, 5, &|_, _| {});
    let limit = cfg.safety.max_tilt_deg;
    for (phase, t) in &summary.commanded_tilt {
        assert!(t.samples > 100, "{phase}: {t:?}");
        assert!(t.max_abs.pitch_deg <= limit && t.max_abs.roll_deg <= limit, "{phase}: {t:?}");
        assert!(t.std.pitch_deg > 0.0 && t.std.roll_deg > 0.0, "{phase}: the controller works: {t:?}");
    }
    let json = serde_json::to_value(&summary).unwrap();
    assert!(json["commanded_tilt"]["tracking"]["std"]["roll_deg"].as_f64().is_some(), "in the JSON");
}

#[test]
fn a_camera_stall_in_tracking_is_coasted_held_and_recovered() {
    let s = stalled("circle-cw", 9.0, 1.5);
    let cfg = Config::default();
    let r = run_flight(&s, &cfg, 3, FlightOptions::default());
    let lost = r.transitions.iter().find(|t| t.to == State::Lost).expect("pattern lost during the stall");
    // The coast, after the last frame has gone stale (80 ms).
    let coast = cfg.mission.lost_coast_tracking_s;
    assert!(lost.at_s > 9.0 + coast && lost.at_s < 9.0 + coast + 0.2, "coasted {:.2} s first", lost.at_s - 9.0);
    assert!(
        r.transitions.iter().any(|t| t.from == State::Lost && t.reason == "pattern reacquired"),
        "{:?}",
        r.transitions
    );
    assert!(r.success, "{:?}", r.failure);
}

#[test]
fn a_carrier_turning_faster_than_the_uav_can_follow_is_lost_without_sinking_into_the_floor() {
    // At 90 °/s the tracking position moves at 2.4 m/s on a 1.5 m circle: more than the
    // 20° tilt limit can follow, so the UAV falls behind, banked and sinking, and loses
    // the pattern. The blind hold must stop that sink on the autopilot's height rate; a
    // hold allowed only 8 % over a hover estimate the banked chase had left low sank
    // into the floor within about a second in nearly every such flight.
    let mut s = Scenario::built_in("rotate-cw").unwrap();
    s.carrier.rate_dps = 90.0;
    let (_, results) = montecarlo::run(&s, &Config::default(), 16, 11, &|_, _| {});
    let mut lost = 0;
    for r in &results {
        let Some(lost_at_s) = r.transitions.iter().find(|t| t.to == State::Lost).map(|t| t.at_s) else {
            continue;
        };
        lost += 1;
        if let Some((_, reason)) = r.failure.as_ref().filter(|(_, reason)| reason.contains("ground")) {
            let held_s = r.sim_time_s - lost_at_s;
            assert!(held_s > 5.0, "flight {}: {reason} {held_s:.1} s after the pattern was lost", r.seed);
        }
    }
    assert!(lost >= 4, "only {lost} of 16 flights lost the pattern");
}

/// A built-in scenario whose camera delivers nothing for `for_s` from `at_s`.
fn stalled(name: &str, at_s: f64, for_s: f64) -> Scenario {
    let mut s = Scenario::built_in(name).unwrap();
    s.faults.camera_stall_at_s = at_s;
    s.faults.camera_stall_s = for_s;
    s
}

#[test]
fn a_camera_stall_in_the_landing_does_not_bring_the_lost_hold_down_onto_the_deck() {
    // One second without frames at 18.5 s, as the descent from W begins in most flights.
    // Carried on through the coast, the descent brought the lost hold that followed down
    // onto the deck in one flight of five.
    let (summary, results) = montecarlo::run(&stalled("circle-cw", 18.5, 1.0), &Config::default(), 24, 2, &|_, _| {});
    let on_deck = results
        .iter()
        .filter(|r| r.failure.as_ref().is_some_and(|(phase, reason)| phase == "lost" && reason.contains("deck")))
        .count();
    assert!(on_deck <= 1, "{on_deck} of 24 lost holds touched the deck: {:?}", summary.failures);
    assert!(summary.succeeded >= 20, "{} of 24 landed", summary.succeeded);
}

#[test]
fn a_blind_spell_in_the_last_centimetres_does_not_slide_the_uav_off_the_pad() {
    // No frames for 0.3 s at 19.2 s, on the rotating carrier: most flights are then in
    // the last 10 cm of the descent, which goes on blind. Flown on the motion filter's
    // prediction, one of 96 landed outside the area and the spread along y was 2.9 cm;
    // with only the trim sideways (and the deck's cushion allowed for) all land, 2.2 cm
    // and at most about 8 cm from the centre.
    let (summary, _) = montecarlo::run(&stalled("rotate-cw", 19.2, 0.3), &Config::default(), 96, 1, &|_, _| {});
    let t = &summary.touchdown;
    assert_eq!(summary.succeeded, 96, "{:?}", summary.failures);
    assert!(t.std.y_cm <= 2.7, "touchdown σy {:.2} cm", t.std.y_cm);
    assert!(t.max_radial_cm <= 9.0, "{:.1} cm from the pad centre", t.max_radial_cm);
}

#[test]
fn the_rc_switch_hands_control_back_to_the_pilot() {
    let mut s = Scenario::built_in("circle-ccw").unwrap();
    s.faults.rc_switch_off_at_s = 8.0;
    let r = run_flight(&s, &Config::default(), 4, FlightOptions::default());
    assert!(r.transitions.iter().any(|t| t.to == State::Manual));
    assert_eq!(r.failure.as_ref().map(|f| f.1.as_str()), Some("pilot took over (serial switch off)"));
    assert_eq!(r.final_command.unwrap().ctrl, 0, "no axis left under serial control");
}

#[test]
fn paper_mode_flies_the_same_world() {
    let s = Scenario::built_in("circle-cw").unwrap();
    let cfg = Config::paper_mode();
    let ok = (1..=4).filter(|&seed| run_flight(&s, &cfg, seed, FlightOptions::default()).success).count();
    assert!(ok >= 2, "paper mode landed {ok}/4");
}

/// A parameter change as the ground-station link hands it to the loop.
fn param(cfg: &Config, changes: &[(&'static str, f64)]) -> ToControl {
    let mut t = cfg.tunables().unwrap();
    for (name, value) in changes {
        t.set(name, *value).unwrap();
    }
    let (param, value) = *changes.last().unwrap();
    ToControl::Tunables { stack: Box::new(t.stack), param, value, note: format!("param {param} = {value}") }
}

#[test]
fn gains_set_in_flight_are_flown() {
    let s = Scenario::built_in("circle-cw").unwrap();
    let cfg = Config::default();
    let opts = |requests| FlightOptions { record: true, requests, ..Default::default() };
    let base = run_flight(&s, &cfg, 2, opts(Vec::new()));
    let zero = [("PID_XY_P", 0.0), ("PID_XY_I", 0.0), ("PID_XY_D", 0.0), ("PID_XY_DD", 0.0)];
    let tuned = run_flight(&s, &cfg, 2, opts(vec![(7.0, param(&cfg, &zero))]));
    let split = base.log.iter().position(|r| r.t_s >= 7.0).unwrap();
    let sticks =
        |log: &[irland::sim::flight::LogRow]| log.iter().map(|r| (r.pitch, r.roll, r.thrust)).collect::<Vec<_>>();
    assert_eq!(sticks(&base.log[..split]), sticks(&tuned.log[..split]), "identical before the change");
    assert_eq!(base.log[split].state, "tracking");
    // After the change the horizontal sticks no longer follow the position error.
    let differs = base.log[split..split + 250]
        .iter()
        .zip(&tuned.log[split..])
        .filter(|(a, b)| (a.pitch, a.roll) != (b.pitch, b.roll))
        .count();
    assert!(differs > 200, "only {differs} of 250 steps changed their sticks");
    let err = |log: &[irland::sim::flight::LogRow]| {
        let n = log.len() as f64;
        (log.iter().map(|r| (r.true_x_m - r.set_x_m).powi(2) + (r.true_y_m - r.set_y_m).powi(2)).sum::<f64>() / n)
            .sqrt()
    };
    let window = |log: &[irland::sim::flight::LogRow]| {
        log.iter().filter(|r| r.t_s >= 8.0 && r.t_s < 11.0 && r.set_x_m.is_finite()).cloned().collect::<Vec<_>>()
    };
    let (e_base, e_tuned) = (err(&window(&base.log)), err(&window(&tuned.log)));
    assert!(e_tuned > 2.0 * e_base, "horizontal RMS {:.1} cm → {:.1} cm", e_base * 100.0, e_tuned * 100.0);
}

#[test]
fn safety_and_pan_tilt_limits_set_in_flight_take_effect() {
    let s = Scenario::built_in("circle-ccw").unwrap();
    let mut cfg = Config::default();
    let t = 7.0;
    let mut stack = cfg.stack();
    stack.safety.max_tilt_deg = 2.0;
    stack.pan_tilt.pan_limit_deg = 3.0;
    let request = ToControl::Tunables { stack: Box::new(stack), param: "none", value: 0.0, note: "limits".into() };
    cfg.mission.auto_approach_s = -1.0;
    let r = run_flight(
        &s,
        &cfg,
        3,
        FlightOptions { record: true, max_time_s: 12.0, requests: vec![(t, request)], ..Default::default() },
    );
    let after: Vec<_> = r.log.iter().filter(|row| row.t_s > t + 0.5).collect();
    assert!(!after.is_empty());
    // 2° of tilt is 80 stick units.
    assert!(after.iter().all(|row| row.pitch.abs() <= 80 && row.roll.abs() <= 80), "tilt limit applied");
    let before: Vec<_> = r.log.iter().filter(|row| row.t_s > 5.0 && row.t_s < t).collect();
    assert!(before.iter().any(|row| row.pitch.abs() > 80 || row.roll.abs() > 80), "the limit is binding");
    assert!(after.iter().all(|row| row.pan_rad.abs() <= 3.5f64.to_radians()), "pan limit applied");
}
