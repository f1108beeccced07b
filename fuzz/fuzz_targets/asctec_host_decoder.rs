//! The emulator's host → autopilot parser on arbitrary bytes.
#![no_main]
use bytes::BytesMut;
use irland_hal::asctec::codec::HostDecoder;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut d = HostDecoder::default();
    let mut buf = BytesMut::from(data);
    while d.decode(&mut buf).is_some() {}
    assert!(buf.len() < 17);
});
