//! The `irland` binary as users run it: the main job, signals, the recorder after
//! `kill -9`, bad configs, `estimate` and `check-config`, and the systemd unit.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Real-time missions take one guard each: several simulated worlds flying at once on a
/// small machine starve each other's 1 kHz physics and 250 Hz control threads.
static REAL_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn real_time() -> std::sync::MutexGuard<'static, ()> {
    REAL_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

fn irland() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_irland"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn signal(pid: u32, sig: &str) {
    let ok = Command::new("kill").args([sig, &pid.to_string()]).status().unwrap().success();
    assert!(ok, "kill {sig} {pid}");
}

/// Starts the simulated daemon and returns it once the mission reaches `state`.
fn run_until(state: &str, extra: &[&str]) -> (std::process::Child, Vec<String>) {
    let mut child = irland()
        .args(["run", "--config", "config/sim.toml"])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let deadline = Instant::now() + Duration::from_secs(40);
    let mut lines = Vec::new();
    while Instant::now() < deadline {
        if let Ok(line) = rx.recv_timeout(Duration::from_millis(100)) {
            let reached = line.contains(&format!("→ {state}"));
            lines.push(line);
            if reached {
                return (child, lines);
            }
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    panic!("never reached {state}: {lines:#?}");
}

#[test]
fn the_main_job_flies_a_mission_and_prints_the_touchdown_error() {
    let _guard = real_time();
    let out = irland().args(["run", "--config", "config/sim.toml"]).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    for state in ["start", "departure", "tracking", "approach", "landing", "landed"] {
        assert!(stderr.contains(&format!("→ {state}")), "no transition to {state}:\n{stderr}");
    }
    assert!(stdout.contains("landed: touchdown error x"), "{stdout}");
}

#[test]
fn sigterm_in_flight_runs_the_safe_sequence_and_exits_zero_within_five_seconds() {
    let _guard = real_time();
    let (mut child, _) = run_until("tracking", &[]);
    let t0 = Instant::now();
    signal(child.id(), "-TERM");
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(5), "still running 5 s after SIGTERM");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status:?}");
    let mut stdout = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut stdout).unwrap();
    assert!(stdout.contains("stopped in state tracking"), "{stdout}");
}

#[test]
fn the_recorder_survives_kill_dash_nine() {
    let _guard = real_time();
    let dir = tempfile::tempdir().unwrap();
    let set = format!("record.dir=\"{}\"", dir.path().display());
    let (mut child, _) = run_until("departure", &["--set", &set]);
    std::thread::sleep(Duration::from_millis(1500));
    signal(child.id(), "-KILL");
    let status = child.wait().unwrap();
    assert!(!status.success());
    let run = std::fs::read_dir(dir.path()).unwrap().next().unwrap().unwrap().path();
    let flight = std::fs::read_to_string(run.join("flight.csv")).unwrap();
    let rows = flight.lines().count() - 1;
    // ≥ 2.5 s of flight at 250 Hz minus at most 100 ms unflushed.
    assert!(rows > 500, "{rows} rows");
    let mut reader = csv::Reader::from_reader(flight.as_bytes());
    let parsed: Vec<Result<irland::record::FlightRecord, _>> = reader.deserialize().collect();
    let complete = parsed.iter().filter(|r| r.is_ok()).count();
    assert!(complete + 1 >= rows, "only the last line may be torn: {complete} of {rows} parse");
    let frames = std::fs::read_to_string(run.join("frames.csv")).unwrap();
    let lines: Vec<&str> = frames.lines().skip(1).collect();
    let parsed = lines.iter().filter(|l| irland::record::frames::parse_line(l).is_ok()).count();
    assert!(parsed + 1 >= lines.len() && parsed > 300, "{parsed} of {} frame rows parse", lines.len());
    // The frames replay: `irland estimate` reads the recording.
    let out = irland().args(["estimate", "--input"]).arg(run.join("frames.csv")).output().unwrap();
    let valid = String::from_utf8_lossy(&out.stdout).lines().filter(|l| l.split(',').nth(1) == Some("1")).count();
    assert!(valid > 300, "{valid} valid poses from the recording");
}

