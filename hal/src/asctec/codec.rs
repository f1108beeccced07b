//! Sans-IO codec for the AscTec autopilot's stock serial protocol ("protocol A" on
//! LL Serial 0): host commands `>*>di` (CTRL_INPUT) and `>*>p` (poll), and the
//! vehicle's `>*>`…`<#<` data frames and `>a?a<` acknowledgements.
//!
//! Frame: `3E 2A 3E | len u16 LE | PD u8 | payload[len] | CRC16 LE | 3C 23 3C`, the CRC
//! over the payload only (reflected CRC-CCITT, init 0x00FF). The decoders never clear a
//! partial frame, resynchronise byte by byte, cap the length field and count what they
//! skip.

use bytes::{Buf, BufMut, BytesMut};

/// `>*>`: start of every frame and command.
pub const START: [u8; 3] = *b">*>";
/// `<#<`: end of a data frame.
pub const STOP: [u8; 3] = *b"<#<";
/// Largest payload accepted; the largest stock structure is 92 bytes.
pub const MAX_PAYLOAD: usize = 256;
/// Frame overhead around the payload.
pub const FRAME_OVERHEAD: usize = 11;

/// Packet descriptors of the structures decoded here.
pub mod pd {
    /// Low-level status.
    pub const LL_STATUS: u8 = 0x02;
    /// Attitude, rates, accelerations and height.
    pub const IMU_CALCDATA: u8 = 0x03;
    /// RC channels.
    pub const RC_DATA: u8 = 0x15;
    /// GPS fix.
    pub const GPS_DATA: u8 = 0x23;
}

/// Poll request bits.
pub mod poll {
    /// Request LL_STATUS.
    pub const LL_STATUS: u16 = 0x0001;
    /// Request IMU_CALCDATA.
    pub const IMU_CALCDATA: u16 = 0x0004;
    /// Request RC_DATA.
    pub const RC_DATA: u16 = 0x0008;
    /// Request GPS_DATA.
    pub const GPS_DATA: u16 = 0x0080;
}

/// CTRL_INPUT `ctrl` bits: which axes come from serial.
pub mod ctrl {
    /// Pitch from serial.
    pub const PITCH: i16 = 0x01;
    /// Roll from serial.
    pub const ROLL: i16 = 0x02;
    /// Yaw rate from serial.
    pub const YAW: i16 = 0x04;
    /// Thrust from serial.
    pub const THRUST: i16 = 0x08;
    /// All four axes.
    pub const ALL_AXES: i16 = 0x0F;
}

/// LL_STATUS flightMode bits.
pub mod flight_mode {
    /// The RC's serial switch allows serial control.
    pub const SERIAL_ENABLED: u16 = 0x20;
    /// Serial commands are arriving and in use.
    pub const SERIAL_ACTIVE: u16 = 0x40;
    /// The autopilot is in its emergency mode.
    pub const EMERGENCY: u16 = 0x80;
}

/// The CRC: poly 0x1021 reflected, register starting at 0x00FF, no final XOR (check 0x9DB8).
pub const CRC_ASCTEC: crc::Algorithm<u16> = crc::Algorithm {
    width: 16,
    poly: 0x1021,
    // The catalogue convention gives init unreflected; the AscTec routine starts its
    // LSB-first register at 0x00FF, which is 0xFF00 here.
    init: 0xFF00,
    refin: true,
    refout: true,
    xorout: 0x0000,
    check: 0x9DB8,
    residue: 0x0000,
};

static CRC: crc::Crc<u16> = crc::Crc::<u16>::new(&CRC_ASCTEC);

/// The protocol's CRC-16 of a payload.
pub fn crc16(payload: &[u8]) -> u16 {
    CRC.checksum(payload)
}

/// Stick command (CTRL_INPUT), in the autopilot's stick units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CtrlInput {
    /// −2047…2047; ±2047 ≈ ±51.2° attitude.
    pub pitch: i16,
    /// −2047…2047; ±2047 ≈ ±51.2° attitude.
    pub roll: i16,
    /// −2047…2047: a yaw-rate command.
    pub yaw: i16,
    /// 0…4095 collective.
    pub thrust: i16,
    /// Which axes the command sets ([`ctrl`] bits).
    pub ctrl: i16,
}

