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
//! `FD`.
//!
//! Fast Sync Read (0x8A, the parameters of a Sync Read): every addressed device answers in one
//! status packet from the broadcast id, in the instruction's order: `FF FF FD 00 | FE | length |
//! 0x55`, then per device `error | id | data (X) | CRC (2)`, length = 1 + N·(X + 4). Nothing in
//! it is stuffed; each block's CRC is the CRC of every byte on the wire before it (the header,
//! the blocks ahead with their CRCs, its own error, id and data), so the last one is the
//! packet's CRC (the only one ROBOTIS's SDK checks) and each block can be checked on its own
//! ([`FastBlocks`]). No allocation.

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
    /// Fast Sync Read: one status packet from the broadcast id carries every device's block.
    pub const FAST_SYNC_READ: u8 = 0x8A;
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

/// Reassembles packets from a byte stream: instructions (the fake bus) or status packets (the
/// link). A status packet from the broadcast id is a Fast Sync Read's reply: it is not
/// unstuffed, and its bytes, whole, stay readable ([`Self::fast_reply`]) even when its CRC
/// failed, so that the blocks can be checked one by one.
#[derive(Debug)]
pub struct Decoder {
    buf: [u8; 2 * MAX_PACKET],
    len: usize,
    params: [u8; MAX_PACKET],
    /// The last Fast Sync Read reply, as it came (header to CRC).
    fast: [u8; MAX_PACKET],
    fast_len: usize,
}

impl Default for Decoder {
    fn default() -> Self {
        Self { buf: [0; 2 * MAX_PACKET], len: 0, params: [0; MAX_PACKET], fast: [0; MAX_PACKET], fast_len: 0 }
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
        self.fast_len = 0;
    }

    /// The last Fast Sync Read reply (header to CRC, as it came), or else the bytes held of one
    /// that has not come whole (a device that did not answer ends it early): empty if neither.
    pub fn fast_reply(&self) -> &[u8] {
        if self.fast_len > 0 {
            &self.fast[..self.fast_len]
        } else if self.len >= 8 && self.buf[..4] == HEADER && self.buf[4] == BROADCAST {
            &self.buf[..self.len]
        } else {
            &[]
        }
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
        let instruction = self.buf[7];
        let fast = id == BROADCAST && instruction == instruction::STATUS;
        if fast {
            self.fast[..total].copy_from_slice(&self.buf[..total]);
            self.fast_len = total;
        }
        let crc = u16::from_le_bytes([self.buf[total - 2], self.buf[total - 1]]);
        if calculate_checksum(0, &self.buf[..total - 2]) != crc {
            self.consume(total);
            return Some(Err(WireError::Crc { id }));
        }
        let n = if fast {
            self.params[..total - 10].copy_from_slice(&self.buf[8..total - 2]);
            total - 10
        } else {
            unstuff(&self.buf[8..total - 2], &mut self.params)
        };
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

/// Bytes of the header of a Fast Sync Read reply (`FF FF FD 00 FE` length `55`).
pub const FAST_HEADER: usize = 8;

/// Bytes of one device's block in a Fast Sync Read reply of `data` bytes a device.
pub const fn fast_block_bytes(data: usize) -> usize {
    data + 4
}

/// Writes the header of a Fast Sync Read reply for `devices` blocks of `data` bytes into `out`;
/// the CRC so far (the first block's CRC goes on from it).
pub fn encode_fast_header(out: &mut [u8], devices: usize, data: usize) -> u16 {
    out[..4].copy_from_slice(&HEADER);
    out[4] = BROADCAST;
    let length = (1 + devices * fast_block_bytes(data)) as u16;
    out[5..7].copy_from_slice(&length.to_le_bytes());
    out[7] = instruction::STATUS;
    calculate_checksum(0, &out[..FAST_HEADER])
}

/// Writes one device's block (`error`, `id`, `data`, the CRC of everything before it: `crc`
/// went on over this block) into `out`; its length and the CRC after its two CRC bytes (where
/// the next block goes on).
pub fn encode_fast_block(out: &mut [u8], crc: u16, error: u8, id: u8, data: &[u8]) -> (usize, u16) {
    out[0] = error;
    out[1] = id;
    out[2..2 + data.len()].copy_from_slice(data);
    let end = 2 + data.len();
    let block_crc = calculate_checksum(crc, &out[..end]);
    out[end..end + 2].copy_from_slice(&block_crc.to_le_bytes());
    (end + 2, calculate_checksum(block_crc, &out[end..end + 2]))
}

/// One device's block of a Fast Sync Read reply, checked on its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FastBlock<'a> {
    /// The block's CRC matched: its error byte, id and data.
    Good {
        /// The device's status error byte (the Alert bit included).
        error: u8,
        /// The device's id.
        id: u8,
        /// Its data.
        data: &'a [u8],
    },
    /// The block's CRC failed (the id in it, which may be damaged too).
    Damaged {
        /// The id byte as it came.
        id: u8,
    },
}

/// The blocks of a Fast Sync Read reply (`reply`: header to CRC, whole or cut short) of
/// `data` bytes a device, in order; ends where the bytes do. Each block is checked against its
/// own CRC, going on from the CRC bytes of the block before it as they came, so a damaged
/// block leaves the next ones checkable.
#[derive(Debug, Clone)]
pub struct FastBlocks<'a> {
    reply: &'a [u8],
    data: usize,
    at: usize,
    crc: u16,
}

