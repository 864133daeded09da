//! What a forwarded sample looks like on Zenoh: a small header, then the message's bytes as they
//! lie in shared memory (every message is `#[repr(C)]`, fixed-size and `bytemuck::Pod`).
//!
//! ```text
//! offset  size  field
//!      0     4  magic "XNGW"
//!      4     2  header format (FORMAT, little endian)
//!      6     2  n, length of the type name (bytes, at most MAX_TYPE_NAME)
//!      8     4  payload size (bytes, little endian)
//!     12     8  the sample's number on its stream, from this gateway (0, 1, 2, ...; little endian)
//!     20     n  the message's versioned type name, e.g. "xneck::JointState.v2" (UTF-8)
//!   20+n  size  the message (native layout: every host of a run is little endian)
//! ```
//!
//! The receiver refuses a sample whose header is broken, whose type or version is not the one
//! its stream carries, or whose size is not that type's size; it never applies it. The sample
//! numbers tell it how many samples the link lost (a gap), whatever the message's own numbering.

use iceoryx2::prelude::ZeroCopySend;
use std::sync::atomic::{AtomicU64, Ordering};

/// The first four bytes of every sample.
pub const MAGIC: [u8; 4] = *b"XNGW";
/// The header format this gateway writes and reads.
pub const FORMAT: u16 = 2;
/// Longest type name a header may carry (bytes).
pub const MAX_TYPE_NAME: usize = 128;
/// Bytes before the type name.
const FIXED: usize = 20;

/// Why a received sample was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Refusal {
    /// Too short, wrong magic, a type name that is not UTF-8 or too long, or fewer or more
    /// bytes than the header says.
    Malformed,
    /// A header format this gateway does not read.
    Format,
    /// Another message type than the stream's.
    Type,
    /// The stream's type in another version (a host built from another layout).
    Version,
    /// The right type and version but not its size.
    Size,
}

impl Refusal {
    /// Every reason, in report order.
    pub const ALL: [Refusal; 5] =
        [Refusal::Malformed, Refusal::Format, Refusal::Type, Refusal::Version, Refusal::Size];
}

/// The versioned type name of `T` (its iceoryx2 `type_name`), which both ends of a stream must share.
#[allow(unsafe_code)] // iceoryx2 marks the getter unsafe; reading a name has no precondition
pub fn type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: the implementor's promise (the same layout under the same name everywhere) is about
    // the type, not about this call; the name is a static string.
    unsafe { <T as ZeroCopySend>::type_name() }
}

/// Writes sample `number` of its stream, `value`, into `out` (cleared first; it keeps its
/// capacity).
pub fn encode<T: ZeroCopySend + bytemuck::Pod>(value: &T, number: u64, out: &mut Vec<u8>) {
    let name = type_name::<T>().as_bytes();
    let payload = bytemuck::bytes_of(value);
    out.clear();
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT.to_le_bytes());
    out.extend_from_slice(&(name.len() as u16).to_le_bytes());
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(&number.to_le_bytes());
    out.extend_from_slice(name);
    out.extend_from_slice(payload);
}

/// The sample's number and its message, if it is a well-formed `T` of the same version and size.
pub fn decode<T: ZeroCopySend + bytemuck::Pod>(sample: &[u8]) -> Result<(u64, T), Refusal> {
    let fixed = sample.get(..FIXED).ok_or(Refusal::Malformed)?;
    if fixed[..4] != MAGIC {
        return Err(Refusal::Malformed);
    }
    if u16::from_le_bytes([fixed[4], fixed[5]]) != FORMAT {
        return Err(Refusal::Format);
    }
    let name_len = usize::from(u16::from_le_bytes([fixed[6], fixed[7]]));
    let size = u32::from_le_bytes([fixed[8], fixed[9], fixed[10], fixed[11]]) as usize;
    let number = u64::from_le_bytes(fixed[12..20].try_into().map_err(|_| Refusal::Malformed)?);
    if name_len > MAX_TYPE_NAME {
        return Err(Refusal::Malformed);
    }
    let name = sample.get(FIXED..FIXED + name_len).ok_or(Refusal::Malformed)?;
    let name = std::str::from_utf8(name).map_err(|_| Refusal::Malformed)?;
    let payload = &sample[FIXED + name_len..];
    let expected = type_name::<T>();
    if name != expected {
        let base = |n: &'static str| n.rsplit_once(".v").map_or(n, |(base, _)| base);
        let theirs = name.rsplit_once(".v").map_or(name, |(base, _)| base);
        return Err(if theirs == base(expected) { Refusal::Version } else { Refusal::Type });
    }
    if size != size_of::<T>() {
        return Err(Refusal::Size);
    }
    if payload.len() != size {
        return Err(Refusal::Malformed);
    }
    Ok((number, bytemuck::pod_read_unaligned(payload)))
}