fn check_config_fails(toml: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    std::fs::write(&p, toml).unwrap();
    let out = irland().arg("check-config").arg(&p).output().unwrap();
    assert!(!out.status.success());
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn bad_configs_name_file_key_and_line() {
    let e = check_config_fails("[camera]\nbackend = \"sim\"\nrate = 250\n");
    assert!(e.contains("bad.toml") && e.contains("rate") && e.contains("line 3"), "{e}");
    let e = check_config_fails("[mission]\nauto_takeoff = 1\n");
    assert!(e.contains("bad.toml") && e.contains("line 2") && e.contains("auto_takeoff"), "{e}");
    let e = check_config_fails("[safety]\nmax_tilt_deg = 80.0\n");
    assert!(e.contains("bad.toml:2") && e.contains("safety.max_tilt_deg"), "{e}");
    let e = check_config_fails("[control.xy]\nkp = -3.0\nki = 0.1\nkd = 1.0\ni_limit = 1.0\nout_limit = 3.0\n");
    assert!(e.contains("control.xy"), "{e}");
}

#[test]
fn bad_ground_station_settings_stop_the_start_with_the_reason() {
    let e = check_config_fails("[groundstation]\nconnect = \"tcp:1.2.3.4:5760\"\n");
    assert!(e.contains("groundstation.connect") && e.contains("unknown transport 'tcp'"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("params.toml");
    std::fs::write(&params, "PID_XY_P = 300\n").unwrap();
    let e = check_config_fails(&format!("[groundstation]\nparam_file = \"{}\"\n", params.display()));
    assert!(e.contains("groundstation.param_file") && e.contains("PID_XY_P = 300 is outside 0..30"), "{e}");
    let key = dir.path().join("absent.key");
    let out = irland()
        .args(["run", "--config", "config/sim.toml"])
        .args(["--set", "groundstation.connect=udpout:127.0.0.1:14550"])
        .args(["--set", &format!("groundstation.key_file={}", key.display())])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && e.contains("cannot read the signing key file"), "{e}");
}

#[test]
fn a_missing_device_stops_the_start_before_any_device_opens() {
    let dir = tempfile::tempdir().unwrap();
    let chan = dir.path().join("pwmchip0/pwm0");
    std::fs::create_dir_all(&chan).unwrap();
    std::fs::create_dir_all(dir.path().join("pwmchip0/pwm1")).unwrap();
    for f in ["period", "duty_cycle", "enable"] {
        std::fs::write(chan.join(f), "0").unwrap();
    }
    let root = format!("servos.sysfs_root=\"{}\"", dir.path().display());
    let out = irland()
        .args(["run", "--config", "config/sim.toml"])
        .args(["--set", "servos.backend=\"sysfs\"", "--set", &root])
        .args(["--set", "camera.backend=\"pixart\"", "--set", "camera.i2c_path=\"/dev/i2c-nonexistent\""])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(e.contains("/dev/i2c-nonexistent does not exist"), "{e}");
    assert_eq!(std::fs::read_to_string(chan.join("period")).unwrap(), "0", "the servos were not touched");
}

#[test]
fn estimate_reports_malformed_lines_and_writes_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.csv");
    let good = std::fs::read_to_string("tests/data/frames.csv").unwrap();
    let mut text: Vec<&str> = good.lines().take(6).collect();
    text.insert(3, "0.5,1,2,3");
    text.insert(4, "0.6,400,900,3,620,382,3,510,300,3,512,420,2");
    std::fs::write(&input, text.join("\n")).unwrap();
    let output = dir.path().join("out.csv");
    let out = irland().args(["estimate", "--input"]).arg(&input).arg("--output").arg(&output).output().unwrap();
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("in.csv:4: expected 13 or 17 columns"), "{e}");
    assert!(e.contains("in.csv:5: slot 1"), "{e}");
    let written = std::fs::read_to_string(&output).unwrap();
    assert_eq!(written.lines().next(), Some("t_s,valid,x_m,y_m,z_m,yaw_rad,confidence"));
    assert_eq!(written.lines().count(), 1 + 5, "header plus the five good frames");
    for method in ["refined", "paper"] {
        let out =
            irland().args(["estimate", "--input", "tests/data/frames.csv", "--estimator", method]).output().unwrap();
        assert!(out.status.success());
        let valid = String::from_utf8_lossy(&out.stdout).lines().filter(|l| l.split(',').nth(1) == Some("1")).count();
        assert!(valid > 300, "{method}: {valid} valid");
    }
}

