//! Interop helper for `tests/python/test_pymavlink_interop.py`: writes signed MAVLink frames
//! carrying sagscope datagrams to a file, or verifies a file of frames another implementation
//! (pymavlink) wrote.
//!
//! ```text
//! mavlink_interop write  KEY_HEX OUT_FILE   # prints {"datagrams": [hex, ...]}
//! mavlink_interop verify KEY_HEX IN_FILE    # prints counters and the datagrams it accepted
//! ```

use std::process::ExitCode;

use sagscope_protocol::carrier::{Carrier, CarrierConfig, CarrierStats, SigningKey};
use sagscope_protocol::envelope;
use sagscope_protocol::fragment::{self, MessageKey};
use sagscope_protocol::packets::{
    ConductorSamples, CurveSample, Detection, GeodeticOrigin, Keyframe, Packet, Pose,
    SessionHeader, TiePoint, TiePoints,
};

fn sample_packets() -> Vec<Packet> {
    let detection = Detection {
        u_16th_px: 1000 * 16,
        v_16th_px: 500 * 16,
        score_u8: 240,
        mask_area_px: 420,
        flags: 2,
    };
    let keyframe = Keyframe::new(
        12,
        987_654_321,
        Some(Pose {
            camera_centre_enu_mm: [1000, -2000, 45_000],
            world_from_camera_q: [32767, 0, 0, 0],
            horizontal_sigma_mm: 20,
            vertical_sigma_mm: 30,
            attitude_sigma_mdeg: 100,
            gnss_fix_type: 6,
        }),
        &[detection; 8],
    )
    .expect("8 detections fit");
    let header = SessionHeader {
        session_id: 7,
        system_id: 1,
        component_id: 191,
        origin: GeodeticOrigin {
            lat_deg: 30.5,
            lon_deg: 114.25,
            h_m: 20.0,
        },
        camera: sagscope_protocol::camera::CameraModel::phantom4rtk().into(),
        boresight_wxyz: [1.0, 0.0, 0.0, 0.0],
        model_id: 0x0102_0304,
        model_version: heapless::String::try_from("interop").expect("short"),
    };
    // The keyframe's conductor samples: 40 of them, a message of two datagrams.
    let samples: Vec<CurveSample> = (0..40u16)
        .map(|i| CurveSample {
            u_16th_px: 16 * (1900 + i),
            v_16th_px: 16 * (100 + 16 * i) + 8,
            weight_flags: 32,
        })
        .collect();
    let (conductors, _) = ConductorSamples::new(12, &samples);
    // Its tie points: 30 tracked ground features, a message of two datagrams.
    let points: Vec<TiePoint> = (0..30u16)
        .map(|k| TiePoint {
            track: 500 + k,
            u_16th_px: 16 * (100 + 120 * k),
            v_16th_px: 16 * (1500 + k) + 3,
        })
        .collect();
    let (ties, _) = TiePoints::new(12, &points);
    vec![
        Packet::SessionHeader(header),
        Packet::Keyframe(keyframe),
        Packet::Conductors(conductors),
        Packet::Ties(ties),
    ]
}

fn hex_list(items: &[Vec<u8>]) -> String {
    let quoted: Vec<String> = items
        .iter()
        .map(|d| format!("\"{}\"", hex::encode(d)))
        .collect();
    format!("[{}]", quoted.join(", "))
}

fn stats_json(stats: &CarrierStats) -> String {
    format!(
        "\"received\": {}, \"unsigned_rejected\": {}, \"bad_signature\": {}, \"replayed\": {}, \"bad_crc\": {}, \"bad_flags\": {}, \"bad_payload\": {}",
        stats.received,
        stats.unsigned_rejected,
        stats.bad_signature,
        stats.replayed,
        stats.bad_crc,
        stats.bad_flags,
        stats.bad_payload
    )
}

fn run(args: &[String]) -> Result<(), String> {
    let [mode, key, path] = args else {
        return Err("usage: mavlink_interop write|verify KEY_HEX FILE".into());
    };
    let key = SigningKey::from_hex(key).map_err(|e| e.to_string())?;
    match mode.as_str() {
        "write" => {
            let mut carrier = Carrier::new(CarrierConfig::signed(1, 191, key, 2));
            let mut datagrams = Vec::new();
            for (seq, packet) in sample_packets().iter().enumerate() {
                let mut buf = [0u8; envelope::MAX_PACKET_LEN];
                let bytes = envelope::encode(packet, &mut buf).map_err(|e| e.to_string())?;
                let message_key = MessageKey {
                    reliable: true,
                    epoch: 1,
                    seq: seq as u32,
                };
                for datagram in fragment::split(bytes, message_key).map_err(|e| e.to_string())? {
                    datagrams.push(datagram.to_vec());
                }
            }
            let mut out = Vec::new();
            for datagram in &datagrams {
                out.extend(carrier.encode_tunnel(datagram).map_err(|e| e.to_string())?);
            }
            std::fs::write(path, out).map_err(|e| e.to_string())?;
            println!("{{\"datagrams\": {}}}", hex_list(&datagrams));
            Ok(())
        }
        "verify" => {
            let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
            let mut carrier = Carrier::new(CarrierConfig::signed(255, 190, key, 0));
            // Feed in small chunks, as a serial port would deliver them.
            let mut datagrams = Vec::new();
            for chunk in bytes.chunks(7) {
                datagrams.extend(carrier.datagrams_from(chunk));
            }
            println!(
                "{{{}, \"datagrams\": {}}}",
                stats_json(&carrier.stats()),
                hex_list(&datagrams)
            );
            Ok(())
        }
        other => Err(format!("unknown mode `{other}`")),
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("mavlink_interop: {message}");
            ExitCode::FAILURE
        }
    }
}
