//! What the fuzz target `decode` asserts about the device protocol (`xneck_protocol`),
//! and the seed corpus it starts from (`fuzz/corpus/decode/`, written by the `seed-corpus` binary).
//!
//! Every input is used three ways, so that the fuzzer reaches the checks behind the CRC (a random
//! mutation almost never carries a matching CRC-32):
//! 1. as a datagram, as it arrives;
//! 2. as the same datagram with its last four bytes replaced by the CRC of the rest;
//! 3. as the fields of a packet (type, sequence numbers, joint count, flags, raw f64 bits), which
//!    is encoded and decoded again.
//!
//! An out-of-bounds read cannot pass silently: the protocol is safe Rust (the workspace denies
//! `unsafe`), so it would be an index panic, and cargo-afl builds with debug assertions and
//! overflow checks; any panic aborts the target, which AFL records as a crash.
#![warn(missing_docs)]

use xneck_protocol::{
    COMMAND_FLAGS_KNOWN, CRC_BYTES, CommandPayload, DecodeError, HEADER_BYTES, HelloPayload, MAGIC,
    MAX_JOINTS, MAX_PACKET_BYTES, Packet, Payload, Role, STATE_FLAGS_KNOWN, StatePayload, VERSION,
    crc32,
};

/// Asserts the decoder's properties on one fuzz input (panics on a violation).
pub fn check(data: &[u8]) {
    datagram(data);
    if data.len() >= HEADER_BYTES + CRC_BYTES {
        let mut sealed = data.to_vec();
        reseal(&mut sealed);
        datagram(&sealed);
    }
    round_trip(&packet_from(data));
}

/// Rewrites the trailing CRC-32 of `bytes` to match the bytes before it.
fn reseal(bytes: &mut [u8]) {
    let body = bytes.len() - CRC_BYTES;
    let crc = crc32(&bytes[..body]);
    bytes[body..].copy_from_slice(&crc.to_le_bytes());
}

/// The verdict of the header checks, in the order `DecodeError` documents: length, magic,
/// version, declared payload length, CRC. `None` when all pass.
fn header_verdict(b: &[u8]) -> Option<DecodeError> {
    if b.len() < HEADER_BYTES + CRC_BYTES {
        return Some(DecodeError::BadLength);
    }
    if b[0..4] != MAGIC {
        return Some(DecodeError::BadMagic);
    }
    let version = u16::from_le_bytes([b[4], b[5]]);
    if version != VERSION {
        return Some(DecodeError::UnknownVersion(version));
    }
    let body = HEADER_BYTES + usize::from(u16::from_le_bytes([b[8], b[9]]));
    if b.len() != body + CRC_BYTES {
        return Some(DecodeError::BadLength);
    }
    let crc = u32::from_le_bytes([b[body], b[body + 1], b[body + 2], b[body + 3]]);
    (crc != crc32(&b[..body])).then_some(DecodeError::BadCrc)
}

