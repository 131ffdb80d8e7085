//! The signed MAVLink carrier and the links: signing on by default; unsigned, wrongly signed,
//! replayed and corrupted frames are dropped and counted; streams resynchronise.
#![cfg(feature = "std")]

use sagscope_protocol::carrier::{
    Carrier, CarrierConfig, KeyError, MavMessage, SAGSCOPE_PAYLOAD_TYPE, SigningKey,
    TUNNEL_CRC_EXTRA, dialect,
};
use sagscope_protocol::link::{Link, LinkAddress, MemoryLink, UdpLink};

const KEY_HEX: &str = "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f";

fn key() -> SigningKey {
    SigningKey::from_hex(KEY_HEX).unwrap()
}

fn air() -> Carrier {
    Carrier::new(CarrierConfig::signed(1, 191, key(), 2))
}

fn ground() -> Carrier {
    Carrier::new(CarrierConfig::signed(255, 190, key(), 0))
}

#[test]
fn dialect_is_wire_identical_to_common() {
    use sagscope_protocol::carrier::mavlink_core::Message;
    assert_eq!(MavMessage::extra_crc(385), TUNNEL_CRC_EXTRA);
    assert_eq!(MavMessage::extra_crc(251), 170);
    assert_eq!(MavMessage::extra_crc(0), 50); // HEARTBEAT from minimal.xml
    let _ = dialect::TUNNEL_DATA::default();
}

#[test]
fn signed_tunnel_round_trips() {
    let mut tx = air();
    let mut rx = ground();
    let frame = tx.encode_tunnel(&[1, 2, 3, 4, 5]).unwrap();
    // STX, len, incompat = signed, ..., 13-byte signature at the end.
    assert_eq!(frame[0], 0xfd);
    assert_eq!(frame[2], 0x01);
    assert_eq!(frame.len(), 10 + usize::from(frame[1]) + 2 + 13);
    rx.push_bytes(&frame);
    let incoming = rx.next_message().unwrap();
    assert!(incoming.signed);
    assert_eq!((incoming.system_id, incoming.component_id), (1, 191));
    assert_eq!(incoming.sagscope_datagram(), Some(&[1u8, 2, 3, 4, 5][..]));
    match incoming.message {
        MavMessage::TUNNEL(tunnel) => assert_eq!(tunnel.payload_type, SAGSCOPE_PAYLOAD_TYPE),
        other => panic!("unexpected {other:?}"),
    }
    assert_eq!(rx.stats().received, 1);
    assert!(rx.next_message().is_none());
}

#[test]
fn wrong_key_unsigned_and_replayed_frames_are_dropped_and_counted() {
    let mut tx = air();
    let mut wrong = Carrier::new(CarrierConfig::signed(1, 191, SigningKey([9; 32]), 2));
    let mut unsigned = Carrier::new(CarrierConfig {
        key: None,
        ..CarrierConfig::signed(1, 191, key(), 2)
    });
    let good = tx.encode_tunnel(&[7; 40]).unwrap();
    let mut rx = ground();
    let bytes = [
        wrong.encode_tunnel(&[1; 40]).unwrap(),
        unsigned.encode_tunnel(&[2; 40]).unwrap(),
        good.clone(),
        good.clone(),
    ]
    .concat();
    let datagrams = rx.datagrams_from(&bytes);
    assert_eq!(datagrams, vec![vec![7u8; 40]]);
    let stats = rx.stats();
    assert_eq!(stats.bad_signature, 1);
    assert_eq!(stats.unsigned_rejected, 1);
    assert_eq!(stats.replayed, 1);
    assert_eq!(stats.received, 1);

    // Opting in to unsigned frames accepts them.
    let mut lax = Carrier::new(CarrierConfig {
        allow_unsigned: true,
        ..CarrierConfig::signed(255, 190, key(), 0)
    });
    assert_eq!(
        lax.datagrams_from(&unsigned.encode_tunnel(&[3; 4]).unwrap()),
        vec![vec![3u8; 4]]
    );
}

