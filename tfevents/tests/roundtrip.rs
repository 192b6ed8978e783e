//! What the writer writes reads back, and the framing matches TFRecord's published test vector.

use tfevents::{read_events, EventWriter, What, FILE_VERSION};

/// CRC-32C("123456789") = 0xe3069283 (RFC 3720's check value); masked as TFRecord does.
#[test]
fn masked_crc_matches_the_crc32c_check_value() {
    let crc: u32 = 0xe306_9283;
    let masked = crc.rotate_right(15).wrapping_add(0xa282_ead8);
    assert_eq!(tfevents::masked_crc(b"123456789"), masked);
}

#[test]
fn scalars_read_back_and_a_flipped_byte_is_caught() {
    let dir = std::env::temp_dir().join(format!("tfevents-{}", std::process::id()));
    let mut w = EventWriter::create(&dir, "test").unwrap();
    w.scalars(100, 1.5, &[("eval/success_rate", 0.25), ("losses/q", -3.0)])
        .unwrap();
    w.scalars(200, 2.5, &[("eval/success_rate", 0.75)]).unwrap();
    w.flush().unwrap();
    let events = read_events(w.path()).unwrap();
    assert_eq!(events.len(), 3);
    assert_eq!(events[0].what, Some(What::FileVersion(FILE_VERSION.into())));
    let Some(What::Summary(s)) = &events[1].what else {
        panic!("a summary")
    };
    assert_eq!(events[1].step, 100);
    assert_eq!(s.value[1].tag, "losses/q");
    assert_eq!(s.value[1].simple_value, Some(-3.0));
    let mut bytes = std::fs::read(w.path()).unwrap();
    let n = bytes.len();
    bytes[n - 6] ^= 0x40;
    let bad = dir.join("events.out.tfevents.bad");
    std::fs::write(&bad, bytes).unwrap();
    let err = read_events(&bad).unwrap_err().to_string();
    assert!(err.contains("record 2") && err.contains("CRC"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
