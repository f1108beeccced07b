//! Byte stream → MAVLink frames, sans-IO, for datagrams and serial radios alike. Frame
//! boundaries come from the header; checksums and payloads are the `mavlink` crate's.
//! A byte that does not start a valid frame is dropped and counted, and the search
//! resumes at the next start marker — as the reference C parser resynchronises.

use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkV1MessageRaw, MAVLinkV2MessageRaw, MavlinkVersion, Message};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const V1_OVERHEAD: usize = 1 + 5 + 2;
const V2_MIN_HEADER: usize = 9;
const V2_SYSID32_EXTRA: usize = 3;
const V2_SIGNATURE: usize = 13;
const IFLAG_SIGNED: u8 = 0x01;
const IFLAG_SYSID32: u8 = 0x02;
const SUPPORTED_IFLAGS: u8 = IFLAG_SIGNED | IFLAG_SYSID32;
/// Buffered bytes beyond this without a frame are discarded (a stream of garbage).
const MAX_BUFFERED: usize = 4 * 1024;

/// One frame with a valid checksum, as received.
#[derive(Clone)]
pub enum RawFrame {
    V1(MAVLinkV1MessageRaw),
    V2(MAVLinkV2MessageRaw),
}

impl RawFrame {
    pub fn version(&self) -> MavlinkVersion {
        match self {
            RawFrame::V1(_) => MavlinkVersion::V1,
            RawFrame::V2(_) => MavlinkVersion::V2,
        }
    }

    pub fn system_id(&self) -> u32 {
        match self {
            RawFrame::V1(r) => r.system_id() as u32,
            RawFrame::V2(r) => r.system_id(),
        }
    }

    /// (system, component) of the sender; MAVLink 2's 32-bit system ids clipped to 8 bits,
    /// as the common dialect addresses systems.
    pub fn sender(&self) -> (u8, u8) {
        (self.system_id().min(255) as u8, self.component_id())
    }

    pub fn component_id(&self) -> u8 {
        match self {
            RawFrame::V1(r) => r.component_id(),
            RawFrame::V2(r) => r.component_id(),
        }
    }

    pub fn message_id(&self) -> u32 {
        match self {
            RawFrame::V1(r) => r.message_id() as u32,
            RawFrame::V2(r) => r.message_id(),
        }
    }

    /// Signed MAVLink 2 frame (the signature itself is checked by `signing`).
    pub fn signed(&self) -> bool {
        matches!(self, RawFrame::V2(r) if r.incompatibility_flags() & IFLAG_SIGNED != 0)
    }

    /// The message, or `None` when the payload does not parse (bad enum value and the like).
    pub fn message(&self) -> Option<MavMessage> {
        let (version, payload) = match self {
            RawFrame::V1(r) => (MavlinkVersion::V1, r.payload()),
            RawFrame::V2(r) => (MavlinkVersion::V2, r.payload()),
        };
        MavMessage::parse(version, self.message_id(), payload).ok()
    }
}

/// Counters of what the decoder threw away.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    pub frames: u64,
    /// Bytes dropped while searching for a frame (noise, bad checksums, unknown messages).
    pub dropped_bytes: u64,
    /// Candidate frames whose checksum failed or whose header was impossible.
    pub bad_frames: u64,
}

/// Reassembles frames from chunks of bytes in arrival order.
#[derive(Debug, Default)]
pub struct FrameDecoder {
    buf: Vec<u8>,
    stats: DecodeStats,
}

/// Length of the frame starting at `b[0]`: `Ok(None)` if more bytes are needed, `Err` if
/// the header cannot start a frame.
fn frame_len(b: &[u8]) -> Result<Option<usize>, ()> {
    match b.first() {
        Some(&STX_V1) => Ok(b.get(1).map(|&len| V1_OVERHEAD + len as usize)),
        Some(&STX_V2) => {
            let (Some(&len), Some(&iflags)) = (b.get(1), b.get(2)) else { return Ok(None) };
            if iflags & !SUPPORTED_IFLAGS != 0 {
                return Err(());
            }
            let header = V2_MIN_HEADER + if iflags & IFLAG_SYSID32 != 0 { V2_SYSID32_EXTRA } else { 0 };
            let signature = if iflags & IFLAG_SIGNED != 0 { V2_SIGNATURE } else { 0 };
            Ok(Some(1 + header + len as usize + 2 + signature))
        }
        _ => Err(()),
    }
}

