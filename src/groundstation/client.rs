//! The operator's side, for `irland gcs` and the tests: a minimal ground station that
//! heartbeats, sends commands until acknowledged and speaks the parameter protocol.

use std::collections::VecDeque;
use std::time::Duration;

use mavlink::dialects::common::*;
use tokio::time::Instant;

use super::framing::FrameDecoder;
use super::signing::SigningKey;
use super::transport::{Address, Received, Transport};
use super::Encoder;

/// MAVLink's customary ids for a ground station.
pub const GCS_SYSTEM_ID: u8 = 255;
pub const GCS_COMPONENT_ID: u8 = 190;
/// A command is sent this many times, a second apart, until acknowledged.
const COMMAND_ATTEMPTS: u8 = 3;

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("{0}")]
    Address(String),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error("no vehicle heartbeat within {0:?}")]
    NoVehicle(Duration),
    #[error("no answer from the vehicle")]
    NoAnswer,
    #[error("the vehicle has no parameter {0}")]
    UnknownParameter(String),
}

/// A message with its sender (system, component).
pub type Inbound = (u8, u8, MavMessage);

pub struct GcsClient {
    transport: Transport,
    decoder: FrameDecoder,
    encoder: Encoder,
    inbox: VecDeque<Inbound>,
    buf: Vec<u8>,
    /// The vehicle (system, component), once its heartbeat was seen.
    pub vehicle: Option<(u8, u8)>,
    /// Send a heartbeat every second while waiting (off: play a ground station that died).
    pub heartbeat: bool,
    /// The latest `STATUSTEXT`s received (chunks joined), oldest first.
    pub texts: VecDeque<String>,
    chunks: TextChunks,
    next_heartbeat: Instant,
}

/// `STATUSTEXT`s kept in [`GcsClient::texts`].
const TEXTS_KEPT: usize = 32;

impl GcsClient {
    pub async fn connect(address: &str, key: Option<&SigningKey>) -> Result<Self, ClientError> {
        let address: Address = address.parse().map_err(ClientError::Address)?;
        let transport = Transport::open(&address).await?;
        Ok(GcsClient {
            transport,
            decoder: FrameDecoder::default(),
            encoder: Encoder::new(GCS_SYSTEM_ID, GCS_COMPONENT_ID, key.map(|k| k.signer(1))),
            inbox: VecDeque::new(),
            buf: vec![0u8; 4096],
            vehicle: None,
            heartbeat: true,
            texts: VecDeque::new(),
            chunks: TextChunks::default(),
            next_heartbeat: Instant::now(),
        })
    }

    pub fn local_addr(&self) -> Option<std::net::SocketAddr> {
        self.transport.local_addr()
    }

    /// The vehicle's address once it has spoken (UDP).
    pub fn peer_addr(&self) -> Option<std::net::SocketAddr> {
        self.transport.peer_addr()
    }

    pub async fn send(&mut self, msg: &MavMessage) -> Result<(), ClientError> {
        let raw = self.encoder.encode(msg);
        self.transport.send(raw.raw_bytes()).await?;
        Ok(())
    }

    async fn heartbeat_if_due(&mut self) -> Result<(), ClientError> {
        if self.heartbeat && Instant::now() >= self.next_heartbeat {
            self.next_heartbeat = Instant::now() + Duration::from_secs(1);
            let hb = HEARTBEAT_DATA {
                mavtype: MavType::MAV_TYPE_GCS,
                autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
                ..Default::default()
            };
            self.send(&MavMessage::HEARTBEAT(hb)).await?;
        }
        Ok(())
    }

