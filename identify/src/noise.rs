//! What the record shows of its sensors: the encoder count (given or inferred), the rest
//! segments, the tension noise (given or read off the rests' scatter) and the segments over which
//! the tensions were held.

use crate::record::Record;
use serde::Serialize;
use std::f64::consts::TAU;
use xneck_common::TendonVector;

/// Shortest rest segment (s): every angle constant within one count for this long.
pub const MIN_REST_S: f64 = 0.2;
/// Fewest samples in a rest segment.
pub const MIN_REST_SAMPLES: usize = 10;
/// A smallest angle step below this (rad) is no encoder count: the angles are exact.
pub const EXACT_ANGLE_RAD: f64 = 1e-7;
/// Band (rad) within which exact angles count as at rest.
pub const EXACT_REST_BAND_RAD: f64 = 1e-6;
/// A held tension segment: its samples stay within this many σ of their running mean...
pub const HELD_BAND_SIGMA: f64 = 5.0;
/// ... and scatter by at most this many σ about their mean...
pub const HELD_SCATTER_SIGMA: f64 = 1.5;
/// ... over at least this many samples.
pub const MIN_HELD_SAMPLES: usize = 20;

/// A segment [start, end) of samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Segment {
    /// First sample.
    pub start: usize,
    /// One past the last.
    pub end: usize,
}

impl Segment {
    /// Samples in it.
    pub fn len(&self) -> usize {
        self.end - self.start
    }

    /// No samples.
    pub fn is_empty(&self) -> bool {
        self.end == self.start
    }
}

/// The encoder count: smallest nonzero step between successive readings of any angle, `None`
/// when below [`EXACT_ANGLE_RAD`] (exact angles).
pub fn inferred_count_rad(record: &Record) -> Option<f64> {
    let n = record.joints;
    let smallest = (1..record.len())
        .flat_map(|k| (0..n).map(move |j| (k, j)))
        .map(|(k, j)| (record.alpha(k, j) - record.alpha(k - 1, j)).abs())
        .filter(|d| *d > 1e-12)
        .fold(f64::INFINITY, f64::min);
    (smallest.is_finite() && smallest >= EXACT_ANGLE_RAD).then_some(smallest)
}

/// Counts per revolution of a count (rad).
pub fn counts_per_rev(count_rad: f64) -> f64 {
    TAU / count_rad
}

/// Maximal runs of at least [`MIN_REST_S`] and [`MIN_REST_SAMPLES`] in which every angle stays
/// within half a count (or [`EXACT_REST_BAND_RAD`]) of the run's first reading.
pub fn rest_segments(record: &Record, count_rad: Option<f64>) -> Vec<Segment> {
    let band = count_rad.map_or(EXACT_REST_BAND_RAD, |q| 0.5 * q);
    let n = record.joints;
    let mut out = Vec::new();
    let mut start = 0;
    for k in 1..=record.len() {
        let still =
            k < record.len() && (0..n).all(|j| (record.alpha(k, j) - record.alpha(start, j)).abs() <= band);
        if !still {
            let segment = Segment { start, end: k };
            if segment.len() >= MIN_REST_SAMPLES && record.time_s[k - 1] - record.time_s[start] >= MIN_REST_S
            {
                out.push(segment);
            }
            start = k;
        }
    }
    out
}

/// Pooled scatter of the recorded tensions about their means within the rests (N): the tension
/// noise the record shows (the arm rests, so the applied tension was constant there).
pub fn rest_tension_scatter_n(record: &Record, rests: &[Segment]) -> f64 {
    let (mut sum_sq, mut dof) = (0.0, 0usize);
    for s in rests {
        let mean = mean_tension(record, *s);
        for f in &record.tension_n[s.start..s.end] {
            sum_sq += (f - mean).norm_squared();
        }
        dof += 2 * (s.len() - 1);
    }
    if dof == 0 { 0.0 } else { (sum_sq / dof as f64).sqrt() }
}

/// Pooled scatter of the angles about their means within the rests (rad).
pub fn rest_angle_scatter_rad(record: &Record, rests: &[Segment]) -> f64 {
    let n = record.joints;
    let (mut sum_sq, mut dof) = (0.0, 0usize);
    for s in rests {
        for j in 0..n {
            let mean = (s.start..s.end).map(|k| record.alpha(k, j)).sum::<f64>() / s.len() as f64;
            sum_sq += (s.start..s.end).map(|k| (record.alpha(k, j) - mean).powi(2)).sum::<f64>();
            dof += s.len() - 1;
        }
    }
    if dof == 0 { 0.0 } else { (sum_sq / dof as f64).sqrt() }
}

