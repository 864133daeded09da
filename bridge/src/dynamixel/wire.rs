//! The device side of Dynamixel Protocol 2.0, as the fake bus speaks it: instruction packets
//! decoded (framing, CRC-16, byte stuffing undone), status packets encoded. The CRC is the
//! `dynamixel2` crate's ([`dynamixel2::checksum::calculate_checksum`]); the host side (the link)
//! is that crate's `Bus`. ROBOTIS's own SDK checks this end (`tests/peers/dynamixel/`).
//!
//! The same decoder reads the status packets on the host side: `dynamixel2` 0.9.1's own reader
//! drops its matcher's state on a mismatch, so it misses the pattern in `FF FF FF FD FD` (a
//! Present Velocity of -1 before a Present Position whose low byte is `FD`) and reports one
//! parameter too many (`docs/dynamixel.md`).
//!
//! Instruction: `FF FF FD 00 | id | length (2) | instruction | parameters | CRC (2)`, length =
//! parameters + 3. Status: `FF FF FD 00 | id | length | 0x55 | error | parameters | CRC`,
//! length = parameters + 4. Stuffing: in the parameters, `FF FF FD` is followed by an extra
//! `FD`. No allocation.

use dynamixel2::checksum::calculate_checksum;

/// The header every packet starts with.
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// The broadcast id.
pub const BROADCAST: u8 = 0xFE;
/// Largest packet handled (bytes, stuffed).
pub const MAX_PACKET: usize = 1024;

/// Instruction codes.
pub mod instruction {
    /// Ping.
    pub const PING: u8 = 0x01;
    /// Read.
    pub const READ: u8 = 0x02;
    /// Write.
    pub const WRITE: u8 = 0x03;
    /// Status (a reply).
    pub const STATUS: u8 = 0x55;
    /// Sync Read.
    pub const SYNC_READ: u8 = 0x82;
    /// Sync Write.
    pub const SYNC_WRITE: u8 = 0x83;
    /// Bulk Read.
    pub const BULK_READ: u8 = 0x92;
}

/// Status error numbers (the low 7 bits of the error byte); 0x80 is the Alert bit.
pub mod status_error {
    /// The instruction is not known.
    pub const INSTRUCTION: u8 = 0x02;
    /// The CRC of the instruction did not match.
    pub const CRC: u8 = 0x03;
    /// A value outside the register's range.
    pub const DATA_RANGE: u8 = 0x04;
    /// Too few or too many bytes.
    pub const DATA_LENGTH: u8 = 0x05;
    /// A read-only register, an address outside the table, or EEPROM with the torque on.
    pub const ACCESS: u8 = 0x07;
    /// The Alert bit: a hardware error is latched (see Hardware Error Status).
    pub const ALERT: u8 = 0x80;
}

/// One decoded instruction: its id and code; the parameters are [`Decoder::params`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    /// The addressed id (or [`BROADCAST`]).
    pub id: u8,
    /// The instruction code.
    pub instruction: u8,
    /// Unstuffed parameter bytes.
    pub params: usize,
    /// Bytes the packet took on the wire (stuffed, with header and CRC).
    pub wire_bytes: usize,
}

/// A packet that failed: counted by the caller, the bytes dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WireError {
    /// The CRC did not match (the packet's id given).
    Crc {
        /// The id in the damaged packet's header.
        id: u8,
    },
    /// A length field too small or too large for a packet.
    BadLength,
}

/// Reassembles instruction packets from a byte stream.
#[derive(Debug)]
pub struct Decoder {
    buf: [u8; 2 * MAX_PACKET],
    len: usize,
    params: [u8; MAX_PACKET],
}

impl Default for Decoder {
    fn default() -> Self {
        Self { buf: [0; 2 * MAX_PACKET], len: 0, params: [0; MAX_PACKET] }
    }
}

impl Decoder {
    /// Space to read new bytes into; then [`Self::filled`] with how many came.
    pub fn space(&mut self) -> &mut [u8] {
        if self.len == self.buf.len() {
            // A stream of garbage: keep the tail, where a header may start.
            self.buf.copy_within(self.len - 3.., 0);
            self.len = 3;
        }
        &mut self.buf[self.len..]
    }

    /// `n` bytes were read into [`Self::space`].
    pub fn filled(&mut self, n: usize) {
        self.len += n;
    }

    /// Drops every byte held (the host does before each instruction, as it flushes the port).
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// The parameters of the last frame returned (of a status packet: the error byte, then its
    /// parameters).
    pub fn params(&self, frame: &Frame) -> &[u8] {
        &self.params[..frame.params]
    }

    fn consume(&mut self, n: usize) {
        self.buf.copy_within(n..self.len, 0);
        self.len -= n;
    }

