//! A full mission with the daemon's pieces under paused tokio time: the AscTec link task
//! over an in-process stream to the autopilot emulator, the PixArt driver on the
//! register-level emulator, the mock servos and the flight stack, all stepped with the
//! simulated world on one virtual clock.

use std::time::Duration;

use irland::mission::State;
use irland::sim::scenario::Scenario;
use irland::sim::world::{World, WorldParams, PHYSICS_DT_S};
use irland::stack::{FlightStack, FrameInput, StackConfig, VehicleInput};
use irland_hal::asctec::emulator::serve;
use irland_hal::asctec::link::{self, LinkConfig};
use irland_hal::asctec::Autopilot;
use irland_hal::camera::mock::NoDelay;
use irland_hal::camera::pixart::{PixArt, Sensitivity};
use irland_hal::camera::{AxisFlips, IrCamera};
use irland_hal::servo::{PanTilt, ServoCalibration, ServoPanTilt};

#[tokio::test(start_paused = true)]
async fn a_full_mission_flies_under_paused_time() {
    let origin = tokio::time::Instant::now();
    let mut cfg = StackConfig::default();
    cfg.mission.auto_takeoff = true;
    let scenario = Scenario::built_in("rotate-ccw").unwrap();
    let (mut world, devices) = World::new(&scenario, WorldParams::default(), cfg.estimator.camera, cfg.mission, 11);
    let core = devices.autopilot.clone();
    let autopilot = link::spawn(
        move || {
            let core = core.clone();
            async move {
                let (host, vehicle) = tokio::io::duplex(4096);
                tokio::spawn(async move {
                    let _ = serve(vehicle, core, origin).await;
                });
                Ok(host)
            }
        },
        LinkConfig::default(),
        origin,
    );
    let mut camera = PixArt::new(devices.pixart.clone(), NoDelay, Sensitivity::WiiLevel(3), AxisFlips::default())
        .with_write_delay_ms(0);
    let cal = ServoCalibration::default();
    let mut servos = ServoPanTilt::new(
        (devices.servos.output(0), cal),
        (devices.servos.output(1), cal),
        devices.servos.clone(),
        (0.0, 0.17),
    );
    let mut stack = FlightStack::new(cfg);
    let mut states = vec![State::Idle];
    let mut tick = 0u64;
    loop {
        tokio::time::advance(Duration::from_secs_f64(PHYSICS_DT_S)).await;
        for _ in 0..4 {
            tokio::task::yield_now().await;
        }
        world.step(&devices);
        tick += 1;
        let now = origin.elapsed().as_secs_f64();
        assert!((world.now_s - now).abs() < 1e-6, "one clock for world and tasks");
        if !tick.is_multiple_of(4) {
            continue;
        }
        let tel = autopilot.telemetry();
        let measured = servos.measured(now).unwrap();
        let f = camera.read_frame(now).unwrap();
        let fresh = now - tel.imu_t_s < 0.08;
        let frame = FrameInput {
            t_sample_s: f.t_sample_s,
            slots: f.slots,
            repeated: f.repeated,
            pan_rad: measured.pan_rad,
            tilt_rad: measured.tilt_rad,
            attitude_rad: tel.attitude_rad().filter(|_| fresh),
            imu_heading_rad: tel.heading_rad().filter(|_| fresh),
        };
        let vehicle = VehicleInput { flying: tel.flying(), serial_switch_on: tel.serial_switch_on().unwrap_or(false) };
        let out = stack.step(&frame, &vehicle, None, now);
        autopilot.request(out.request, now);
        servos.command(out.pan_tilt_rad.0, out.pan_tilt_rad.1, now).unwrap();
        world.carrier_fast = out.state == State::Tracking;
        if states.last() != Some(&out.state) {
            states.push(out.state);
        }
        if out.state == State::Landed && !tel.flying() {
            break;
        }
        assert!(now < 60.0, "mission did not finish: {states:?}");
    }
    assert_eq!(
        states,
        [State::Idle, State::Start, State::Departure, State::Tracking, State::Approach, State::Landing, State::Landed]
    );
    let touchdown = world.contacts.iter().find(|c| c.on_deck).expect("touched down on the deck");
    assert!(touchdown.offset_m.norm() < 0.08 && touchdown.vertical_speed_mps < 0.5, "{touchdown:?}");
    let t = autopilot.telemetry();
    // 50 Hz over the ~18 s flight.
    assert!(t.commands_sent > 800 && t.decode.crc_errors == 0, "{t:?}");
    autopilot.stop().await;
}
