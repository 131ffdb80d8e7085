//! A sequence of datagrams (length-prefixed in the input) into the reassembler with a
//! moving clock: it must never panic, hold more than its slots, or return more bytes than the
//! fragments could carry.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sagscope_protocol::envelope::MAX_PACKET_LEN;
use sagscope_protocol::fragment::Reassembler;

fuzz_target!(|data: &[u8]| {
    let mut reassembler: Reassembler<4> = Reassembler::new(1_000_000);
    let mut now_us = 0u64;
    let mut rest = data;
    while let Some((&len, tail)) = rest.split_first() {
        let len = usize::from(len).min(tail.len());
        let (datagram, tail) = tail.split_at(len);
        rest = tail;
        now_us += u64::from(len as u8) * 10_000;
        if let Ok(Some(complete)) = reassembler.push(datagram, now_us) {
            assert!(!complete.bytes.is_empty() && complete.bytes.len() <= MAX_PACKET_LEN);
        }
        assert!(reassembler.in_progress() <= 4);
    }
});
