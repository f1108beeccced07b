//! The ground-station link over MAVLink 2 (common dialect): the daemon shows up in
//! QGroundControl, MAVProxy or pymavlink as a quadrotor, streams its state, serves its
//! tunables through the parameter protocol and takes take-off/land/abort/disarm commands.
//!
//! It runs as its own task. The control loop never waits for it: it publishes a
//! [`Snapshot`] on a `watch`, reports events with `try_send`, and picks up requests with
//! `try_recv` between two steps — a slow or absent ground station costs it nothing.

pub mod client;
pub mod framing;
pub mod modes;
pub mod params;
pub mod signing;
pub mod telemetry;
pub mod transport;
pub mod vehicle;

use std::path::PathBuf;
use std::time::{Duration, SystemTime};

use tokio::time::Instant;

use mavlink::dialects::common::{MavMessage, MavSeverity};
use mavlink::{MAVLinkV2MessageRaw, MavHeader};
use serde::{Deserialize, Serialize};
use tokio::sync::{mpsc, oneshot, watch};

use crate::mission::Refusal;
use framing::FrameDecoder;
use params::{GcsLossAction, Tunables};
use signing::{Signer, SigningKey, Verifier};
pub use telemetry::Snapshot;
use transport::{Address, Received, Transport};
pub use vehicle::{Counters, FromControl, ToControl};
use vehicle::{Outbox, VehicleLink};

/// Config section `[groundstation]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GroundstationConfig {
    /// The `mavlink` crate's address syntax (`udpout:127.0.0.1:14550`,
    /// `udpin:0.0.0.0:14550`, `serial:/dev/ttyUSB0:57600`); empty: no link.
    pub connect: String,
    pub system_id: u8,
    pub component_id: u8,
    pub heartbeat_hz: f64,
    /// `SYS_STATUS` rate.
    pub status_hz: f64,
    /// `ATTITUDE`, `LOCAL_POSITION_NED`, `LANDING_TARGET`, `NAMED_VALUE_FLOAT` rate.
    pub telemetry_hz: f64,
    /// Inbound frames per second accepted on average; more are dropped and counted.
    pub inbound_max_hz: f64,
    /// File with the 32-byte signing key as 64 hex digits. Set: commands and parameter
    /// changes must be signed with it, and everything sent is signed.
    pub key_file: Option<PathBuf>,
    /// Signing link id of our outbound stream.
    pub signing_link_id: u8,
    /// Each inbound signing stream's last timestamp persists here, so that a signed frame
    /// recorded before a restart is still a replay after it (under the state directory
    /// on a deployed UAV); empty: replay protection lasts until the daemon stops.
    pub signing_state_file: Option<PathBuf>,
    /// Parameter changes persist here and are applied at start (under the state directory
    /// on a deployed UAV); empty: changes last until the daemon stops.
    pub param_file: Option<PathBuf>,
    /// No ground-station heartbeat for this long → `loss_action`. Watched only after the
    /// first heartbeat arrived.
    pub loss_timeout_s: f64,
    pub loss_action: GcsLossAction,
}

impl Default for GroundstationConfig {
    fn default() -> Self {
        GroundstationConfig {
            connect: String::new(),
            system_id: 1,
            component_id: 191,
            heartbeat_hz: 1.0,
            status_hz: 2.0,
            telemetry_hz: 10.0,
            inbound_max_hz: 200.0,
            key_file: None,
            signing_state_file: None,
            signing_link_id: 0,
            param_file: None,
            loss_timeout_s: 5.0,
            loss_action: GcsLossAction::Continue,
        }
    }
}

