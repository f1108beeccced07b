//! PixArt extended-mode decoding of arbitrary bytes, and the estimator on whatever comes
//! out: no panic, no non-finite valid pose.
#![no_main]
use irland::estimate::{Estimator, EstimatorConfig, Method, Observation};
use irland_hal::camera::pixart::decode_extended;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: [u8; 13]| {
    let mut raw = [0u8; 12];
    raw.copy_from_slice(&data[..12]);
    let slots = decode_extended(&raw);
    for s in slots.iter().flatten() {
        assert!(s.u_px <= 1023 && s.v_px <= 767 && s.size <= 15);
    }
    let method = if data[12] & 1 == 0 { Method::Refined } else { Method::Paper };
    let obs = Observation {
        attitude_rad: (data[12] & 2 != 0).then_some((0.05, -0.1)),
        ..Observation::from_slots(slots)
    };
    if let Ok(e) = Estimator::new(EstimatorConfig { method, ..EstimatorConfig::default() }).estimate(&obs) {
        assert!(e.position_m.iter().all(|v| v.is_finite()));
    }
});
