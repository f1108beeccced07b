//! The bench side of hardware-in-the-loop: the simulated world in real time, the AscTec
//! emulator on a real serial port, and the simulated camera's frames streamed over UDP
//! to a daemon whose camera backend is `udp`. The production daemon on a Pi then flies
//! the simulated UAV over a real cable.
//!
//! The simulated camera keeps the pattern centred with its own pan/tilt loop and sends
//! its mount angles with every frame (the `pan_rad, tilt_rad, roll_rad, pitch_rad`
//! columns), which the daemon uses instead of its own servo feedback.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use irland_hal::camera::mock::NoDelay;
use irland_hal::camera::pixart::{PixArt, Sensitivity};
use irland_hal::camera::{AxisFlips, IrCamera};
use irland_hal::servo::{PanTilt, ServoCalibration, ServoPanTilt};

use super::realtime::SimWorld;
use super::scenario::Scenario;
use super::world::{Contact, World, WorldParams};
use crate::control::pan_tilt::{PanTiltConfig, PanTiltController};
use crate::record::frames::RawFrame;

pub struct BenchOptions {
    pub scenario: Scenario,
    pub seed: u64,
    pub serial: String,
    pub baud: u32,
    pub frames_to: Option<SocketAddr>,
    pub duration_s: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct BenchReport {
    pub sim_time_s: f64,
    pub frames_sent: u64,
    pub contacts: Vec<Contact>,
    pub motors_on: bool,
}

/// Streams camera frames at 250 Hz until `stop`.
fn stream_frames(
    devices: super::world::Devices,
    to: SocketAddr,
    origin: Instant,
    stop: Arc<AtomicBool>,
    sent: Arc<std::sync::atomic::AtomicU64>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    let socket = UdpSocket::bind("0.0.0.0:0")?;
    std::thread::Builder::new().name("irland-bench-frames".into()).spawn(move || {
        let mut camera = PixArt::new(devices.pixart.clone(), NoDelay, Sensitivity::WiiLevel(3), AxisFlips::default())
            .with_write_delay_ms(0);
        let cal = ServoCalibration::default();
        let cfg = PanTiltConfig::default();
        let mut servos = ServoPanTilt::new(
            (devices.servos.output(0), cal),
            (devices.servos.output(1), cal),
            devices.servos.clone(),
            (0.0, cfg.safe_tilt_deg.to_radians()),
        );
        let mut pan_tilt = PanTiltController::new(cfg);
        // The camera head's own pointing loop, on the world's side: the lens as built.
        let cam_model = super::truth::Nominal::default().camera;
        let mut pacer = irland_hal::time::Pacer::new(Duration::from_millis(4));
        while !stop.load(Ordering::Relaxed) {
            let now = origin.elapsed().as_secs_f64();
            let measured = servos.measured(now).unwrap_or_default();
            if let Ok(f) = camera.read_frame(now) {
                let attitude = {
                    let core = devices.autopilot.lock().unwrap_or_else(|p| p.into_inner());
                    (core.vehicle.roll_rad, core.vehicle.pitch_rad)
                };
                let raw = RawFrame {
                    t_s: now,
                    slots: f.slots,
                    pan_rad: measured.pan_rad,
                    tilt_rad: measured.tilt_rad,
                    attitude_rad: Some(attitude),
                };
                if !f.repeated && socket.send_to(raw.to_line().as_bytes(), to).is_ok() {
                    sent.fetch_add(1, Ordering::Relaxed);
                }
                let pts: Vec<_> = f.slots.iter().flatten().collect();
                let offset = (pts.len() >= 3).then(|| {
                    let (su, sv) = pts.iter().fold((0.0, 0.0), |(a, b), p| (a + p.u_px as f64, b + p.v_px as f64));
                    let m = cam_model.normalize(su / pts.len() as f64, sv / pts.len() as f64);
                    (m.x.atan(), m.y.atan())
                });
                let cmd = pan_tilt.step(offset, (measured.pan_rad, measured.tilt_rad), now);
                let _ = servos.command(cmd.0, cmd.1, now);
            }
            pacer.wait();
        }
    })
}

/// Runs the bench until `shutdown` resolves or `duration_s` passes.
pub async fn run(opts: BenchOptions, shutdown: impl std::future::Future<Output = ()>) -> anyhow::Result<BenchReport> {
    use tokio_serial::SerialPortBuilderExt;
    let origin = Instant::now();
    let (world, devices) = World::new(&opts.scenario, WorldParams::default(), opts.seed);
    let port = tokio_serial::new(&opts.serial, opts.baud)
        .open_native_async()
        .map_err(|e| anyhow::anyhow!("cannot open serial port {}: {e}", opts.serial))?;
    let sim = SimWorld::spawn(world, devices.clone(), tokio::time::Instant::from_std(origin));
    let core = devices.autopilot.clone();
    let serve =
        tokio::spawn(irland_hal::asctec::emulator::serve(port, core.clone(), tokio::time::Instant::from_std(origin)));
    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let frames = match opts.frames_to {
        Some(to) => Some(stream_frames(devices.clone(), to, origin, stop.clone(), sent.clone())?),
        None => None,
    };
    tokio::select! {
        _ = shutdown => {}
        _ = tokio::time::sleep(Duration::from_secs_f64(opts.duration_s)) => {}
        r = serve => if let Ok(Err(e)) = r { tracing::warn!(error = %e, "bench: serial port closed") },
    }
    stop.store(true, Ordering::Relaxed);
    if let Some(f) = frames {
        let _ = f.join();
    }
    let (sim_time_s, contacts) = {
        let w = sim.world.lock().unwrap_or_else(|p| p.into_inner());
        (w.now_s, w.contacts.clone())
    };
    sim.stop();
    let motors_on = core.lock().unwrap_or_else(|p| p.into_inner()).motors_on();
    Ok(BenchReport { sim_time_s, frames_sent: sent.load(Ordering::Relaxed), contacts, motors_on })
}
