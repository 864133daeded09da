//! What whoever plays the plant (this simulator, the hardware bridge) does to tension commands
//! before applying them: a range check (clamp or reject), a slew-rate limit, and a watchdog that
//! applies safe tensions once commands stop coming. Pure and allocation-free; each caller counts
//! the outcomes in its own report.

use crate::error::PlantConfigError;
use serde::{Deserialize, Serialize};

/// What to do with a tension outside [f_min_n, f_max_n].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RangePolicy {
    /// Clip it to the range and apply it (counted).
    #[default]
    Clamp,
    /// Drop the command (counted); the watchdog covers the silence if it lasts.
    Reject,
}

/// The tensions the plant role accepts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TensionLimits {
    /// Smallest tension applied (N), ≥ 0.
    pub f_min_n: f64,
    /// Largest tension applied (N), > f_min_n.
    pub f_max_n: f64,
    /// Out-of-range tensions: clamp or reject.
    pub out_of_range: RangePolicy,
    /// Largest change per second (N/s), > 0; none: no limit.
    pub slew_limit_n_per_s: Option<f64>,
}

/// What [`TensionLimits::admit`] made of a command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Admission {
    /// Within the range.
    Accepted([f64; 2]),
    /// Clipped to the range.
    Clamped([f64; 2]),
    /// NaN or infinite: dropped.
    NonFinite,
    /// Outside the range with [`RangePolicy::Reject`]: dropped.
    OutOfRange,
}

impl Admission {
    /// The tensions to apply, if any.
    pub fn tensions(self) -> Option<[f64; 2]> {
        match self {
            Admission::Accepted(f) | Admission::Clamped(f) => Some(f),
            Admission::NonFinite | Admission::OutOfRange => None,
        }
    }
}

impl TensionLimits {
    /// Checks the rules: 0 ≤ f_min_n < f_max_n, finite, a positive slew limit, and `safe`
    /// (the watchdog's tensions) within the range.
    pub fn validate(&self, safe: [f64; 2]) -> Result<(), PlantConfigError> {
        let err = |field, rule, value| Err(PlantConfigError { field, rule, value });
        if !(self.f_min_n >= 0.0 && self.f_min_n.is_finite()) {
            return err("f_min_n", "must be finite and >= 0", self.f_min_n);
        }
        if !(self.f_max_n > self.f_min_n && self.f_max_n.is_finite()) {
            return err("f_max_n", "must be finite and > f_min_n", self.f_max_n);
        }
        if let Some(f) = safe.into_iter().find(|f| !(*f >= self.f_min_n && *f <= self.f_max_n)) {
            return err("safe_tension_n", "must be within [f_min_n, f_max_n]", f);
        }
        if let Some(s) = self.slew_limit_n_per_s
            && !(s > 0.0 && s.is_finite())
        {
            return err("slew_limit_n_per_s", "must be finite and > 0 (omit it for no limit)", s);
        }
        Ok(())
    }

    /// Checks a commanded pair against the range.
    pub fn admit(&self, f: [f64; 2]) -> Admission {
        if !f.iter().all(|v| v.is_finite()) {
            return Admission::NonFinite;
        }
        let (lo, hi) = (self.f_min_n, self.f_max_n);
        if f.iter().all(|v| (lo..=hi).contains(v)) {
            return Admission::Accepted(f);
        }
        match self.out_of_range {
            RangePolicy::Reject => Admission::OutOfRange,
            RangePolicy::Clamp => Admission::Clamped(f.map(|v| v.clamp(lo, hi))),
        }
    }

    /// `to`, moved at most slew·`period_s` away from `from` per tension (and kept in range);
    /// `None` when no limit applies or `to` is within it.
    pub fn slew(&self, from: [f64; 2], to: [f64; 2], period_s: f64) -> Option<[f64; 2]> {
        let step = self.slew_limit_n_per_s? * period_s;
        let limited = [0, 1]
            .map(|i| (from[i] + (to[i] - from[i]).clamp(-step, step)).clamp(self.f_min_n, self.f_max_n));
        (limited != to).then_some(limited)
    }
}

/// Counts consecutive periods without a valid command; at the limit it trips (the safe tensions
/// apply) until a valid command returns. Counts its trips and recoveries for the caller's report.
/// The one watchdog of whoever plays the plant: the sim plant and the fake device count one
/// missed period per tick, the bridge a whole limit at once when its deadline passes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Watchdog {
    limit: u32,
    missed: u32,
    tripped: bool,
    trips: u64,
    recoveries: u64,
}

/// A watchdog transition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WatchdogEvent {
    /// Nothing changed.
    None,
    /// The limit was reached: apply the safe tensions from now on.
    Tripped,
    /// A valid command came back after a trip.
    Recovered,
}

