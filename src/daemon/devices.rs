//! Opens the device backends named in the config. Everything is checked before anything
//! is opened, so a missing device leaves no device half-initialised.

use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::time::Instant;

use irland_hal::asctec::emulator::EmulatorCore;
use irland_hal::asctec::link::{self, LinkConfig, LinkHandle};
use irland_hal::camera::mock::{MockPixArt, NoDelay};
use irland_hal::camera::pixart::PixArt;
use irland_hal::camera::thread::{open_linux, CameraEvent, CameraTask, CameraThread};
use irland_hal::camera::AxisFlips;
use irland_hal::servo::feedback::{Ads1115Feedback, ModelFeedback, PotCalibration};
use irland_hal::servo::pwm::{RppalPwm, SysfsPwm};
use irland_hal::servo::{AngleFeedback, PanTilt, PwmOutput, ServoPanTilt};
use tokio::sync::mpsc;

use super::cameras::{ReplayCamera, UdpCamera};
use super::servos::ServoDriver;
use crate::config::{AutopilotBackend, CameraBackend, Config, FeedbackBackend, ServoBackend};
use crate::sim::realtime::SimWorld;
use crate::sim::scenario::Scenario;
use crate::sim::world::{Devices as SimDevices, World, WorldParams};

#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    #[error("{what} {path} does not exist{hint}")]
    Missing { what: &'static str, path: String, hint: &'static str },
    #[error("cannot open {what} {path}: {source}")]
    Open {
        what: &'static str,
        path: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error("cannot start a thread: {0}")]
    Thread(#[from] std::io::Error),
}

fn must_exist(what: &'static str, path: &Path, hint: &'static str) -> Result<(), DeviceError> {
    if path.exists() {
        Ok(())
    } else {
        Err(DeviceError::Missing { what, path: path.display().to_string(), hint })
    }
}

/// Checks every device path of the config without opening anything.
pub fn preflight(cfg: &Config) -> Result<(), DeviceError> {
    if cfg.camera.backend == CameraBackend::Pixart {
        must_exist("I²C bus", &cfg.camera.i2c_path, " (enable I²C: dtparam=i2c_arm=on)")?;
    }
    if let Some(f) = cfg.camera.replay_file.as_ref().filter(|_| cfg.camera.backend == CameraBackend::Replay) {
        must_exist("replay file", f, "")?;
    }
    if cfg.servos.backend == ServoBackend::Sysfs {
        must_exist(
            "PWM chip",
            &cfg.servos.sysfs_root.join(format!("pwmchip{}", cfg.servos.sysfs_chip)),
            " (dtoverlay=pwm-2chan)",
        )?;
    }
    if cfg.servos.feedback == FeedbackBackend::Ads1115 {
        must_exist("I²C bus", &cfg.servos.ads1115_i2c_path, "")?;
    }
    if cfg.autopilot.backend == AutopilotBackend::Asctec {
        must_exist("serial port", Path::new(&cfg.autopilot.port), " (enable the UART: enable_uart=1)")?;
    }
    Ok(())
}

/// The camera poller: a thread for a sensor on a real bus, a task for the rest.
pub enum CameraPoller {
    Thread(CameraThread),
    Task(CameraTask),
}

impl CameraPoller {
    pub fn stop(self) {
        match self {
            CameraPoller::Thread(t) => t.stop(),
            CameraPoller::Task(t) => t.stop(),
        }
    }
}

pub struct Opened {
    pub camera: CameraPoller,
    pub frames: mpsc::Receiver<CameraEvent>,
    pub servos: ServoDriver,
    pub autopilot: LinkHandle,
    pub sim: Option<SimWorld>,
}

/// The autopilot link's settings from `[autopilot]`.
pub fn link_config(cfg: &Config) -> LinkConfig {
    LinkConfig {
        command_rate_hz: cfg.autopilot.command_rate_hz,
        max_command_rate_hz: cfg.autopilot.max_command_rate_hz,
        baud: cfg.autopilot.baud,
        motor_gesture: cfg.autopilot.motor_gesture.into(),
        gesture_attempts: cfg.autopilot.gesture_attempts,
        ..LinkConfig::default()
    }
}

/// The PixArt driver on the simulated world's register-level emulator, set up from
/// `[camera]` as the real sensor would be.
pub fn sim_camera(cfg: &Config, devices: &SimDevices) -> PixArt<MockPixArt, NoDelay> {
    let flips = AxisFlips { flip_u: cfg.camera.flip_u, flip_v: cfg.camera.flip_v };
    PixArt::new(devices.pixart.clone(), NoDelay, cfg.sensitivity(), flips).with_write_delay_ms(0)
}

/// The simulated servos with the calibration and feedback `[servos]` names.
pub fn sim_servos(cfg: &Config, devices: &SimDevices) -> Result<Box<dyn PanTilt>, DeviceError> {
    let fb = feedback(cfg, Some(devices))?;
    Ok(servo_pair(cfg, devices.servos.output(0), devices.servos.output(1), fb))
}

