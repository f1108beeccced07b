//! An emulator of the autopilot's side of the protocol.
//!
//! [`EmulatorCore`] is sans-IO: bytes in at a given time, response bytes out. It applies
//! CTRL_INPUT only for the axes whose `ctrl` bits are set, only while the RC's serial
//! switch is on and only until the command times out; it performs the motor start/stop
//! stick gesture; it answers polls from the vehicle state the simulator writes into it;
//! and it can corrupt, drop or withhold bytes. [`serve`] runs it over any async stream
//! (a `tokio::io::duplex` or a pseudo-terminal).

use std::sync::{Arc, Mutex};

use bytes::BytesMut;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

use super::codec::{
    ctrl, encode_frame, flight_mode, pd, poll, CtrlInput, HostDecoder, HostMessage, ImuCalcData, LlStatus, RcData,
};

/// Behaviour settings of the emulated autopilot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmulatorConfig {
    /// Serial commands older than this no longer apply (the RC takes over again).
    pub command_timeout_s: f64,
    /// How long the start/stop gesture must be held.
    pub gesture_hold_s: f64,
    /// The RC pilot's thrust stick while serial control is not in effect (0…4095).
    pub rc_thrust: i16,
    /// How this firmware reads the start/stop gesture (the sources disagree).
    pub gesture_firmware: GestureFirmware,
    /// The attitude controller follows a command this long after it arrived (the
    /// low-level processor's own processing).
    pub command_latency_s: f64,
    /// A uniform jitter of ± this much on the latency, drawn per command.
    pub command_jitter_s: f64,
    /// Which way this firmware's IMU angles and sticks count.
    pub axes: AxisSigns,
    /// IMU_CALCDATA's `height` and `dheight` count downwards. The protocol gives their
    /// units (mm, mm/s) but not their sign.
    pub height_counts_down: bool,
}

/// The sign conventions of one low-level firmware, against irland's (roll positive right
/// side down, pitch positive nose up, yaw counter-clockwise seen from above). The protocol
/// documentation does not state them and the public drivers disagree
/// (`ref/asctec-hl-protocol.md` §9.3), so each axis can count either way; a flag set means
/// the firmware counts that axis the other way round.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AxisSigns {
    /// IMU_CALCDATA's `angle_roll` is positive left side down.
    pub imu_roll_flipped: bool,
    /// `angle_nick` is positive nose down.
    pub imu_pitch_flipped: bool,
    /// `angle_yaw` counts clockwise.
    pub imu_yaw_flipped: bool,
    /// A positive pitch stick pitches the nose down.
    pub stick_pitch_flipped: bool,
    /// A positive roll stick rolls left side down.
    pub stick_roll_flipped: bool,
    /// A positive yaw stick turns clockwise.
    pub stick_yaw_flipped: bool,
}

fn signed(flipped: bool, v: f64) -> f64 {
    if flipped {
        -v
    } else {
        v
    }
}

fn signed_stick(flipped: bool, v: i16) -> i16 {
    if flipped {
        v.saturating_neg()
    } else {
        v
    }
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        EmulatorConfig {
            command_timeout_s: 0.2,
            gesture_hold_s: 0.5,
            rc_thrust: 0,
            gesture_firmware: GestureFirmware::Directional,
            command_latency_s: 0.0,
            command_jitter_s: 0.0,
            axes: AxisSigns::default(),
            height_counts_down: false,
        }
    }
}

/// The motor gestures a low-level firmware may take (`ref/asctec-hl-protocol.md` §6.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GestureFirmware {
    /// Yaw −2047 starts, +2047 stops (the HL SDK 2.0 example).
    #[default]
    Directional,
    /// Only yaw −2047 acts, and toggles (ccny, Clearpath).
    ToggleLeft,
    /// Only yaw +2047 acts, and toggles (ETH HLP).
    ToggleRight,
    /// Either full deflection toggles.
    ToggleEither,
    /// On/off by stick disabled (the HL SDK's `SF_SDK_DISABLE_MOTORONOFF_BY_STICK`).
    Disabled,
}