impl Watchdog {
    /// Trips after `limit` (≥ 1) consecutive missed periods.
    pub fn new(limit: u32) -> Self {
        Self { limit: limit.max(1), missed: 0, tripped: false, trips: 0, recoveries: 0 }
    }

    /// Consecutive missed periods that trip it.
    pub fn limit(&self) -> u32 {
        self.limit
    }

    /// A period passed without a valid command.
    pub fn missed(&mut self) -> WatchdogEvent {
        self.missed_periods(1)
    }

    /// `n` periods passed without a valid command.
    pub fn missed_periods(&mut self, n: u32) -> WatchdogEvent {
        self.missed = self.missed.saturating_add(n);
        if !self.tripped && self.missed >= self.limit {
            self.tripped = true;
            self.trips += 1;
            return WatchdogEvent::Tripped;
        }
        WatchdogEvent::None
    }

    /// A valid command arrived.
    pub fn answered(&mut self) -> WatchdogEvent {
        self.missed = 0;
        if std::mem::take(&mut self.tripped) {
            self.recoveries += 1;
            WatchdogEvent::Recovered
        } else {
            WatchdogEvent::None
        }
    }

    /// The safe tensions are in force.
    pub fn tripped(&self) -> bool {
        self.tripped
    }

    /// Times it tripped.
    pub fn trips(&self) -> u64 {
        self.trips
    }

    /// Times a valid command ended a trip.
    pub fn recoveries(&self) -> u64 {
        self.recoveries
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: TensionLimits = TensionLimits {
        f_min_n: 5.0,
        f_max_n: 50.0,
        out_of_range: RangePolicy::Clamp,
        slew_limit_n_per_s: None,
    };

    #[test]
    fn range_is_clamped_or_rejected_and_non_finite_dropped() {
        assert_eq!(LIMITS.admit([10.0, 20.0]), Admission::Accepted([10.0, 20.0]));
        assert_eq!(LIMITS.admit([1.0, 60.0]), Admission::Clamped([5.0, 50.0]));
        assert_eq!(LIMITS.admit([f64::NAN, 10.0]), Admission::NonFinite);
        let reject = TensionLimits { out_of_range: RangePolicy::Reject, ..LIMITS };
        assert_eq!(reject.admit([10.0, 50.1]), Admission::OutOfRange);
        assert_eq!(reject.admit([10.0, 50.1]).tensions(), None);
    }

    #[test]
    fn slew_limits_each_tension_per_period() {
        let limits = TensionLimits { slew_limit_n_per_s: Some(1000.0), ..LIMITS };
        // 1000 N/s over 1 ms: at most 1 N per step.
        assert_eq!(limits.slew([10.0, 10.0], [20.0, 9.5], 1e-3), Some([11.0, 9.5]));
        assert_eq!(limits.slew([10.0, 10.0], [10.5, 9.5], 1e-3), None);
        assert_eq!(LIMITS.slew([10.0, 10.0], [40.0, 5.0], 1e-3), None);
    }

    #[test]
    fn rules_name_their_field() {
        assert_eq!(
            TensionLimits { f_min_n: -1.0, ..LIMITS }.validate([10.0; 2]).unwrap_err().field,
            "f_min_n"
        );
        assert_eq!(TensionLimits { f_max_n: 5.0, ..LIMITS }.validate([5.0; 2]).unwrap_err().field, "f_max_n");
        assert_eq!(LIMITS.validate([60.0, 10.0]).unwrap_err().field, "safe_tension_n");
        let slew = TensionLimits { slew_limit_n_per_s: Some(0.0), ..LIMITS };
        assert_eq!(slew.validate([10.0; 2]).unwrap_err().field, "slew_limit_n_per_s");
        assert!(LIMITS.validate([10.0; 2]).is_ok());
    }

    #[test]
    fn watchdog_trips_after_the_limit_and_recovers_on_an_answer() {
        let mut w = Watchdog::new(3);
        assert_eq!([w.missed(), w.missed()], [WatchdogEvent::None; 2]);
        assert_eq!(w.answered(), WatchdogEvent::None);
        assert_eq!(
            [w.missed(), w.missed(), w.missed()],
            [WatchdogEvent::None, WatchdogEvent::None, WatchdogEvent::Tripped]
        );
        assert!(w.tripped());
        assert_eq!(w.missed(), WatchdogEvent::None);
        assert_eq!(w.answered(), WatchdogEvent::Recovered);
        assert!(!w.tripped());
        assert_eq!(w.missed_periods(3), WatchdogEvent::Tripped);
        assert_eq!((w.trips(), w.recoveries()), (2, 1));
    }
}
