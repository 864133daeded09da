//! The xneck device protocol, version 1: one packet per UDP datagram, little-endian, fixed layout
//! (`docs/bridge-protocol.md` has the byte tables).
//!
//! ```text
//! header (28 bytes) │ payload (payload_len bytes) │ CRC-32 (4 bytes) over header + payload
//! ```
//!
//! [`Packet::encode`] and [`Packet::decode`] work on caller-provided buffers: no allocation, and
//! no input makes `decode` panic (the fuzz target `fuzz/fuzz_targets/decode.rs` checks that).
//! The hardware bridge (`xneck-bridge`) speaks it; this crate knows nothing of the arm or of IPC.
#![warn(missing_docs)]

/// Joints a state can carry. The bridge checks at compile time that it equals the messages'
/// limit (`xneck_common::MAX_JOINTS`).
pub const MAX_JOINTS: usize = 8;

/// First four bytes of every packet.
pub const MAGIC: [u8; 4] = *b"XNKB";
/// The protocol version this code speaks. Any change of layout or meaning bumps it; a receiver
/// drops packets of any other version ([`DecodeError::UnknownVersion`]).
pub const VERSION: u16 = 1;
/// Bytes of the header.
pub const HEADER_BYTES: usize = 28;
/// Bytes of the trailing CRC-32.
pub const CRC_BYTES: usize = 4;
/// Payload of a [`Payload::Command`].
pub const COMMAND_PAYLOAD_BYTES: usize = 32;
/// Payload of a [`Payload::Hello`].
pub const HELLO_PAYLOAD_BYTES: usize = 8;
/// The largest packet: a state of [`MAX_JOINTS`] joints.
pub const MAX_PACKET_BYTES: usize = HEADER_BYTES + state_payload_bytes(MAX_JOINTS) + CRC_BYTES;

/// Payload bytes of a state of `joints` joints: 8 + 16 per joint + 16.
pub const fn state_payload_bytes(joints: usize) -> usize {
    8 + 16 * joints + 16
}

/// State flag: the device held its previous command this tick (no new valid command in time).
pub const STATE_HELD_COMMAND: u32 = 1 << 0;
/// State flag: the device applies its safe tensions (its watchdog tripped).
pub const STATE_SAFE_MODE: u32 = 1 << 1;
/// Every state flag version 1 defines; other bits make a state invalid.
pub const STATE_FLAGS_KNOWN: u32 = STATE_HELD_COMMAND | STATE_SAFE_MODE;
/// Command flag: the host's watchdog sends its safe tensions (the controller went silent).
pub const COMMAND_HOST_SAFE: u32 = 1 << 0;
/// Every command flag version 1 defines.
pub const COMMAND_FLAGS_KNOWN: u32 = COMMAND_HOST_SAFE;

/// Message type byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum MessageType {
    /// Device → host: the arm's state at one tick.
    State = 1,
    /// Host → device: the tensions answering one state.
    Command = 2,
    /// Either way: "I am here" (the host sends it until the first state arrives).
    Hello = 3,
}

/// Who sent a [`HelloPayload`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Role {
    /// The bridge.
    Host = 1,
    /// The device.
    Device = 2,
}

/// Device → host: one state sample. Entries past `joints` are zero after [`Packet::decode`] and
/// ignored by [`Packet::encode`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatePayload {
    /// Active joints, 1..=8.
    pub joints: u8,
    /// `STATE_*` flags.
    pub flags: u32,
    /// α (rad).
    pub alpha_rad: [f64; MAX_JOINTS],
    /// α̇ (rad/s).
    pub alpha_dot_rad_s: [f64; MAX_JOINTS],
    /// Measured (fake device: applied) tensions [f_L, f_R] (N).
    pub tension_n: [f64; 2],
}