/// The RC's flight-mode switch (channel 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ModeSwitch {
    /// Attitude ("ACC") mode: sticks are angles and thrust.
    #[default]
    Attitude,
    /// Height control: thrust is a climb rate.
    Height,
    /// GPS position control: pitch/roll are velocities.
    Gps,
}

/// Injected link faults.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkFaults {
    /// Probability per byte (either direction) of a flipped bit.
    pub byte_error_rate: f64,
    /// Probability that a requested frame is not sent.
    pub frame_drop_rate: f64,
    /// Neither answer nor accept anything.
    pub silent: bool,
}

/// What the physics (or a test) says about the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleState {
    /// Roll, radians.
    pub roll_rad: f64,
    /// Pitch, radians.
    pub pitch_rad: f64,
    /// Yaw, radians, counter-clockwise.
    pub yaw_rad: f64,
    /// Battery voltage.
    pub battery_v: f64,
    /// Height above the start, metres.
    pub height_m: f64,
    /// Climb rate, m/s.
    pub climb_mps: f64,
}

/// The stick values in effect, after the serial/RC selection, in irland's sense of each
/// axis whatever the firmware's convention ([`AxisSigns`]): what the attitude controller
/// does, not the bytes it was sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EffectiveSticks {
    /// Pitch stick.
    pub pitch: i16,
    /// Roll stick.
    pub roll: i16,
    /// Yaw-rate stick.
    pub yaw: i16,
    /// Thrust stick.
    pub thrust: i16,
    /// Motors running.
    pub motors_on: bool,
    /// The thrust comes from the serial interface (not the RC).
    pub serial_thrust: bool,
}

const GESTURE_YAW: i16 = 2000;
const GESTURE_THRUST_MAX: i16 = 100;

/// Sans-IO emulator state.
#[derive(Debug)]
pub struct EmulatorCore {
    cfg: EmulatorConfig,
    decoder: HostDecoder,
    rx: BytesMut,
    /// The vehicle's state as the physics sets it.
    pub vehicle: VehicleState,
    /// The RC's serial switch.
    pub serial_switch_on: bool,
    /// The RC's thrust stick where the pilot holds it (from `EmulatorConfig::rc_thrust`).
    pub rc_thrust: i16,
    /// The RC's flight-mode switch.
    pub mode_switch: ModeSwitch,
    /// The RC link is lost: emergency mode, the serial interface disabled.
    pub rc_link_lost: bool,
    /// RC_DATA's serial-switch channel reads the other way than the switch (a remapped
    /// channel on the transmitter).
    pub rc_channel_inverted: bool,
    /// Faults injected on the link.
    pub faults: LinkFaults,
    motors_on: bool,
    last_ctrl: Option<(CtrlInput, f64)>,
    /// Commands waiting out the latency (when each takes effect), and the one in effect.
    in_flight: std::collections::VecDeque<(f64, CtrlInput)>,
    applied: Option<CtrlInput>,
    /// Start time and direction (−1 start, +1 stop) of a gesture being held.
    gesture: Option<(f64, i8)>,
    gesture_released: bool,
    rng: ChaCha8Rng,
    /// CTRL_INPUT commands and polls received.
    pub commands_received: u64,
    /// Polls received.
    pub polls_received: u64,
}

impl EmulatorCore {
    /// An emulator with `cfg`; `seed` drives its injected faults.
    pub fn new(cfg: EmulatorConfig, seed: u64) -> Self {
        EmulatorCore {
            rc_thrust: cfg.rc_thrust,
            cfg,
            decoder: HostDecoder::default(),
            rx: BytesMut::with_capacity(256),
            vehicle: VehicleState { battery_v: 12.4, ..Default::default() },
            serial_switch_on: true,
            mode_switch: ModeSwitch::Attitude,
            rc_link_lost: false,
            rc_channel_inverted: false,
            faults: LinkFaults::default(),
            motors_on: false,
            last_ctrl: None,
            in_flight: std::collections::VecDeque::new(),
            applied: None,
            gesture: None,
            gesture_released: true,
            rng: ChaCha8Rng::seed_from_u64(seed),
            commands_received: 0,
            polls_received: 0,
        }
    }

