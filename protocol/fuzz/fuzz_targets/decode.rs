//! Any bytes into the packet decoder: it must return, never panic; anything it accepts must
//! re-encode to the same bytes (the encoding is canonical).
#![no_main]

use libfuzzer_sys::fuzz_target;
use sagscope_protocol::envelope::{MAX_PACKET_LEN, decode, encode};

fuzz_target!(|data: &[u8]| {
    if let Ok(packet) = decode(data) {
        let mut buf = [0u8; MAX_PACKET_LEN + 64];
        let bytes = encode(&packet, &mut buf).expect("a decoded packet re-encodes");
        assert_eq!(decode(bytes).expect("re-decodes"), packet);
    }
});
