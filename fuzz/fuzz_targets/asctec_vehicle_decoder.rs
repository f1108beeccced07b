//! The autopilot → host parser on arbitrary bytes, fed in arbitrary chunk sizes: it must
//! never panic, never stall (every call consumes or waits for more), and account for
//! every byte it drops.
#![no_main]
use bytes::BytesMut;
use irland_hal::asctec::codec::VehicleDecoder;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&chunk, bytes)) = data.split_first() else { return };
    let chunk = (chunk as usize % 64) + 1;
    let mut d = VehicleDecoder::default();
    let mut buf = BytesMut::new();
    for part in bytes.chunks(chunk) {
        buf.extend_from_slice(part);
        while d.decode(&mut buf).is_some() {}
        // Whatever is left is a possible frame prefix, never more than one frame.
        assert!(buf.len() <= irland_hal::asctec::codec::MAX_PAYLOAD + irland_hal::asctec::codec::FRAME_OVERHEAD);
    }
});
