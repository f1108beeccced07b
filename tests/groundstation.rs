//! The ground-station link end to end: the simulated daemon in real time on loopback,
//! driven by the crate's own client and by pymavlink, an independent implementation.

use std::path::Path;
use std::time::Duration;

use irland::config::Config;
use irland::daemon::{self, Exit};
use irland::groundstation::client::GcsClient;
use irland::groundstation::params::PARAMS;
use irland::groundstation::signing::SigningKey;
use irland::groundstation::telemetry::state_of_custom_mode;
use irland::groundstation::vehicle::FORCE_DISARM;
use irland::groundstation::Encoder;
use irland::mission::State;
use mavlink::dialects::common::*;

/// One real-time mission at a time: simulated worlds flying at once starve each other.
static REAL_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn sim_config(port: u16, extra: &[String]) -> Config {
    let mut overrides = vec![
        "mission.auto_takeoff=false".to_string(),
        "mission.auto_approach_s=-1".to_string(),
        format!("groundstation.connect=\"udpout:127.0.0.1:{port}\""),
    ];
    overrides.extend_from_slice(extra);
    Config::load(&Path::new(ROOT).join("config/sim.toml"), &overrides).unwrap()
}

/// A client listening on a free loopback port, as QGroundControl listens on 14550.
async fn listening_client(key: Option<&SigningKey>) -> (GcsClient, u16) {
    let c = GcsClient::connect("udpin:127.0.0.1:0", key).await.unwrap();
    let port = c.local_addr().unwrap().port();
    (c, port)
}

async fn wait_state(c: &mut GcsClient, state: State, timeout_s: u64) {
    let got = c
        .wait_for(Duration::from_secs(timeout_s), |(_, _, m)| match m {
            MavMessage::HEARTBEAT(hb) if hb.mavtype == MavType::MAV_TYPE_QUADROTOR => {
                (state_of_custom_mode(hb.custom_mode) == Some(state)).then_some(())
            }
            _ => None,
        })
        .await
        .unwrap();
    assert!(got.is_some(), "never reached {state}; texts {:?}", c.texts);
}

/// Waits for the vehicle's heartbeat and for its first position: the control loop runs
/// and sees the pattern, so a take-off can be accepted.
async fn wait_ready(c: &mut GcsClient) {
    c.wait_vehicle(Duration::from_secs(10)).await.unwrap();
    let seen = c
        .wait_for(Duration::from_secs(10), |(_, _, m)| matches!(m, MavMessage::LOCAL_POSITION_NED(_)).then_some(()))
        .await
        .unwrap();
    assert!(seen.is_some(), "no position from the vehicle");
}