impl CtrlInput {
    /// chksum = pitch + roll + yaw + thrust + ctrl + 0xAAAA, wrapping in 16 bits.
    pub fn checksum(&self) -> i16 {
        [self.pitch, self.roll, self.yaw, self.thrust, self.ctrl]
            .iter()
            .fold(0xAAAAu16 as i16, |acc, v| acc.wrapping_add(*v))
    }
}

/// A message from the host to the autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HostMessage {
    /// A stick command.
    Ctrl(CtrlInput),
    /// A telemetry poll ([`poll`] bits).
    Poll(u16),
}

/// Length of an encoded CTRL_INPUT.
pub const CTRL_INPUT_LEN: usize = 17;

/// The bytes of a CTRL_INPUT.
pub fn encode_ctrl_input(c: &CtrlInput) -> [u8; CTRL_INPUT_LEN] {
    let mut out = [0u8; CTRL_INPUT_LEN];
    out[..5].copy_from_slice(b">*>di");
    for (i, v) in [c.pitch, c.roll, c.yaw, c.thrust, c.ctrl, c.checksum()].iter().enumerate() {
        out[5 + 2 * i..7 + 2 * i].copy_from_slice(&v.to_le_bytes());
    }
    out
}

/// The bytes of a poll request.
pub fn encode_poll(mask: u16) -> [u8; 6] {
    let m = mask.to_le_bytes();
    [b'>', b'*', b'>', b'p', m[0], m[1]]
}

impl HostMessage {
    /// Appends the message's bytes.
    pub fn encode_into(&self, dst: &mut BytesMut) {
        match self {
            HostMessage::Ctrl(c) => dst.put_slice(&encode_ctrl_input(c)),
            HostMessage::Poll(m) => dst.put_slice(&encode_poll(*m)),
        }
    }
}

/// LL_STATUS (PD 0x02).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LlStatus {
    /// Main battery, mV.
    pub battery_voltage_1_mv: i16,
    /// Second battery input, mV.
    pub battery_voltage_2_mv: i16,
    /// Status word.
    pub status: i16,
    /// Low-level loop cycles per second.
    pub cpu_load: i16,
    /// Compass in use.
    pub compass_enabled: u8,
    /// CTRL_INPUT frames whose checksum failed.
    pub chksum_error: u8,
    /// Motors running with thrust.
    pub flying: u8,
    /// Motors spinning.
    pub motors_on: u8,
    /// [`flight_mode`] bits.
    pub flight_mode: u16,
    /// Seconds since power-up.
    pub up_time: i16,
}

/// The fields of IMU_CALCDATA (PD 0x03) the daemon uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ImuCalcData {
    /// Pitch ("nick"), 1/1000 degree.
    pub angle_nick_mdeg: i32,
    /// Roll, 1/1000 degree.
    pub angle_roll_mdeg: i32,
    /// 0…360000.
    pub angle_yaw_mdeg: i32,
    /// Bias-free gyro, 0.0154 °/s per LSB.
    pub angvel_nick: i32,
    /// Roll rate, 0.0154 °/s per LSB.
    pub angvel_roll: i32,
    /// Yaw rate, 0.0154 °/s per LSB.
    pub angvel_yaw: i32,
    /// Calibrated accelerations, 10000 = 1 g.
    pub acc_x_calib: i16,
    /// Calibrated y acceleration, 10000 = 1 g.
    pub acc_y_calib: i16,
    /// Calibrated z acceleration, 10000 = 1 g.
    pub acc_z_calib: i16,
    /// Fused height, mm, and its rate, mm/s.
    pub height_mm: i32,
    /// Height rate, mm/s.
    pub dheight_mmps: i32,
}

/// Payload length of IMU_CALCDATA.
pub const IMU_CALCDATA_LEN: usize = 92;
/// Payload length of LL_STATUS.
pub const LL_STATUS_LEN: usize = 16;
/// Payload length of RC_DATA.
pub const RC_DATA_LEN: usize = 33;

