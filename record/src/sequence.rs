//! Sequence-number accounting: proof that nothing published is missing from the record.
//!
//! Every publisher numbers its samples 0, 1, 2, … for its life. A sample whose number does not
//! exceed the previous one comes from a restarted publisher and opens a new segment; within a
//! segment every number between 0 and the last one received must have arrived, and each one that
//! did not is counted (including numbers before the first sample, e.g. a late subscription).

use serde::Serialize;

/// Missing ranges kept per segment; the `missing` count stays exact beyond it.
const GAPS_KEPT: usize = 64;

/// One publisher life as the recorder saw it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Segment {
    /// First sequence number received.
    pub first_seq: u64,
    /// Last sequence number received.
    pub last_seq: u64,
    /// Samples received.
    pub samples: u64,
    /// Numbers in 0..=last_seq that never arrived.
    pub missing: u64,
    /// The first missing ranges, inclusive `[from, to]`.
    pub gaps: Vec<[u64; 2]>,
}

impl Segment {
    fn starting_at(seq: u64) -> Self {
        let mut segment = Self { first_seq: seq, last_seq: seq, samples: 1, missing: 0, gaps: Vec::new() };
        if seq > 0 {
            segment.note_gap(0, seq - 1);
        }
        segment
    }

    fn note_gap(&mut self, from: u64, to: u64) {
        self.missing += to - from + 1;
        if self.gaps.len() < GAPS_KEPT {
            self.gaps.push([from, to]);
        }
    }
}

/// The segments of one stream.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct SequenceLog {
    segments: Vec<Segment>,
}

impl SequenceLog {
    /// Accounts for one received sample; returns the numbers `[from, to]` (inclusive) this one skipped, if it skipped any.
    pub fn record(&mut self, seq: u64) -> Option<[u64; 2]> {
        match self.segments.last_mut() {
            Some(segment) if seq > segment.last_seq => {
                let gap = (seq > segment.last_seq + 1).then(|| [segment.last_seq + 1, seq - 1]);
                if let Some([from, to]) = gap {
                    segment.note_gap(from, to);
                }
                segment.last_seq = seq;
                segment.samples += 1;
                gap
            }
            _ => {
                let segment = Segment::starting_at(seq);
                let gap = segment.gaps.first().copied();
                self.segments.push(segment);
                gap
            }
        }
    }

    /// Publisher lives seen, oldest first.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// Samples received over all segments.
    pub fn samples(&self) -> u64 {
        self.segments.iter().map(|s| s.samples).sum()
    }

    /// Numbers missing over all segments.
    pub fn missing(&self) -> u64 {
        self.segments.iter().map(|s| s.missing).sum()
    }

    /// Times the publisher restarted (segments after the first).
    pub fn restarts(&self) -> usize {
        self.segments.len().saturating_sub(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn log(seqs: impl IntoIterator<Item = u64>) -> SequenceLog {
        let mut log = SequenceLog::default();
        for s in seqs {
            log.record(s);
        }
        log
    }

    #[test]
    fn each_gap_is_returned_once_by_the_sample_after_it() {
        let mut log = SequenceLog::default();
        let gaps: Vec<_> = [3, 4, 7, 8, 0, 2].into_iter().filter_map(|s| log.record(s)).collect();
        assert_eq!(gaps, vec![[0, 2], [5, 6], [1, 1]]);
    }

    #[test]
    fn a_complete_sequence_has_no_gaps() {
        let log = log(0..1000);
        assert_eq!((log.samples(), log.missing(), log.restarts()), (1000, 0, 0));
        assert_eq!(log.segments()[0].last_seq, 999);
    }

    #[test]
    fn skipped_numbers_are_counted_and_listed() {
        let log = log([0, 1, 4, 5, 9]);
        let segment = &log.segments()[0];
        assert_eq!(segment.missing, 2 + 3);
        assert_eq!(segment.gaps, vec![[2, 3], [6, 8]]);
    }

    #[test]
    fn a_late_first_sample_counts_what_came_before() {
        let log = log(3..6);
        assert_eq!(log.segments()[0].gaps, vec![[0, 2]]);
        assert_eq!(log.missing(), 3);
    }

    #[test]
    fn a_backward_jump_opens_a_new_segment() {
        let log = log([0, 1, 2, 0, 1, 3]);
        assert_eq!(log.restarts(), 1);
        assert_eq!(log.segments()[0].missing, 0);
        assert_eq!(log.segments()[1].gaps, vec![[2, 2]]);
        assert_eq!((log.samples(), log.missing()), (6, 1));
    }

    #[test]
    fn the_gap_list_is_bounded_but_the_count_is_exact() {
        let log = log((0..1000).map(|i| i * 2));
        let segment = &log.segments()[0];
        assert_eq!(segment.missing, 999);
        assert_eq!(segment.gaps.len(), GAPS_KEPT);
    }
}
