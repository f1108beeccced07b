//! Closed-loop flights in the simulated world: the built-in scenarios, determinism and
//! the failsafes.

use irland::config::Config;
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
            assert!(t.offset_m.norm() < 0.08, "{name}: touchdown {:?}", t.offset_m);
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
fn a_camera_stall_in_tracking_is_coasted_held_and_recovered() {
    let mut s = Scenario::built_in("circle-cw").unwrap();
    s.faults.camera_stall_at_s = 9.0;
    s.faults.camera_stall_s = 1.5;
    let r = run_flight(&s, &Config::default(), 3, FlightOptions::default());
    let lost = r.transitions.iter().find(|t| t.to == State::Lost).expect("pattern lost during the stall");
    assert!(lost.at_s > 9.3 && lost.at_s < 9.6, "coasted {:.2} s first", lost.at_s - 9.0);
    assert!(
        r.transitions.iter().any(|t| t.from == State::Lost && t.reason == "pattern reacquired"),
        "{:?}",
        r.transitions
    );
    assert!(r.success, "{:?}", r.failure);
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
    let mut cfg = Config::default();
    cfg.estimator.method = irland::estimate::Method::Paper;
    cfg.control = irland::control::ControlConfig::paper();
    let ok = (1..=4).filter(|&seed| run_flight(&s, &cfg, seed, FlightOptions::default()).success).count();
    assert!(ok >= 2, "paper mode landed {ok}/4");
}
