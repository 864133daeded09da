//! Seeded impairment of a packet stream: added latency, loss, duplication, reordering and
//! corruption, each counted. Fixed-size storage: pushing and popping allocate nothing.

use crate::config::{ConfigError, broken};
use crate::protocol::MAX_PACKET_BYTES;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// Longest `latency_ms` (ms).
pub const MAX_LATENCY_MS: f64 = 1000.0;

/// What to do to one direction of a link. Probabilities are per packet, each decided
/// independently in this order: loss, duplication (one extra copy), corruption (per copy on the
/// wire), reordering (held back until the next packet has gone).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Impairment {
    /// Delay added to every packet (ms). Default 0; 0..=1000.
    pub latency_ms: f64,
    /// Probability a packet is lost. Default 0.
    pub loss_probability: f64,
    /// Probability a packet goes out twice. Default 0.
    pub duplicate_probability: f64,
    /// Probability a copy has one bit flipped. Default 0.
    pub corrupt_probability: f64,
    /// Probability a packet is held back and goes after the next one. Default 0.
    pub reorder_probability: f64,
}

impl Impairment {
    /// Checks every rule; the error names the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.latency_ms >= 0.0 && self.latency_ms <= MAX_LATENCY_MS) {
            return Err(broken("latency_ms", "must be within 0..=1000", self.latency_ms));
        }
        match [
            ("loss_probability", self.loss_probability),
            ("duplicate_probability", self.duplicate_probability),
            ("corrupt_probability", self.corrupt_probability),
            ("reorder_probability", self.reorder_probability),
        ]
        .into_iter()
        .find(|(_, p)| !(*p >= 0.0 && *p <= 1.0))
        {
            Some((field, p)) => Err(broken(field, "must be a probability within 0..=1", p)),
            None => Ok(()),
        }
    }
}

/// What an [`Impairer`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct ImpairmentCounts {
    /// Packets offered.
    pub offered: u64,
    /// Packets lost.
    pub lost: u64,
    /// Extra copies made.
    pub duplicated: u64,
    /// Copies with a flipped bit.
    pub corrupted: u64,
    /// Packets held back behind the next one.
    pub reordered: u64,
    /// Copies released: offered − lost + duplicated − overflowed − in_flight.
    pub released: u64,
    /// Copies dropped because the delay line was full (a latency too long for the rate).
    pub overflowed: u64,
    /// Copies still delayed or held back for reordering when the counts were taken.
    pub in_flight: u64,
}

/// SplitMix64: tiny, seedable, the same sequence on every platform and build.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        // 53 random bits as a uniform in [0, 1); p = 0 never, p = 1 always.
        p > 0.0 && ((self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)) < p
    }
}

/// Copies in flight at once; at 10 kHz that is 6 ms of latency.
const SLOTS: usize = 64;

#[derive(Debug, Clone, Copy)]
struct Slot {
    release: Instant,
    len: usize,
    bytes: [u8; MAX_PACKET_BYTES],
}

/// A delay line with the impairments of one direction.
#[derive(Debug)]
pub struct Impairer {
    config: Impairment,
    latency: Duration,
    rng: Rng,
    // FIFO ring; release times never decrease because every copy gets the same latency.
    ring: Box<[Slot; SLOTS]>,
    head: usize,
    queued: usize,
    held: Option<Slot>,
    counts: ImpairmentCounts,
}

impl Impairer {
    /// An impairer applying `config`, its random decisions drawn from `seed`.
    pub fn new(config: Impairment, seed: u64) -> Self {
        let empty = Slot { release: Instant::now(), len: 0, bytes: [0; MAX_PACKET_BYTES] };
        Self {
            config,
            latency: Duration::from_secs_f64(config.latency_ms.max(0.0) * 1e-3),
            rng: Rng::new(seed),
            ring: Box::new([empty; SLOTS]),
            head: 0,
            queued: 0,
            held: None,
            counts: ImpairmentCounts::default(),
        }
    }

    /// What was done so far.
    pub fn counts(&self) -> ImpairmentCounts {
        ImpairmentCounts { in_flight: self.queued as u64 + u64::from(self.held.is_some()), ..self.counts }
    }

    /// Offers `packet` (at most [`MAX_PACKET_BYTES`]; longer ones are cut) at time `now`.
    pub fn push(&mut self, now: Instant, packet: &[u8]) {
        self.counts.offered += 1;
        if self.config.loss_probability > 0.0 && self.rng.chance(self.config.loss_probability) {
            self.counts.lost += 1;
            return;
        }
        let copies = if self.rng.chance(self.config.duplicate_probability) {
            self.counts.duplicated += 1;
            2
        } else {
            1
        };
        let len = packet.len().min(MAX_PACKET_BYTES);
        let mut slot = Slot { release: now + self.latency, len, bytes: [0; MAX_PACKET_BYTES] };
        slot.bytes[..len].copy_from_slice(&packet[..len]);
        let reorder = self.held.is_none() && self.rng.chance(self.config.reorder_probability);
        for _ in 0..copies {
            let mut copy = slot;
            if len > 0 && self.rng.chance(self.config.corrupt_probability) {
                let bit = (self.rng.next_u64() % (len as u64 * 8)) as usize;
                copy.bytes[bit / 8] ^= 1 << (bit % 8);
                self.counts.corrupted += 1;
            }
            if reorder && self.held.is_none() {
                self.counts.reordered += 1;
                self.held = Some(copy);
            } else {
                self.enqueue(copy);
            }
        }
        if !reorder && let Some(mut held) = self.held.take() {
            // The held packet goes right behind this one.
            held.release = slot.release;
            self.enqueue(held);
        }
    }

