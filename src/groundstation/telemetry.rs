//! What the vehicle tells the ground station, built from the control loop's latest
//! [`Snapshot`]. Frame mapping (docs/groundstation.md): the local NED frame is the pattern
//! frame with y and z flipped (north = pattern +x, out over the deck; east = −y; down =
//! −z), so `LOCAL_POSITION_NED` is the camera's position relative to the LED pattern.

use mavlink::dialects::common::*;
use nalgebra::Vector3;

use crate::mission::State;

/// The control loop's state as the link reports it; published once per control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    pub t_s: f64,
    pub state: State,
    /// Motors running.
    pub flying: bool,
    /// IMU roll and pitch from the autopilot.
    pub attitude_rad: Option<(f64, f64)>,
    /// IMU heading, counter-clockwise.
    pub heading_rad: Option<f64>,
    /// Filtered camera position in the pattern frame, when the pattern is tracked.
    pub position_m: Option<Vector3<f64>>,
    pub velocity_mps: Option<Vector3<f64>>,
    /// The UAV's yaw in the pattern frame.
    pub yaw_rad: Option<f64>,
    /// Paper confidence of the last valid estimate, 0–100.
    pub confidence: Option<f64>,
    pub setpoint_m: Option<Vector3<f64>>,
    /// Where the camera sits when landed on the pad, pattern frame.
    pub pad_m: Vector3<f64>,
    pub battery_v: Option<f64>,
    pub camera_ok: bool,
    pub servos_ok: bool,
    pub autopilot_ok: bool,
}

impl Default for Snapshot {
    fn default() -> Self {
        Snapshot {
            t_s: 0.0,
            state: State::Idle,
            flying: false,
            attitude_rad: None,
            heading_rad: None,
            position_m: None,
            velocity_mps: None,
            yaw_rad: None,
            confidence: None,
            setpoint_m: None,
            pad_m: Vector3::zeros(),
            battery_v: None,
            camera_ok: false,
            servos_ok: false,
            autopilot_ok: false,
        }
    }
}

/// Mode numbers start here, above every ArduPilot vehicle's table (docs/groundstation.md).
pub const CUSTOM_MODE_BASE: u32 = 100;

/// `HEARTBEAT.custom_mode`: 100 + the mission state's number.
pub fn custom_mode(state: State) -> u32 {
    CUSTOM_MODE_BASE
        + match state {
            State::Idle => 0,
            State::Start => 1,
            State::Departure => 2,
            State::Tracking => 3,
            State::Approach => 4,
            State::Landing => 5,
            State::Landed => 6,
            State::Lost => 7,
            State::Manual => 8,
        }
}

/// The inverse of [`custom_mode`], for clients.
pub fn state_of_custom_mode(mode: u32) -> Option<State> {
    State::ALL.into_iter().find(|s| custom_mode(*s) == mode)
}

/// Pattern frame → local NED.
pub fn pattern_to_ned(v: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.x, -v.y, -v.z)
}

/// `booting`: the control loop has not run yet.
pub fn heartbeat(s: &Snapshot, booting: bool) -> MavMessage {
    let mut mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if s.flying {
        mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    match s.state {
        State::Manual => mode |= MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
        st if st.airborne() => {
            mode |= MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
        }
        _ => {}
    }
    let system_status = match s.state {
        _ if booting => MavState::MAV_STATE_BOOT,
        State::Lost => MavState::MAV_STATE_CRITICAL,
        st if st.airborne() || s.flying => MavState::MAV_STATE_ACTIVE,
        _ => MavState::MAV_STATE_STANDBY,
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: custom_mode(s.state),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_GENERIC,
        base_mode: mode,
        system_status,
        mavlink_version: 3,
    })
}