/// RC_DATA (PD 0x15).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RcData {
    /// Raw receiver channels.
    pub channels_in: [u16; 8],
    /// Bias-free, 0…4095; index 4 is the serial-interface switch (> 2048 = enabled).
    pub channels_out: [u16; 8],
    /// Receiver lock.
    pub lock: u8,
}

impl RcData {
    /// The serial-interface switch (channel 5) is on.
    pub fn serial_switch_on(&self) -> bool {
        self.channels_out[4] > 2048
    }
}

/// A decoded frame from the autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VehicleMessage {
    /// LL_STATUS.
    LlStatus(LlStatus),
    /// IMU_CALCDATA.
    ImuCalc(ImuCalcData),
    /// RC_DATA.
    Rc(RcData),
    /// `>a` PD `a<`: a command was accepted.
    Ack(u8),
    /// A valid frame of a structure not decoded here.
    Other {
        /// Its packet descriptor.
        descriptor: u8,
        /// Its payload length.
        len: usize,
    },
}

fn i16_at(p: &[u8], o: usize) -> i16 {
    i16::from_le_bytes([p[o], p[o + 1]])
}
/// A payload of `len` bytes can be the C struct of `size` bytes: no shorter, and longer
/// only by the padding to 4-byte alignment a compiler may add (RC_DATA's 33 bytes may
/// arrive as 34 or 36, `ref/asctec-hl-protocol.md` §4.6). The CRC does not cover the
/// descriptor, so a flipped descriptor bit (IMU_CALCDATA 0x03 → LL_STATUS 0x02) is
/// caught here, by the length, or a 92-byte IMU frame would be read as a status whose
/// flight-mode word is an angular rate.
fn fits(len: usize, size: usize) -> bool {
    (size..=size.div_ceil(4) * 4).contains(&len)
}

fn u16_at(p: &[u8], o: usize) -> u16 {
    u16::from_le_bytes([p[o], p[o + 1]])
}
fn i32_at(p: &[u8], o: usize) -> i32 {
    i32::from_le_bytes([p[o], p[o + 1], p[o + 2], p[o + 3]])
}

impl LlStatus {
    /// Parses the payload; `None` when its length is not this struct's.
    pub fn decode(p: &[u8]) -> Option<Self> {
        fits(p.len(), LL_STATUS_LEN).then(|| LlStatus {
            battery_voltage_1_mv: i16_at(p, 0),
            battery_voltage_2_mv: i16_at(p, 2),
            status: i16_at(p, 4),
            cpu_load: i16_at(p, 6),
            compass_enabled: p[8],
            chksum_error: p[9],
            flying: p[10],
            motors_on: p[11],
            flight_mode: u16_at(p, 12),
            up_time: i16_at(p, 14),
        })
    }

    /// The payload bytes (for the emulator).
    pub fn encode(&self) -> [u8; LL_STATUS_LEN] {
        let mut p = [0u8; LL_STATUS_LEN];
        p[0..2].copy_from_slice(&self.battery_voltage_1_mv.to_le_bytes());
        p[2..4].copy_from_slice(&self.battery_voltage_2_mv.to_le_bytes());
        p[4..6].copy_from_slice(&self.status.to_le_bytes());
        p[6..8].copy_from_slice(&self.cpu_load.to_le_bytes());
        p[8] = self.compass_enabled;
        p[9] = self.chksum_error;
        p[10] = self.flying;
        p[11] = self.motors_on;
        p[12..14].copy_from_slice(&self.flight_mode.to_le_bytes());
        p[14..16].copy_from_slice(&self.up_time.to_le_bytes());
        p
    }
}

impl ImuCalcData {
    /// Parses the payload; `None` when its length is not this struct's.
    pub fn decode(p: &[u8]) -> Option<Self> {
        fits(p.len(), IMU_CALCDATA_LEN).then(|| ImuCalcData {
            angle_nick_mdeg: i32_at(p, 0),
            angle_roll_mdeg: i32_at(p, 4),
            angle_yaw_mdeg: i32_at(p, 8),
            angvel_nick: i32_at(p, 12),
            angvel_roll: i32_at(p, 16),
            angvel_yaw: i32_at(p, 20),
            acc_x_calib: i16_at(p, 24),
            acc_y_calib: i16_at(p, 26),
            acc_z_calib: i16_at(p, 28),
            height_mm: i32_at(p, 76),
            dheight_mmps: i32_at(p, 80),
        })
    }

