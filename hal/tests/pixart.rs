//! The PixArt driver against an embedded-hal-mock transaction script and against the
//! register-level emulator with injected faults.

use embedded_hal_mock::eh1::i2c::{Mock, Transaction};
use irland_hal::camera::mock::{MockPixArt, NoDelay};
use irland_hal::camera::pixart::{encode_extended, PixArt, PixArtError, Sensitivity, ADDRESS, REINIT_AFTER_ERRORS};
use irland_hal::camera::{AxisFlips, Blob, IrCamera};

fn blob(u: u16, v: u16) -> Option<Blob> {
    Some(Blob { u_px: u, v_px: v, size: 3 })
}

fn init_script(block1: [u8; 9], block2: [u8; 2]) -> Vec<Transaction> {
    let mut b1 = vec![0x00];
    b1.extend_from_slice(&block1);
    vec![
        Transaction::write(ADDRESS, vec![0x30, 0x01]),
        Transaction::write(ADDRESS, b1),
        Transaction::write(ADDRESS, vec![0x1A, block2[0], block2[1]]),
        Transaction::write(ADDRESS, vec![0x33, 0x03]),
        Transaction::write(ADDRESS, vec![0x30, 0x08]),
        // The read-back probe: this sensor keeps its registers readable.
        Transaction::write_read(ADDRESS, vec![0x30], vec![0x08]),
        Transaction::write_read(ADDRESS, vec![0x33], vec![0x03]),
    ]
}

fn read(data: [u8; 12]) -> Transaction {
    let mut r = vec![0x00];
    r.extend_from_slice(&data);
    Transaction::write_read(ADDRESS, vec![0x36], r)
}

#[test]
fn initialises_and_reads_a_coherent_frame_per_the_script() {
    let (b1, b2) = Sensitivity::WiiLevel(3).blocks().unwrap();
    let data = encode_extended(&[blob(812, 301), blob(105, 690), blob(511, 384), None]);
    let mut expectations = init_script(b1, b2);
    expectations.extend([read(data), read(data)]);
    let mut bus = Mock::new(&expectations);
    let mut cam = PixArt::new(bus.clone(), NoDelay, Sensitivity::WiiLevel(3), AxisFlips::default());
    let f = cam.read_frame(1.5).unwrap();
    assert_eq!(f.slots, [blob(812, 301), blob(105, 690), blob(511, 384), None]);
    assert!(!f.repeated);
    assert_eq!(f.t_sample_s, 1.5);
    bus.done();
}

#[test]
fn a_torn_read_is_read_again_until_two_agree() {
    let (b1, b2) = Sensitivity::Inio.blocks().unwrap();
    let old = encode_extended(&[blob(255, 300), None, None, None]);
    let new = encode_extended(&[blob(256, 300), None, None, None]);
    let mut torn = new;
    torn[..2].copy_from_slice(&old[..2]);
    let mut expectations = init_script(b1, b2);
    expectations.extend([read(torn), read(new), read(new)]);
    let mut bus = Mock::new(&expectations);
    let mut cam = PixArt::new(bus.clone(), NoDelay, Sensitivity::Inio, AxisFlips::default());
    assert_eq!(cam.read_frame(0.0).unwrap().slots[0], blob(256, 300));
    bus.done();
}

#[test]
fn flips_map_raw_axes_into_the_image_convention() {
    let mock = MockPixArt::new();
    mock.handle().set_blobs([blob(100, 200), None, None, None]);
    let mut cam = PixArt::new(mock, NoDelay, Sensitivity::WiiLevel(3), AxisFlips { flip_u: true, flip_v: true })
        .with_write_delay_ms(0);
    assert_eq!(cam.read_frame(0.0).unwrap().slots[0], blob(923, 567));
}

#[test]
fn the_emulator_stays_silent_until_configured_and_then_serves_blobs() {
    let mock = MockPixArt::new();
    let h = mock.handle();
    h.set_blobs([blob(10, 20), None, blob(1000, 700), None]);
    let mut cam = PixArt::new(mock, NoDelay, Sensitivity::WiiLevel(3), AxisFlips::default()).with_write_delay_ms(0);
    assert_eq!(h.register(0x30), 0x00, "nothing written yet");
    let f = cam.read_frame(0.0).unwrap();
    assert_eq!(h.register(0x30), 0x08);
    assert_eq!(h.register(0x33), 0x03);
    assert_eq!(f.slots, [blob(10, 20), None, blob(1000, 700), None]);
    // Same data again: marked as a repeat, not passed on as new.
    assert!(cam.read_frame(0.004).unwrap().repeated);
    h.set_blobs([blob(11, 20), None, None, None]);
    assert!(!cam.read_frame(0.008).unwrap().repeated);
}