    fn enqueue(&mut self, slot: Slot) {
        if self.queued == SLOTS {
            self.counts.overflowed += 1;
            return;
        }
        self.ring[(self.head + self.queued) % SLOTS] = slot;
        self.queued += 1;
    }

    /// When the next queued copy is due.
    pub fn next_release(&self) -> Option<Instant> {
        (self.queued > 0).then(|| self.ring[self.head].release)
    }

    /// Copies the next due packet into `out` (≥ [`MAX_PACKET_BYTES`]) and returns its length.
    pub fn pop_due(&mut self, now: Instant, out: &mut [u8]) -> Option<usize> {
        if self.queued == 0 || self.ring[self.head].release > now {
            return None;
        }
        let slot = &self.ring[self.head];
        let len = slot.len.min(out.len());
        out[..len].copy_from_slice(&slot.bytes[..len]);
        self.head = (self.head + 1) % SLOTS;
        self.queued -= 1;
        self.counts.released += 1;
        Some(len)
    }

    /// Releases a packet still held for reordering (no next packet will come): it is queued now.
    pub fn release_held(&mut self, now: Instant) {
        if let Some(mut held) = self.held.take() {
            held.release = held.release.max(now);
            self.enqueue(held);
        }
    }

    /// Whether anything is still queued or held.
    pub fn is_idle(&self) -> bool {
        self.queued == 0 && self.held.is_none()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drain(imp: &mut Impairer, now: Instant) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        let mut buf = [0u8; MAX_PACKET_BYTES];
        while let Some(n) = imp.pop_due(now, &mut buf) {
            out.push(buf[..n].to_vec());
        }
        out
    }

    #[test]
    fn no_impairment_passes_everything_in_order() {
        let mut imp = Impairer::new(Impairment::default(), 1);
        let now = Instant::now();
        for i in 0..10u8 {
            imp.push(now, &[i; 4]);
        }
        let got = drain(&mut imp, now);
        assert_eq!(got, (0..10u8).map(|i| vec![i; 4]).collect::<Vec<_>>());
        assert_eq!(imp.counts().released, 10);
    }

    #[test]
    fn latency_holds_packets_until_due() {
        let mut imp = Impairer::new(Impairment { latency_ms: 5.0, ..Default::default() }, 1);
        let now = Instant::now();
        imp.push(now, &[1]);
        assert!(drain(&mut imp, now).is_empty());
        assert_eq!(imp.next_release(), Some(now + Duration::from_millis(5)));
        assert_eq!(drain(&mut imp, now + Duration::from_millis(5)), vec![vec![1]]);
    }

    #[test]
    fn reordering_swaps_with_the_next_packet() {
        let mut imp = Impairer::new(Impairment { reorder_probability: 1.0, ..Default::default() }, 1);
        let now = Instant::now();
        imp.push(now, &[1]);
        imp.push(now, &[2]);
        assert_eq!(drain(&mut imp, now), vec![vec![2], vec![1]]);
        imp.push(now, &[3]);
        imp.release_held(now);
        assert_eq!(drain(&mut imp, now), vec![vec![3]]);
        assert_eq!(imp.counts().reordered, 2);
    }

    #[test]
    fn counts_add_up_and_corruption_flips_one_bit() {
        let config = Impairment {
            loss_probability: 0.2,
            duplicate_probability: 0.2,
            corrupt_probability: 0.3,
            reorder_probability: 0.1,
            ..Default::default()
        };
        let mut imp = Impairer::new(config, 42);
        let now = Instant::now();
        let mut got = Vec::new();
        for i in 0..1000u32 {
            imp.push(now, &i.to_le_bytes());
            got.extend(drain(&mut imp, now));
        }
        imp.release_held(now);
        got.extend(drain(&mut imp, now));
        let c = imp.counts();
        assert_eq!(c.released, c.offered - c.lost + c.duplicated);
        assert_eq!((c.in_flight, c.overflowed), (0, 0));
        assert_eq!(got.len() as u64, c.released);
        assert!(c.lost > 100 && c.duplicated > 100 && c.corrupted > 100 && c.reordered > 30, "{c:?}");
    }

    #[test]
    fn corruption_flips_exactly_one_bit() {
        let mut imp = Impairer::new(Impairment { corrupt_probability: 1.0, ..Default::default() }, 3);
        let now = Instant::now();
        for _ in 0..100 {
            imp.push(now, &[0u8; 16]);
            let got = drain(&mut imp, now);
            let ones: u32 = got[0].iter().map(|b| b.count_ones()).sum();
            assert_eq!(ones, 1);
        }
    }

    #[test]
    fn rng_is_reproducible() {
        let (mut a, mut b) = (Rng::new(9), Rng::new(9));
        assert!((0..100).all(|_| a.next_u64() == b.next_u64()));
    }
}