/// The frame in `bytes` (exactly one frame) if its checksum is right for a known message.
fn checked(bytes: &[u8]) -> Option<RawFrame> {
    if bytes[0] == STX_V1 {
        let mut raw = [0u8; mavlink::consts::v1::FRAME_SIZE];
        raw.get_mut(..bytes.len())?.copy_from_slice(bytes);
        let f = MAVLinkV1MessageRaw::from_bytes_unparsed(raw);
        f.has_valid_crc::<MavMessage>().then_some(RawFrame::V1(f))
    } else {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.as_mut_slice().get_mut(..bytes.len())?.copy_from_slice(bytes);
        raw.has_valid_crc::<MavMessage>().then_some(RawFrame::V2(raw))
    }
}

impl FrameDecoder {
    pub fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// Appends `bytes` and returns every complete frame now available.
    pub fn push(&mut self, bytes: &[u8], out: &mut Vec<RawFrame>) {
        self.buf.extend_from_slice(bytes);
        self.scan(out, false);
        if self.buf.len() > MAX_BUFFERED {
            self.stats.dropped_bytes += self.buf.len() as u64;
            self.buf.clear();
        }
    }

    /// A datagram ended: frames never span datagrams, so whatever is left is either a
    /// truncated frame or a false start hiding real frames behind it; rescan it byte by
    /// byte and drop what does not parse.
    pub fn end_of_datagram(&mut self, out: &mut Vec<RawFrame>) {
        self.scan(out, true);
    }

    fn scan(&mut self, out: &mut Vec<RawFrame>, at_end: bool) {
        let mut start = 0;
        while start < self.buf.len() {
            let rest = &self.buf[start..];
            let candidate = match frame_len(rest) {
                Ok(Some(len)) if rest.len() >= len => checked(&rest[..len]).map(|f| (f, len)),
                Ok(_) if !at_end => break,
                Ok(_) => None,
                Err(()) => {
                    if matches!(rest.first(), Some(&STX_V1 | &STX_V2)) {
                        self.stats.bad_frames += 1;
                    }
                    // Skip to the next start marker.
                    let skip = rest[1..].iter().position(|&b| b == STX_V1 || b == STX_V2).map_or(rest.len(), |p| p + 1);
                    self.stats.dropped_bytes += skip as u64;
                    start += skip;
                    continue;
                }
            };
            match candidate {
                Some((frame, len)) => {
                    self.stats.frames += 1;
                    out.push(frame);
                    start += len;
                }
                None => {
                    self.stats.bad_frames += 1;
                    self.stats.dropped_bytes += 1;
                    start += 1;
                }
            }
        }
        self.buf.drain(..start);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavMessage, HEARTBEAT_DATA};
    use mavlink::MavHeader;

    fn heartbeat_bytes(seq: u8) -> Vec<u8> {
        let mut raw = MAVLinkV2MessageRaw::new();
        let header = MavHeader { system_id: 255, component_id: 190, sequence: seq };
        raw.serialize_message(header, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        raw.raw_bytes().to_vec()
    }

    #[test]
    fn reassembles_frames_split_at_every_position() {
        let mut stream = heartbeat_bytes(1);
        stream.extend(heartbeat_bytes(2));
        for cut in 0..stream.len() {
            let mut d = FrameDecoder::default();
            let mut out = Vec::new();
            d.push(&stream[..cut], &mut out);
            d.push(&stream[cut..], &mut out);
            assert_eq!(out.len(), 2, "cut at {cut}");
            assert!(matches!(out[0].message(), Some(MavMessage::HEARTBEAT(_))));
            assert_eq!(d.stats().dropped_bytes, 0);
        }
    }

    #[test]
    fn resynchronises_after_noise_and_a_corrupted_frame() {
        let mut bad = heartbeat_bytes(1);
        bad[12] ^= 0x40; // payload bit flip: checksum fails
        let mut stream = vec![0x00, 0x13, STX_V2];
        stream.extend(&bad);
        stream.extend(heartbeat_bytes(2));
        let mut d = FrameDecoder::default();
        let mut out = Vec::new();
        d.push(&stream, &mut out);
        d.end_of_datagram(&mut out);
        assert_eq!(out.len(), 1);
        let RawFrame::V2(r) = &out[0] else { panic!("v2 expected") };
        assert_eq!(r.sequence(), 2);
        assert!(d.stats().bad_frames >= 1);
        assert_eq!(d.stats().dropped_bytes as usize, 3 + bad.len());
        assert_eq!(d.stats().frames, 1);
    }

    #[test]
    fn a_truncated_datagram_is_counted_not_kept() {
        let hb = heartbeat_bytes(1);
        let mut d = FrameDecoder::default();
        let mut out = Vec::new();
        d.push(&hb[..hb.len() - 1], &mut out);
        d.end_of_datagram(&mut out);
        assert!(out.is_empty());
        assert_eq!(d.stats().dropped_bytes as usize, hb.len() - 1);
        d.push(&hb, &mut out);
        assert_eq!(out.len(), 1);
    }
}