#[test]
fn nack_is_reported_and_a_burst_of_errors_reinitialises() {
    let mock = MockPixArt::new();
    let h = mock.handle();
    h.set_blobs([blob(10, 20), None, None, None]);
    let mut cam = PixArt::new(mock, NoDelay, Sensitivity::WiiLevel(3), AxisFlips::default()).with_write_delay_ms(0);
    cam.read_frame(0.0).unwrap();
    h.inject_nack(REINIT_AFTER_ERRORS);
    for _ in 0..REINIT_AFTER_ERRORS {
        assert!(matches!(cam.read_frame(0.008), Err(PixArtError::NoAcknowledge(_))));
    }
    assert!(!cam.is_configured(), "a burst of errors forces a new initialisation");
    let f = cam.read_frame(0.012).unwrap();
    assert_eq!(f.slots[0], blob(10, 20), "re-initialised and reading again");
    h.inject_bus_error(1);
    assert!(matches!(cam.read_frame(0.016), Err(PixArtError::Bus(_))));
}

#[test]
fn torn_and_stuck_data_from_the_emulator() {
    let mock = MockPixArt::new();
    let h = mock.handle();
    let mut cam = PixArt::new(mock, NoDelay, Sensitivity::WiiLevel(3), AxisFlips::default()).with_write_delay_ms(0);
    h.set_blobs([blob(255, 300), None, None, None]);
    cam.read_frame(0.0).unwrap();
    h.set_blobs([blob(600, 100), blob(700, 100), None, None]);
    h.inject_torn_reads(1);
    let f = cam.read_frame(0.004).unwrap();
    assert_eq!(f.slots[..2], [blob(600, 100), blob(700, 100)], "torn read discarded");
    h.inject_torn_reads(10);
    assert!(matches!(cam.read_frame(0.008), Err(PixArtError::Torn(_))));
    h.inject_torn_reads(0);
    h.set_stuck(true);
    h.set_blobs([None; 4]);
    assert!(cam.read_frame(0.012).unwrap().repeated, "stuck sensor repeats its last frame");
}

/// Reads frames every 4 ms from `t0` for `for_s`; the slots of the last one.
fn read_for(cam: &mut PixArt<MockPixArt, NoDelay>, t0: f64, for_s: f64) -> [Option<Blob>; 4] {
    let mut last = [None; 4];
    let mut t = t0;
    while t < t0 + for_s {
        last = cam.read_frame(t).unwrap().slots;
        t += 0.004;
    }
    last
}

#[test]
fn a_brown_out_is_recovered_whatever_the_unconfigured_sensor_reads() {
    // Each combination the sources leave open: data 0xFF or 0x00 while unconfigured,
    // registers readable or write-only.
    for (fill, write_only) in [(0xFF, false), (0x00, false), (0xFF, true), (0x00, true)] {
        let mock = MockPixArt::new();
        let h = mock.handle();
        h.set_unconfigured_fill(fill);
        h.set_write_only_registers(write_only);
        h.set_blobs([blob(10, 20), blob(500, 300), None, None]);
        let mut cam = PixArt::new(mock, NoDelay, Sensitivity::WiiLevel(3), AxisFlips::default()).with_write_delay_ms(0);
        assert_eq!(read_for(&mut cam, 0.0, 0.1)[1], blob(500, 300));
        h.power_cycle(); // brown-out: still acknowledging, registers gone
        let f = cam.read_frame(0.2).unwrap();
        assert!(f.slots.iter().all(Option::is_none), "{fill:#x}: no blob at (0, 0) passes: {:?}", f.slots);
        // Recovered within the read-back period or the suspect window.
        let back = read_for(&mut cam, 0.204, 1.2);
        assert_eq!(back[1], blob(500, 300), "{fill:#x} write-only {write_only}: re-initialised");
        assert!(cam.reinits() >= 1);
        assert_eq!(h.register(0x30), 0x08);
    }
}

#[test]
fn a_lost_configuration_is_found_by_the_read_back_before_frames_look_wrong() {
    let mock = MockPixArt::new();
    let h = mock.handle();
    h.set_blobs([blob(10, 20), None, None, None]);
    let mut cam = PixArt::new(mock, NoDelay, Sensitivity::WiiLevel(3), AxisFlips::default()).with_write_delay_ms(0);
    cam.read_frame(0.0).unwrap();
    // Only MODE lost (basic mode): the frames still carry something, the read-back says so.
    h.set_register(0x33, 0x01);
    read_for(&mut cam, 0.004, 1.1);
    assert_eq!((h.register(0x33), cam.reinits()), (0x03, 1));
}

#[test]
fn an_empty_view_reinitialises_at_most_every_half_second() {
    let mock = MockPixArt::new();
    let h = mock.handle();
    let mut cam = PixArt::new(mock, NoDelay, Sensitivity::WiiLevel(3), AxisFlips::default()).with_write_delay_ms(0);
    read_for(&mut cam, 0.0, 2.0);
    assert!((3..=4).contains(&cam.reinits()), "{}", cam.reinits());
    h.set_blobs([blob(10, 20), None, None, None]);
    read_for(&mut cam, 2.0, 2.0);
    assert!(cam.reinits() <= 4, "a view with blobs is left alone");
}
