//! Property tests of the codec: every packet round-trips, every single-bit flip is refused, and
//! no input (random, or a mutated packet with a repaired CRC) panics or decodes to anything but
//! the bytes it came from.

use proptest::prelude::*;
use xneck_bridge::protocol::*;

fn finite() -> impl Strategy<Value = f64> {
    any::<u64>().prop_map(f64::from_bits).prop_filter("finite", |v| v.is_finite())
}

fn packet() -> impl Strategy<Value = Packet> {
    let state =
        (1usize..=8, 0u32..=STATE_FLAGS_KNOWN, prop::array::uniform16(finite()), [finite(), finite()])
            .prop_map(|(j, flags, values, tension)| {
                Payload::State(StatePayload::new(flags, &values[..j], &values[8..8 + j], tension))
            });
    let command = (any::<u64>(), [finite(), finite()], 0u32..=COMMAND_FLAGS_KNOWN).prop_map(
        |(state_seq, tension_n, flags)| Payload::Command(CommandPayload { state_seq, tension_n, flags }),
    );
    let hello = (prop::bool::ANY, 0u8..=8, any::<u32>()).prop_map(|(host, joints, period_us)| {
        Payload::Hello(HelloPayload { role: if host { Role::Host } else { Role::Device }, joints, period_us })
    });
    (any::<u64>(), any::<u64>(), prop_oneof![state, command, hello])
        .prop_map(|(seq, stamp_ns, payload)| Packet { seq, stamp_ns, payload })
}

fn bytes_of(p: &Packet) -> Vec<u8> {
    let mut buf = [0u8; MAX_PACKET_BYTES];
    let n = p.encode(&mut buf);
    buf[..n].to_vec()
}

/// A decoded packet is exactly what its bytes say: encoding it gives the same bytes back.
fn decodes_faithfully(bytes: &[u8]) {
    if let Ok(p) = Packet::decode(bytes) {
        assert_eq!(bytes_of(&p), bytes, "decoded to {p:?}, which encodes differently");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn every_packet_round_trips(p in packet()) {
        let bytes = bytes_of(&p);
        prop_assert_eq!(bytes.len(), p.encoded_len());
        prop_assert_eq!(Packet::decode(&bytes), Ok(p));
    }

    #[test]
    fn every_single_bit_flip_is_refused(p in packet()) {
        let bytes = bytes_of(&p);
        for bit in 0..bytes.len() * 8 {
            let mut flipped = bytes.clone();
            flipped[bit / 8] ^= 1 << (bit % 8);
            prop_assert!(Packet::decode(&flipped).is_err(), "bit {} flipped decoded", bit);
        }
    }

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        decodes_faithfully(&bytes);
    }

    #[test]
    fn mutated_packets_with_a_repaired_crc_decode_faithfully_or_not_at_all(
        p in packet(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
        cut in prop::option::of(any::<prop::sample::Index>()),
    ) {
        let mut bytes = bytes_of(&p);
        for (at, value) in edits {
            let i = at.index(bytes.len() - CRC_BYTES);
            bytes[i] = value;
        }
        if let Some(cut) = cut {
            bytes.truncate(cut.index(bytes.len() + 1));
        }
        if bytes.len() >= CRC_BYTES {
            let body = bytes.len() - CRC_BYTES;
            let crc = crc32(&bytes[..body]);
            bytes[body..].copy_from_slice(&crc.to_le_bytes());
        }
        decodes_faithfully(&bytes);
    }
}