    /// The payload bytes (for the emulator).
    pub fn encode(&self) -> [u8; IMU_CALCDATA_LEN] {
        let mut p = [0u8; IMU_CALCDATA_LEN];
        let i32s = [
            (0, self.angle_nick_mdeg),
            (4, self.angle_roll_mdeg),
            (8, self.angle_yaw_mdeg),
            (12, self.angvel_nick),
            (16, self.angvel_roll),
            (20, self.angvel_yaw),
            (76, self.height_mm),
            (80, self.dheight_mmps),
        ];
        for (o, v) in i32s {
            p[o..o + 4].copy_from_slice(&v.to_le_bytes());
        }
        for (o, v) in [(24, self.acc_x_calib), (26, self.acc_y_calib), (28, self.acc_z_calib)] {
            p[o..o + 2].copy_from_slice(&v.to_le_bytes());
        }
        p
    }
}

impl RcData {
    /// Parses the payload; `None` when its length is not this struct's.
    pub fn decode(p: &[u8]) -> Option<Self> {
        if !fits(p.len(), RC_DATA_LEN) {
            return None;
        }
        let mut r = RcData { lock: p[32], ..RcData::default() };
        for i in 0..8 {
            r.channels_in[i] = u16_at(p, 2 * i);
            r.channels_out[i] = u16_at(p, 16 + 2 * i);
        }
        Some(r)
    }

    /// The payload bytes (for the emulator).
    pub fn encode(&self) -> [u8; RC_DATA_LEN] {
        let mut p = [0u8; RC_DATA_LEN];
        for i in 0..8 {
            p[2 * i..2 * i + 2].copy_from_slice(&self.channels_in[i].to_le_bytes());
            p[16 + 2 * i..18 + 2 * i].copy_from_slice(&self.channels_out[i].to_le_bytes());
        }
        p[32] = self.lock;
        p
    }
}

/// Wraps a payload into a data frame.
pub fn encode_frame(descriptor: u8, payload: &[u8], dst: &mut BytesMut) {
    dst.reserve(payload.len() + FRAME_OVERHEAD);
    dst.put_slice(&START);
    dst.put_u16_le(payload.len() as u16);
    dst.put_u8(descriptor);
    dst.put_slice(payload);
    dst.put_u16_le(crc16(payload));
    dst.put_slice(&STOP);
}

/// What a decoder skipped, for link statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// Frames decoded.
    pub frames: u64,
    /// Frames whose CRC failed.
    pub crc_errors: u64,
    /// False starts (bad length or stop string) that forced a one-byte resync.
    pub resyncs: u64,
    /// Bytes discarded outside any frame.
    pub dropped_bytes: u64,
    /// Commands whose additive checksum was wrong (emulator side).
    pub checksum_errors: u64,
}

/// Drops everything before the next `>`, keeping a possible prefix at the end.
fn skip_to_marker(src: &mut BytesMut, stats: &mut DecodeStats) -> bool {
    match src.iter().position(|&b| b == b'>') {
        Some(0) => true,
        Some(i) => {
            stats.dropped_bytes += i as u64;
            src.advance(i);
            true
        }
        None => {
            stats.dropped_bytes += src.len() as u64;
            src.clear();
            false
        }
    }
}

fn drop_one(src: &mut BytesMut, stats: &mut DecodeStats) {
    stats.resyncs += 1;
    stats.dropped_bytes += 1;
    src.advance(1);
}

/// Decoder of vehicle → host traffic.
#[derive(Debug, Default)]
pub struct VehicleDecoder {
    /// What was decoded and skipped.
    pub stats: DecodeStats,
}

