//! Wire benchmarks: encode + fragment + MAVLink-sign, and parse + verify + reassemble + decode,
//! of a keyframe with pose and 8 detections; plus the bytes it costs on the air.
//!
//! `cargo bench -p sagscope-protocol --bench wire` prints, before criterion's timings, the size
//! of one signed keyframe frame and the bit rate at 1 and 2 keyframes per second.

use std::hint::black_box;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use sagscope_protocol::carrier::{Carrier, CarrierConfig, SigningKey};
use sagscope_protocol::envelope::{self, MAX_PACKET_LEN};
use sagscope_protocol::fragment::{self, MessageKey, Reassembler};
use sagscope_protocol::packets::{Detection, Keyframe, Packet, Pose};

fn keyframe() -> Packet {
    let detections: Vec<Detection> = (0..8u16)
        .map(|i| Detection {
            u_16th_px: 16 * (400 + 350 * i),
            v_16th_px: 16 * (900 + 20 * i) + 5,
            score_u8: 230 + i as u8,
            mask_area_px: 600 + 37 * u32::from(i),
            flags: 2,
        })
        .collect();
    Packet::Keyframe(
        Keyframe::new(
            1234,
            3_600_000_000,
            Some(Pose {
                camera_centre_enu_mm: [153_210, -48_115, 62_480],
                world_from_camera_q: [2, 23170, -23170, 3],
                horizontal_sigma_mm: 15,
                vertical_sigma_mm: 25,
                attitude_sigma_mdeg: 120,
                gnss_fix_type: 6,
            }),
            &detections,
        )
        .expect("8 detections fit"),
    )
}

fn key() -> SigningKey {
    SigningKey([7; 32])
}

fn encode_and_sign(carrier: &mut Carrier, packet: &Packet, seq: u32) -> Vec<Vec<u8>> {
    let mut buf = [0u8; MAX_PACKET_LEN];
    let bytes = envelope::encode(packet, &mut buf).expect("encodes");
    let message_key = MessageKey {
        reliable: true,
        epoch: 1,
        seq,
    };
    fragment::split(bytes, message_key)
        .expect("fits")
        .iter()
        .map(|datagram| carrier.encode_tunnel(datagram).expect("frames"))
        .collect()
}

fn report_sizes() {
    let mut carrier = Carrier::new(CarrierConfig::signed(1, 191, key(), 0));
    let packet = keyframe();
    let frames = encode_and_sign(&mut carrier, &packet, 0);
    let mut buf = [0u8; MAX_PACKET_LEN];
    let packet_len = envelope::encode(&packet, &mut buf).expect("encodes").len();
    let wire: usize = frames.iter().map(Vec::len).sum();
    println!(
        "keyframe (pose + 8 detections): packet {packet_len} B, {} TUNNEL frame(s), {wire} B signed on the wire",
        frames.len()
    );
    for rate in [1.0, 2.0] {
        println!(
            "  {rate} keyframe/s: {:.2} kbit/s",
            wire as f64 * 8.0 * rate / 1000.0
        );
    }
}

fn bench_wire(c: &mut Criterion) {
    report_sizes();
    let packet = keyframe();
    let mut sender = Carrier::new(CarrierConfig::signed(1, 191, key(), 0));
    c.bench_function("keyframe8/encode+sign", |b| {
        let mut seq = 0;
        b.iter(|| {
            seq += 1;
            black_box(encode_and_sign(&mut sender, black_box(&packet), seq))
        })
    });

    // Fresh signed frames for every iteration (a replayed frame would be rejected), signed
    // outside the timed part.
    let mut receiver = Carrier::new(CarrierConfig::signed(255, 190, key(), 0));
    let mut reassembler: Reassembler<4> = Reassembler::new(1_000_000);
    let mut seq = 0;
    c.bench_function("keyframe8/verify+decode", |b| {
        b.iter_batched(
            || {
                seq += 1;
                encode_and_sign(&mut sender, &packet, seq)
            },
            |frames| {
                let mut decoded = None;
                for frame in &frames {
                    for datagram in receiver.datagrams_from(frame) {
                        if let Ok(Some(complete)) = reassembler.push(&datagram, 0) {
                            decoded = envelope::decode(complete.bytes).ok();
                        }
                    }
                }
                assert!(decoded.is_some(), "verified and decoded");
                black_box(decoded)
            },
            BatchSize::SmallInput,
        )
    });
}

criterion_group!(benches, bench_wire);
criterion_main!(benches);
