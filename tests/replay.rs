//! `irland replay`: a run recorded by the daemon (flown under paused time) re-flies
//! through the control loop with identical commands; a changed setting or an injected
//! ground-station request shows where the commands part; unreadable runs exit 2.

use std::path::{Path, PathBuf};
use std::process::Command;

use irland::config::Config;
use irland::record::replay::{replay, replay_config};

fn irland() -> Command {
    Command::new(env!("CARGO_BIN_EXE_irland"))
}

/// Flies `config/sim.toml` under paused time with the recorder on; returns the run folder.
fn record(root: &Path, scenario: &str) -> PathBuf {
    let overrides = [format!("sim.scenario={scenario}"), format!("record.dir={:?}", root.display().to_string())];
    let cfg = Config::load(Path::new("config/sim.toml"), &overrides).unwrap();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().start_paused(true).build().unwrap();
    let report = rt.block_on(irland::daemon::run(cfg, std::future::pending())).unwrap();
    assert_eq!(report.exit, irland::daemon::Exit::Landed);
    report.record_dir.unwrap()
}

#[test]
fn a_recorded_run_replays_identically_and_a_changed_gain_diverges() {
    let root = tempfile::tempdir().unwrap();
    let run = record(root.path(), "circle-ccw");
    let same = replay(&run, &replay_config(&run, None, &[]).unwrap()).unwrap();
    assert!(same.identical, "{:?}", same.first_divergence);
    let rows = std::fs::read_to_string(run.join("flight.csv")).unwrap().lines().count() as u64 - 1;
    assert_eq!(same.steps, rows, "every recorded step re-flown");
    assert!(same.flight_s > 10.0);

    let changed = replay(&run, &replay_config(&run, None, &["control.xy.kp=2.0".into()]).unwrap()).unwrap();
    assert!(!changed.identical);
    let d = changed.first_divergence.as_ref().unwrap();
    assert!(["start", "departure"].contains(&d.state.as_str()), "diverges once position control starts: {d:?}");
    assert!(changed.pitch.max_abs > 0 && changed.roll.max_abs > 0 && changed.pitch.rms > 0.0, "{changed:?}");

    // The same through the command line, with its exit codes.
    let out = irland().args(["replay", "--log"]).arg(&run).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{text}");
    assert!(text.contains("identical") && text.contains(&format!("{rows} steps")), "{text}");
    let json = root.path().join("r.json");
    let out = irland()
        .args(["replay", "--log"])
        .arg(&run)
        .args(["--set", "control.xy.kp=2.0", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(text.contains("first divergence") && text.contains("pitch"), "{text}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["identical"], false);
    assert!(v["roll"]["max_abs"].as_i64().unwrap() > 0);

    // A parameter change and a command written into the log are applied on replay, at
    // their step and not before.
    let inputs = std::fs::read_to_string(run.join("inputs.csv")).unwrap();
    let mut reader = csv::Reader::from_reader(inputs.as_bytes());
    let mut rows: Vec<irland::record::inputs::InputRecord> = reader.deserialize().map(Result::unwrap).collect();
    let at = rows.iter().position(|r| r.now_s >= 8.0).unwrap();
    rows[at].requests = "param:PID_XY_P=2;cmd:1:hold".into();
    let mut w = csv::Writer::from_path(run.join("inputs.csv")).unwrap();
    for r in &rows {
        w.serialize(r).unwrap();
    }
    w.flush().unwrap();
    let injected = replay(&run, &replay_config(&run, None, &[]).unwrap()).unwrap();
    let d = injected.first_divergence.expect("the injected change is flown");
    assert!(d.step as usize >= at, "diverged at {} before the change at {at}", d.step);
}

#[test]
fn unreadable_runs_exit_two_with_the_reason() {
    let root = tempfile::tempdir().unwrap();
    let code = |dir: &Path| {
        let out = irland().args(["replay", "--log"]).arg(dir).output().unwrap();
        (out.status.code(), String::from_utf8_lossy(&out.stderr).to_string())
    };
    let (c, e) = code(&root.path().join("nothing-here"));
    assert_eq!(c, Some(2));
    assert!(e.contains("not a run folder"), "{e}");

    // A folder from before replay: flight.csv and frames.csv, no inputs.csv.
    let old = root.path().join("run-old");
    std::fs::create_dir_all(&old).unwrap();
    std::fs::write(old.join("flight.csv"), "t_s,state,frame_t_s\n0.0,idle,0.0\n").unwrap();
    std::fs::write(old.join("config.toml"), "").unwrap();
    let (c, e) = code(&old);
    assert_eq!(c, Some(2));
    assert!(e.contains("no inputs.csv"), "{e}");

    // A damaged row in the middle is named; only a torn last row is forgiven.
    let run = record(root.path(), "rotate-cw");
    let inputs = std::fs::read_to_string(run.join("inputs.csv")).unwrap();
    let mut lines: Vec<String> = inputs.lines().map(str::to_string).collect();
    lines[10] = lines[10].replacen(",frame,", ",blurry,", 1);
    std::fs::write(run.join("inputs.csv"), lines.join("\n") + "\n").unwrap();
    let (c, e) = code(&run);
    assert_eq!(c, Some(2));
    assert!(e.contains("inputs.csv") && e.contains("blurry"), "{e}");
    lines[10] = inputs.lines().nth(10).unwrap().to_string();
    let last = lines.len() - 1;
    let half = lines[last].len() / 2;
    lines[last].truncate(half);
    std::fs::write(run.join("inputs.csv"), lines.join("\n")).unwrap();
    assert_eq!(code(&run).0, Some(0), "a torn last row is dropped");
}
