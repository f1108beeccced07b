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

/// Checks inbound signatures and keeps each stream's last timestamp, as the MAVLink
/// signing specification describes.
#[derive(Debug)]
pub struct Verifier {
    key: SigningKey,
    /// Last accepted timestamp per (link id, system, component).
    streams: HashMap<(u8, u32, u8), u64>,
    latest: u64,
}

impl Verifier {
    pub fn new(key: SigningKey) -> Self {
        Verifier { key, streams: HashMap::new(), latest: 0 }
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
    fn key_files_hold_hex_and_debug_output_hides_the_key() {
        let key = SigningKey::from_passphrase("x");
        let hex: String = key.0.iter().map(|b| format!("{b:02x}")).collect();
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