/// Counts the samples a stream lost from the numbers of those that arrived, in order: a gap of
/// `g` numbers is `g` lost; a number at or below the last one (its writer started again), or
/// more than [`Gaps::RENUMBERED`] ahead (a writer's marker number, e.g. the transport bench's
/// last ping), starts the count afresh. Shared by reference (Zenoh's callbacks take `&self`);
/// one writer at a time.
#[derive(Debug)]
pub struct Gaps {
    /// The number expected next; `NONE` before the first.
    next: AtomicU64,
}

const NONE: u64 = u64::MAX;

impl Default for Gaps {
    fn default() -> Self {
        Self { next: AtomicU64::new(NONE) }
    }
}

impl Gaps {
    /// A jump this far ahead is a renumbering, not losses: 2^32 samples are five days at 10 kHz.
    pub const RENUMBERED: u64 = 1 << 32;

    /// Takes the number of an arrived sample; returns how many were lost before it.
    pub fn lost_before(&self, number: u64) -> u64 {
        let next = self.next.swap(number.saturating_add(1), Ordering::Relaxed);
        match number.checked_sub(next) {
            Some(lost) if next != NONE && lost <= Self::RENUMBERED => lost,
            _ => 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use xneck_runtime::messages::{JointState, ProcessRole, RunCommand, RunControl, TensionCommand};

    fn state() -> JointState {
        JointState::new(7, 0.25, &[0.1, -0.2], &[1.5, 2.5], [20.0, 10.0])
    }

    #[test]
    fn a_message_round_trips_bit_for_bit() {
        let mut bytes = Vec::new();
        let mut sent = state();
        sent.alpha_rad[0] = f64::from_bits(0x3ff0_0000_0000_0001);
        encode(&sent, 41, &mut bytes);
        assert_eq!(&bytes[20..20 + 20], b"xneck::JointState.v2");
        let (number, back): (u64, JointState) = decode(&bytes).unwrap();
        assert_eq!(number, 41);
        assert_eq!(bytemuck::bytes_of(&back), bytemuck::bytes_of(&sent));
        let control = RunControl::new(3, RunCommand::Start, ProcessRole::Launcher, 0);
        encode(&control, u64::MAX, &mut bytes);
        assert_eq!(decode::<RunControl>(&bytes), Ok((u64::MAX, control)));
    }

    #[test]
    fn every_kind_of_bad_sample_is_refused_with_its_reason() {
        let mut good = Vec::new();
        encode(&state(), 0, &mut good);
        let with = |edit: &dyn Fn(&mut Vec<u8>)| {
            let mut bytes = good.clone();
            edit(&mut bytes);
            decode::<JointState>(&bytes).map(|(_, s)| s)
        };
        assert_eq!(with(&|b| b.truncate(5)), Err(Refusal::Malformed));
        assert_eq!(with(&|b| b[0] = b'Y'), Err(Refusal::Malformed));
        assert_eq!(with(&|b| b.push(0)), Err(Refusal::Malformed));
        assert_eq!(with(&|b| b.truncate(b.len() - 1)), Err(Refusal::Malformed));
        assert_eq!(with(&|b| b[6..8].copy_from_slice(&200u16.to_le_bytes())), Err(Refusal::Malformed));
        assert_eq!(with(&|b| b[4] = 1), Err(Refusal::Format));
        // "…JointState.v2" → "…JointState.v3": the same type in another version.
        assert_eq!(with(&|b| b[20 + 19] = b'3'), Err(Refusal::Version));
        assert_eq!(with(&|b| b[8..12].copy_from_slice(&8u32.to_le_bytes())), Err(Refusal::Size));
        let mut command = Vec::new();
        let zero: TensionCommand = bytemuck::Zeroable::zeroed();
        encode(&zero, 0, &mut command);
        assert_eq!(decode::<JointState>(&command), Err(Refusal::Type));
        assert_eq!(with(&|_| {}), Ok(state()));
    }

    #[test]
    fn gaps_count_the_missing_numbers_and_a_restart_counts_none() {
        let gaps = Gaps::default();
        let numbers = [5, 6, 9, 10, 10, 2, 3, 7, u64::MAX, 8, 9];
        let lost: Vec<u64> = numbers.iter().map(|&n| gaps.lost_before(n)).collect();
        assert_eq!(lost, [0, 0, 2, 0, 0, 0, 0, 3, 0, 0, 0]);
    }
}