/// What the vehicle speaks: MAVLink 2, parameter values as C-cast floats; the version of this build in
/// the `flight_sw_version` layout (major, minor, patch, 255 = release).
pub fn autopilot_version() -> MavMessage {
    let part = |s: &str| s.parse::<u32>().unwrap_or(0) & 0xFF;
    let version = part(env!("CARGO_PKG_VERSION_MAJOR")) << 24
        | part(env!("CARGO_PKG_VERSION_MINOR")) << 16
        | part(env!("CARGO_PKG_VERSION_PATCH")) << 8
        | 0xFF;
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
        flight_sw_version: version,
        ..Default::default()
    })
}

/// Link counters reported in `SYS_STATUS`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Inbound frames or bytes thrown away: bad checksums, noise, unparsable payloads.
    pub malformed: u64,
    /// Protected messages refused for a missing, wrong or replayed signature.
    pub signature_rejected: u64,
    /// Inbound frames dropped by the rate limit.
    pub rate_limited: u64,
}

pub fn sys_status(s: &Snapshot, counters: &LinkCounters) -> MavMessage {
    use mavlink::dialects::common::MavSysStatusSensor as S;
    let camera = S::MAV_SYS_STATUS_SENSOR_VISION_POSITION;
    let servos = S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL;
    let autopilot =
        S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | S::MAV_SYS_STATUS_SENSOR_3D_GYRO | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL;
    let battery = S::MAV_SYS_STATUS_SENSOR_BATTERY;
    let present = camera | servos | autopilot | battery;
    // No geofence here: not present, not enabled; its health bit says "no breach", as
    // for a disabled fence, so that clients (MAVProxy) do not announce one.
    let mut health = S::MAV_SYS_STATUS_GEOFENCE;
    for (ok, bits) in
        [(s.camera_ok, camera), (s.servos_ok, servos), (s.autopilot_ok, autopilot), (s.battery_v.is_some(), battery)]
    {
        if ok {
            health |= bits;
        }
    }
    let clip = |n: u64| n.min(u16::MAX as u64) as u16;
    MavMessage::SYS_STATUS(SYS_STATUS_DATA {
        onboard_control_sensors_present: present,
        onboard_control_sensors_enabled: present,
        onboard_control_sensors_health: health,
        voltage_battery: s.battery_v.map_or(u16::MAX, |v| (v * 1000.0).clamp(0.0, 65534.0) as u16),
        current_battery: -1,
        battery_remaining: -1,
        errors_comm: clip(counters.malformed),
        errors_count1: clip(counters.signature_rejected),
        errors_count2: clip(counters.rate_limited),
        // Nothing beyond the classic bits exists here: no parachute, no geofence.
        onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
        onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
        onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
        ..Default::default()
    })
}

fn time_boot_ms(s: &Snapshot) -> u32 {
    (s.t_s.max(0.0) * 1000.0) as u32
}

pub fn attitude(s: &Snapshot) -> Option<MavMessage> {
    let (roll, pitch) = s.attitude_rad?;
    // NED yaw is clockwise from north; the IMU heading is counter-clockwise (0…2π).
    let yaw = crate::estimate::geometry::wrap_angle(-s.heading_rad.unwrap_or(0.0));
    Some(MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: time_boot_ms(s),
        roll: roll as f32,
        pitch: pitch as f32,
        yaw: yaw as f32,
        ..Default::default()
    }))
}

pub fn local_position(s: &Snapshot) -> Option<MavMessage> {
    let p = pattern_to_ned(s.position_m?);
    let v = pattern_to_ned(s.velocity_mps.unwrap_or_else(Vector3::zeros));
    Some(MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: time_boot_ms(s),
        x: p.x as f32,
        y: p.y as f32,
        z: p.z as f32,
        vx: v.x as f32,
        vy: v.y as f32,
        vz: v.z as f32,
    }))
}