#[test]
fn estimate_help_says_what_valid_and_confidence_mean() {
    for flag in ["-h", "--help"] {
        let out = irland().args(["estimate", flag]).output().unwrap();
        assert!(out.status.success());
        let help = String::from_utf8_lossy(&out.stdout);
        assert!(help.contains("Output columns: t_s,valid,x_m,y_m,z_m,yaw_rad,confidence"), "{help}");
        assert!(help.contains("valid       1 when the frame gave a pose"), "{help}");
        assert!(help.contains("confidence  the paper's score"), "{help}");
    }
}

#[test]
fn shipped_configs_are_valid() {
    for f in ["config/sim.toml", "config/irland.toml"] {
        let out = irland().args(["check-config", f]).output().unwrap();
        assert!(out.status.success(), "{f}: {}", String::from_utf8_lossy(&out.stderr));
    }
    for dir in ["config/scenarios", "config/worlds"] {
        for s in std::fs::read_dir(dir).unwrap() {
            let p = s.unwrap().path();
            irland::sim::scenario::Scenario::load(p.to_str().unwrap()).unwrap();
        }
    }
}

#[test]
fn the_systemd_unit_verifies_and_is_hardened() {
    if Command::new("systemd-analyze").arg("--version").output().is_err() {
        panic!("systemd-analyze is required (Debian package systemd; .ci/run installs it)");
    }
    let dir = tempfile::tempdir().unwrap();
    let unit = std::fs::read_to_string("systemd/irland.service").unwrap();
    let bin = Path::new(env!("CARGO_BIN_EXE_irland"));
    let unit = unit.replace("/usr/bin/irland", bin.to_str().unwrap());
    let p = dir.path().join("irland.service");
    std::fs::write(&p, unit).unwrap();
    let out = Command::new("systemd-analyze").arg("verify").arg(&p).output().unwrap();
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && msg.trim().is_empty(), "{msg}");
    let out = Command::new("systemd-analyze").args(["security", "--offline=yes"]).arg(&p).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let score: f64 = text
        .lines()
        .find_map(|l| l.split("exposure level for irland.service:").nth(1))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no exposure score in {text}"));
    assert!(score <= 2.0, "exposure {score}");
}

