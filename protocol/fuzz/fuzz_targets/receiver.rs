//! Datagrams (length-prefixed) into the reliability receiver, polling feedback in between:
//! no panic, and feedback always fits a TUNNEL payload.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sagscope_protocol::fragment::TUNNEL_PAYLOAD_LEN;
use sagscope_protocol::reliability::{Receiver, ReceiverConfig};

fuzz_target!(|data: &[u8]| {
    let mut receiver: Receiver = Receiver::new(ReceiverConfig::default());
    let mut now_us = 0u64;
    let mut rest = data;
    while let Some((&len, tail)) = rest.split_first() {
        let len = usize::from(len).min(tail.len());
        let (datagram, tail) = tail.split_at(len);
        rest = tail;
        now_us += 50_000;
        let _ = receiver.handle_datagram(datagram, now_us);
        while let Some(feedback) = receiver.poll_feedback(now_us) {
            assert!(feedback.len() <= TUNNEL_PAYLOAD_LEN);
        }
    }
});