/// The landing pad as a precision-landing target, in the UAV's yaw-aligned body frame
/// (forward, right, down), the way a level downward camera would see it.
pub fn landing_target(s: &Snapshot) -> MavMessage {
    let mut data = LANDING_TARGET_DATA {
        time_usec: (s.t_s.max(0.0) * 1e6) as u64,
        frame: MavFrame::MAV_FRAME_BODY_FRD,
        mavtype: LandingTargetType::LANDING_TARGET_TYPE_LIGHT_BEACON,
        q: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    };
    if let (Some(p), Some(yaw)) = (s.position_m, s.yaw_rad) {
        let d = s.pad_m - p;
        let forward_dir = Vector3::new(-yaw.cos(), -yaw.sin(), 0.0);
        let right_dir = Vector3::new(-yaw.sin(), yaw.cos(), 0.0);
        let (forward, right, down) = (d.dot(&forward_dir), d.dot(&right_dir), -d.z);
        data.angle_x = forward.atan2(down) as f32;
        data.angle_y = right.atan2(down) as f32;
        data.distance = d.norm() as f32;
        data.x = forward as f32;
        data.y = right as f32;
        data.z = down as f32;
        data.position_valid = MavBool::MAV_BOOL_TRUE;
    }
    MavMessage::LANDING_TARGET(data)
}

/// `NAMED_VALUE_FLOAT`s: `TRK_ERR` (m, distance from the setpoint) and `EST_CONF`.
pub fn named_values(s: &Snapshot) -> impl Iterator<Item = MavMessage> + '_ {
    let err = s.position_m.zip(s.setpoint_m).map(|(p, sp)| ("TRK_ERR", (p - sp).norm()));
    let conf = s.confidence.map(|c| ("EST_CONF", c));
    err.into_iter().chain(conf).map(move |(name, value)| {
        MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
            time_boot_ms: time_boot_ms(s),
            value: value as f32,
            name: name.into(),
        })
    })
}