/// A datagram decodes to nothing but what its bytes say, and is refused for the first failed
/// check.
fn datagram(bytes: &[u8]) {
    let decoded = Packet::decode(bytes);
    if let Some(expected) = header_verdict(bytes) {
        assert_eq!(decoded, Err(expected), "header checks out of order");
        return;
    }
    let packet = match decoded {
        Ok(p) => p,
        Err(e) => {
            assert!(
                matches!(
                    e,
                    DecodeError::UnknownType(_) | DecodeError::BadLength | DecodeError::InvalidValue(_)
                ),
                "{e:?} after the header checks passed"
            );
            return;
        }
    };
    assert_eq!(packet.encoded_len(), bytes.len(), "{packet:?}: encoded length");
    let mut buf = [0u8; MAX_PACKET_BYTES];
    let n = packet.encode(&mut buf);
    assert_eq!(&buf[..n], bytes, "{packet:?} encodes to other bytes");
    assert_eq!(Packet::decode(&buf[..n]), Ok(packet), "decode(encode(m)) != m");
    let mut short = [0xA5u8; MAX_PACKET_BYTES];
    assert_eq!(packet.encode(&mut short[..n - 1]), 0, "encoded into a short buffer");
    assert!(short.iter().all(|&b| b == 0xA5), "a refused encode wrote bytes");
    match packet.payload {
        Payload::State(s) => {
            let j = usize::from(s.joints);
            assert!((1..=MAX_JOINTS).contains(&j), "state of {j} joints accepted");
            assert_eq!(s.flags & !STATE_FLAGS_KNOWN, 0, "unknown state flags accepted");
            let active = s.alpha_rad[..j].iter().chain(&s.alpha_dot_rad_s[..j]).chain(&s.tension_n);
            assert!(active.into_iter().all(|v| v.is_finite()), "non-finite state accepted");
            let rest = s.alpha_rad[j..].iter().chain(&s.alpha_dot_rad_s[j..]);
            assert!(rest.into_iter().all(|&v| v.to_bits() == 0), "entries past `joints` not zero");
        }
        Payload::Command(c) => {
            assert!(c.tension_n.iter().all(|v| v.is_finite()), "non-finite command accepted");
            assert_eq!(c.flags & !COMMAND_FLAGS_KNOWN, 0, "unknown command flags accepted");
        }
        Payload::Hello(h) => assert!(usize::from(h.joints) <= MAX_JOINTS, "hello of {} joints", h.joints),
    }
}

/// Reads fuzz bytes as little-endian fields; zeros once the input is used up.
struct Fields<'a>(&'a [u8]);

impl Fields<'_> {
    fn bytes<const K: usize>(&mut self) -> [u8; K] {
        let mut out = [0u8; K];
        let k = K.min(self.0.len());
        out[..k].copy_from_slice(&self.0[..k]);
        self.0 = &self.0[k..];
        out
    }

    fn u8(&mut self) -> u8 {
        self.bytes::<1>()[0]
    }

    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.bytes())
    }

    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.bytes())
    }

    fn f64(&mut self) -> f64 {
        f64::from_bits(self.u64())
    }
}

/// A packet built from fuzz bytes, valid or not: joint counts 0..=9, any flags, any f64 bits.
fn packet_from(data: &[u8]) -> Packet {
    let mut f = Fields(data);
    let kind = f.u8() % 3;
    let seq = f.u64();
    let stamp_ns = f.u64();
    let payload = match kind {
        0 => {
            let joints = f.u8() % (MAX_JOINTS as u8 + 2);
            let flags = f.u32();
            let alpha: [f64; MAX_JOINTS] = std::array::from_fn(|_| f.f64());
            let alpha_dot: [f64; MAX_JOINTS] = std::array::from_fn(|_| f.f64());
            let j = usize::from(joints).min(MAX_JOINTS);
            let mut s = StatePayload::new(flags, &alpha[..j], &alpha_dot[..j], [f.f64(), f.f64()]);
            s.joints = joints;
            Payload::State(s)
        }
        1 => Payload::Command(CommandPayload {
            state_seq: f.u64(),
            tension_n: [f.f64(), f.f64()],
            flags: f.u32(),
        }),
        _ => Payload::Hello(HelloPayload {
            role: if f.u8() & 1 == 0 { Role::Host } else { Role::Device },
            joints: f.u8(),
            period_us: f.u32(),
        }),
    };
    Packet { seq, stamp_ns, payload }
}