impl VehicleDecoder {
    /// Decodes the next message from `src`, leaving incomplete data in place.
    pub fn decode(&mut self, src: &mut BytesMut) -> Option<VehicleMessage> {
        loop {
            if !skip_to_marker(src, &mut self.stats) {
                return None;
            }
            if src.len() < 2 {
                return None;
            }
            match src[1] {
                b'a' => {
                    if src.len() < 5 {
                        return None;
                    }
                    if src[3] == b'a' && src[4] == b'<' {
                        let pd = src[2];
                        src.advance(5);
                        return Some(VehicleMessage::Ack(pd));
                    }
                    drop_one(src, &mut self.stats);
                }
                b'*' => {
                    if src.len() < 3 {
                        return None;
                    }
                    if src[2] != b'>' {
                        drop_one(src, &mut self.stats);
                        continue;
                    }
                    if src.len() < 6 {
                        return None;
                    }
                    let len = u16::from_le_bytes([src[3], src[4]]) as usize;
                    if len > MAX_PAYLOAD {
                        drop_one(src, &mut self.stats);
                        continue;
                    }
                    let total = len + FRAME_OVERHEAD;
                    if src.len() < total {
                        return None;
                    }
                    if src[total - 3..total] != STOP {
                        drop_one(src, &mut self.stats);
                        continue;
                    }
                    let descriptor = src[5];
                    let payload = &src[6..6 + len];
                    let crc = u16::from_le_bytes([src[6 + len], src[7 + len]]);
                    if crc != crc16(payload) {
                        self.stats.crc_errors += 1;
                        self.stats.dropped_bytes += total as u64;
                        src.advance(total);
                        continue;
                    }
                    let msg = match descriptor {
                        pd::LL_STATUS => LlStatus::decode(payload).map(VehicleMessage::LlStatus),
                        pd::IMU_CALCDATA => ImuCalcData::decode(payload).map(VehicleMessage::ImuCalc),
                        pd::RC_DATA => RcData::decode(payload).map(VehicleMessage::Rc),
                        _ => None,
                    }
                    .unwrap_or(VehicleMessage::Other { descriptor, len });
                    src.advance(total);
                    self.stats.frames += 1;
                    return Some(msg);
                }
                _ => drop_one(src, &mut self.stats),
            }
        }
    }
}

/// Decoder of host → vehicle traffic (the emulator's side).
#[derive(Debug, Default)]
pub struct HostDecoder {
    /// What was decoded and skipped.
    pub stats: DecodeStats,
}

impl HostDecoder {
    /// The next complete message in `src`, consuming its bytes; `None` until one is complete.
    pub fn decode(&mut self, src: &mut BytesMut) -> Option<HostMessage> {
        loop {
            if !skip_to_marker(src, &mut self.stats) {
                return None;
            }
            if src.len() < 4 {
                return None;
            }
            if src[1] != b'*' || src[2] != b'>' {
                drop_one(src, &mut self.stats);
                continue;
            }
            match src[3] {
                b'p' => {
                    if src.len() < 6 {
                        return None;
                    }
                    let mask = u16::from_le_bytes([src[4], src[5]]);
                    src.advance(6);
                    self.stats.frames += 1;
                    return Some(HostMessage::Poll(mask));
                }
                b'd' => {
                    if src.len() < 5 {
                        return None;
                    }
                    if src[4] != b'i' {
                        drop_one(src, &mut self.stats);
                        continue;
                    }
                    if src.len() < CTRL_INPUT_LEN {
                        return None;
                    }
                    let v = |i: usize| i16::from_le_bytes([src[5 + 2 * i], src[6 + 2 * i]]);
                    let c = CtrlInput { pitch: v(0), roll: v(1), yaw: v(2), thrust: v(3), ctrl: v(4) };
                    let sum = v(5);
                    if sum != c.checksum() {
                        // Like the autopilot: a command with a bad checksum is ignored.
                        self.stats.checksum_errors += 1;
                        drop_one(src, &mut self.stats);
                        continue;
                    }
                    src.advance(CTRL_INPUT_LEN);
                    self.stats.frames += 1;
                    return Some(HostMessage::Ctrl(c));
                }
                _ => drop_one(src, &mut self.stats),
            }
        }
    }
}