fn spawn_link<S, C, Fut>(connect: C, cfg: &Config, origin: Instant) -> LinkHandle
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
    C: FnMut() -> Fut + Send + 'static,
    Fut: std::future::Future<Output = std::io::Result<S>> + Send + 'static,
{
    link::spawn(connect, link_config(cfg), origin)
}

fn servo_pair<P: PwmOutput + 'static, F: AngleFeedback + 'static>(
    cfg: &Config,
    pan: P,
    tilt: P,
    feedback: F,
) -> Box<dyn PanTilt> {
    let safe = (cfg.pan_tilt.safe_pan_deg.to_radians(), cfg.pan_tilt.safe_tilt_deg.to_radians());
    Box::new(ServoPanTilt::new(
        (pan, cfg.servos.pan.calibration()),
        (tilt, cfg.servos.tilt.calibration()),
        feedback,
        safe,
    ))
}

fn feedback(cfg: &Config, sim: Option<&SimDevices>) -> Result<Box<dyn AngleFeedback>, DeviceError> {
    Ok(match (cfg.servos.feedback, sim) {
        (FeedbackBackend::Sim, Some(d)) => Box::new(d.servos.clone()),
        (FeedbackBackend::Sim, None) | (FeedbackBackend::Model, _) => Box::new(ModelFeedback::new(0.015)),
        (FeedbackBackend::Ads1115, _) => {
            let p = cfg.servos.ads1115_i2c_path.display().to_string();
            let bus = irland_hal::linux_i2c::LinuxI2c::open(&cfg.servos.ads1115_i2c_path)
                .map_err(|e| DeviceError::Open { what: "ADS1115 bus", path: p.clone(), source: e.into() })?;
            let pot = |c: &crate::config::ServoCalibrationConfig| PotCalibration {
                volts_at_neutral: c.pot_volts_at_neutral,
                deg_per_volt: c.pot_deg_per_volt,
            };
            Box::new(
                Ads1115Feedback::new(bus, pot(&cfg.servos.pan), pot(&cfg.servos.tilt))
                    .map_err(|e| DeviceError::Open { what: "ADS1115", path: p, source: e.into() })?,
            )
        }
    })
}

/// The simulated world when any backend is simulated (the scenario the config names).
fn sim_world(cfg: &Config) -> Result<Option<(World, SimDevices)>, DeviceError> {
    if !cfg.uses_sim() {
        return Ok(None);
    }
    let scenario = Scenario::load(&cfg.sim.scenario).map_err(|e| DeviceError::Open {
        what: "scenario",
        path: cfg.sim.scenario.clone(),
        source: e.into(),
    })?;
    Ok(Some(World::new(&scenario, WorldParams::default(), cfg.sim.seed)))
}

/// Starts the servo driver for `[servos]`; it moves the servos to the safe pose at once.
fn open_servos(cfg: &Config, sim_devices: Option<&SimDevices>, origin: Instant) -> Result<ServoDriver, DeviceError> {
    Ok(match (cfg.servos.backend, sim_devices) {
        (ServoBackend::Sim, Some(d)) => ServoDriver::spawn_task(sim_servos(cfg, d)?, cfg.servos.rate_hz, origin),
        (ServoBackend::Sim, None) => unreachable!("uses_sim() is true for a sim servo backend"),
        (ServoBackend::Sysfs, _) => {
            let fb = feedback(cfg, sim_devices)?;
            let open = |ch| SysfsPwm::open(&cfg.servos.sysfs_root, cfg.servos.sysfs_chip, ch);
            let err = |e: irland_hal::servo::ServoError| DeviceError::Open {
                what: "PWM",
                path: cfg.servos.sysfs_root.display().to_string(),
                source: e.into(),
            };
            let pair = servo_pair(
                cfg,
                open(cfg.servos.pan_channel).map_err(err)?,
                open(cfg.servos.tilt_channel).map_err(err)?,
                fb,
            );
            ServoDriver::spawn_thread(pair, cfg.servos.rate_hz, origin.into_std())?
        }
        (ServoBackend::Rppal, _) => {
            let fb = feedback(cfg, sim_devices)?;
            let neutral =
                |c: &crate::config::ServoCalibrationConfig| Duration::from_secs_f64(c.pulse_neutral_us * 1e-6);
            let err = |e: irland_hal::servo::ServoError| DeviceError::Open {
                what: "PWM",
                path: "rppal".into(),
                source: e.into(),
            };
            let chip = cfg.servos.rppal_pwmchip;
            let pan = RppalPwm::open(chip, cfg.servos.pan_channel as u8, neutral(&cfg.servos.pan)).map_err(err)?;
            let tilt = RppalPwm::open(chip, cfg.servos.tilt_channel as u8, neutral(&cfg.servos.tilt)).map_err(err)?;
            ServoDriver::spawn_thread(servo_pair(cfg, pan, tilt, fb), cfg.servos.rate_hz, origin.into_std())?
        }
    })
}