    /// The next message, heartbeating while waiting; `None` after `timeout`.
    pub async fn recv(&mut self, timeout: Duration) -> Result<Option<Inbound>, ClientError> {
        let deadline = Instant::now() + timeout;
        loop {
            self.heartbeat_if_due().await?;
            if let Some(m) = self.inbox.pop_front() {
                match (&m.2, self.vehicle) {
                    (MavMessage::HEARTBEAT(hb), None) if hb.mavtype != MavType::MAV_TYPE_GCS => {
                        self.vehicle = Some((m.0, m.1));
                    }
                    (MavMessage::STATUSTEXT(t), _) => {
                        if let Some(text) = self.chunks.add(t) {
                            if self.texts.len() == TEXTS_KEPT {
                                self.texts.pop_front();
                            }
                            self.texts.push_back(text);
                        }
                    }
                    _ => {}
                }
                return Ok(Some(m));
            }
            let wake = if self.heartbeat { deadline.min(self.next_heartbeat) } else { deadline };
            let r = tokio::time::timeout_at(wake, self.transport.recv(&mut self.buf)).await;
            let mut frames = Vec::new();
            match r {
                Ok(Ok(Received::Datagram(n))) => {
                    self.decoder.push(&self.buf[..n], &mut frames);
                    self.decoder.end_of_datagram(&mut frames);
                }
                Ok(Ok(Received::Stream(n))) => self.decoder.push(&self.buf[..n], &mut frames),
                Ok(Err(e)) => return Err(e.into()),
                Err(_) if Instant::now() >= deadline => return Ok(None),
                Err(_) => {}
            }
            for f in frames {
                if let Some(m) = f.message() {
                    let (system, component) = f.sender();
                    self.inbox.push_back((system, component, m));
                }
            }
        }
    }

    /// Waits until `pick` accepts a message (or `timeout`).
    pub async fn wait_for<T>(
        &mut self,
        timeout: Duration,
        mut pick: impl FnMut(&Inbound) -> Option<T>,
    ) -> Result<Option<T>, ClientError> {
        let deadline = Instant::now() + timeout;
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            match self.recv(left).await? {
                Some(m) => {
                    if let Some(t) = pick(&m) {
                        return Ok(Some(t));
                    }
                }
                None => break,
            }
        }
        Ok(None)
    }

    /// Waits for the vehicle's heartbeat.
    pub async fn wait_vehicle(&mut self, timeout: Duration) -> Result<HEARTBEAT_DATA, ClientError> {
        let hb = self
            .wait_for(timeout, |(_, _, m)| match m {
                MavMessage::HEARTBEAT(hb) if hb.mavtype != MavType::MAV_TYPE_GCS => Some(hb.clone()),
                _ => None,
            })
            .await?;
        hb.ok_or(ClientError::NoVehicle(timeout))
    }

    fn target(&self) -> (u8, u8) {
        self.vehicle.unwrap_or((0, 0))
    }

    /// Sends a `COMMAND_LONG` until acknowledged (three tries, a second apart).
    pub async fn command(&mut self, command: MavCmd, params: [f32; 7]) -> Result<MavResult, ClientError> {
        let (target_system, target_component) = self.target();
        for confirmation in 0..COMMAND_ATTEMPTS {
            let c = COMMAND_LONG_DATA {
                param1: params[0],
                param2: params[1],
                param3: params[2],
                param4: params[3],
                param5: params[4],
                param6: params[5],
                param7: params[6],
                command,
                target_system,
                target_component,
                confirmation,
            };
            self.send(&MavMessage::COMMAND_LONG(c)).await?;
            let ack = self
                .wait_for(Duration::from_secs(1), |(_, _, m)| match m {
                    MavMessage::COMMAND_ACK(a) if a.command == command => Some(a.result),
                    _ => None,
                })
                .await?;
            if let Some(result) = ack {
                return Ok(result);
            }
        }
        Err(ClientError::NoAnswer)
    }

    async fn param_answer(&mut self, name: &str) -> Result<Option<f32>, ClientError> {
        self.wait_for(Duration::from_secs(1), |(_, _, m)| match m {
            MavMessage::PARAM_VALUE(p) if p.param_id.to_str() == Ok(name) => Some(p.param_value),
            _ => None,
        })
        .await
    }

    pub async fn param_get(&mut self, name: &str) -> Result<f32, ClientError> {
        let (target_system, target_component) = self.target();
        for _ in 0..COMMAND_ATTEMPTS {
            let r = PARAM_REQUEST_READ_DATA { param_index: -1, target_system, target_component, param_id: name.into() };
            self.send(&MavMessage::PARAM_REQUEST_READ(r)).await?;
            if let Some(v) = self.param_answer(name).await? {
                return Ok(v);
            }
        }
        Err(ClientError::UnknownParameter(name.to_string()))
    }

    /// Sets a parameter; returns the value the vehicle echoes (the old one if refused).
    pub async fn param_set(&mut self, name: &str, value: f32) -> Result<f32, ClientError> {
        let (target_system, target_component) = self.target();
        for _ in 0..COMMAND_ATTEMPTS {
            let s = PARAM_SET_DATA {
                param_value: value,
                target_system,
                target_component,
                param_id: name.into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            };
            self.send(&MavMessage::PARAM_SET(s)).await?;
            if let Some(v) = self.param_answer(name).await? {
                return Ok(v);
            }
        }
        Err(ClientError::UnknownParameter(name.to_string()))
    }

    /// Every parameter, in the vehicle's order.
    pub async fn param_list(&mut self) -> Result<Vec<(String, f32)>, ClientError> {
        let (target_system, target_component) = self.target();
        self.send(&MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA { target_system, target_component })).await?;
        let mut table: Vec<Option<(String, f32)>> = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            let got = self
                .wait_for(Duration::from_millis(500), |(_, _, m)| match m {
                    MavMessage::PARAM_VALUE(p) => Some(p.clone()),
                    _ => None,
                })
                .await?;
            let Some(p) = got else { break };
            table.resize(p.param_count as usize, None);
            if let Some(slot) = table.get_mut(p.param_index as usize) {
                *slot = Some((p.param_id.to_str().unwrap_or_default().to_string(), p.param_value));
            }
            if !table.is_empty() && table.iter().all(Option::is_some) {
                break;
            }
        }
        if table.is_empty() || table.iter().any(Option::is_none) {
            return Err(ClientError::NoAnswer);
        }
        Ok(table.into_iter().flatten().collect())
    }
}