/// `tokio_util` codec for the host side: encodes [`HostMessage`], decodes
/// [`VehicleMessage`].
#[derive(Debug, Default)]
pub struct HostCodec {
    /// The vehicle → host decoder.
    pub decoder: VehicleDecoder,
}

impl tokio_util::codec::Decoder for HostCodec {
    type Item = VehicleMessage;
    type Error = std::io::Error;
    fn decode(&mut self, src: &mut BytesMut) -> Result<Option<Self::Item>, Self::Error> {
        Ok(self.decoder.decode(src))
    }
}

impl tokio_util::codec::Encoder<HostMessage> for HostCodec {
    type Error = std::io::Error;
    fn encode(&mut self, item: HostMessage, dst: &mut BytesMut) -> Result<(), Self::Error> {
        item.encode_into(dst);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace().map(|b| u8::from_str_radix(b, 16).unwrap()).collect()
    }

    #[test]
    fn crc_matches_the_check_values() {
        assert_eq!(crc16(b"123456789"), 0x9DB8);
        assert_eq!(crc16(b""), 0x00FF);
    }

    #[test]
    fn commands_match_the_reference_vectors() {
        assert_eq!(encode_poll(poll::LL_STATUS | poll::IMU_CALCDATA).to_vec(), hex("3E 2A 3E 70 05 00"));
        assert_eq!(encode_poll(0x0200).to_vec(), hex("3E 2A 3E 70 00 02"));
        let c = CtrlInput { pitch: 100, roll: -200, yaw: 0, thrust: 1500, ctrl: 0x0F };
        assert_eq!(c.checksum() as u16, 0xB031);
        assert_eq!(encode_ctrl_input(&c).to_vec(), hex("3E 2A 3E 64 69 64 00 38 FF 00 00 DC 05 0F 00 31 B0"));
        let gesture = CtrlInput { yaw: -2047, ctrl: 0x0C, ..CtrlInput::default() };
        assert_eq!(encode_ctrl_input(&gesture).to_vec(), hex("3E 2A 3E 64 69 00 00 00 00 01 F8 00 00 0C 00 B7 A2"));
        let neutral = CtrlInput { ctrl: 0x0C, ..CtrlInput::default() };
        assert_eq!(encode_ctrl_input(&neutral).to_vec(), hex("3E 2A 3E 64 69 00 00 00 00 00 00 00 00 0C 00 B6 AA"));
    }

    const LL_FRAME: &str = "3E 2A 3E 10 00 02 18 2E 00 00 00 00 E8 03 01 00 00 00 21 00 00 00 52 1D 3C 23 3C";

    #[test]
    fn decodes_the_reference_ll_status_frame() {
        let mut buf = BytesMut::from(&hex(LL_FRAME)[..]);
        let mut d = VehicleDecoder::default();
        let msg = d.decode(&mut buf).unwrap();
        let VehicleMessage::LlStatus(s) = msg else { panic!("{msg:?}") };
        assert_eq!(s.battery_voltage_1_mv, 11800);
        assert_eq!(s.cpu_load, 1000);
        assert_eq!(s.flight_mode, 0x21);
        assert!(buf.is_empty());
        let mut re = BytesMut::new();
        encode_frame(pd::LL_STATUS, &s.encode(), &mut re);
        assert_eq!(re.to_vec(), hex(LL_FRAME));
    }

    #[test]
    fn frames_split_at_every_position_decode_once() {
        let frame = hex(LL_FRAME);
        for split in 0..=frame.len() {
            let mut d = VehicleDecoder::default();
            let mut buf = BytesMut::from(&frame[..split]);
            let first = d.decode(&mut buf);
            buf.extend_from_slice(&frame[split..]);
            let second = d.decode(&mut buf);
            let got: Vec<_> = first.into_iter().chain(second).collect();
            assert_eq!(got.len(), 1, "split at {split}");
            assert_eq!(d.stats.dropped_bytes, 0);
        }
    }

