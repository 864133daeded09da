//! Any datagram: `Packet::decode` must not panic, and whatever it accepts must encode back to
//! exactly the bytes it came from (no two datagrams decode to the same packet).
#![no_main]

use libfuzzer_sys::fuzz_target;
use xneck_bridge::protocol::{MAX_PACKET_BYTES, Packet};

fuzz_target!(|data: &[u8]| {
    if let Ok(packet) = Packet::decode(data) {
        let mut buf = [0u8; MAX_PACKET_BYTES];
        let n = packet.encode(&mut buf);
        assert_eq!(&buf[..n], data, "{packet:?} encodes to other bytes");
    }
});