impl<'a> FastBlocks<'a> {
    /// The blocks of `reply` (none if it is not a Fast Sync Read reply's header).
    pub fn new(reply: &'a [u8], data: usize) -> Self {
        let ok = reply.len() >= FAST_HEADER && reply[..4] == HEADER && reply[4] == BROADCAST;
        let crc = if ok { calculate_checksum(0, &reply[..FAST_HEADER]) } else { 0 };
        Self { reply: if ok { reply } else { &[] }, data, at: FAST_HEADER, crc }
    }
}

impl<'a> Iterator for FastBlocks<'a> {
    type Item = FastBlock<'a>;

    fn next(&mut self) -> Option<FastBlock<'a>> {
        let end = self.at + fast_block_bytes(self.data);
        if end > self.reply.len() {
            return None;
        }
        let block = &self.reply[self.at..end];
        let body = &block[..2 + self.data];
        let sent = u16::from_le_bytes([block[2 + self.data], block[3 + self.data]]);
        let good = calculate_checksum(self.crc, body) == sent;
        self.crc = calculate_checksum(sent, &block[2 + self.data..]);
        self.at = end;
        Some(if good {
            FastBlock::Good { error: block[0], id: block[1], data: &body[2..] }
        } else {
            FastBlock::Damaged { id: block[1] }
        })
    }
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

    /// A Fast Sync Read reply of three blocks: the decoder frames it by its length (a header
    /// pattern in the data is data: nothing is stuffed), its last CRC is the packet's, and a
    /// damaged block is found alone, the blocks after it still checked.
    #[test]
    fn a_fast_sync_read_reply_is_checked_block_by_block() {
        let data: [[u8; 4]; 3] = [[1, 2, 3, 4], [0xFF, 0xFF, 0xFD, 0x00], [9, 8, 7, 6]];
        let mut out = [0u8; 64];
        let mut crc = encode_fast_header(&mut out, 3, 4);
        let mut n = FAST_HEADER;
        for (i, d) in data.iter().enumerate() {
            let (k, next) = encode_fast_block(&mut out[n..], crc, 0, 10 + i as u8, d);
            (n, crc) = (n + k, next);
        }
        assert_eq!(n, FAST_HEADER + 3 * fast_block_bytes(4));
        let mut d = Decoder::default();
        d.space()[..n].copy_from_slice(&out[..n]);
        d.filled(n);
        let f = d.next_frame().unwrap().unwrap();
        assert_eq!((f.id, f.instruction, f.wire_bytes), (BROADCAST, instruction::STATUS, n));
        let blocks: Vec<_> = FastBlocks::new(d.fast_reply(), 4).collect();
        for (i, b) in blocks.iter().enumerate() {
            assert_eq!(*b, FastBlock::Good { error: 0, id: 10 + i as u8, data: &data[i] });
        }
        assert_eq!(blocks.len(), 3);
        // Damage the middle block's data: the packet's CRC fails, only that block is damaged.
        out[FAST_HEADER + fast_block_bytes(4) + 3] ^= 0x5A;
        let mut d = Decoder::default();
        d.space()[..n].copy_from_slice(&out[..n]);
        d.filled(n);
        assert_eq!(d.next_frame(), Some(Err(WireError::Crc { id: BROADCAST })));
        let blocks: Vec<_> = FastBlocks::new(d.fast_reply(), 4).collect();
        assert!(matches!(blocks[0], FastBlock::Good { id: 10, .. }));
        assert_eq!(blocks[1], FastBlock::Damaged { id: 11 });
        assert!(matches!(blocks[2], FastBlock::Good { id: 12, .. }));
        // Cut short after the first block: it alone is there.
        let cut = FAST_HEADER + fast_block_bytes(4) + 2;
        let mut d = Decoder::default();
        d.space()[..cut].copy_from_slice(&out[..cut]);
        d.filled(cut);
        assert!(d.next_frame().is_none());
        assert_eq!(FastBlocks::new(d.fast_reply(), 4).count(), 1);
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