/// `STATUSTEXT`s for `text`: one message up to 50 bytes, longer texts in chunks sharing an
/// id, as MAVLink 2 defines; the last chunk carries a NUL, so a text of a multiple of 50
/// bytes ends with an empty chunk.
pub fn status_texts(severity: MavSeverity, text: &str, id: u16) -> Vec<MavMessage> {
    let bytes = text.as_bytes();
    if bytes.len() <= 50 {
        return vec![MavMessage::STATUSTEXT(STATUSTEXT_DATA { severity, text: text.into(), id: 0, chunk_seq: 0 })];
    }
    bytes
        .chunks(50)
        .chain(bytes.len().is_multiple_of(50).then_some(&[][..]))
        .enumerate()
        .map(|(i, chunk)| {
            let mut buf = [0u8; 50];
            buf[..chunk.len()].copy_from_slice(chunk);
            MavMessage::STATUSTEXT(STATUSTEXT_DATA { severity, text: buf.into(), id, chunk_seq: i as u8 })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn custom_mode_round_trips_every_state() {
        for m in 100..109 {
            assert_eq!(state_of_custom_mode(m).map(custom_mode), Some(m));
        }
        assert_eq!(state_of_custom_mode(109), None);
        assert_eq!(state_of_custom_mode(3), None, "ArduCopter's numbers are not irland's");
    }

    #[test]
    fn the_pad_straight_ahead_and_below_gives_positive_forward_angle() {
        // UAV 0.6 m out and 0.3 m above the pad, nose towards the pattern (yaw 0).
        let pad = Vector3::new(0.6, 0.0, -0.02);
        let s = Snapshot {
            position_m: Some(Vector3::new(1.2, 0.0, 0.28)),
            yaw_rad: Some(0.0),
            pad_m: pad,
            ..Default::default()
        };
        let MavMessage::LANDING_TARGET(t) = landing_target(&s) else { unreachable!() };
        assert!(t.position_valid.contains(MavBool::MAV_BOOL_TRUE));
        assert!((t.x - 0.6).abs() < 1e-6 && t.y.abs() < 1e-6 && (t.z - 0.3).abs() < 1e-6);
        assert!((t.angle_x - (0.6f32).atan2(0.3)).abs() < 1e-6);
        // Turned 90° counter-clockwise, the pad (still at −x) is on the UAV's right.
        let s = Snapshot { yaw_rad: Some(std::f64::consts::FRAC_PI_2), ..s };
        let MavMessage::LANDING_TARGET(t) = landing_target(&s) else { unreachable!() };
        assert!(t.x.abs() < 1e-6 && (t.y - 0.6).abs() < 1e-6, "{t:?}");
        let none = landing_target(&Snapshot::default());
        let MavMessage::LANDING_TARGET(t) = none else { unreachable!() };
        assert!(!t.position_valid.contains(MavBool::MAV_BOOL_TRUE));
    }

    #[test]
    fn attitude_yaw_stays_within_plus_minus_pi() {
        for heading in [0.0, 3.0, 3.3, 6.26, 7.0, -4.0] {
            let s = Snapshot { attitude_rad: Some((0.0, 0.0)), heading_rad: Some(heading), ..Default::default() };
            let Some(MavMessage::ATTITUDE(a)) = attitude(&s) else { unreachable!() };
            assert!((-std::f32::consts::PI..=std::f32::consts::PI).contains(&a.yaw), "{heading} → {}", a.yaw);
        }
    }

    #[test]
    fn long_texts_are_chunked_and_short_ones_are_not() {
        assert_eq!(status_texts(MavSeverity::MAV_SEVERITY_INFO, "state: tracking", 7).len(), 1);
        let long = "state: manual: RC serial switch turned off: pilot has control";
        let parts = status_texts(MavSeverity::MAV_SEVERITY_WARNING, long, 7);
        assert_eq!(parts.len(), 2);
        let mut joined = Vec::new();
        for (i, m) in parts.iter().enumerate() {
            let MavMessage::STATUSTEXT(t) = m else { unreachable!() };
            assert_eq!((t.id, t.chunk_seq), (7, i as u8));
            joined.extend(t.text.iter().copied().take_while(|&b| b != 0));
        }
        assert_eq!(String::from_utf8(joined).unwrap(), long);
        assert_eq!(status_texts(MavSeverity::MAV_SEVERITY_INFO, &"x".repeat(100), 1).len(), 3, "NUL-terminated");
    }

    #[test]
    fn sys_status_reports_health_and_battery() {
        let s = Snapshot { camera_ok: true, autopilot_ok: false, battery_v: Some(11.1), ..Default::default() };
        let MavMessage::SYS_STATUS(st) = sys_status(&s, &LinkCounters { malformed: 3, ..Default::default() }) else {
            unreachable!()
        };
        assert!(st.onboard_control_sensors_health.contains(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_VISION_POSITION));
        assert!(!st.onboard_control_sensors_health.contains(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS));
        assert_eq!((st.voltage_battery, st.errors_comm), (11100, 3));
        // Bit by bit: present and enabled are exactly the devices irland has.
        use MavSysStatusSensor as B;
        let have = B::MAV_SYS_STATUS_SENSOR_VISION_POSITION
            | B::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | B::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | B::MAV_SYS_STATUS_SENSOR_3D_GYRO
            | B::MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | B::MAV_SYS_STATUS_SENSOR_BATTERY;
        assert_eq!(st.onboard_control_sensors_present, have);
        assert_eq!(st.onboard_control_sensors_enabled, have);
        assert!(!st.onboard_control_sensors_present.contains(B::MAV_SYS_STATUS_GEOFENCE), "no fence");
        assert!(st.onboard_control_sensors_health.contains(B::MAV_SYS_STATUS_GEOFENCE), "and no breach");
        assert_eq!(st.onboard_control_sensors_health - have, B::MAV_SYS_STATUS_GEOFENCE);
        assert!(st.onboard_control_sensors_present_extended.is_empty(), "no parachute");
        assert!(st.onboard_control_sensors_enabled_extended.is_empty());
        assert!(st.onboard_control_sensors_health_extended.is_empty());
    }
}