impl GroundstationConfig {
    pub fn enabled(&self) -> bool {
        !self.connect.is_empty()
    }

    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.enabled() {
            self.connect.parse::<Address>().map_err(|e| ("connect", e))?;
        }
        if self.system_id == 0 {
            return Err(("system_id", "0 is the broadcast id; use 1–255".into()));
        }
        for (key, hz) in
            [("heartbeat_hz", self.heartbeat_hz), ("status_hz", self.status_hz), ("telemetry_hz", self.telemetry_hz)]
        {
            if !(hz > 0.0 && hz <= 50.0) {
                return Err((key, format!("{hz} must be within (0, 50]")));
            }
        }
        if !(self.inbound_max_hz >= 10.0 && self.inbound_max_hz.is_finite()) {
            return Err(("inbound_max_hz", "must be at least 10".into()));
        }
        if !(1.0..=60.0).contains(&self.loss_timeout_s) {
            return Err(("loss_timeout_s", format!("{} must be within 1–60", self.loss_timeout_s)));
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum GcsError {
    #[error("groundstation.connect: {0}")]
    Address(String),
    #[error("groundstation.connect = {address}: {source}")]
    Open { address: String, source: std::io::Error },
    #[error(transparent)]
    Key(#[from] signing::KeyError),
    #[error("groundstation.signing_state_file {path}: {message}")]
    SigningState { path: String, message: String },
}

/// Serialises outbound messages as MAVLink 2, signed when a key is set.
pub struct Encoder {
    system_id: u8,
    component_id: u8,
    sequence: u8,
    signer: Option<Signer>,
}

impl Encoder {
    pub fn new(system_id: u8, component_id: u8, signer: Option<Signer>) -> Self {
        Encoder { system_id, component_id, sequence: 0, signer }
    }

    pub fn encode(&mut self, msg: &MavMessage) -> MAVLinkV2MessageRaw {
        let header =
            MavHeader { system_id: self.system_id as u32, component_id: self.component_id, sequence: self.sequence };
        self.sequence = self.sequence.wrapping_add(1);
        let mut raw = MAVLinkV2MessageRaw::new();
        match &self.signer {
            Some(s) => {
                raw.serialize_message_for_signing(header, msg);
                s.sign(&mut raw);
            }
            None => raw.serialize_message(header, msg),
        }
        raw
    }
}

/// The control loop's end of the link.
pub struct LinkHandle {
    /// Requests to apply between two steps.
    pub to_control: mpsc::Receiver<ToControl>,
    from_control: mpsc::Sender<FromControl>,
    snapshot: watch::Sender<Option<Snapshot>>,
    stop: Option<oneshot::Sender<()>>,
    join: tokio::task::JoinHandle<Counters>,
    pub local_addr: Option<std::net::SocketAddr>,
}

impl LinkHandle {
    /// The latest state, for the next telemetry tick. Never blocks.
    pub fn publish(&self, snapshot: Snapshot) {
        self.snapshot.send_replace(Some(snapshot));
    }

    /// Reports an event; dropped (and logged) if the link task is far behind.
    pub fn tell(&self, msg: FromControl) {
        if self.from_control.try_send(msg).is_err() {
            tracing::debug!("ground-station link behind: event dropped");
        }
    }

    /// Sends what is pending and a last heartbeat, then closes the link.
    pub async fn stop(mut self) -> Counters {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        match tokio::time::timeout(Duration::from_secs(2), &mut self.join).await {
            Ok(Ok(c)) => c,
            _ => {
                self.join.abort();
                Counters::default()
            }
        }
    }
}

/// Opens the transport and starts the link task.
pub async fn start(cfg: &GroundstationConfig, tunables: Tunables, origin: Instant) -> Result<LinkHandle, GcsError> {
    let address: Address = cfg.connect.parse().map_err(GcsError::Address)?;
    let key = cfg.key_file.as_deref().map(SigningKey::load).transpose()?;
    let streams = match (&key, &cfg.signing_state_file) {
        (Some(_), Some(path)) => signing::load_streams(path)?,
        (Some(_), None) => {
            tracing::warn!("groundstation.signing_state_file not set: replay protection does not survive a restart");
            signing::StreamTimes::new()
        }
        _ => signing::StreamTimes::new(),
    };
    let transport =
        Transport::open(&address).await.map_err(|source| GcsError::Open { address: cfg.connect.clone(), source })?;
    let local_addr = transport.local_addr();
    let encoder = Encoder::new(cfg.system_id, cfg.component_id, key.as_ref().map(|k| k.signer(cfg.signing_link_id)));
    let core = VehicleLink::new(cfg.clone(), tunables, key.map(|k| Verifier::with_streams(k, streams)));
    let (ctl_tx, ctl_rx) = mpsc::channel(16);
    let (from_tx, from_rx) = mpsc::channel(64);
    let (snap_tx, snap_rx) = watch::channel(None);
    let (stop_tx, stop_rx) = oneshot::channel();
    tracing::info!(connect = %cfg.connect, signed = cfg.key_file.is_some(), "ground-station link up");
    let task = LinkTask {
        transport,
        address,
        core,
        encoder,
        origin,
        to_control: ctl_tx,
        param_file: cfg.param_file.clone(),
        signing_state_file: cfg.signing_state_file.clone(),
    };
    let join = tokio::spawn(task.serve(from_rx, snap_rx, stop_rx));
    Ok(LinkHandle {
        to_control: ctl_rx,
        from_control: from_tx,
        snapshot: snap_tx,
        stop: Some(stop_tx),
        join,
        local_addr,
    })
}

struct LinkTask {
    transport: Transport,
    address: Address,
    core: VehicleLink,
    encoder: Encoder,
    origin: Instant,
    to_control: mpsc::Sender<ToControl>,
    param_file: Option<PathBuf>,
    signing_state_file: Option<PathBuf>,
}

impl LinkTask {
    fn now_s(&self) -> f64 {
        self.origin.elapsed().as_secs_f64()
    }

    async fn serve(
        mut self,
        mut from_control: mpsc::Receiver<FromControl>,
        snapshot: watch::Receiver<Option<Snapshot>>,
        mut stop: oneshot::Receiver<()>,
    ) -> Counters {
        let mut decoder = FrameDecoder::default();
        let mut buf = vec![0u8; 4096];
        let mut ticker = tokio::time::interval(Duration::from_millis(20));
        ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        loop {
            let mut out = Outbox::default();
            let mut stopping = false;
            let published = *snapshot.borrow();
            let snap = published.unwrap_or_default();
            tokio::select! {
                _ = &mut stop => stopping = true,
                r = self.transport.recv(&mut buf) => {
                    let (n, datagram) = match r {
                        Ok(Received::Datagram(n)) => (n, true),
                        Ok(Received::Stream(n)) => (n, false),
                        Err(e) => {
                            self.recover(e).await;
                            (0, false)
                        }
                    };
                    let signing_now = signing::signing_timestamp(SystemTime::now());
                    self.core.receive(&mut decoder, &buf[..n], datagram, self.now_s(), signing_now, &snap, &mut out);
                }
                Some(m) = from_control.recv() => self.core.on_control(m, &mut out),
                _ = ticker.tick() => self.core.tick(self.now_s(), published.as_ref(), &mut out),
            }
            if stopping {
                while let Ok(m) = from_control.try_recv() {
                    self.core.on_control(m, &mut out);
                }
                out.messages.push(telemetry::heartbeat(&snapshot.borrow().unwrap_or_default(), false));
            }
            self.deliver(out).await;
            if stopping {
                let c = self.core.counters();
                tracing::info!(?c, "ground-station link closed");
                return c;
            }
        }
    }

    /// Persists the signing streams, hands requests to the control loop, persists
    /// parameters, sends messages. A signed command is handed on only after its stream's
    /// timestamp is on disk: played back after a crash, it is still a replay.
    async fn deliver(&mut self, mut out: Outbox) {
        if let (true, Some(path)) = (out.persist_streams, self.signing_state_file.clone()) {
            if let Some(streams) = self.core.signing_streams() {
                let saved =
                    tokio::task::spawn_blocking(move || signing::save_streams(&path, &streams).map_err(|e| (path, e)))
                        .await;
                if let Ok(Err((path, e))) = saved {
                    tracing::error!(path = %path.display(), error = %e, "cannot persist the signing streams");
                    let text = format!("signing state not saved: {e}");
                    self.core.text(MavSeverity::MAV_SEVERITY_ERROR, &text, &mut out);
                }
            }
        }
        for r in std::mem::take(&mut out.to_control) {
            if let Err(mpsc::error::TrySendError::Full(ToControl::Command { id, command })) =
                self.to_control.try_send(r)
            {
                let refusal = Refusal { command, reason: "control loop busy", retry_later: true };
                self.core.on_control(FromControl::CommandResult { id, refusal: Some(refusal) }, &mut out);
            }
        }
        if let (true, Some(path)) = (out.params_changed, self.param_file.clone()) {
            // File I/O off the runtime's workers; the link waits, the control loop does not.
            let tunables = *self.core.tunables();
            let saved = tokio::task::spawn_blocking(move || tunables.save(&path).map_err(|e| (path, e))).await;
            if let Ok(Err((path, e))) = saved {
                tracing::error!(path = %path.display(), error = %e, "cannot persist parameters");
                let text = format!("parameters not saved: {e}");
                self.core.text(MavSeverity::MAV_SEVERITY_ERROR, &text, &mut out);
            }
        }
        for m in &out.messages {
            let raw = self.encoder.encode(m);
            if let Err(e) = self.transport.send(raw.raw_bytes()).await {
                tracing::debug!(error = %e, "ground-station send failed");
            }
        }
    }

    /// A receive failed: a serial radio unplugged is reopened once a second; a UDP error
    /// (an ICMP report) is only waited out.
    async fn recover(&mut self, e: std::io::Error) {
        tracing::warn!(error = %e, "ground-station link: receive failed");
        if let Address::Serial { .. } = self.address {
            loop {
                tokio::time::sleep(Duration::from_secs(1)).await;
                match Transport::open(&self.address).await {
                    Ok(t) => {
                        self.transport = t;
                        tracing::info!("ground-station radio reopened");
                        return;
                    }
                    Err(e) => tracing::debug!(error = %e, "ground-station radio still unavailable"),
                }
            }
        } else {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}
