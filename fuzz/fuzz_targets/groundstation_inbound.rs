//! The ground-station link's inbound path — frame reassembly, signature checks, rate
//! limit, message handling — on arbitrary bytes, cut into datagrams by the first byte.
#![no_main]
use irland::groundstation::framing::FrameDecoder;
use irland::groundstation::params::{GcsLossAction, Tunables};
use irland::groundstation::signing::{SigningKey, Verifier};
use irland::groundstation::telemetry::Snapshot;
use irland::groundstation::vehicle::{Outbox, VehicleLink};
use irland::groundstation::GroundstationConfig;
use irland::stack::StackConfig;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&cut, bytes)) = data.split_first() else { return };
    let settings = GroundstationConfig::default();
    let tunables = Tunables { stack: StackConfig::default(), gcs_loss_timeout_s: 5.0, gcs_loss_action: GcsLossAction::Land };
    let key = SigningKey::from_passphrase("fuzz");
    let mut link = VehicleLink::new(settings, tunables, Some(Verifier::new(key)));
    let mut decoder = FrameDecoder::default();
    let mut out = Outbox::default();
    let size = (cut as usize).max(1);
    for (i, chunk) in bytes.chunks(size).enumerate() {
        let t = i as f64 * 0.01;
        link.receive(&mut decoder, chunk, cut % 2 == 0, t, 1 << 40, &Snapshot::default(), &mut out);
        link.tick(t, (t > 0.5).then_some(&Snapshot::default()), &mut out);
    }
    // Nothing unsigned may reach the control loop.
    assert!(out.to_control.is_empty());
});
