//! MAVLink 2 message signing: the secret key, checking inbound signatures and replays,
//! signing outbound frames (the `mavlink` crate's `SigningData` does the hashing).
//!
//! The key never appears in logs: its `Debug` prints nothing of it.

use std::collections::HashMap;
use std::path::Path;
use std::time::SystemTime;

use mavlink::{MAVLinkV2MessageRaw, SigningConfig, SigningData};

use super::framing::RawFrame;

/// Seconds from the Unix epoch to the signing epoch, 2015-01-01 00:00 UTC.
const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;
/// A new stream's first timestamp may lag our clock by this much (one minute, in 10 µs).
const NEW_STREAM_WINDOW: u64 = 60 * 100_000;

/// The 32-byte secret shared with the ground station.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey([u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(<secret>)")
    }
}

#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    #[error("cannot read the signing key file {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("{path}: a signing key file holds 64 hexadecimal digits (32 bytes)")]
    Format { path: String },
}

impl SigningKey {
    pub fn from_bytes(bytes: [u8; 32]) -> Self {
        SigningKey(bytes)
    }

    /// MAVProxy's `signing setup PASSPHRASE` key: SHA-256 of the passphrase.
    pub fn from_passphrase(passphrase: &str) -> Self {
        use sha2::Digest;
        SigningKey(sha2::Sha256::digest(passphrase.as_bytes()).into())
    }

    /// The 64 hex digits of a key file.
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Parses 64 hex digits (surrounding whitespace allowed).
    pub fn from_hex(text: &str) -> Option<Self> {
        let t = text.trim();
        if t.len() != 64 || !t.is_ascii() {
            return None;
        }
        let mut key = [0u8; 32];
        for (i, b) in key.iter_mut().enumerate() {
            *b = u8::from_str_radix(&t[2 * i..2 * i + 2], 16).ok()?;
        }
        Some(SigningKey(key))
    }

    pub fn load(path: &Path) -> Result<Self, KeyError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| KeyError::Read { path: p.clone(), source })?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            if let Ok(meta) = std::fs::metadata(path) {
                if meta.permissions().mode() & 0o004 != 0 {
                    tracing::warn!(path = %p, "signing key file is readable by everyone");
                }
            }
        }
        SigningKey::from_hex(&text).ok_or(KeyError::Format { path: p })
    }

    /// Outbound signer on `link_id`.
    pub fn signer(&self, link_id: u8) -> Signer {
        Signer(SigningData::from_config(SigningConfig::new(self.0, link_id, true, false)))
    }
}

/// The signing clock: 10 µs units since 2015-01-01.
pub fn signing_timestamp(now: SystemTime) -> u64 {
    let us = now.duration_since(SystemTime::UNIX_EPOCH).map_or(0, |d| d.as_micros() as u64);
    us.saturating_sub(SIGNING_EPOCH_UNIX_S * 1_000_000) / 10
}

/// What a frame's signature says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// MAVLink 1, or MAVLink 2 without a signature.
    Unsigned,
    Valid,
    /// Signed with another key, or altered on the way.
    BadSignature,
    /// Correctly signed, but its timestamp is not newer than the stream's last one (or a
    /// new stream more than a minute behind): a recorded frame played back.
    Replay,
}

/// Last accepted timestamp per signing stream (link id, system, component).
pub type StreamTimes = HashMap<(u8, u32, u8), u64>;

/// Reads the streams saved by [`save_streams`]; a missing file is no streams.
pub fn load_streams(path: &Path) -> Result<StreamTimes, super::GcsError> {
    let bad = |message: String| super::GcsError::SigningState { path: path.display().to_string(), message };
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(StreamTimes::new()),
        Err(e) => return Err(bad(e.to_string())),
    };
    let mut streams = StreamTimes::new();
    for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#')) {
        let f: Vec<u64> = line.split_whitespace().map_while(|w| w.parse().ok()).collect();
        match f.as_slice() {
            &[link, sys, comp, ts] if link <= 255 && sys <= 255 && comp <= 255 => {
                streams.insert((link as u8, sys as u32, comp as u8), ts);
            }
            _ => return Err(bad(format!("line {}: want LINK SYSTEM COMPONENT TIMESTAMP, got {line:?}", n + 1))),
        }
    }
    Ok(streams)
}

/// Writes the streams atomically (a temporary file renamed over the old one).
pub fn save_streams(path: &Path, streams: &StreamTimes) -> std::io::Result<()> {
    let mut lines: Vec<_> = streams.iter().collect();
    lines.sort();
    let mut text =
        String::from("# irland: last MAVLink signing timestamp per stream (link system component timestamp)\n");
    for ((link, sys, comp), ts) in lines {
        text.push_str(&format!("{link} {sys} {comp} {ts}\n"));
    }
    let tmp = path.with_extension("tmp");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}

/// Checks inbound signatures and keeps each stream's last timestamp, as the MAVLink
/// signing specification describes — across restarts when the streams are persisted.
#[derive(Debug)]
pub struct Verifier {
    key: SigningKey,
    streams: StreamTimes,
    latest: u64,
    changed: bool,
}

impl Verifier {
    pub fn new(key: SigningKey) -> Self {
        Verifier::with_streams(key, StreamTimes::new())
    }

    /// A verifier that remembers the streams of an earlier run: their frames must be newer
    /// than what that run accepted, and a new stream newer than a minute before the
    /// newest of them.
    pub fn with_streams(key: SigningKey, streams: StreamTimes) -> Self {
        let latest = streams.values().copied().max().unwrap_or(0);
        Verifier { key, streams, latest, changed: false }
    }