/// Starts the autopilot link for `[autopilot]`.
fn open_autopilot(cfg: &Config, sim_devices: Option<&SimDevices>, origin: Instant) -> LinkHandle {
    match cfg.autopilot.backend {
        AutopilotBackend::Asctec => {
            let (port, baud) = (cfg.autopilot.port.clone(), cfg.autopilot.baud);
            spawn_link(
                move || {
                    let (port, baud) = (port.clone(), baud);
                    async move {
                        use tokio_serial::{DataBits, FlowControl, Parity, SerialPortBuilderExt, StopBits};
                        // The AscTec HL serial port: 8N1, no flow control (set, not assumed).
                        tokio_serial::new(&port, baud)
                            .data_bits(DataBits::Eight)
                            .parity(Parity::None)
                            .stop_bits(StopBits::One)
                            .flow_control(FlowControl::None)
                            .open_native_async()
                            .map_err(std::io::Error::other)
                    }
                },
                cfg,
                origin,
            )
        }
        AutopilotBackend::Sim => {
            let core: Arc<Mutex<EmulatorCore>> =
                sim_devices.expect("sim autopilot implies a sim world").autopilot.clone();
            let t0 = origin;
            spawn_link(
                move || {
                    let core = core.clone();
                    async move {
                        let (host, vehicle) = tokio::io::duplex(4096);
                        tokio::spawn(async move {
                            let _ = irland_hal::asctec::emulator::serve(vehicle, core, t0).await;
                        });
                        Ok(host)
                    }
                },
                cfg,
                origin,
            )
        }
    }
}

/// What the props-off bench procedure drives: the servos and the autopilot (no camera).
pub struct BenchDevices {
    pub servos: ServoDriver,
    pub autopilot: LinkHandle,
    pub sim: Option<SimWorld>,
}

/// Opens the servos and the autopilot link, checked as [`open`] checks them.
pub fn open_bench(cfg: &Config, origin: Instant) -> Result<BenchDevices, DeviceError> {
    preflight(cfg)?;
    let sim_parts = sim_world(cfg)?;
    let sim_devices = sim_parts.as_ref().map(|(_, d)| d.clone());
    let servos = open_servos(cfg, sim_devices.as_ref(), origin)?;
    let autopilot = open_autopilot(cfg, sim_devices.as_ref(), origin);
    let sim = sim_parts.map(|(world, devices)| SimWorld::spawn(world, devices, origin));
    Ok(BenchDevices { servos, autopilot, sim })
}

/// Opens every backend and starts the device threads and the autopilot link.
pub fn open(cfg: &Config, origin: Instant) -> Result<Opened, DeviceError> {
    preflight(cfg)?;
    let sim_parts = sim_world(cfg)?;
    let sim_devices = sim_parts.as_ref().map(|(_, d)| d.clone());
    // Servos first: their driver moves them to the safe pose at once.
    let servos = open_servos(cfg, sim_devices.as_ref(), origin)?;

    let (tx, frames) = mpsc::channel(16);
    let flips = AxisFlips { flip_u: cfg.camera.flip_u, flip_v: cfg.camera.flip_v };
    let rate = cfg.camera.rate_hz;
    let camera = match cfg.camera.backend {
        CameraBackend::Pixart => {
            let path = cfg.camera.i2c_path.display().to_string();
            let cam = open_linux(&path, cfg.sensitivity(), flips).map_err(|e| DeviceError::Open {
                what: "I²C bus",
                path,
                source: e.into(),
            })?;
            CameraPoller::Thread(CameraThread::spawn(cam, rate, origin.into_std(), tx)?)
        }
        CameraBackend::Sim => {
            let d = sim_devices.as_ref().expect("sim camera implies a sim world");
            CameraPoller::Task(CameraTask::spawn(sim_camera(cfg, d), rate, origin, tx))
        }
        CameraBackend::Replay => {
            let path = cfg.camera.replay_file.clone().unwrap_or_default();
            let cam = ReplayCamera::open(&path).map_err(|e| DeviceError::Open {
                what: "replay file",
                path: path.display().to_string(),
                source: e.into(),
            })?;
            CameraPoller::Task(CameraTask::spawn(cam, rate, origin, tx))
        }
        CameraBackend::Udp => {
            let cam = UdpCamera::bind(&cfg.camera.udp_listen).map_err(|e| DeviceError::Open {
                what: "UDP socket",
                path: cfg.camera.udp_listen.clone(),
                source: e.into(),
            })?;
            CameraPoller::Task(CameraTask::spawn(cam, rate, origin, tx))
        }
    };

    let autopilot = open_autopilot(cfg, sim_devices.as_ref(), origin);

    let sim = sim_parts.map(|(world, devices)| SimWorld::spawn(world, devices, origin));

    Ok(Opened { camera, frames, servos, autopilot, sim })
}