    /// The last CTRL_INPUT received.
    pub fn last_command(&self) -> Option<CtrlInput> {
        self.last_ctrl.map(|(c, _)| c)
    }

    /// The motors run.
    pub fn motors_on(&self) -> bool {
        self.motors_on
    }

    /// What the emulator's decoder skipped.
    pub fn decode_stats(&self) -> super::codec::DecodeStats {
        self.decoder.stats
    }

    fn corrupt(&mut self, bytes: &mut [u8]) {
        if self.faults.byte_error_rate <= 0.0 {
            return;
        }
        for b in bytes.iter_mut() {
            if self.rng.random_bool(self.faults.byte_error_rate.min(1.0)) {
                *b ^= 1 << self.rng.random_range(0..8);
            }
        }
    }

    /// Serial commands are taken: switch on, RC link up, a command recently.
    fn serial_active(&self, now_s: f64) -> bool {
        self.serial_switch_on
            && !self.rc_link_lost
            && self.last_ctrl.is_some_and(|(_, t)| now_s - t <= self.cfg.command_timeout_s)
    }

    /// Feeds bytes from the host; returns the bytes the autopilot sends back.
    pub fn receive(&mut self, bytes: &[u8], now_s: f64) -> BytesMut {
        let mut out = BytesMut::new();
        if self.faults.silent {
            return out;
        }
        let mut incoming = bytes.to_vec();
        self.corrupt(&mut incoming);
        self.rx.extend_from_slice(&incoming);
        while let Some(msg) = self.decoder.decode(&mut self.rx) {
            match msg {
                HostMessage::Ctrl(c) => {
                    self.commands_received += 1;
                    self.last_ctrl = Some((c, now_s));
                    self.queue_for_attitude_loop(c, now_s);
                    self.update_gesture(now_s);
                }
                HostMessage::Poll(mask) => {
                    self.polls_received += 1;
                    self.answer_poll(mask, &mut out);
                }
            }
        }
        let start = 0;
        self.corrupt(&mut out[start..]);
        out
    }

    /// Hands a command to the attitude loop after the latency (commands keep their order).
    fn queue_for_attitude_loop(&mut self, c: CtrlInput, now_s: f64) {
        let (latency, j) = (self.cfg.command_latency_s, self.cfg.command_jitter_s);
        if latency <= 0.0 && j <= 0.0 {
            self.applied = Some(c);
            return;
        }
        let jitter = if j > 0.0 { self.rng.random_range(-j..=j) } else { 0.0 };
        let due = (now_s + latency + jitter).max(self.in_flight.back().map_or(now_s, |b| b.0));
        self.in_flight.push_back((due, c));
    }