/// Whether the protocol's value rules accept `packet` (independent of the decoder).
fn is_valid(packet: &Packet) -> bool {
    match &packet.payload {
        Payload::State(s) => {
            let j = usize::from(s.joints);
            (1..=MAX_JOINTS).contains(&j)
                && s.flags & !STATE_FLAGS_KNOWN == 0
                && s.alpha_rad[..j]
                    .iter()
                    .chain(&s.alpha_dot_rad_s[..j])
                    .chain(&s.tension_n)
                    .all(|v| v.is_finite())
        }
        Payload::Command(c) => {
            c.flags & !COMMAND_FLAGS_KNOWN == 0 && c.tension_n.iter().all(|v| v.is_finite())
        }
        Payload::Hello(h) => usize::from(h.joints) <= MAX_JOINTS,
    }
}

/// decode(encode(m)) == m for every valid m; an invalid m is either not encoded (too many
/// joints) or refused with the rule it breaks.
fn round_trip(packet: &Packet) {
    let mut buf = [0u8; MAX_PACKET_BYTES];
    let n = packet.encode(&mut buf);
    if let Payload::State(s) = &packet.payload
        && usize::from(s.joints) > MAX_JOINTS
    {
        assert_eq!(n, 0, "a state of {} joints was encoded", s.joints);
        return;
    }
    assert_eq!(n, packet.encoded_len(), "{packet:?}: bytes written");
    let decoded = Packet::decode(&buf[..n]);
    if is_valid(packet) {
        assert_eq!(decoded, Ok(*packet), "decode(encode(m)) != m");
    } else {
        // A state of 0 joints is refused by its length rule or by its count rule, either names it.
        assert!(
            matches!(decoded, Err(DecodeError::InvalidValue(_) | DecodeError::BadLength)),
            "{packet:?} (invalid) decoded to {decoded:?}"
        );
    }
}

/// Encodes `packet` (which must encode).
fn encoded(packet: Packet) -> Vec<u8> {
    let mut buf = [0u8; MAX_PACKET_BYTES];
    let n = packet.encode(&mut buf);
    assert!(n > 0, "seed {packet:?} does not encode");
    buf[..n].to_vec()
}

/// A copy of `bytes` with `edit` applied and the CRC made to match again.
fn edited(mut bytes: Vec<u8>, edit: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    edit(&mut bytes);
    reseal(&mut bytes);
    bytes
}

/// One file of the seed corpus.
#[derive(Debug, Clone)]
pub struct Seed {
    /// File name under `fuzz/corpus/decode/`.
    pub name: &'static str,
    /// The datagram.
    pub bytes: Vec<u8>,
    /// Whether it is a valid packet (the others break one rule each).
    pub valid: bool,
}