impl StatePayload {
    /// A state of `alpha.len()` joints (at most [`MAX_JOINTS`]; extra entries are dropped).
    pub fn new(flags: u32, alpha: &[f64], alpha_dot: &[f64], tension_n: [f64; 2]) -> Self {
        let joints = alpha.len().min(alpha_dot.len()).min(MAX_JOINTS);
        let mut s = Self {
            joints: joints as u8,
            flags,
            alpha_rad: [0.0; MAX_JOINTS],
            alpha_dot_rad_s: [0.0; MAX_JOINTS],
            tension_n,
        };
        s.alpha_rad[..joints].copy_from_slice(&alpha[..joints]);
        s.alpha_dot_rad_s[..joints].copy_from_slice(&alpha_dot[..joints]);
        s
    }
}

/// Host → device: the tensions answering one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandPayload {
    /// Header `seq` of the state this answers.
    pub state_seq: u64,
    /// [f_L, f_R] (N).
    pub tension_n: [f64; 2],
    /// `COMMAND_*` flags.
    pub flags: u32,
}

/// "I am here", with what the sender expects of the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HelloPayload {
    /// Who sends it.
    pub role: Role,
    /// Joint count the sender expects (0 = no opinion).
    pub joints: u8,
    /// Control period the sender expects (µs, 0 = no opinion).
    pub period_us: u32,
}

/// What a packet carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Payload {
    /// [`MessageType::State`].
    State(StatePayload),
    /// [`MessageType::Command`].
    Command(CommandPayload),
    /// [`MessageType::Hello`].
    Hello(HelloPayload),
}

/// One protocol packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Packet {
    /// Per sender and message type, +1 per new message (a re-sent message keeps its number).
    pub seq: u64,
    /// Sender's clock (ns); for a state, the device time of the sample from the device's start.
    pub stamp_ns: u64,
    /// The message.
    pub payload: Payload,
}

/// Why a datagram is not a valid packet. The checks run in this order: length (enough for a
/// header and a CRC), magic, version, declared payload length against the datagram, CRC, type,
/// the type's payload length, values. So a flipped bit anywhere but magic, version and length
/// shows as [`DecodeError::BadCrc`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The first four bytes are not [`MAGIC`] (not our protocol).
    #[error("bad magic")]
    BadMagic,
    /// A version this code does not speak.
    #[error("unknown protocol version {0}")]
    UnknownVersion(u16),
    /// A message type version 1 does not define.
    #[error("unknown message type {0}")]
    UnknownType(u8),
    /// Datagram shorter than header + CRC, its size not header + payload_len + CRC, or a payload
    /// length wrong for its type (or joint count).
    #[error("bad length")]
    BadLength,
    /// The CRC-32 does not match the bytes.
    #[error("bad CRC")]
    BadCrc,
    /// A well-formed packet with a value outside its rules (named).
    #[error("invalid value of `{0}`")]
    InvalidValue(&'static str),
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    let mut a = [0; 2];
    a.copy_from_slice(&b[at..at + 2]);
    u16::from_le_bytes(a)
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    let mut a = [0; 4];
    a.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(a)
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_bits(u64_at(b, at))
}

fn finite(values: &[f64], field: &'static str) -> Result<(), DecodeError> {
    if values.iter().all(|v| v.is_finite()) { Ok(()) } else { Err(DecodeError::InvalidValue(field)) }
}

/// CRC-32 (IEEE 802.3, reflected, init and final xor 0xFFFFFFFF; as zlib's `crc32`).
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

impl Packet {
    /// The message type.
    pub fn message_type(&self) -> MessageType {
        match self.payload {
            Payload::State(_) => MessageType::State,
            Payload::Command(_) => MessageType::Command,
            Payload::Hello(_) => MessageType::Hello,
        }
    }

    fn payload_bytes(&self) -> usize {
        match &self.payload {
            Payload::State(s) => state_payload_bytes(s.joints as usize),
            Payload::Command(_) => COMMAND_PAYLOAD_BYTES,
            Payload::Hello(_) => HELLO_PAYLOAD_BYTES,
        }
    }

    /// Bytes [`Packet::encode`] writes (at most [`MAX_PACKET_BYTES`]).
    pub fn encoded_len(&self) -> usize {
        HEADER_BYTES + self.payload_bytes() + CRC_BYTES
    }