    /// The streams, once something changed since the last call.
    pub fn take_changed(&mut self) -> Option<StreamTimes> {
        std::mem::take(&mut self.changed).then(|| self.streams.clone())
    }

    /// Judges `frame` at our clock `now_ts` ([`signing_timestamp`]).
    pub fn check(&mut self, frame: &RawFrame, now_ts: u64) -> Verdict {
        let RawFrame::V2(raw) = frame else { return Verdict::Unsigned };
        if !frame.signed() {
            return Verdict::Unsigned;
        }
        let mut expected = [0u8; 6];
        raw.calculate_signature(&self.key.0, &mut expected);
        if expected != raw.signature_value() {
            return Verdict::BadSignature;
        }
        self.latest = self.latest.max(now_ts);
        let ts = raw.signature_timestamp();
        let stream = (raw.signature_link_id(), raw.system_id(), raw.component_id());
        let fresh = match self.streams.get(&stream) {
            Some(&last) => ts > last,
            None => ts + NEW_STREAM_WINDOW >= self.latest,
        };
        if !fresh {
            return Verdict::Replay;
        }
        self.streams.insert(stream, ts);
        self.latest = self.latest.max(ts);
        self.changed = true;
        Verdict::Valid
    }
}

/// Signs outbound MAVLink 2 frames.
pub struct Signer(SigningData);

impl Signer {
    /// Signs a frame serialised with `serialize_message_for_signing`.
    pub fn sign(&self, raw: &mut MAVLinkV2MessageRaw) {
        self.0.sign_message(raw);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavMessage, HEARTBEAT_DATA};
    use mavlink::MavHeader;

    fn signed_frame(key: &SigningKey, link: u8, ts: u64) -> RawFrame {
        let mut raw = MAVLinkV2MessageRaw::new();
        let header = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
        raw.serialize_message_for_signing(header, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        key.signer(link).sign(&mut raw);
        // Rewrite the timestamp the signer took from the wall clock, then re-sign by hand.
        raw.signature_timestamp_bytes_mut().copy_from_slice(&ts.to_le_bytes()[..6]);
        let mut sig = [0u8; 6];
        raw.calculate_signature(&key.0, &mut sig);
        raw.signature_value_mut().copy_from_slice(&sig);
        RawFrame::V2(raw)
    }

    #[test]
    fn accepts_the_right_key_and_refuses_others_and_replays() {
        let key = SigningKey::from_passphrase("irland bench");
        let other = SigningKey::from_passphrase("someone else");
        let now = 1_000_000_000;
        let mut v = Verifier::new(key.clone());
        assert_eq!(v.check(&signed_frame(&key, 1, now), now), Verdict::Valid);
        assert_eq!(v.check(&signed_frame(&key, 1, now), now), Verdict::Replay, "same timestamp again");
        assert_eq!(v.check(&signed_frame(&key, 1, now + 1), now), Verdict::Valid);
        assert_eq!(v.check(&signed_frame(&other, 1, now + 2), now), Verdict::BadSignature);
        // A new stream (link 2) a minute and a bit behind our clock is a replay too.
        assert_eq!(v.check(&signed_frame(&key, 2, now - NEW_STREAM_WINDOW - 10), now), Verdict::Replay);
        assert_eq!(v.check(&signed_frame(&key, 2, now - 10), now), Verdict::Valid);
    }

    #[test]
    fn persisted_streams_keep_a_recorded_frame_a_replay_after_a_restart() {
        let key = SigningKey::from_passphrase("irland bench");
        let now = 1_000_000_000;
        let mut v = Verifier::new(key.clone());
        let recorded = signed_frame(&key, 1, now);
        assert_eq!(v.check(&recorded, now), Verdict::Valid);
        assert_eq!(v.check(&signed_frame(&key, 1, now + 100), now + 100), Verdict::Valid);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("signing-streams");
        save_streams(&path, &v.take_changed().unwrap()).unwrap();
        assert!(v.take_changed().is_none(), "nothing new");
        // Without the file, the restarted vehicle obeys the recording (inside the minute).
        assert_eq!(Verifier::new(key.clone()).check(&recorded, now + 200), Verdict::Valid);
        let mut restarted = Verifier::with_streams(key.clone(), load_streams(&path).unwrap());
        assert_eq!(restarted.check(&recorded, now + 200), Verdict::Replay);
        // Another stream recorded long before the last run's newest frame is one too.
        assert_eq!(restarted.check(&signed_frame(&key, 2, now - NEW_STREAM_WINDOW), now + 200), Verdict::Replay);
        assert_eq!(restarted.check(&signed_frame(&key, 1, now + 300), now + 300), Verdict::Valid);
        std::fs::write(&path, "1 255 190\n").unwrap();
        let e = load_streams(&path).unwrap_err().to_string();
        assert!(e.contains("line 1"), "{e}");
        assert!(load_streams(&dir.path().join("none")).unwrap().is_empty());
    }

    #[test]
    fn key_files_hold_hex_and_debug_output_hides_the_key() {
        let key = SigningKey::from_passphrase("x");
        let hex = key.to_hex();
        assert_eq!(SigningKey::from_hex(&format!("  {hex}\n")), Some(key.clone()));
        assert_eq!(SigningKey::from_hex(&hex[..62]), None);
        assert_eq!(SigningKey::from_hex(&hex.replace('a', "g")).is_none(), hex.contains('a'));
        assert!(!format!("{key:?}").contains(&hex[..8]));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("key");
        std::fs::write(&p, "not a key").unwrap();
        assert!(matches!(SigningKey::load(&p), Err(KeyError::Format { .. })));
        std::fs::write(&p, &hex).unwrap();
        assert_eq!(SigningKey::load(&p).unwrap(), key);
    }
}