    #[test]
    fn garbage_false_starts_and_bad_crc_are_skipped() {
        let good = hex(LL_FRAME);
        let mut bad_crc = good.clone();
        bad_crc[10] ^= 0x01;
        let mut stream = b"noise>>*".to_vec();
        stream.extend_from_slice(b">*"); // stray start: length would be ~0x3E2A
        stream.extend_from_slice(&good);
        stream.extend_from_slice(&bad_crc);
        stream.extend_from_slice(&hex("3E 61 64 61 3C"));
        stream.extend_from_slice(&good);
        let mut buf = BytesMut::from(&stream[..]);
        let mut d = VehicleDecoder::default();
        let mut got = Vec::new();
        while let Some(m) = d.decode(&mut buf) {
            got.push(m);
        }
        assert_eq!(got.len(), 3, "{got:?}");
        assert!(matches!(got[0], VehicleMessage::LlStatus(_)));
        assert_eq!(got[1], VehicleMessage::Ack(0x64));
        assert!(matches!(got[2], VehicleMessage::LlStatus(_)));
        assert_eq!(d.stats.crc_errors, 1);
        assert!(d.stats.resyncs > 0);
    }

    #[test]
    fn oversized_length_does_not_stall() {
        let mut stream = hex("3E 2A 3E FF FF 02");
        stream.extend_from_slice(&hex(LL_FRAME));
        let mut buf = BytesMut::from(&stream[..]);
        let mut d = VehicleDecoder::default();
        assert!(matches!(d.decode(&mut buf), Some(VehicleMessage::LlStatus(_))));
    }

    #[test]
    fn host_decoder_reads_commands_one_byte_at_a_time() {
        let c = CtrlInput { pitch: 100, roll: -200, yaw: 0, thrust: 1500, ctrl: 0x0F };
        let mut stream = encode_ctrl_input(&c).to_vec();
        stream.extend_from_slice(&encode_poll(5));
        let mut corrupted = encode_ctrl_input(&c).to_vec();
        corrupted[7] ^= 0x10;
        stream.extend_from_slice(&corrupted);
        let mut d = HostDecoder::default();
        let mut buf = BytesMut::new();
        let mut got = Vec::new();
        for b in stream {
            buf.put_u8(b);
            while let Some(m) = d.decode(&mut buf) {
                got.push(m);
            }
        }
        assert_eq!(got, vec![HostMessage::Ctrl(c), HostMessage::Poll(5)]);
        assert_eq!(d.stats.checksum_errors, 1);
    }

    #[test]
    fn telemetry_structs_round_trip() {
        let imu = ImuCalcData { angle_nick_mdeg: -1234, angle_roll_mdeg: 5678, height_mm: 480, ..Default::default() };
        assert_eq!(ImuCalcData::decode(&imu.encode()), Some(imu));
        let mut rc = RcData { lock: 1, ..Default::default() };
        rc.channels_out[4] = 4095;
        assert!(RcData::decode(&rc.encode()).unwrap().serial_switch_on());
    }

    #[test]
    fn a_padded_struct_decodes_and_a_flipped_descriptor_does_not() {
        let mut rc = RcData { lock: 1, ..Default::default() };
        rc.channels_out[4] = 4095;
        let mut padded = rc.encode().to_vec();
        padded.extend_from_slice(&[0, 0, 0]);
        assert_eq!(RcData::decode(&padded), Some(rc), "RC_DATA padded to 36 bytes");
        padded.push(0);
        assert_eq!(RcData::decode(&padded), None, "37 bytes is no padding of 33");
        assert_eq!(RcData::decode(&rc.encode()[..32]), None);

        // IMU_CALCDATA (0x03) whose descriptor lost its low bit on the wire: a valid CRC
        // over 92 bytes tagged LL_STATUS (0x02) is not a status.
        let imu = ImuCalcData { angvel_nick: 0, ..Default::default() };
        let mut wire = BytesMut::new();
        encode_frame(pd::LL_STATUS, &imu.encode(), &mut wire);
        let msg = VehicleDecoder::default().decode(&mut wire);
        assert_eq!(msg, Some(VehicleMessage::Other { descriptor: pd::LL_STATUS, len: IMU_CALCDATA_LEN }));
    }
}
