//! The raw-frame CSV parser (replay files, `irland estimate`) on arbitrary text.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(f) = irland::record::frames::parse_line(text) {
            assert!(f.t_s.is_finite());
            assert_eq!(irland::record::frames::parse_line(&f.to_line()).map(|g| g.slots), Ok(f.slots));
        }
    }
});