    /// Writes the packet to the front of `buf`; returns the bytes written. Returns 0 and writes
    /// nothing when `buf` is shorter than [`Packet::encoded_len`] or a state has more than
    /// [`MAX_JOINTS`] joints. Values are written as they are (a non-finite tension is sent and
    /// the receiver refuses it).
    pub fn encode(&self, buf: &mut [u8]) -> usize {
        if let Payload::State(s) = &self.payload
            && s.joints as usize > MAX_JOINTS
        {
            return 0;
        }
        let len = self.encoded_len();
        if buf.len() < len {
            return 0;
        }
        let payload_len = self.payload_bytes();
        let out = &mut buf[..len];
        out.fill(0);
        out[0..4].copy_from_slice(&MAGIC);
        out[4..6].copy_from_slice(&VERSION.to_le_bytes());
        out[6] = self.message_type() as u8;
        out[8..10].copy_from_slice(&(payload_len as u16).to_le_bytes());
        out[12..20].copy_from_slice(&self.seq.to_le_bytes());
        out[20..28].copy_from_slice(&self.stamp_ns.to_le_bytes());
        let p = &mut out[HEADER_BYTES..HEADER_BYTES + payload_len];
        let mut put = |at: usize, bytes: &[u8]| p[at..at + bytes.len()].copy_from_slice(bytes);
        match &self.payload {
            Payload::State(s) => {
                let j = s.joints as usize;
                put(0, &[s.joints]);
                put(4, &s.flags.to_le_bytes());
                for i in 0..j {
                    put(8 + 8 * i, &s.alpha_rad[i].to_le_bytes());
                    put(8 + 8 * (j + i), &s.alpha_dot_rad_s[i].to_le_bytes());
                }
                put(8 + 16 * j, &s.tension_n[0].to_le_bytes());
                put(16 + 16 * j, &s.tension_n[1].to_le_bytes());
            }
            Payload::Command(c) => {
                put(0, &c.state_seq.to_le_bytes());
                put(8, &c.tension_n[0].to_le_bytes());
                put(16, &c.tension_n[1].to_le_bytes());
                put(24, &c.flags.to_le_bytes());
            }
            Payload::Hello(h) => {
                put(0, &[h.role as u8, h.joints]);
                put(4, &h.period_us.to_le_bytes());
            }
        }
        let body = HEADER_BYTES + payload_len;
        let crc = crc32(&out[..body]);
        out[body..].copy_from_slice(&crc.to_le_bytes());
        len
    }

    /// Reads one packet from a whole datagram.
    pub fn decode(buf: &[u8]) -> Result<Packet, DecodeError> {
        if buf.len() < HEADER_BYTES + CRC_BYTES {
            return Err(DecodeError::BadLength);
        }
        if buf[0..4] != MAGIC {
            return Err(DecodeError::BadMagic);
        }
        let version = u16_at(buf, 4);
        if version != VERSION {
            return Err(DecodeError::UnknownVersion(version));
        }
        let payload_len = u16_at(buf, 8) as usize;
        if buf.len() != HEADER_BYTES + payload_len + CRC_BYTES {
            return Err(DecodeError::BadLength);
        }
        let body = HEADER_BYTES + payload_len;
        if u32_at(buf, body) != crc32(&buf[..body]) {
            return Err(DecodeError::BadCrc);
        }
        let kind = buf[6];
        if buf[7] != 0 || u16_at(buf, 10) != 0 {
            return Err(DecodeError::InvalidValue("header.reserved"));
        }
        let seq = u64_at(buf, 12);
        let stamp_ns = u64_at(buf, 20);
        let p = &buf[HEADER_BYTES..body];
        let payload = match kind {
            k if k == MessageType::State as u8 => Payload::State(decode_state(p)?),
            k if k == MessageType::Command as u8 => Payload::Command(decode_command(p)?),
            k if k == MessageType::Hello as u8 => Payload::Hello(decode_hello(p)?),
            other => return Err(DecodeError::UnknownType(other)),
        };
        Ok(Packet { seq, stamp_ns, payload })
    }
}