    fn answer_poll(&mut self, mask: u16, out: &mut BytesMut) {
        let v = self.vehicle;
        let mut send = |core: &mut Self, descriptor: u8, payload: &[u8]| {
            if core.faults.frame_drop_rate > 0.0 && core.rng.random_bool(core.faults.frame_drop_rate.min(1.0)) {
                return;
            }
            encode_frame(descriptor, payload, out);
        };
        if mask & poll::LL_STATUS != 0 {
            // The low nibble as ETH decodes it: 0x01 attitude, 0x03 height, 0x07 GPS.
            let mut mode = match self.mode_switch {
                ModeSwitch::Attitude => 0x01,
                ModeSwitch::Height => 0x03,
                ModeSwitch::Gps => 0x07,
            };
            if self.serial_switch_on {
                mode |= flight_mode::SERIAL_ENABLED;
            }
            if self.rc_link_lost {
                mode |= flight_mode::EMERGENCY;
            } else if self.last_ctrl.is_some() && self.serial_switch_on {
                mode |= flight_mode::SERIAL_ACTIVE;
            }
            let s = LlStatus {
                battery_voltage_1_mv: (v.battery_v * 1000.0).round().clamp(0.0, i16::MAX as f64) as i16,
                cpu_load: 1000,
                compass_enabled: 1,
                flying: self.motors_on as u8,
                motors_on: self.motors_on as u8,
                flight_mode: mode,
                chksum_error: self.decoder.stats.checksum_errors.min(255) as u8,
                ..LlStatus::default()
            };
            send(self, pd::LL_STATUS, &s.encode());
        }
        if mask & poll::IMU_CALCDATA != 0 {
            let mdeg = |r: f64| (r.to_degrees() * 1000.0).round() as i32;
            let a = self.cfg.axes;
            let imu = ImuCalcData {
                angle_nick_mdeg: mdeg(signed(a.imu_pitch_flipped, v.pitch_rad)),
                angle_roll_mdeg: mdeg(signed(a.imu_roll_flipped, v.roll_rad)),
                angle_yaw_mdeg: mdeg(signed(a.imu_yaw_flipped, v.yaw_rad).rem_euclid(std::f64::consts::TAU)),
                height_mm: (signed(self.cfg.height_counts_down, v.height_m) * 1000.0).round() as i32,
                dheight_mmps: (signed(self.cfg.height_counts_down, v.climb_mps) * 1000.0).round() as i32,
                acc_z_calib: 10000,
                ..ImuCalcData::default()
            };
            send(self, pd::IMU_CALCDATA, &imu.encode());
        }
        if mask & poll::RC_DATA != 0 {
            let mut rc = RcData { lock: 1, ..RcData::default() };
            rc.channels_out = [2047, 2047, self.rc_thrust.max(0) as u16, 2047, 0, 0, 0, 0];
            rc.channels_out[4] = if self.serial_switch_on != self.rc_channel_inverted { 4095 } else { 0 };
            rc.channels_out[5] = match self.mode_switch {
                ModeSwitch::Attitude => 0,
                ModeSwitch::Height => 2048,
                ModeSwitch::Gps => 4095,
            };
            rc.channels_in = rc.channels_out;
            send(self, pd::RC_DATA, &rc.encode());
        }
    }

    /// The motor gesture: thrust at minimum and full yaw held for `gesture_hold_s`, read
    /// as the configured firmware reads it. It must be released before it can act again.
    fn update_gesture(&mut self, now_s: f64) {
        let s = self.sticks_at(now_s);
        let dir = if s.thrust < GESTURE_THRUST_MAX && s.yaw <= -GESTURE_YAW {
            -1
        } else if s.thrust < GESTURE_THRUST_MAX && s.yaw >= GESTURE_YAW {
            1
        } else {
            0
        };
        if dir == 0 {
            self.gesture = None;
            self.gesture_released = true;
            return;
        }
        match self.gesture {
            Some((t0, d)) if d == dir => {
                if self.gesture_released && now_s - t0 >= self.cfg.gesture_hold_s {
                    self.motors_on = match (self.cfg.gesture_firmware, dir < 0) {
                        (GestureFirmware::Directional, left) => left,
                        (GestureFirmware::ToggleLeft, true)
                        | (GestureFirmware::ToggleRight, false)
                        | (GestureFirmware::ToggleEither, _) => !self.motors_on,
                        (GestureFirmware::ToggleLeft, false)
                        | (GestureFirmware::ToggleRight, true)
                        | (GestureFirmware::Disabled, _) => self.motors_on,
                    };
                    self.gesture_released = false;
                }
            }
            _ => self.gesture = Some((now_s, dir)),
        }
    }