#[test]
fn sim_flies_the_stack_configuration_it_is_given_and_names_a_bad_key() {
    let dir = tempfile::tempdir().unwrap();
    let sim = |args: &[&str]| {
        let json = dir.path().join("summary.json");
        let out = irland().args(["sim", "--flights", "2", "--json"]).arg(&json).args(args).output().unwrap();
        let summary = std::fs::read_to_string(&json).unwrap_or_default();
        let _ = std::fs::remove_file(&json);
        (out.status.success(), summary, String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let (ok, summary, _) = sim(&[]);
    assert!(ok && summary.contains("\"feed_forward\": true"), "{summary}");

    // The pure-feedback controllers, from a file and from --set.
    let file = dir.path().join("stack.toml");
    std::fs::write(&file, "[control]\nfeed_forward = false\n").unwrap();
    let (ok, summary, err) = sim(&["--config", file.to_str().unwrap()]);
    assert!(ok && summary.contains("\"feed_forward\": false"), "{err}{summary}");
    let (ok, summary, err) = sim(&["--set", "control.feed_forward=false"]);
    assert!(ok && summary.contains("\"feed_forward\": false"), "{err}{summary}");
    // Paper mode first, then the override on top of it.
    let (ok, summary, err) = sim(&["--estimator", "paper", "--set", "control.feed_forward=true"]);
    assert!(
        ok && summary.contains("\"feed_forward\": true") && summary.contains("\"estimator\": \"paper\""),
        "{err}{summary}"
    );

    // A bad value is refused by its key, with the file's line where the file wrote it.
    let (ok, summary, err) = sim(&["--set", "control.landing_xy_gain=9"]);
    assert!(!ok && summary.is_empty() && err.contains("control.landing_xy_gain"), "{err}");
    std::fs::write(&file, "[control]\nlanding_xy_gain = 9\n").unwrap();
    let (ok, _, err) = sim(&["--config", file.to_str().unwrap()]);
    assert!(!ok && err.contains("stack.toml:2: control.landing_xy_gain"), "{err}");
    let (ok, _, err) = sim(&["--config", "no/such/file.toml"]);
    assert!(!ok && err.contains("no/such/file.toml"), "{err}");
}

/// One simulated flight's CSV log, in a folder that lives as long as the handle.
fn one_simulated_flight_log() -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let out = irland().args(["sim", "--flights", "1", "--log-dir"]).arg(dir.path()).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let log = dir.path().join("flight-0000.csv");
    (dir, log)
}

#[test]
fn sim_log_holds_truth_estimate_and_filter_per_frame() {
    let (_dir, log) = one_simulated_flight_log();
    let text = std::fs::read_to_string(&log).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
    let (state, true_y, filt_y, spots) = (col("state"), col("true_y_m"), col("filt_y_m"), col("est_spots"));
    let tracking: Vec<Vec<&str>> =
        text.lines().skip(1).map(|l| l.split(',').collect::<Vec<_>>()).filter(|r| r[state] == "tracking").collect();
    assert!(tracking.len() > 1000, "{} tracking rows", tracking.len());
    for row in &tracking {
        let miss_m = row[filt_y].parse::<f64>().unwrap() - row[true_y].parse::<f64>().unwrap();
        assert!(miss_m.abs() < 0.3, "the filter's y is {miss_m} m off the truth");
        assert!(["0", "3", "4"].contains(&row[spots]), "spots {}", row[spots]);
    }
}

#[test]
fn plot_draws_the_figure_from_a_simulated_and_a_recorded_log() {
    let (dir, log) = one_simulated_flight_log();
    for name in ["fig.svg", "fig.png"] {
        let target = dir.path().join(name);
        let out = irland().args(["plot", "--log"]).arg(&log).arg("--output").arg(&target).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let bytes = std::fs::read(&target).unwrap();
        assert!(bytes.len() > 10_000, "{name}: {} bytes", bytes.len());
        if name.ends_with("png") {
            assert_eq!(&bytes[1..4], b"PNG");
        } else {
            assert!(String::from_utf8_lossy(&bytes).contains("<svg"));
        }
    }
    let out = irland().args(["plot", "--log"]).arg(&log).args(["--output", "fig.pdf"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains(".svg or .png"));
}

#[test]
fn doctor_on_a_machine_without_the_devices_names_every_problem_and_fails() {
    let root = tempfile::tempdir().unwrap();
    let out = irland().args(["doctor", "--config", "config/irland.toml", "--root"]).arg(root.path()).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{text}");
    for path in ["/dev/i2c-1", "pwmchip0", "/dev/ttyAMA0", "/var/lib/irland"] {
        assert!(text.contains(path), "{path} named: {text}");
    }
    assert!(text.lines().filter(|l| l.starts_with("PROBLEM")).count() >= 8, "{text}");
    assert!(!text.contains("ok "), "nothing passes on an empty root: {text}");
    let bad = irland().args(["doctor", "--config", "no-such.toml"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn doctor_passes_a_prepared_board_and_finds_the_autopilot_on_its_port() {
    use irland_hal::asctec::emulator::{serve, EmulatorConfig, EmulatorCore};
    use std::os::unix::fs::PermissionsExt;
    let root = tempfile::tempdir().unwrap();
    let r = root.path();
    let mkfile = |p: &str, text: &str| {
        let p = r.join(p.trim_start_matches('/'));
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(&p, text).unwrap();
        p
    };
    // The autopilot emulator behind a pseudo-terminal, the port named through the root.
    let (mut master, slave) = tokio_serial::SerialStream::pair().unwrap();
    let slave_path = tokio_serial::SerialPort::name(&slave).unwrap();
    drop(slave);
    let core = std::sync::Arc::new(std::sync::Mutex::new(EmulatorCore::new(EmulatorConfig::default(), 1)));
    tokio::spawn(async move {
        // Reads fail while nobody has the slave open: keep the master (and the pty) alive.
        loop {
            let _ = serve(&mut master, core.clone(), tokio::time::Instant::now()).await;
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    });
    std::fs::create_dir_all(r.join("dev")).unwrap();
    std::os::unix::fs::symlink(&slave_path, r.join("dev/ttyAMA0")).unwrap();
    assert!(r.join("dev/ttyAMA0").exists(), "{slave_path}");
    mkfile("/sys/class/pwm/pwmchip0/npwm", "2\n");
    mkfile("/sys/class/pwm/pwmchip0/export", "");
    mkfile("/etc/passwd", "root:x:0:0::/root:/bin/sh\nirland:x:998:998::/nonexistent:/usr/sbin/nologin\n");
    mkfile("/etc/group", "dialout:x:20:irland\ngpio:x:997:irland\ni2c:x:996:pi,irland\n");
    mkfile("/etc/systemd/system/irland.service", "[Unit]\n");
    mkfile("/etc/systemd/system/multi-user.target.wants/irland.service", "[Unit]\n");
    std::fs::create_dir_all(r.join("var/lib/irland")).unwrap();
    let key = mkfile("/etc/irland/mavlink.key", &"ab".repeat(32));
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o640)).unwrap();
    let cfg = r.join("irland.toml");
    // The shipped config without the I²C devices (no bus on this machine), with the key.
    let shipped = std::fs::read_to_string("config/irland.toml").unwrap();
    let text = shipped
        .replace("backend = \"pixart\"", "backend = \"sim\"")
        .replace("feedback = \"ads1115\"", "feedback = \"model\"")
        .replace("# key_file = \"/etc/irland/mavlink.key\"", "key_file = \"/etc/irland/mavlink.key\"");
    std::fs::write(&cfg, text).unwrap();
    let run = |cfg: &std::path::Path| {
        let out = irland().arg("doctor").arg("--config").arg(cfg).arg("--root").arg(r).output().unwrap();
        (out.status.code(), String::from_utf8_lossy(&out.stdout).to_string())
    };
    // The emulator task keeps answering while this thread waits for the child.
    let (code, text) = tokio::task::block_in_place(|| run(&cfg));
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("ok       autopilot answers a poll at 57600 baud"), "{text}");
    assert!(text.contains("ok       irland in group gpio"), "{text}");
    // A world-readable key and a missing group membership are named with their fix.
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
    mkfile("/etc/group", "dialout:x:20:\ngpio:x:997:irland\n");
    let (code, text) = tokio::task::block_in_place(|| run(&cfg));
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("sudo chmod 0640 /etc/irland/mavlink.key"), "{text}");
    assert!(text.contains("sudo usermod -aG dialout irland"), "{text}");
}

#[test]
fn check_axes_takes_answers_from_a_file_and_writes_the_flags_they_imply() {
    let _guard = real_time();
    let dir = tempfile::tempdir().unwrap();
    let answers = dir.path().join("answers.txt");
    // Everything the other way: the camera turned right and up, the rear and the right
    // motors sped up, and the faster yaw pair is the counter-clockwise one.
    std::fs::write(&answers, "right\nup\nprops off\nrear\nright\nleft-right\nfront-rear\n").unwrap();
    let snippet = dir.path().join("axes.toml");
    let check_axes = |skip: &[&str]| {
        let mut c = irland();
        c.args(["check-axes", "--config", "config/sim.toml", "--step-s", "0.2"]);
        for part in skip {
            c.args(["--skip", part]);
        }
        c.arg("--answers").arg(&answers).arg("--output").arg(&snippet).output().unwrap()
    };
    let out = check_axes(&["imu"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("motors ON"), "the motors ran for the stick steps: {stdout}");
    let text = std::fs::read_to_string(&snippet).unwrap();
    let cfg = irland::config::Config::parse(&text, "axes.toml", &[]).unwrap();
    assert!(cfg.servos.pan.reversed && cfg.servos.tilt.reversed, "{text}");
    let s = cfg.control.sticks;
    assert!(s.invert_pitch && s.invert_roll && s.invert_yaw, "{text}");
    assert!(!text.contains("invert_imu"), "the skipped IMU part writes nothing: {text}");

    // Input that runs out is a stop, not a guess, and writes no snippet.
    std::fs::write(&answers, "left\n").unwrap();
    std::fs::remove_file(&snippet).unwrap();
    let out = check_axes(&["imu", "sticks"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("end of input"));
    assert!(!snippet.exists());
}