/// A `STATUSTEXT` chunk's bytes, up to the NUL.
fn text_bytes(t: &STATUSTEXT_DATA) -> &[u8] {
    let end = t.text.iter().position(|&b| b == 0).unwrap_or(t.text.len());
    &t.text[..end]
}

/// `STATUSTEXT` as a string (one chunk).
pub fn status_text(t: &STATUSTEXT_DATA) -> String {
    String::from_utf8_lossy(text_bytes(t)).into_owned()
}

/// Joins chunked `STATUSTEXT`s (MAVLink 2: a shared `id`, `chunk_seq` counting up, the
/// last chunk NUL-terminated).
#[derive(Debug, Default)]
pub struct TextChunks {
    /// (id, last chunk_seq, bytes so far): a character may straddle two chunks.
    partial: Option<(u16, u8, Vec<u8>)>,
}

impl TextChunks {
    /// The whole text once `t` completes one.
    pub fn add(&mut self, t: &STATUSTEXT_DATA) -> Option<String> {
        if t.id == 0 {
            return Some(status_text(t));
        }
        let mut text = match self.partial.take() {
            Some((id, seq, text)) if id == t.id && seq.wrapping_add(1) == t.chunk_seq => text,
            _ if t.chunk_seq == 0 => Vec::new(),
            _ => return None, // a chunk of a text whose start was lost
        };
        let part = text_bytes(t);
        text.extend_from_slice(part);
        if part.len() < t.text.len() {
            Some(String::from_utf8_lossy(&text).into_owned())
        } else {
            self.partial = Some((t.id, t.chunk_seq, text));
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::groundstation::telemetry::status_texts;

    #[test]
    fn chunked_texts_are_joined_and_orphans_dropped() {
        let long = "state: manual: RC serial switch turned off: pilot has control";
        let mut j = TextChunks::default();
        let parts: Vec<_> = status_texts(MavSeverity::MAV_SEVERITY_INFO, long, 9)
            .into_iter()
            .map(|m| match m {
                MavMessage::STATUSTEXT(t) => t,
                _ => unreachable!(),
            })
            .collect();
        assert_eq!(j.add(&parts[0]), None);
        assert_eq!(j.add(&parts[1]).as_deref(), Some(long));
        assert_eq!(j.add(&parts[1]), None, "a second half alone is not a text");
        let exact = "y".repeat(50);
        let mut out = None;
        for m in status_texts(MavSeverity::MAV_SEVERITY_INFO, &exact, 10) {
            if let MavMessage::STATUSTEXT(t) = m {
                out = j.add(&t).or(out);
            }
        }
        assert_eq!(out.as_deref(), Some(exact.as_str()));
        // A two-byte character split between two chunks comes back whole.
        let split = format!("{}°C", "x".repeat(49));
        let mut whole = None;
        for m in status_texts(MavSeverity::MAV_SEVERITY_INFO, &split, 11) {
            if let MavMessage::STATUSTEXT(t) = m {
                whole = j.add(&t).or(whole);
            }
        }
        assert_eq!(whole.as_deref(), Some(split.as_str()));
    }
}
