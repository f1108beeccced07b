//! The AscTec link against the autopilot emulator over real pseudo-terminals: command
//! rate, telemetry, unplug/replug, and the hand-back on shutdown.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use irland_hal::asctec::codec::{ctrl, CtrlInput};
use irland_hal::asctec::emulator::{serve, EmulatorConfig, EmulatorCore};
use irland_hal::asctec::link::{run, LinkConfig, Requested};
use irland_hal::asctec::{AutopilotRequest, AutopilotTelemetry};
use tokio::sync::watch;
use tokio::time::Instant;

type Plugs = Arc<Mutex<Vec<tokio::task::JoinHandle<()>>>>;

/// Each connect opens a fresh pty pair and serves the emulator on its far end.
fn connector(
    core: Arc<Mutex<EmulatorCore>>,
    plugs: Plugs,
    origin: Instant,
) -> impl FnMut() -> std::pin::Pin<Box<dyn std::future::Future<Output = std::io::Result<tokio_serial::SerialStream>> + Send>>
{
    move || {
        let (core, plugs) = (core.clone(), plugs.clone());
        Box::pin(async move {
            let (host, vehicle) = tokio_serial::SerialStream::pair().map_err(std::io::Error::other)?;
            let task = tokio::spawn(async move {
                let _ = serve(vehicle, core, origin).await;
            });
            plugs.lock().unwrap().push(task);
            Ok(host)
        })
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn commands_flow_at_the_configured_rate_and_survive_unplugging() {
    let origin = Instant::now();
    let core = Arc::new(Mutex::new(EmulatorCore::new(EmulatorConfig::default(), 1)));
    core.lock().unwrap().vehicle.battery_v = 11.9;
    let plugs: Plugs = Arc::default();
    let (req_tx, req_rx) = watch::channel(Requested::default());
    let (tel_tx, mut tel_rx) = watch::channel(AutopilotTelemetry::default());
    let (sd_tx, sd_rx) = watch::channel(false);
    let cfg = LinkConfig { reconnect_backoff_s: 0.1, ..LinkConfig::default() };
    let link = tokio::spawn(run(connector(core.clone(), plugs.clone(), origin), cfg, req_rx, tel_tx, sd_rx, origin));

    // Keep a fresh stick request flowing, as the control loop does.
    let feeder = {
        let req_tx = req_tx.clone();
        tokio::spawn(async move {
            loop {
                let c = CtrlInput { pitch: 10, roll: -10, yaw: 0, thrust: 2100, ctrl: ctrl::ALL_AXES };
                let _ = req_tx.send(Requested {
                    request: AutopilotRequest::Sticks(c),
                    made_s: origin.elapsed().as_secs_f64(),
                    sample_s: None,
                });
                tokio::time::sleep(Duration::from_millis(4)).await;
            }
        })
    };
    tokio::time::sleep(Duration::from_millis(300)).await;
    let before = core.lock().unwrap().commands_received;
    tokio::time::sleep(Duration::from_secs(1)).await;
    let per_second = core.lock().unwrap().commands_received - before;
    assert!((45..=52).contains(&per_second), "{per_second} commands in 1 s at 50 Hz");
    let t = *tel_rx.borrow_and_update();
    assert!(t.link_ok && t.connected);
    assert_eq!(t.battery_v(), Some(11.9));
    assert_eq!(core.lock().unwrap().last_command().unwrap().thrust, 2100);

    // Unplug: the far end goes away. The link notices, reconnects and carries on.
    plugs.lock().unwrap()[0].abort();
    let deadline = Instant::now() + Duration::from_secs(3);
    loop {
        let t = *tel_rx.borrow();
        if t.reconnects >= 1 && t.connected && t.link_ok && plugs.lock().unwrap().len() >= 2 {
            break;
        }
        assert!(Instant::now() < deadline, "no reconnect: {t:?}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let before = core.lock().unwrap().commands_received;
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(core.lock().unwrap().commands_received - before > 15, "commands flow again after replug");

    // Shutdown hands control back to the RC: the last command clears every axis bit.
    feeder.abort();
    sd_tx.send(true).unwrap();
    tokio::time::timeout(Duration::from_secs(2), link).await.expect("link stops").unwrap();
    tokio::time::sleep(Duration::from_millis(50)).await;
    assert_eq!(core.lock().unwrap().last_command().unwrap().ctrl, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_control_loop_releases_control_and_a_silent_autopilot_is_reported() {
    let origin = Instant::now();
    let core = Arc::new(Mutex::new(EmulatorCore::new(EmulatorConfig::default(), 2)));
    let plugs: Plugs = Arc::default();
    let (req_tx, req_rx) = watch::channel(Requested::default());
    let (tel_tx, tel_rx) = watch::channel(AutopilotTelemetry::default());
    let (sd_tx, sd_rx) = watch::channel(false);
    let link =
        tokio::spawn(run(connector(core.clone(), plugs, origin), LinkConfig::default(), req_rx, tel_tx, sd_rx, origin));
    // One request, then nothing: after 0.1 s the link must stop forwarding it.
    let c = CtrlInput { thrust: 2500, ctrl: ctrl::ALL_AXES, ..CtrlInput::default() };
    req_tx
        .send(Requested {
            request: AutopilotRequest::Sticks(c),
            made_s: origin.elapsed().as_secs_f64(),
            sample_s: None,
        })
        .unwrap();
    tokio::time::sleep(Duration::from_millis(60)).await;
    assert_eq!(core.lock().unwrap().last_command().unwrap().thrust, 2500);
    tokio::time::sleep(Duration::from_millis(250)).await;
    assert_eq!(core.lock().unwrap().last_command().unwrap().ctrl, 0, "stale request released to RC");
    // The autopilot goes silent: telemetry is flagged as lost.
    core.lock().unwrap().faults.silent = true;
    tokio::time::sleep(Duration::from_millis(800)).await;
    assert!(!tel_rx.borrow().link_ok);
    sd_tx.send(true).unwrap();
    let _ = tokio::time::timeout(Duration::from_secs(2), link).await;
}
