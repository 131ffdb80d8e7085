//! A simulated vehicle for the ingest tests: protocol reliability sender + signed carrier.

#![allow(dead_code)]

use std::collections::BTreeSet;

use nalgebra::{UnitQuaternion, Vector2, Vector3};
use sagscope_protocol::camera::CameraModel;
use sagscope_protocol::carrier::{Carrier, CarrierConfig, SigningKey};
use sagscope_protocol::envelope::{self, MAX_PACKET_LEN};
use sagscope_protocol::packets::{
    Detection, GeodeticOrigin, Keyframe, Packet, Pose, SessionHeader,
};
use sagscope_protocol::quantize::{PoseAccuracy, wire_string};
use sagscope_protocol::reliability::{Sender, SenderConfig};

pub const KEY: [u8; 32] = [0x5a; 32];

pub struct Vehicle {
    pub system_id: u8,
    pub sender: Box<Sender<512>>,
    pub carrier: Carrier,
    /// Reliable sequence numbers the ground has acknowledged.
    pub acked: BTreeSet<u32>,
    pub pushed: u32,
    /// Feedback frames that reached this vehicle but were addressed to another one.
    pub misaddressed: u64,
}

impl Vehicle {
    pub fn new(system_id: u8, epoch: u16) -> Self {
        let config = SenderConfig {
            rto_us: 200_000,
            max_rto_us: 800_000,
            sync_interval_us: 200_000,
            ..SenderConfig::default()
        };
        Self {
            system_id,
            sender: Box::new(Sender::new(epoch, config)),
            carrier: Carrier::new(CarrierConfig::signed(system_id, 191, SigningKey(KEY), 0)),
            acked: BTreeSet::new(),
            pushed: 0,
            misaddressed: 0,
        }
    }

    pub fn push(&mut self, packet: &Packet) {
        let mut buf = [0u8; MAX_PACKET_LEN];
        let bytes = envelope::encode(packet, &mut buf).unwrap();
        self.sender.push(bytes).unwrap();
        self.pushed += 1;
    }

    /// Frames due now.
    pub fn transmit(&mut self, now_us: u64) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        while let Some(d) = self.sender.poll_transmit(now_us) {
            out.push(self.carrier.encode_tunnel(&d).unwrap());
        }
        out
    }

    /// Takes bytes from the ground; applies feedback addressed to this vehicle and records acks.
    pub fn feedback(&mut self, bytes: &[u8], now_us: u64) {
        self.carrier.push_bytes(bytes);
        while let Some(m) = self.carrier.next_message() {
            let addressed = match &m.message {
                sagscope_protocol::carrier::MavMessage::TUNNEL(t) => {
                    t.target_system == self.system_id
                }
                _ => false,
            };
            let Some(d) = m.sagscope_datagram() else {
                continue;
            };
            if !addressed {
                self.misaddressed += 1;
                continue;
            }
            if let Ok(Packet::Ack(ack)) = self.sender.handle_feedback(d, now_us) {
                self.acked.extend(0..ack.next_expected);
                for r in &ack.received {
                    self.acked.extend(r.first..=r.last);
                }
            }
        }
    }
}

pub fn header(session_id: u32, system_id: u8) -> Packet {
    Packet::SessionHeader(SessionHeader {
        session_id,
        system_id,
        component_id: 191,
        origin: GeodeticOrigin {
            lat_deg: 30.5,
            lon_deg: 114.3,
            h_m: 20.0,
        },
        camera: CameraModel::phantom4rtk().into(),
        boresight_wxyz: [1.0, 0.0, 0.0, 0.0],
        model_id: 0x1234_5678,
        model_version: wire_string("test-model").unwrap(),
    })
}

pub fn keyframe(frame_seq: u32, n_det: usize) -> Packet {
    let pose = Pose::from_domain(
        &Vector3::new(f64::from(frame_seq) * 2.0, 10.0, 45.0),
        &UnitQuaternion::from_euler_angles(3.0, 0.0, 0.1),
        &PoseAccuracy {
            horizontal_sigma_m: 0.02,
            vertical_sigma_m: 0.03,
            attitude_sigma_deg: 0.05,
            gnss_fix_type: 6,
        },
    )
    .unwrap();
    let dets: Vec<Detection> = (0..n_det)
        .map(|i| {
            Detection::from_domain(&Vector2::new(500.0 + i as f64 * 30.0, 900.25), 0.9, 400, 0)
                .unwrap()
        })
        .collect();
    Packet::Keyframe(
        Keyframe::new(
            frame_seq,
            1_000_000 + u64::from(frame_seq) * 200_000,
            Some(pose),
            &dets,
        )
        .unwrap(),
    )
}