/// Commands the take-off as an operator does: `TEMPORARILY_REJECTED` (the pattern out of
/// view for a moment on a loaded machine) is tried again.
async fn takeoff(c: &mut GcsClient) -> MavResult {
    for _ in 0..5 {
        let r = c.command(MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 7]).await.unwrap();
        if r != MavResult::MAV_RESULT_TEMPORARILY_REJECTED {
            return r;
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    panic!("take-off rejected for now, five times: {:?}", c.texts);
}

async fn sys_status(c: &mut GcsClient) -> SYS_STATUS_DATA {
    c.wait_for(Duration::from_secs(2), |(_, _, m)| match m {
        MavMessage::SYS_STATUS(s) => Some(s.clone()),
        _ => None,
    })
    .await
    .unwrap()
    .expect("SYS_STATUS")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_operator_tunes_and_flies_the_mission_from_the_ground_station() {
    let _guard = REAL_TIME.lock().await;
    let (mut c, port) = listening_client(None).await;
    let logs = tempfile::tempdir().unwrap();
    let cfg = sim_config(port, &[format!("record.dir=\"{}\"", logs.path().display())]);
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let daemon = tokio::spawn(daemon::run(cfg, async move {
        let _ = stop_rx.await;
    }));

    let hb = c.wait_vehicle(Duration::from_secs(10)).await.unwrap();
    wait_ready(&mut c).await;
    assert_eq!((hb.mavtype, state_of_custom_mode(hb.custom_mode)), (MavType::MAV_TYPE_QUADROTOR, Some(State::Idle)));
    assert!(!hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
    // Healthy once the control loop runs (before that the vehicle reports itself booting).
    let mut health = MavSysStatusSensor::empty();
    for _ in 0..5 {
        health = sys_status(&mut c).await.onboard_control_sensors_health;
        if health.contains(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_VISION_POSITION) {
            break;
        }
    }
    assert!(health.contains(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_VISION_POSITION), "{health:?}");

    let table = c.param_list().await.unwrap();
    assert_eq!(table.len(), PARAMS.len());
    assert_eq!(table.iter().find(|(n, _)| n == "PID_XY_P").map(|p| p.1), Some(9.0));
    assert_eq!(c.param_set("PID_XY_P", 8.0).await.unwrap(), 8.0);
    assert_eq!(c.param_get("PID_XY_P").await.unwrap(), 8.0);
    assert_eq!(c.param_set("PID_XY_P", 80.0).await.unwrap(), 8.0, "out of range: unchanged");

    let zeros = [0.0; 7];
    assert_eq!(c.command(MavCmd::MAV_CMD_NAV_LAND, zeros).await.unwrap(), MavResult::MAV_RESULT_DENIED);
    assert_eq!(takeoff(&mut c).await, MavResult::MAV_RESULT_ACCEPTED, "{:?}", c.texts);
    wait_state(&mut c, State::Tracking, 30).await;
    assert!(c.texts.iter().any(|t| t.starts_with("state: tracking")), "{:?}", c.texts);
    // Position telemetry: NED from the pattern, the camera ahead (north) and above (z < 0).
    let pos = c
        .wait_for(Duration::from_secs(1), |(_, _, m)| match m {
            MavMessage::LOCAL_POSITION_NED(p) => Some(p.clone()),
            _ => None,
        })
        .await
        .unwrap()
        .unwrap();
    assert!((pos.x - 1.2).abs() < 0.15 && pos.z < -0.1, "{pos:?}");
    let disarm = |force: f32| [0.0, force, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, disarm(0.0)).await.unwrap(),
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(
        c.command(MavCmd::MAV_CMD_NAV_TAKEOFF, zeros).await.unwrap(),
        MavResult::MAV_RESULT_ACCEPTED,
        "idempotent"
    );
    assert_eq!(c.command(MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, zeros).await.unwrap(), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(c.command(MavCmd::MAV_CMD_NAV_LAND, zeros).await.unwrap(), MavResult::MAV_RESULT_ACCEPTED);
    wait_state(&mut c, State::Landed, 30).await;

    let report = daemon.await.unwrap().unwrap();
    drop(stop_tx);
    assert_eq!(report.exit, Exit::Landed);
    let flight_log = std::fs::read_dir(logs.path()).unwrap().next().unwrap().unwrap().path().join("flight.csv");
    let log = std::fs::read_to_string(flight_log).unwrap();
    assert!(log.contains("param PID_XY_P = 8 (was 9)"), "the change is in the flight log");
    assert!(c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, disarm(FORCE_DISARM)).await.is_err(), "the daemon is gone");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_signed_link_obeys_only_its_key_and_counts_the_rest() {
    let _guard = REAL_TIME.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let key = SigningKey::from_passphrase("irland test bench");
    let key_file = dir.path().join("mavlink.key");
    std::fs::write(&key_file, key_hex("irland test bench")).unwrap();
    let params = dir.path().join("params.toml");
    let (mut c, port) = listening_client(None).await;
    let cfg = sim_config(
        port,
        &[
            format!("groundstation.key_file=\"{}\"", key_file.display()),
            format!("groundstation.param_file=\"{}\"", params.display()),
        ],
    );
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let daemon = tokio::spawn(daemon::run(cfg, async move {
        let _ = stop_rx.await;
    }));
    wait_ready(&mut c).await;
    let zeros = [0.0; 7];
    assert_eq!(c.command(MavCmd::MAV_CMD_NAV_TAKEOFF, zeros).await.unwrap(), MavResult::MAV_RESULT_DENIED);
    assert_eq!(c.param_set("PID_Z_P", 1000.0).await.unwrap(), 1100.0, "unsigned set refused");
    assert_eq!(c.param_get("PID_Z_P").await.unwrap(), 1100.0, "reading is open");
    drop(c);

    let stranger = SigningKey::from_passphrase("not the key");
    let mut s = reconnect(port, Some(&stranger)).await;
    assert_eq!(s.command(MavCmd::MAV_CMD_NAV_TAKEOFF, zeros).await.unwrap(), MavResult::MAV_RESULT_DENIED);
    drop(s);

    let mut k = reconnect(port, Some(&key)).await;
    assert_eq!(k.param_set("PID_Z_P", 1000.0).await.unwrap(), 1000.0);
    // A recorded signed frame played back is a replay.
    let raw = Encoder::new(255, 190, Some(key.signer(3))).encode(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 1050.0,
        target_system: 1,
        target_component: 191,
        param_id: "PID_Z_P".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    let before = sys_status(&mut k).await.errors_count1;
    let replayer = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let vehicle = k.peer_addr().expect("the vehicle has spoken");
    for _ in 0..2 {
        replayer.send_to(raw.raw_bytes(), vehicle).unwrap();
        std::thread::sleep(Duration::from_millis(100));
    }
    let mut after = before;
    for _ in 0..10 {
        after = sys_status(&mut k).await.errors_count1;
        if after > before {
            break;
        }
    }
    assert_eq!(after, before + 1, "the second copy is refused");
    assert_eq!(k.param_get("PID_Z_P").await.unwrap(), 1050.0, "the first copy was applied");
    assert_eq!(takeoff(&mut k).await, MavResult::MAV_RESULT_ACCEPTED);
    wait_state(&mut k, State::Departure, 10).await;
    let _ = stop_tx.send(());
    let report = daemon.await.unwrap().unwrap();
    assert_eq!(report.exit, Exit::Signal);
    let saved = std::fs::read_to_string(&params).unwrap();
    assert!(saved.contains("PID_Z_P = 1050"), "{saved}");
    // The persisted value is what the next start flies with.
    let next = sim_config(port, &[format!("groundstation.param_file=\"{}\"", params.display())]);
    assert_eq!(next.tunables().unwrap().stack.control.z.kp, 1050.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn losing_the_ground_station_lands_the_uav_when_so_configured() {
    let _guard = REAL_TIME.lock().await;
    let (mut c, port) = listening_client(None).await;
    let cfg = sim_config(
        port,
        &["groundstation.loss_timeout_s=1.5".to_string(), "groundstation.loss_action=\"land\"".to_string()],
    );
    let daemon = tokio::spawn(daemon::run(cfg, std::future::pending()));
    wait_ready(&mut c).await;
    assert_eq!(takeoff(&mut c).await, MavResult::MAV_RESULT_ACCEPTED);
    wait_state(&mut c, State::Tracking, 30).await;
    c.heartbeat = false;
    wait_state(&mut c, State::Landed, 40).await;
    assert!(c.texts.iter().any(|t| t == "failsafe: ground station lost: approach and land"), "{:?}", c.texts);
    assert!(c.texts.iter().any(|t| t.starts_with("state: approach")), "{:?}", c.texts);
    let report = daemon.await.unwrap().unwrap();
    assert_eq!(report.exit, Exit::Landed);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_link_works_over_a_serial_radio() {
    use tokio_serial::SerialPort;
    let _guard = REAL_TIME.lock().await;
    // Two pseudo-terminals joined by a relay play the radio pair.
    let pty = || {
        let (master, slave) = tokio_serial::SerialStream::pair().unwrap();
        let name = slave.name().unwrap();
        drop(slave);
        (master, name)
    };
    let ((mut uav_end, uav_path), (mut gcs_end, gcs_path)) = (pty(), pty());
    let relay = tokio::spawn(async move {
        loop {
            if tokio::io::copy_bidirectional(&mut uav_end, &mut gcs_end).await.is_err() {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    });
    let mut cfg = sim_config(0, &[]);
    cfg.groundstation.connect = format!("serial:{uav_path}:57600");
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let daemon = tokio::spawn(daemon::run(cfg, async move {
        let _ = stop_rx.await;
    }));
    let mut c = GcsClient::connect(&format!("serial:{gcs_path}:57600"), None).await.unwrap();
    wait_ready(&mut c).await;
    assert_eq!(c.param_get("MIS_TRACK_X").await.unwrap(), 1.2);
    assert_eq!(c.command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]).await.unwrap(), MavResult::MAV_RESULT_DENIED);
    assert!(c.texts.iter().any(|t| t == "approach refused: approach starts from tracking only"), "{:?}", c.texts);
    let _ = stop_tx.send(());
    assert_eq!(daemon.await.unwrap().unwrap().exit, Exit::Signal);
    relay.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_gcs_console_reports_sets_and_explains_refusals() {
    let _guard = REAL_TIME.lock().await;
    let port = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let daemon = tokio::spawn(daemon::run(sim_config(port, &[]), async move {
        let _ = stop_rx.await;
    }));
    // Wait until the control loop runs, then hand the port to the console.
    let mut probe = GcsClient::connect(&format!("udpin:127.0.0.1:{port}"), None).await.unwrap();
    let ready = probe
        .wait_for(Duration::from_secs(10), |(_, _, m)| match m {
            MavMessage::HEARTBEAT(hb) if hb.system_status != MavState::MAV_STATE_BOOT => Some(()),
            _ => None,
        })
        .await
        .unwrap();
    assert!(ready.is_some(), "the vehicle never left boot");
    drop(probe);
    let gcs = |args: &'static [&'static str]| {
        let connect = format!("udpin:127.0.0.1:{port}");
        tokio::task::spawn_blocking(move || {
            std::process::Command::new(env!("CARGO_BIN_EXE_irland"))
                .args(["gcs", "--connect", &connect])
                .args(args)
                .output()
                .unwrap()
        })
    };
    let text =
        |o: &std::process::Output| String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
    let status = gcs(&["status"]).await.unwrap();
    assert!(status.status.success() && text(&status).contains("state idle, disarmed"), "{}", text(&status));
    assert!(text(&status).contains("camera ok"), "{}", text(&status));
    let set = gcs(&["param", "set", "MIS_TRACK_X", "1.5"]).await.unwrap();
    assert!(set.status.success() && text(&set).contains("MIS_TRACK_X = 1.5"), "{}", text(&set));
    let bad = gcs(&["param", "set", "MIS_TRACK_X", "9"]).await.unwrap();
    assert!(!bad.status.success() && text(&bad).contains("outside 0.3..2.5"), "{}", text(&bad));
    let get = gcs(&["param", "get", "MIS_TRACK_X"]).await.unwrap();
    assert!(text(&get).contains("MIS_TRACK_X = 1.5"), "{}", text(&get));
    let approach = gcs(&["approach"]).await.unwrap();
    assert!(!approach.status.success(), "{}", text(&approach));
    assert!(
        text(&approach).contains("DENIED (approach refused: approach starts from tracking only)"),
        "{}",
        text(&approach)
    );
    let _ = stop_tx.send(());
    daemon.await.unwrap().unwrap();
}

/// pymavlink, from PyPI, in a virtual environment under `target/` (made on first use;
/// `IRLAND_PYTHON` names another interpreter that has it).
fn pymavlink_python() -> std::path::PathBuf {
    if let Some(p) = std::env::var_os("IRLAND_PYTHON") {
        return p.into();
    }
    let venv = Path::new(ROOT).join("target/pyenv");
    let python = venv.join("bin/python3");
    let has = |p: &Path| {
        std::process::Command::new(p).args(["-c", "import pymavlink, MAVProxy"]).status().is_ok_and(|s| s.success())
    };
    if !has(&python) {
        let ok = std::process::Command::new("python3").args(["-m", "venv"]).arg(&venv).status().unwrap().success();
        assert!(ok, "python3 -m venv failed (Debian: apt-get install python3-venv)");
        let req = Path::new(ROOT).join("tests/python/requirements.txt");
        let ok = std::process::Command::new(venv.join("bin/pip"))
            .args(["install", "--quiet", "-r"])
            .arg(req)
            .status()
            .unwrap()
            .success();
        assert!(ok, "pip could not install pymavlink and MAVProxy from PyPI");
    }
    python
}

/// Flies the simulated daemon (signed with `passphrase`, commanded take-off and approach)
/// against the Python ground-station script `script`, which listens on the port it is
/// given with `--port`; returns the script's output after checking it succeeded.
async fn python_session(script: &str, passphrase: &str, args: impl Fn(&Path) -> Vec<String>) -> String {
    let python = pymavlink_python();
    let _guard = REAL_TIME.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let key_file = dir.path().join("mavlink.key");
    std::fs::write(&key_file, key_hex(passphrase)).unwrap();
    let port = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let client = tokio::process::Command::new(python)
        .arg(Path::new(ROOT).join("tests/python").join(script))
        .args(["--port", &port.to_string()])
        .args(args(&key_file))
        .kill_on_drop(true)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut daemon = tokio::process::Command::new(env!("CARGO_BIN_EXE_irland"))
        .current_dir(ROOT)
        .args(["run", "--config", "config/sim.toml", "--set", "mission.auto_takeoff=false"])
        .args(["--set", "mission.auto_approach_s=-1"])
        .args(["--set", &format!("groundstation.connect=udpout:127.0.0.1:{port}")])
        .args(["--set", &format!("groundstation.key_file={}", key_file.display())])
        .kill_on_drop(true)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let out = tokio::time::timeout(Duration::from_secs(120), client.wait_with_output()).await.unwrap().unwrap();
    let _ = daemon.start_kill();
    let _ = daemon.wait().await;
    let text = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{script} failed:\n{text}");
    text
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pymavlink_flies_a_signed_mission() {
    let text =
        python_session("gcs_session.py", "pymavlink bench", |key| vec!["--key-file".into(), key.display().to_string()])
            .await;
    assert!(text.contains("motors off") && text.contains("decoded and checked"), "{text}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mavproxy_flies_a_signed_mission_with_the_documented_commands() {
    let passphrase = "irland mavproxy bench";
    let text =
        python_session("mavproxy_session.py", passphrase, |_| vec!["--passphrase".into(), passphrase.into()]).await;
    assert!(text.contains("mavproxy session ok"), "{text}");
}

/// A key file's text for `passphrase`: SHA-256 as hex, the key MAVProxy's
/// `signing key "PASSPHRASE"` uses.
fn key_hex(passphrase: &str) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(passphrase.as_bytes()).iter().map(|b| format!("{b:02x}")).collect()
}

async fn reconnect(port: u16, key: Option<&SigningKey>) -> GcsClient {
    let mut c = GcsClient::connect(&format!("udpin:127.0.0.1:{port}"), key).await.unwrap();
    c.wait_vehicle(Duration::from_secs(5)).await.unwrap();
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_signed_takeoff_recorded_before_a_restart_is_refused_after_it() {
    let _guard = REAL_TIME.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let key = SigningKey::from_passphrase("irland replay bench");
    let key_file = dir.path().join("mavlink.key");
    std::fs::write(&key_file, key_hex("irland replay bench")).unwrap();
    let streams = dir.path().join("signing-streams");
    let extra = [
        format!("groundstation.key_file=\"{}\"", key_file.display()),
        format!("groundstation.signing_state_file=\"{}\"", streams.display()),
    ];
    // The operator's take-off, as a radio eavesdropper records it.
    let takeoff_frame =
        Encoder::new(255, 190, Some(key.signer(4))).encode(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 191,
            command: MavCmd::MAV_CMD_NAV_TAKEOFF,
            ..COMMAND_LONG_DATA::default()
        }));
    let radio = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    for run in 0..2 {
        let (mut c, port) = listening_client(Some(&key)).await;
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let daemon = tokio::spawn(daemon::run(sim_config(port, &extra), async move {
            let _ = stop_rx.await;
        }));
        wait_ready(&mut c).await;
        let vehicle = c.peer_addr().expect("the vehicle has spoken");
        let before = sys_status(&mut c).await.errors_count1;
        radio.send_to(takeoff_frame.raw_bytes(), vehicle).unwrap();
        if run == 0 {
            wait_state(&mut c, State::Start, 5).await;
            assert!(streams.exists(), "the stream's timestamp was saved before the command was obeyed");
        } else {
            // The same bytes to the restarted daemon: a replay, not a take-off.
            let mut after = before;
            for _ in 0..10 {
                after = sys_status(&mut c).await.errors_count1;
                if after > before {
                    break;
                }
            }
            assert_eq!(after, before + 1, "refused and counted");
            tokio::time::sleep(Duration::from_millis(500)).await;
            let hb = c.wait_vehicle(Duration::from_secs(2)).await.unwrap();
            assert_eq!(state_of_custom_mode(hb.custom_mode), Some(State::Idle), "still on the deck");
        }
        let _ = stop_tx.send(());
        daemon.await.unwrap().unwrap();
    }
}