/// Mean recorded tension over a segment (N).
pub fn mean_tension(record: &Record, s: Segment) -> TendonVector {
    record.tension_n[s.start..s.end].iter().sum::<TendonVector>() / s.len() as f64
}

/// Segments over which the recorded tensions are consistent with one held value under noise
/// `sigma_n` (a step's hold): their samples stay within [`HELD_BAND_SIGMA`]·σ of the running
/// mean, scatter by at most [`HELD_SCATTER_SIGMA`]·σ, for at least [`MIN_HELD_SAMPLES`]. None
/// without noise: exact tensions need no averaging.
pub fn held_segments(tension_n: &[TendonVector], sigma_n: f64) -> Vec<Segment> {
    if sigma_n <= 0.0 {
        return Vec::new();
    }
    let band = HELD_BAND_SIGMA * sigma_n;
    let mut out = Vec::new();
    let mut start = 0;
    let mut sum = TendonVector::zeros();
    for k in 0..=tension_n.len() {
        if k < tension_n.len() {
            let mean = if k > start { sum / (k - start) as f64 } else { tension_n[k] };
            if (tension_n[k] - mean).amax() <= band {
                sum += tension_n[k];
                continue;
            }
        }
        let segment = Segment { start, end: k };
        if segment.len() >= MIN_HELD_SAMPLES {
            let mean = sum / segment.len() as f64;
            let scatter = (tension_n[start..k].iter().map(|f| (f - mean).norm_squared()).sum::<f64>()
                / (2 * (segment.len() - 1)) as f64)
                .sqrt();
            if scatter <= HELD_SCATTER_SIGMA * sigma_n {
                out.push(segment);
            }
        }
        if k < tension_n.len() {
            start = k;
            sum = tension_n[k];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(alpha: &[f64], tensions: &[[f64; 2]]) -> Record {
        Record {
            joints: 1,
            time_s: (0..alpha.len()).map(|k| k as f64 * 0.01).collect(),
            alpha_rad: alpha.to_vec(),
            tension_n: tensions.iter().map(|f| TendonVector::from(*f)).collect(),
        }
    }

    #[test]
    fn counts_rests_and_scatter_are_read_off() {
        let q = TAU / 4096.0;
        // 30 samples at rest, 10 moving, 25 at rest.
        let alpha: Vec<f64> = (0..65)
            .map(|k| match k {
                0..30 => 10.0 * q,
                30..40 => (10 + 3 * (k - 29)) as f64 * q,
                _ => 41.0 * q,
            })
            .collect();
        let tensions: Vec<[f64; 2]> =
            (0..65).map(|k| if k % 2 == 0 { [20.1, 9.9] } else { [19.9, 10.1] }).collect();
        let r = record(&alpha, &tensions);
        assert!(
            (inferred_count_rad(&r).unwrap() - q).abs() < 1e-12,
            "the smallest step seen: 40 to 41 counts"
        );
        let rests = rest_segments(&r, Some(q));
        assert_eq!(rests, vec![Segment { start: 0, end: 30 }, Segment { start: 40, end: 65 }]);
        assert!((rest_tension_scatter_n(&r, &rests) - 0.1).abs() < 0.01);
        assert!(rest_angle_scatter_rad(&r, &rests) < 1e-15, "constant angles within each rest");
        assert_eq!(inferred_count_rad(&record(&[0.1, 0.1 + 1e-9], &[[1.0, 1.0]; 2])), None);
    }

    #[test]
    fn held_segments_are_the_holds_not_the_moves() {
        let noise = |k: usize| 0.1 * ((k * 7919 % 13) as f64 / 6.0 - 1.0);
        let mut f: Vec<TendonVector> =
            (0..100).map(|k| TendonVector::new(20.0 + noise(k), 10.0 - noise(k))).collect();
        // A ramp, then another hold.
        f.extend((0..50).map(|k| TendonVector::new(20.0 + 0.2 * k as f64, 10.0)));
        f.extend((0..40).map(|k| TendonVector::new(35.0 + noise(k), 30.0)));
        let held = held_segments(&f, 0.1);
        // The hold takes the ramp's first samples that are within its band, no more.
        assert_eq!(held.len(), 2, "{held:?}");
        assert!(held[0].start == 0 && (100..=103).contains(&held[0].end), "{held:?}");
        assert_eq!(held[1], Segment { start: 150, end: 190 });
        assert!(held_segments(&f, 0.0).is_empty());
    }
}
