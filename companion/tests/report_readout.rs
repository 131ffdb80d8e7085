//! Live read-out: the terminal table and NAMED_VALUE_FLOAT messages to a GCS endpoint over loopback UDP.

use std::net::UdpSocket;
use std::time::Duration;

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use sagscope_companion::readout::{
    GcsSender, LiveTable, SpanProgress, encode_named_value_float, render_table, sag_value_name,
};

#[test]
fn value_names_fit_the_ten_byte_field() {
    assert_eq!(sag_value_name(3, None), "SAG_S03");
    assert_eq!(sag_value_name(3, Some("l")), "SAG_S03L");
    assert_eq!(sag_value_name(12, Some("left-upper")), "SAG_S12LEF");
    assert_eq!(sag_value_name(123, Some("")), "SAG_S123");
    assert!(sag_value_name(99999, Some("XYZ")).len() <= 10);
}

#[test]
fn named_value_float_is_a_valid_mavlink2_frame() {
    let header = MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: 7,
    };
    let bytes = encode_named_value_float(header, 1234, "SAG_S03", 12.345).unwrap();
    assert_eq!(bytes[0], 0xFD, "MAVLink 2 magic");
    let mut reader = MavlinkReader::new(&bytes[..]);
    let (h, msg) = reader
        .read_message::<MavMessage>(MavlinkVersion::V2)
        .unwrap();
    assert_eq!((h.system_id, h.component_id, h.sequence), (1, 191, 7));
    let MavMessage::NAMED_VALUE_FLOAT(d) = msg else {
        panic!("wrong message {msg:?}");
    };
    assert_eq!(d.time_boot_ms, 1234);
    assert_eq!(d.value, 12.345_f32);
    assert_eq!(d.name.to_str().unwrap().trim_end_matches('\0'), "SAG_S03");
    // A corrupted byte fails the CRC.
    let mut bad = bytes.clone();
    bad[12] ^= 0x40;
    assert!(
        MavlinkReader::new(&bad[..])
            .read_message::<MavMessage>(MavlinkVersion::V2)
            .is_err()
    );
}

#[test]
fn sag_values_arrive_at_the_gcs_endpoint() {
    let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
    gcs.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let addr = gcs.local_addr().unwrap();
    let mut tx = GcsSender::connect(&format!("udpout:{addr}"), 1, 191).unwrap();
    tx.send_sag(3, Some("L"), 16.72).unwrap();
    tx.send_sag(4, None, 11.5).unwrap();
    tx.send_sag(5, None, f64::NAN).unwrap(); // not sent
    assert_eq!(tx.sent, 2);
    let mut got = Vec::new();
    for _ in 0..2 {
        let mut buf = [0u8; 280];
        let n = gcs.recv(&mut buf).unwrap();
        let (h, msg) = MavlinkReader::new(&buf[..n])
            .read_message::<MavMessage>(MavlinkVersion::V2)
            .unwrap();
        let MavMessage::NAMED_VALUE_FLOAT(d) = msg else {
            panic!("wrong message");
        };
        got.push((
            h.sequence,
            d.name.to_str().unwrap().trim_end_matches('\0').to_owned(),
            d.value,
        ));
    }
    assert_eq!(got[0], (0, "SAG_S03L".to_owned(), 16.72_f32));
    assert_eq!(got[1], (1, "SAG_S04".to_owned(), 11.5_f32));
    assert!(GcsSender::connect("udpout:not an address", 1, 191).is_err());
}

fn rows() -> Vec<SpanProgress> {
    let mut a = SpanProgress::waiting(1, "L", "T01", "T02");
    a.n_spacers = 6;
    a.coverage = 0.5;
    a.sag_m = Some(12.3456);
    a.sigma_m = Some(0.0412);
    a.status = "ok".to_owned();
    vec![a, SpanProgress::waiting(2, "L", "T02", "T03")]
}

#[test]
fn table_shows_progress_sag_and_status() {
    let t = render_table(&rows());
    let lines: Vec<&str> = t.lines().collect();
    assert_eq!(lines.len(), 3);
    assert!(lines[1].starts_with("S01  L   T01→T02"));
    assert!(
        lines[1].contains("[##########..........]  50%"),
        "{}",
        lines[1]
    );
    assert!(lines[1].contains(" 12.346 ± 0.041"), "{}", lines[1]);
    assert!(lines[2].contains("waiting") && lines[2].contains("[....................]   0%"));
}

#[test]
fn live_table_redraws_in_place_only_on_change() {
    let mut live = LiveTable::new(Vec::new(), true);
    let mut r = rows();
    live.update(&r).unwrap();
    live.update(&r).unwrap(); // unchanged: nothing written
    r[1].n_spacers = 1;
    live.update(&r).unwrap();
    let out = String::from_utf8(live.into_inner()).unwrap();
    assert_eq!(out.matches("\x1b[3A").count(), 1, "one redraw over 3 lines");
    assert_eq!(out.matches("S01").count(), 2);
    // Without a terminal: appended, no control codes.
    let mut plain = LiveTable::new(Vec::new(), false);
    plain.update(&r).unwrap();
    plain.update(&r).unwrap();
    let out = String::from_utf8(plain.into_inner()).unwrap();
    assert!(!out.contains('\x1b'));
    assert_eq!(out.matches("S01").count(), 1);
}