fn decode_state(p: &[u8]) -> Result<StatePayload, DecodeError> {
    // The joint count says how long the payload must be: read it only once the payload has it.
    let Some(&joints) = p.first() else { return Err(DecodeError::BadLength) };
    let j = joints as usize;
    if j <= MAX_JOINTS && p.len() != state_payload_bytes(j) {
        return Err(DecodeError::BadLength);
    }
    if j == 0 || j > MAX_JOINTS {
        return Err(DecodeError::InvalidValue("state.joints"));
    }
    if p[1..4] != [0, 0, 0] {
        return Err(DecodeError::InvalidValue("state.reserved"));
    }
    let flags = u32_at(p, 4);
    if flags & !STATE_FLAGS_KNOWN != 0 {
        return Err(DecodeError::InvalidValue("state.flags"));
    }
    let mut s = StatePayload {
        joints,
        flags,
        alpha_rad: [0.0; MAX_JOINTS],
        alpha_dot_rad_s: [0.0; MAX_JOINTS],
        tension_n: [f64_at(p, 8 + 16 * j), f64_at(p, 16 + 16 * j)],
    };
    for i in 0..j {
        s.alpha_rad[i] = f64_at(p, 8 + 8 * i);
        s.alpha_dot_rad_s[i] = f64_at(p, 8 + 8 * (j + i));
    }
    finite(&s.alpha_rad, "state.alpha_rad")?;
    finite(&s.alpha_dot_rad_s, "state.alpha_dot_rad_s")?;
    finite(&s.tension_n, "state.tension_n")?;
    Ok(s)
}

fn decode_command(p: &[u8]) -> Result<CommandPayload, DecodeError> {
    if p.len() != COMMAND_PAYLOAD_BYTES {
        return Err(DecodeError::BadLength);
    }
    let c = CommandPayload {
        state_seq: u64_at(p, 0),
        tension_n: [f64_at(p, 8), f64_at(p, 16)],
        flags: u32_at(p, 24),
    };
    finite(&c.tension_n, "command.tension_n")?;
    if c.flags & !COMMAND_FLAGS_KNOWN != 0 {
        return Err(DecodeError::InvalidValue("command.flags"));
    }
    if u32_at(p, 28) != 0 {
        return Err(DecodeError::InvalidValue("command.reserved"));
    }
    Ok(c)
}

fn decode_hello(p: &[u8]) -> Result<HelloPayload, DecodeError> {
    if p.len() != HELLO_PAYLOAD_BYTES {
        return Err(DecodeError::BadLength);
    }
    let role = match p[0] {
        r if r == Role::Host as u8 => Role::Host,
        r if r == Role::Device as u8 => Role::Device,
        _ => return Err(DecodeError::InvalidValue("hello.role")),
    };
    if p[1] as usize > MAX_JOINTS {
        return Err(DecodeError::InvalidValue("hello.joints"));
    }
    if u16_at(p, 2) != 0 {
        return Err(DecodeError::InvalidValue("hello.reserved"));
    }
    Ok(HelloPayload { role, joints: p[1], period_us: u32_at(p, 4) })
}

/// How many datagrams failed to decode, per [`DecodeError`] kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[cfg_attr(feature = "report", derive(serde::Serialize, serde::Deserialize, schemars::JsonSchema))]
pub struct DecodeCounters {
    /// [`DecodeError::BadMagic`].
    pub bad_magic: u64,
    /// [`DecodeError::UnknownVersion`].
    pub unknown_version: u64,
    /// [`DecodeError::UnknownType`].
    pub unknown_type: u64,
    /// [`DecodeError::BadLength`].
    pub bad_length: u64,
    /// [`DecodeError::BadCrc`].
    pub bad_crc: u64,
    /// [`DecodeError::InvalidValue`].
    pub invalid_value: u64,
}