    /// The stick values in effect as the firmware received them (the gesture reads these).
    fn sticks_at(&self, now_s: f64) -> EffectiveSticks {
        let rc = EffectiveSticks { thrust: self.rc_thrust, motors_on: self.motors_on, ..Default::default() };
        match self.applied {
            Some(c) if self.serial_active(now_s) => {
                let pick = |bit: i16, serial: i16, rc: i16| if c.ctrl & bit != 0 { serial } else { rc };
                EffectiveSticks {
                    pitch: pick(ctrl::PITCH, c.pitch.clamp(-2047, 2047), rc.pitch),
                    roll: pick(ctrl::ROLL, c.roll.clamp(-2047, 2047), rc.roll),
                    yaw: pick(ctrl::YAW, c.yaw.clamp(-2047, 2047), rc.yaw),
                    thrust: pick(ctrl::THRUST, c.thrust.clamp(0, 4095), rc.thrust),
                    motors_on: self.motors_on,
                    serial_thrust: c.ctrl & ctrl::THRUST != 0,
                }
            }
            _ => rc,
        }
    }

    /// The stick values the attitude controller follows now.
    pub fn effective_sticks(&mut self, now_s: f64) -> EffectiveSticks {
        while self.in_flight.front().is_some_and(|(t, _)| *t <= now_s) {
            self.applied = self.in_flight.pop_front().map(|(_, c)| c);
        }
        let (s, a) = (self.sticks_at(now_s), self.cfg.axes);
        EffectiveSticks {
            pitch: signed_stick(a.stick_pitch_flipped, s.pitch),
            roll: signed_stick(a.stick_roll_flipped, s.roll),
            yaw: signed_stick(a.stick_yaw_flipped, s.yaw),
            ..s
        }
    }

    /// Stops the motors at once (crash or touchdown of the simulated vehicle).
    pub fn force_motors_off(&mut self) {
        self.motors_on = false;
    }
}