/// The seed corpus: valid packets of each kind and size, then one datagram per refusal rule.
pub fn seeds() -> Vec<Seed> {
    use xneck_protocol::{COMMAND_HOST_SAFE, STATE_HELD_COMMAND, STATE_SAFE_MODE};
    let state = |seq, flags, alpha: &[f64], alpha_dot: &[f64], tension| Packet {
        seq,
        stamp_ns: seq.wrapping_mul(1_000_000),
        payload: Payload::State(StatePayload::new(flags, alpha, alpha_dot, tension)),
    };
    let command = |seq, state_seq, tension_n, flags| Packet {
        seq,
        stamp_ns: 7,
        payload: Payload::Command(CommandPayload { state_seq, tension_n, flags }),
    };
    let hello = |role, joints, period_us| Packet {
        seq: 0,
        stamp_ns: 0,
        payload: Payload::Hello(HelloPayload { role, joints, period_us }),
    };
    let two = encoded(state(1, 0, &[0.1, -0.2], &[1.5, 0.0], [20.0, 10.0]));
    let cmd = encoded(command(2, 1, [12.5, 30.0], 0));
    let hi = encoded(hello(Role::Host, 2, 1000));
    let nan = f64::NAN.to_le_bytes();
    let valid = |name, bytes| Seed { name, bytes, valid: true };
    let invalid = |name, bytes| Seed { name, bytes, valid: false };
    vec![
        valid("state-1-joint", encoded(state(0, 0, &[0.5], &[-0.25], [15.0, 15.0]))),
        valid("state-2-joints", two.clone()),
        valid(
            "state-8-joints-flags",
            encoded(state(
                u64::MAX,
                STATE_HELD_COMMAND | STATE_SAFE_MODE,
                &[1.0; 8],
                &[-2.0; 8],
                [0.0, 1e300],
            )),
        ),
        valid(
            "state-subnormal-negzero",
            encoded(state(
                3,
                STATE_HELD_COMMAND,
                &[f64::MIN_POSITIVE / 2.0, -0.0],
                &[f64::MAX, f64::MIN],
                [-0.0, 5e-324],
            )),
        ),
        valid("command", cmd.clone()),
        valid("command-host-safe", encoded(command(u64::MAX, u64::MAX, [0.0, 0.0], COMMAND_HOST_SAFE))),
        valid("hello-host", hi.clone()),
        valid("hello-device-no-opinion", encoded(hello(Role::Device, 0, 0))),
        valid("hello-8-joints", encoded(hello(Role::Device, 8, u32::MAX))),
        invalid("empty", Vec::new()),
        invalid("header-only-zeros", vec![0; HEADER_BYTES + CRC_BYTES]),
        invalid("short", two[..HEADER_BYTES].to_vec()),
        invalid("bad-magic", edited(two.clone(), |b| b[0] = b'Y')),
        invalid("version-2", edited(two.clone(), |b| b[4] = 2)),
        invalid("trailing-byte", {
            let mut b = cmd.clone();
            b.push(0);
            b
        }),
        invalid("bad-crc", {
            let mut b = cmd.clone();
            b[30] ^= 0x10;
            b
        }),
        invalid("unknown-type", edited(cmd.clone(), |b| b[6] = 9)),
        invalid("header-reserved", edited(cmd.clone(), |b| b[10] = 1)),
        invalid("command-on-state-length", edited(two.clone(), |b| b[6] = 2)),
        invalid("state-joints-3-on-2", edited(two.clone(), |b| b[HEADER_BYTES] = 3)),
        invalid("state-joints-0", edited(two.clone(), |b| b[HEADER_BYTES] = 0)),
        invalid("state-joints-9", {
            // A payload sized for 9 joints with the count 9: consistent length, refused count.
            let len = HEADER_BYTES + xneck_protocol::state_payload_bytes(9);
            let mut b = vec![0u8; len + CRC_BYTES];
            b[..HEADER_BYTES].copy_from_slice(&two[..HEADER_BYTES]);
            b[8..10].copy_from_slice(&((len - HEADER_BYTES) as u16).to_le_bytes());
            b[HEADER_BYTES] = 9;
            reseal(&mut b);
            b
        }),
        invalid("state-reserved", edited(two.clone(), |b| b[HEADER_BYTES + 1] = 1)),
        invalid("state-flags-unknown", edited(two.clone(), |b| b[HEADER_BYTES + 4] = 0x80)),
        invalid(
            "state-alpha-nan",
            edited(two.clone(), |b| b[HEADER_BYTES + 8..HEADER_BYTES + 16].copy_from_slice(&nan)),
        ),
        invalid(
            "command-tension-inf",
            edited(cmd.clone(), |b| {
                b[HEADER_BYTES + 16..HEADER_BYTES + 24].copy_from_slice(&f64::INFINITY.to_le_bytes())
            }),
        ),
        invalid("command-flags-unknown", edited(cmd.clone(), |b| b[HEADER_BYTES + 24] = 2)),
        invalid("command-reserved", edited(cmd, |b| b[HEADER_BYTES + 28] = 1)),
        invalid("hello-role-7", edited(hi.clone(), |b| b[HEADER_BYTES] = 7)),
        invalid("hello-joints-9", edited(hi.clone(), |b| b[HEADER_BYTES + 1] = 9)),
        invalid("hello-reserved", edited(hi, |b| b[HEADER_BYTES + 2] = 1)),
    ]
}