impl DecodeCounters {
    /// Counts `error`.
    pub fn count(&mut self, error: DecodeError) {
        let counter = match error {
            DecodeError::BadMagic => &mut self.bad_magic,
            DecodeError::UnknownVersion(_) => &mut self.unknown_version,
            DecodeError::UnknownType(_) => &mut self.unknown_type,
            DecodeError::BadLength => &mut self.bad_length,
            DecodeError::BadCrc => &mut self.bad_crc,
            DecodeError::InvalidValue(_) => &mut self.invalid_value,
        };
        *counter += 1;
    }

    /// All failures.
    pub fn total(&self) -> u64 {
        self.bad_magic
            + self.unknown_version
            + self.unknown_type
            + self.bad_length
            + self.bad_crc
            + self.invalid_value
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> Packet {
        Packet {
            seq: 7,
            stamp_ns: 1_000_000,
            payload: Payload::State(StatePayload::new(
                STATE_SAFE_MODE,
                &[0.1, -0.2],
                &[1.5, f64::MIN_POSITIVE],
                [20.0, 10.0],
            )),
        }
    }

    fn command() -> Packet {
        Packet {
            seq: 3,
            stamp_ns: u64::MAX,
            payload: Payload::Command(CommandPayload {
                state_seq: 6,
                tension_n: [12.5, 30.0],
                flags: COMMAND_HOST_SAFE,
            }),
        }
    }

    fn hello() -> Packet {
        Packet {
            seq: 0,
            stamp_ns: 0,
            payload: Payload::Hello(HelloPayload { role: Role::Host, joints: 2, period_us: 1000 }),
        }
    }

    fn encoded(p: &Packet) -> Vec<u8> {
        let mut buf = [0u8; MAX_PACKET_BYTES];
        let n = p.encode(&mut buf);
        assert_eq!(n, p.encoded_len());
        buf[..n].to_vec()
    }

    /// Rewrites the CRC after a test changed a byte, so the check under test is the one that fails.
    fn reseal(bytes: &mut [u8]) {
        let body = bytes.len() - CRC_BYTES;
        let crc = crc32(&bytes[..body]);
        bytes[body..].copy_from_slice(&crc.to_le_bytes());
    }

    #[test]
    fn every_type_round_trips() {
        let eight = StatePayload::new(0, &[1.0; 8], &[-2.0; 8], [0.0, 1e300]);
        let full = Packet { seq: u64::MAX, stamp_ns: 5, payload: Payload::State(eight) };
        for p in [state(), command(), hello(), full] {
            assert_eq!(Packet::decode(&encoded(&p)), Ok(p));
        }
        assert_eq!(encoded(&full).len(), MAX_PACKET_BYTES);
    }

    #[test]
    fn layout_is_the_documented_one() {
        let b = encoded(&command());
        assert_eq!(&b[0..4], b"XNKB");
        assert_eq!(b[4..6], [1, 0]);
        assert_eq!(b[6], 2);
        assert_eq!(b[8..10], [32, 0]);
        assert_eq!(b[12], 3);
        assert_eq!(b[28], 6);
        assert_eq!(&b[36..44], &12.5f64.to_le_bytes());
        assert_eq!(b.len(), HEADER_BYTES + 32 + CRC_BYTES);
        // The CRC is zlib's crc32: of "123456789" it is 0xCBF43926.
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn short_buffers_and_too_many_joints_encode_nothing() {
        let mut small = [0u8; 40];
        assert_eq!(state().encode(&mut small), 0);
        assert_eq!(small, [0u8; 40]);
        let mut s = StatePayload::new(0, &[0.0], &[0.0], [0.0; 2]);
        s.joints = 9;
        let mut buf = [0u8; 512];
        assert_eq!(Packet { seq: 0, stamp_ns: 0, payload: Payload::State(s) }.encode(&mut buf), 0);
    }

    #[test]
    fn every_decode_error_kind() {
        let good = encoded(&state());
        let with = |f: &dyn Fn(&mut Vec<u8>)| {
            let mut b = good.clone();
            f(&mut b);
            Packet::decode(&b)
        };
        assert_eq!(with(&|b| b.truncate(10)), Err(DecodeError::BadLength));
        assert_eq!(with(&|b| b[0] = b'Y'), Err(DecodeError::BadMagic));
        assert_eq!(with(&|b| b[4] = 2), Err(DecodeError::UnknownVersion(2)));
        assert_eq!(with(&|b| b.push(0)), Err(DecodeError::BadLength));
        assert_eq!(with(&|b| b[8] = 0), Err(DecodeError::BadLength));
        assert_eq!(with(&|b| b[30] ^= 0x10), Err(DecodeError::BadCrc));
        assert_eq!(
            with(&|b| {
                b[6] = 9;
                reseal(b)
            }),
            Err(DecodeError::UnknownType(9))
        );
        // A command header on a state-sized payload.
        assert_eq!(
            with(&|b| {
                b[6] = MessageType::Command as u8;
                reseal(b)
            }),
            Err(DecodeError::BadLength)
        );
        // Joint count 3 on a payload sized for 2.
        assert_eq!(
            with(&|b| {
                b[HEADER_BYTES] = 3;
                reseal(b)
            }),
            Err(DecodeError::BadLength)
        );
        let invalid = |f: &dyn Fn(&mut Vec<u8>)| {
            with(&|b| {
                f(b);
                reseal(b)
            })
        };
        assert_eq!(invalid(&|b| b[HEADER_BYTES] = 0), Err(DecodeError::BadLength));
        assert_eq!(invalid(&|b| b[7] = 1), Err(DecodeError::InvalidValue("header.reserved")));
        assert_eq!(invalid(&|b| b[HEADER_BYTES + 4] = 0x80), Err(DecodeError::InvalidValue("state.flags")));
        assert_eq!(invalid(&|b| b[HEADER_BYTES + 1] = 1), Err(DecodeError::InvalidValue("state.reserved")));
        let nan = f64::NAN.to_le_bytes();
        assert_eq!(
            invalid(&|b| b[HEADER_BYTES + 8..HEADER_BYTES + 16].copy_from_slice(&nan)),
            Err(DecodeError::InvalidValue("state.alpha_rad"))
        );
        let mut cmd = command();
        if let Payload::Command(c) = &mut cmd.payload {
            c.tension_n[1] = f64::INFINITY;
        }
        assert_eq!(Packet::decode(&encoded(&cmd)), Err(DecodeError::InvalidValue("command.tension_n")));
        let mut h = encoded(&hello());
        h[HEADER_BYTES] = 7;
        reseal(&mut h);
        assert_eq!(Packet::decode(&h), Err(DecodeError::InvalidValue("hello.role")));
    }

    #[test]
    fn state_with_a_joint_count_above_eight_is_invalid() {
        // A payload sized for 9 joints with the count 9: the length is consistent, the count is not.
        let mut b = vec![0u8; HEADER_BYTES + state_payload_bytes(9) + CRC_BYTES];
        b[0..4].copy_from_slice(&MAGIC);
        b[4] = 1;
        b[6] = MessageType::State as u8;
        b[8..10].copy_from_slice(&(state_payload_bytes(9) as u16).to_le_bytes());
        b[HEADER_BYTES] = 9;
        reseal(&mut b);
        assert_eq!(Packet::decode(&b), Err(DecodeError::InvalidValue("state.joints")));
    }

    #[test]
    fn counters_count_each_kind() {
        let mut c = DecodeCounters::default();
        for e in [
            DecodeError::BadMagic,
            DecodeError::UnknownVersion(3),
            DecodeError::UnknownType(4),
            DecodeError::BadLength,
            DecodeError::BadCrc,
            DecodeError::BadCrc,
            DecodeError::InvalidValue("x"),
        ] {
            c.count(e);
        }
        assert_eq!(
            c,
            DecodeCounters {
                bad_magic: 1,
                unknown_version: 1,
                unknown_type: 1,
                bad_length: 1,
                bad_crc: 2,
                invalid_value: 1
            }
        );
        assert_eq!(c.total(), 7);
    }
}