/// Serves the emulator over a byte stream until the stream closes. Times are seconds
/// since `origin` on tokio's clock (so paused-time tests work).
pub async fn serve<S>(
    mut stream: S,
    core: Arc<Mutex<EmulatorCore>>,
    origin: tokio::time::Instant,
) -> std::io::Result<()>
where
    S: AsyncRead + AsyncWrite + Unpin,
{
    let mut buf = [0u8; 256];
    loop {
        let n = stream.read(&mut buf).await?;
        if n == 0 {
            return Ok(());
        }
        let now_s = origin.elapsed().as_secs_f64();
        let reply = core.lock().unwrap_or_else(|e| e.into_inner()).receive(&buf[..n], now_s);
        if !reply.is_empty() {
            stream.write_all(&reply).await?;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::codec::{encode_ctrl_input, encode_poll, VehicleDecoder, VehicleMessage};
    use super::*;

    fn send(core: &mut EmulatorCore, c: CtrlInput, t: f64) -> BytesMut {
        core.receive(&encode_ctrl_input(&c), t)
    }

    #[test]
    fn applies_only_selected_axes_while_the_switch_is_on() {
        let mut core = EmulatorCore::new(EmulatorConfig { rc_thrust: 1000, ..Default::default() }, 1);
        let c = CtrlInput { pitch: 300, roll: -400, yaw: 50, thrust: 2500, ctrl: ctrl::PITCH | ctrl::THRUST };
        send(&mut core, c, 0.0);
        let s = core.effective_sticks(0.01);
        assert_eq!((s.pitch, s.roll, s.yaw, s.thrust), (300, 0, 0, 2500));
        core.serial_switch_on = false;
        let s = core.effective_sticks(0.02);
        assert_eq!((s.pitch, s.thrust), (0, 1000));
    }

    #[test]
    fn a_firmware_with_other_signs_reports_and_acts_the_other_way_but_gestures_on_raw_sticks() {
        let axes = AxisSigns {
            imu_roll_flipped: true,
            imu_yaw_flipped: true,
            stick_pitch_flipped: true,
            stick_yaw_flipped: true,
            ..Default::default()
        };
        let mut core = EmulatorCore::new(EmulatorConfig { axes, ..Default::default() }, 1);
        core.vehicle.roll_rad = 0.2;
        core.vehicle.pitch_rad = 0.1;
        core.vehicle.yaw_rad = 0.5;
        let mut dec = VehicleDecoder::default();
        let mut out = core.receive(&encode_poll(poll::IMU_CALCDATA), 0.0);
        let Some(VehicleMessage::ImuCalc(imu)) = dec.decode(&mut out) else { panic!("no IMU_CALCDATA") };
        assert_eq!(imu.angle_roll_mdeg, -(0.2f64.to_degrees() * 1000.0).round() as i32);
        assert_eq!(imu.angle_nick_mdeg, (0.1f64.to_degrees() * 1000.0).round() as i32);
        assert_eq!(imu.angle_yaw_mdeg, ((std::f64::consts::TAU - 0.5).to_degrees() * 1000.0).round() as i32);
        let c = CtrlInput { pitch: 300, roll: -400, yaw: 50, thrust: 2500, ctrl: ctrl::ALL_AXES };
        send(&mut core, c, 0.0);
        let s = core.effective_sticks(0.01);
        assert_eq!((s.pitch, s.roll, s.yaw), (-300, -400, -50), "pitch and yaw act the other way");
        // The start gesture is yaw −2047 as sent, whatever the yaw stick's sense in flight.
        for i in 0..=60 {
            send(&mut core, CtrlInput { yaw: -2047, thrust: 0, ctrl: ctrl::ALL_AXES, ..c }, 0.02 + i as f64 * 0.01);
        }
        assert!(core.motors_on());
    }

    #[test]
    fn commands_time_out_to_rc() {
        let mut core = EmulatorCore::new(EmulatorConfig::default(), 1);
        send(&mut core, CtrlInput { thrust: 2000, ctrl: ctrl::ALL_AXES, ..Default::default() }, 0.0);
        assert_eq!(core.effective_sticks(0.1).thrust, 2000);
        assert_eq!(core.effective_sticks(0.5).thrust, 0);
    }

    #[test]
    fn commands_take_effect_after_the_latency_and_in_order() {
        let cfg = EmulatorConfig { command_latency_s: 0.008, command_jitter_s: 0.002, ..Default::default() };
        let mut core = EmulatorCore::new(cfg, 3);
        let cmd = |thrust| CtrlInput { thrust, ctrl: ctrl::ALL_AXES, ..Default::default() };
        send(&mut core, cmd(1000), 0.0);
        send(&mut core, cmd(2000), 0.001);
        assert_eq!(core.effective_sticks(0.005).thrust, 0, "not yet: at least 6 ms");
        assert_eq!(core.effective_sticks(0.0115).thrust, 2000, "both due within 10 ms + 1 ms");
        let mut fresh = EmulatorCore::new(cfg, 3);
        send(&mut fresh, cmd(1000), 0.0);
        let due = (0..200).map(|i| i as f64 * 1e-4).find(|&t| fresh.effective_sticks(t).thrust == 1000);
        assert!(due.is_some_and(|t| (0.006..=0.0101).contains(&t)), "{due:?}");
    }

    #[test]
    fn gesture_starts_and_stops_the_motors_and_must_be_released_to_act_again() {
        let mut core = EmulatorCore::new(EmulatorConfig::default(), 1);
        let start = CtrlInput { yaw: -2047, ctrl: ctrl::YAW | ctrl::THRUST, ..Default::default() };
        for i in 0..=30 {
            send(&mut core, start, i as f64 * 0.02);
        }
        assert!(core.motors_on());
        // Still held: nothing more happens; after release a stop gesture stops them.
        send(&mut core, CtrlInput { ctrl: ctrl::YAW | ctrl::THRUST, ..Default::default() }, 0.7);
        let stop = CtrlInput { yaw: 2047, ..start };
        for i in 0..=30 {
            send(&mut core, stop, 0.8 + i as f64 * 0.02);
        }
        assert!(!core.motors_on());
    }

    /// Holds a full-yaw gesture for 0.6 s, then centres the sticks; the motors after it.
    fn gesture(core: &mut EmulatorCore, yaw: i16, t0: f64) -> bool {
        let g = CtrlInput { yaw, ctrl: ctrl::YAW | ctrl::THRUST, ..Default::default() };
        for i in 0..=30 {
            send(core, g, t0 + i as f64 * 0.02);
        }
        send(core, CtrlInput { ctrl: ctrl::YAW | ctrl::THRUST, ..Default::default() }, t0 + 0.7);
        core.motors_on()
    }

    #[test]
    fn each_firmware_variant_reads_the_gesture_its_own_way() {
        let firmware = |f| EmulatorCore::new(EmulatorConfig { gesture_firmware: f, ..Default::default() }, 1);
        // (firmware, motors after −2047, after −2047 again, after +2047)
        for (f, want) in [
            (GestureFirmware::Directional, [true, true, false]),
            (GestureFirmware::ToggleLeft, [true, false, false]),
            (GestureFirmware::ToggleRight, [false, false, true]),
            (GestureFirmware::ToggleEither, [true, false, true]),
            (GestureFirmware::Disabled, [false, false, false]),
        ] {
            let mut core = firmware(f);
            let got = [gesture(&mut core, -2047, 0.0), gesture(&mut core, -2047, 1.0), gesture(&mut core, 2047, 2.0)];
            assert_eq!(got, want, "{f:?}");
        }
    }

    #[test]
    fn reports_mode_emergency_and_the_switch_channel() {
        let mut core = EmulatorCore::new(EmulatorConfig::default(), 1);
        let status = |core: &mut EmulatorCore, t: f64| {
            let mut out = core.receive(&encode_poll(poll::LL_STATUS | poll::RC_DATA), t);
            let mut d = VehicleDecoder::default();
            let (mut mode, mut rc) = (None, None);
            while let Some(m) = d.decode(&mut out) {
                match m {
                    VehicleMessage::LlStatus(s) => mode = Some(s.flight_mode),
                    VehicleMessage::Rc(r) => rc = Some(r.serial_switch_on()),
                    _ => {}
                }
            }
            (mode.unwrap(), rc.unwrap())
        };
        send(&mut core, CtrlInput::default(), 0.0);
        assert_eq!(status(&mut core, 0.01), (0x61, true));
        core.mode_switch = ModeSwitch::Height;
        core.rc_link_lost = true;
        assert_eq!(status(&mut core, 0.02), (0xA3, true), "height mode, emergency, serial not active");
        core.rc_channel_inverted = true;
        assert!(!status(&mut core, 0.03).1, "the channel reads the other way");
    }

    #[test]
    fn answers_polls_with_decodable_frames() {
        let mut core = EmulatorCore::new(EmulatorConfig::default(), 1);
        core.vehicle.battery_v = 11.8;
        core.vehicle.roll_rad = 0.1;
        let mut out = core.receive(&encode_poll(poll::LL_STATUS | poll::IMU_CALCDATA | poll::RC_DATA), 0.0);
        let mut d = VehicleDecoder::default();
        let mut got = Vec::new();
        while let Some(m) = d.decode(&mut out) {
            got.push(m);
        }
        assert_eq!(got.len(), 3);
        assert!(got.iter().any(|m| matches!(m, VehicleMessage::LlStatus(s) if s.battery_voltage_1_mv == 11800)));
        assert!(got.iter().any(|m| matches!(m, VehicleMessage::ImuCalc(i) if i.angle_roll_mdeg == 5730)));
    }

    #[test]
    fn silent_autopilot_answers_nothing() {
        let mut core = EmulatorCore::new(EmulatorConfig::default(), 1);
        core.faults.silent = true;
        assert!(core.receive(&encode_poll(poll::LL_STATUS), 0.0).is_empty());
    }
}