    /// The next complete packet, if one is there (garbage before a header is skipped).
    pub fn next_frame(&mut self) -> Option<Result<Frame, WireError>> {
        let start = find_header(&self.buf[..self.len]);
        self.consume(start);
        if self.len < 7 {
            return None;
        }
        let length = usize::from(u16::from_le_bytes([self.buf[5], self.buf[6]]));
        let total = 7 + length;
        if length < 3 || total > MAX_PACKET {
            self.consume(1);
            return Some(Err(WireError::BadLength));
        }
        if self.len < total {
            return None;
        }
        let id = self.buf[4];
        let crc = u16::from_le_bytes([self.buf[total - 2], self.buf[total - 1]]);
        if calculate_checksum(0, &self.buf[..total - 2]) != crc {
            self.consume(total);
            return Some(Err(WireError::Crc { id }));
        }
        let instruction = self.buf[7];
        let n = unstuff(&self.buf[8..total - 2], &mut self.params);
        self.consume(total);
        Some(Ok(Frame { id, instruction, params: n, wire_bytes: total }))
    }
}

/// Where a header may start in `buf` (its length if nowhere; a partial header at the end
/// counts).
fn find_header(buf: &[u8]) -> usize {
    (0..buf.len())
        .find(|&i| {
            let n = HEADER.len().min(buf.len() - i);
            buf[i..i + n] == HEADER[..n]
        })
        .unwrap_or(buf.len())
}

/// Undoes the stuffing of `stuffed` into `out`; the unstuffed length.
fn unstuff(stuffed: &[u8], out: &mut [u8]) -> usize {
    let mut n = 0;
    let mut i = 0;
    while i < stuffed.len() {
        out[n] = stuffed[i];
        n += 1;
        if i >= 3
            && stuffed[i] == 0xFD
            && stuffed[i - 1] == 0xFD
            && stuffed[i - 2] == 0xFF
            && stuffed[i - 3] == 0xFF
        {
            // FF FF FD FD: the second FD was stuffed.
            n -= 1;
        }
        i += 1;
    }
    n
}

/// Stuffs `params` into `out`; the stuffed length.
fn stuff(params: &[u8], out: &mut [u8]) -> usize {
    let mut n = 0;
    for (i, &b) in params.iter().enumerate() {
        out[n] = b;
        n += 1;
        if b == 0xFD && i >= 2 && params[i - 1] == 0xFF && params[i - 2] == 0xFF {
            out[n] = 0xFD;
            n += 1;
        }
    }
    n
}

/// Encodes a status packet from `id` with `error` and `params` into `out`; its length.
/// `out` must hold at least 11 + 4/3 · params bytes.
pub fn encode_status(out: &mut [u8], id: u8, error: u8, params: &[u8]) -> usize {
    out[..4].copy_from_slice(&HEADER);
    out[4] = id;
    out[7] = instruction::STATUS;
    out[8] = error;
    let stuffed = stuff(params, &mut out[9..]);
    let length = (stuffed + 4) as u16;
    out[5..7].copy_from_slice(&length.to_le_bytes());
    let end = 9 + stuffed;
    let crc = calculate_checksum(0, &out[..end]);
    out[end..end + 2].copy_from_slice(&crc.to_le_bytes());
    end + 2
}

/// Bytes of a status packet with `params` unstuffed parameter bytes (no stuffing needed).
pub const fn status_bytes(params: usize) -> usize {
    11 + params
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_status_packet_round_trips_through_the_stuffing() {
        let params = [0xFF, 0xFF, 0xFD, 0x01, 0xFF, 0xFF, 0xFD];
        let mut out = [0u8; 64];
        let n = encode_status(&mut out, 3, 0, &params);
        assert_eq!(n, status_bytes(params.len()) + 2, "two bytes stuffed");
        let mut back = [0u8; 16];
        let k = unstuff(&out[9..n - 2], &mut back);
        assert_eq!(&back[..k], &params);
    }

    #[test]
    fn a_ping_from_the_manual_decodes() {
        // The e-manual's ping of id 1: FF FF FD 00 01 03 00 01 19 4E.
        let mut d = Decoder::default();
        let bytes = [0x00, 0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E];
        d.space()[..bytes.len()].copy_from_slice(&bytes);
        d.filled(bytes.len());
        let f = d.next_frame().unwrap().unwrap();
        assert_eq!((f.id, f.instruction, f.params, f.wire_bytes), (1, instruction::PING, 0, 10));
        assert!(d.next_frame().is_none());
    }

    #[test]
    fn a_pattern_after_a_third_ff_is_stuffed_and_unstuffed() {
        let params = [0x00, 0xFF, 0xFF, 0xFF, 0xFD, 0x01];
        let mut out = [0u8; 64];
        let n = encode_status(&mut out, 1, 0, &params);
        assert_eq!(n, status_bytes(params.len()) + 1, "FF FF FD after a third FF is stuffed");
        let mut d = Decoder::default();
        d.space()[..n].copy_from_slice(&out[..n]);
        d.filled(n);
        let f = d.next_frame().unwrap().unwrap();
        assert_eq!(d.params(&f)[0], 0, "the error byte");
        assert_eq!(&d.params(&f)[1..], &params);
    }

    #[test]
    fn a_damaged_packet_is_a_crc_error() {
        let mut d = Decoder::default();
        let bytes = [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4F];
        d.space()[..bytes.len()].copy_from_slice(&bytes);
        d.filled(bytes.len());
        assert_eq!(d.next_frame(), Some(Err(WireError::Crc { id: 1 })));
    }
}