#[test]
fn a_valid_frame_inside_a_corrupted_one_is_found_byte_by_byte() {
    let mut tx = air();
    let first = tx.encode_tunnel(&[5; 60]).unwrap();
    let second = tx.encode_tunnel(&[6; 60]).unwrap();
    let mut corrupted = first.clone();
    corrupted[20] ^= 0x40;
    // Garbage, a corrupted frame cut short with the valid one inside it, then another valid one.
    let mut stream = b"\x00\x13\x37".to_vec();
    stream.extend_from_slice(&corrupted[..30]);
    stream.extend_from_slice(&first);
    stream.extend_from_slice(&second);
    let mut rx = ground();
    let mut got = Vec::new();
    for byte in &stream {
        got.extend(rx.datagrams_from(std::slice::from_ref(byte)));
    }
    assert_eq!(got, vec![vec![5u8; 60], vec![6u8; 60]]);
    assert!(rx.stats().bad_crc >= 1);
    assert!(rx.stats().garbage_bytes >= 1);

    // A fake MAVLink 1 start byte claiming a long frame holds a stream back; on a datagram
    // link `discard_partial` after each datagram lets the next one through at once.
    let mut rx = ground();
    assert!(rx.datagrams_from(b"\xfe\xfd\x00").is_empty());
    assert!(rx.datagrams_from(&first).is_empty());
    rx.discard_partial();
    assert_eq!(rx.datagrams_from(&second), vec![vec![6u8; 60]]);
}

#[test]
fn oversized_datagrams_and_bad_keys_are_errors() {
    assert!(air().encode_tunnel(&[0; 129]).is_err());
    assert!(matches!(
        SigningKey::from_hex("abcd"),
        Err(KeyError::BadLength { len: 4 })
    ));
    assert!(matches!(
        SigningKey::from_hex(&"zz".repeat(32)),
        Err(KeyError::BadHex(_))
    ));
    assert_eq!(
        SigningKey::from_hex(&format!("  {KEY_HEX}\n"))
            .unwrap()
            .to_hex(),
        KEY_HEX
    );
    assert!(format!("{:?}", key()).contains(".."));
    assert!(SigningKey::from_file(std::path::Path::new("/nonexistent/key.hex")).is_err());
}

#[test]
fn link_addresses_parse() {
    assert!(matches!(
        LinkAddress::parse("udpin:127.0.0.1:14550"),
        Ok(LinkAddress::UdpIn(_))
    ));
    assert!(matches!(
        LinkAddress::parse("udpout:127.0.0.1:14551"),
        Ok(LinkAddress::UdpOut(_))
    ));
    assert!(LinkAddress::parse("tcp:127.0.0.1:1").is_err());
    assert!(LinkAddress::parse("udpin:nonsense").is_err());
}

#[tokio::test]
async fn memory_link_pair_carries_signed_frames() {
    let (a, b) = MemoryLink::pair();
    let a: Box<dyn Link> = Box::new(a);
    let mut tx = air();
    a.send(&tx.encode_tunnel(&[1, 2, 3]).unwrap())
        .await
        .unwrap();
    let mut buf = [0u8; 512];
    let len = b.recv(&mut buf).await.unwrap();
    assert_eq!(ground().datagrams_from(&buf[..len]), vec![vec![1u8, 2, 3]]);
    drop(a);
    assert!(b.recv(&mut buf).await.is_err());
}

#[tokio::test]
async fn udp_links_talk_over_loopback() {
    let server = UdpLink::open_str("udpin:127.0.0.1:0").await.unwrap();
    let port = server.local_addr().unwrap().port();
    // Nobody has spoken to the server yet: it has no peer to answer.
    assert!(server.send(b"x").await.is_err());
    let client = UdpLink::open_str(&format!("udpout:127.0.0.1:{port}"))
        .await
        .unwrap();
    let mut tx = air();
    client
        .send(&tx.encode_tunnel(&[4; 10]).unwrap())
        .await
        .unwrap();
    let mut buf = [0u8; 512];
    let len = server.recv(&mut buf).await.unwrap();
    let mut rx = ground();
    assert_eq!(rx.datagrams_from(&buf[..len]), vec![vec![4u8; 10]]);
    // The server answers the peer it heard.
    server
        .send(&rx.encode_tunnel(&[8; 3]).unwrap())
        .await
        .unwrap();
    let len = client.recv(&mut buf).await.unwrap();
    assert_eq!(air().datagrams_from(&buf[..len]), vec![vec![8u8; 3]]);
}
