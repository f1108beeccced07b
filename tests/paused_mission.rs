//! The daemon itself — device pollers, the AscTec link task over an in-process stream to
//! the autopilot emulator, the PixArt driver on the register-level emulator, the simulated
//! servos, the world and the control task — flying a whole mission under paused tokio
//! time: deterministic, and in a fraction of the mission's duration.

use irland::config::Config;
use irland::daemon::{self, Exit};
use irland::mission::State;

fn sim_config(scenario: &str, extra: &[&str]) -> Config {
    let mut overrides = vec![format!("sim.scenario={scenario}")];
    overrides.extend(extra.iter().map(|s| s.to_string()));
    Config::load(std::path::Path::new("config/sim.toml"), &overrides).unwrap()
}

async fn fly(cfg: Config) -> daemon::RunReport {
    daemon::run(cfg, std::future::pending()).await.unwrap()
}

#[tokio::test(start_paused = true)]
async fn the_daemon_flies_a_full_mission_under_paused_time() {
    let wall = std::time::Instant::now();
    let report = fly(sim_config("rotate-ccw", &[])).await;
    let wall_s = wall.elapsed().as_secs_f64();
    assert_eq!(report.exit, Exit::Landed, "{:?}", report.transitions);
    let states: Vec<State> = report.transitions.iter().map(|t| t.to).collect();
    assert_eq!(
        states,
        [State::Start, State::Departure, State::Tracking, State::Approach, State::Landing, State::Landed]
    );
    let (x, y) = report.touchdown_m.expect("touched down on the deck");
    assert!(x.hypot(y) < 0.08, "touchdown ({x:.3}, {y:.3}) m");
    let flight_s = report.transitions.last().unwrap().at_s;
    eprintln!("{flight_s:.1} s mission flown in {wall_s:.2} s of wall time");
    // The control task ran once per camera frame: 250 Hz over the mission.
    assert!(report.performance.frames as f64 > 200.0 * flight_s, "{} frames", report.performance.frames);
}

#[tokio::test(start_paused = true)]
async fn two_runs_of_the_daemon_are_identical() {
    let a = fly(sim_config("circle-cw", &["sim.seed=5"])).await;
    let b = fly(sim_config("circle-cw", &["sim.seed=5"])).await;
    assert_eq!(a.transitions, b.transitions, "same times, states and reasons");
    assert_eq!(a.touchdown_m, b.touchdown_m);
}

#[tokio::test(start_paused = true)]
async fn the_airborne_marker_is_kept_in_flight_and_stops_an_automatic_takeoff_after_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let state = format!("daemon.state_dir=\"{}\"", dir.path().display());
    let marker = dir.path().join(irland::daemon::marker::FILE);
    // A whole mission: the marker is set in the air and gone after the landing.
    let watch = {
        let marker = marker.clone();
        tokio::spawn(async move {
            let mut seen = false;
            for _ in 0..3000 {
                tokio::time::sleep(std::time::Duration::from_millis(10)).await;
                seen |= marker.exists();
            }
            seen
        })
    };
    let report = fly(sim_config("rotate-ccw", &[&state])).await;
    assert_eq!(report.exit, Exit::Landed);
    assert!(watch.await.unwrap(), "the marker existed during the flight");
    tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    assert!(!marker.exists(), "cleared after the landing");
    // Left behind by a run that died in the air: the next run does not take off by itself.
    std::fs::write(&marker, "airborne\n").unwrap();
    let report = fly(sim_config("rotate-ccw", &[&state, "daemon.max_run_s=4"])).await;
    assert_eq!(report.exit, Exit::Timeout);
    assert!(report.transitions.is_empty(), "{:?}", report.transitions);
}
