//! One plant tick allocates nothing: the counting global allocator of `allocation_counter` sees
//! zero allocations on this thread across many ticks after a warm-up. A tick is what the plant
//! role does per period (`xneck-plant-node`): the command guard (range check, slew limit,
//! watchdog and its safe tensions) and then the substeps of `ArmPlant::step`; for the flexible
//! load, `FlexibleLoad::step` and its output.

use std::hint::black_box;
use xneck_common::{ArmParams, TendonArm, TendonVector};
use xneck_plant::arm::ArmPlant;
use xneck_plant::config::PlantConfig;
use xneck_plant::flexible::{FlexibleConfig, FlexibleLoad, ToolPose};
use xneck_plant::guard::{Admission, RangePolicy, TensionLimits, Watchdog, WatchdogEvent};

/// Allocations on this thread while `f` runs.
fn allocations_in(f: impl FnOnce()) -> u64 {
    allocation_counter::measure(f).count_total
}

/// Ticks of the repeating command pattern.
const PATTERN: u64 = 400;
/// Watchdog limit (periods): shorter than the pattern's silence, so it trips once per pattern.
const WATCHDOG_PERIODS: u32 = 20;

/// The controller's command at tick `k` (`None`: no answer this period): mostly in range, with
/// non-finite and out-of-range ones, steps the slew limit holds back, and a silence longer than
/// the watchdog's limit.
fn command(k: u64) -> Option<[f64; 2]> {
    let t = k as f64 * 1e-3;
    match k % PATTERN {
        300..360 => None,
        n if n % 37 == 0 => Some([f64::NAN, 10.0]),
        n if n % 23 == 0 => Some([150.0, -5.0]),
        n if n % 50 == 0 => Some([45.0, 5.0]),
        _ => Some([20.0 + 5.0 * (7.0 * t).sin(), 15.0 + 3.0 * (3.0 * t).cos()]),
    }
}

/// What the ticks did, so the test knows every branch of the guard ran.
#[derive(Debug, Default, PartialEq)]
struct Outcomes {
    applied: u64,
    clamped: u64,
    dropped: u64,
    slew_limited: u64,
    safe_ticks: u64,
    trips: u64,
    recoveries: u64,
}

/// The plant role's state between ticks.
struct ArmTick<const N: usize> {
    plant: ArmPlant<N>,
    limits: TensionLimits,
    watchdog: Watchdog,
    applied: TendonVector,
    safe: TendonVector,
    substeps: usize,
    step_s: f64,
    period_s: f64,
    outcomes: Outcomes,
}

impl<const N: usize> ArmTick<N> {
    fn new(out_of_range: RangePolicy) -> Self {
        let config = PlantConfig {
            joints: N,
            out_of_range,
            slew_limit_n_per_s: Some(5000.0),
            watchdog_periods: WATCHDOG_PERIODS,
            initial_tension_n: [20.0, 15.0],
            ..PlantConfig::default()
        };
        config.validate().unwrap();
        let arm = TendonArm::<N>::new(ArmParams::default()).unwrap();
        let initial = TendonVector::from(config.initial_tension_n);
        let (plant, _) = ArmPlant::at_equilibrium(arm, &initial).unwrap();
        Self {
            plant,
            limits: config.limits(),
            watchdog: Watchdog::new(config.watchdog_periods),
            applied: initial,
            safe: TendonVector::from(config.safe_tension_n),
            substeps: config.steps_per_tick(),
            step_s: config.step_s,
            period_s: 1.0 / config.rate_hz,
            outcomes: Outcomes::default(),
        }
    }

    /// One period: the command through the guard (or the watchdog), then the plant's substeps.
    fn tick(&mut self, command: Option<[f64; 2]>) {
        let o = &mut self.outcomes;
        let admitted = command.map(|f| self.limits.admit(f));
        o.clamped += u64::from(matches!(admitted, Some(Admission::Clamped(_))));
        o.dropped += u64::from(admitted.is_some_and(|a| a.tensions().is_none()));
        match admitted.and_then(Admission::tensions) {
            Some(f) => {
                o.applied += 1;
                o.recoveries += u64::from(self.watchdog.answered() == WatchdogEvent::Recovered);
                let from = [self.applied[0], self.applied[1]];
                let limited = self.limits.slew(from, f, self.period_s);
                o.slew_limited += u64::from(limited.is_some());
                self.applied = TendonVector::from(limited.unwrap_or(f));
            }
            None => {
                o.trips += u64::from(self.watchdog.missed() == WatchdogEvent::Tripped);
                if self.watchdog.tripped() {
                    self.applied = self.safe;
                    o.safe_ticks += 1;
                }
            }
        }
        for _ in 0..self.substeps {
            self.plant.step(&self.applied, self.step_s);
        }
    }
}

/// Allocations over `PATTERN`·5 arm ticks after one pattern of warm-up.
fn arm_ticks_allocate<const N: usize>(out_of_range: RangePolicy) -> u64 {
    let mut plant = ArmTick::<N>::new(out_of_range);
    for k in 0..PATTERN {
        plant.tick(command(k));
    }
    let warm_up = std::mem::take(&mut plant.outcomes);
    let count = allocations_in(|| {
        for k in PATTERN..6 * PATTERN {
            plant.tick(black_box(command(k)));
        }
    });
    let o = &plant.outcomes;
    let s = plant.plant.state();
    assert!(s.alpha.iter().chain(s.alpha_dot.iter()).all(|v| v.is_finite()), "N = {N}: {s:?}");
    assert!(o.applied > 0 && o.dropped > 0 && o.slew_limited > 0, "N = {N}: {o:?}");
    match out_of_range {
        RangePolicy::Clamp => assert!(o.clamped > 0, "N = {N}: {o:?}"),
        RangePolicy::Reject => assert_eq!(o.clamped, 0, "N = {N}: {o:?}"),
    }
    // The watchdog tripped and recovered in every pattern, the warm-up's one included.
    assert_eq!((o.trips, o.recoveries, warm_up.trips, warm_up.recoveries), (5, 5, 1, 1), "N = {N}");
    assert!(o.safe_ticks > 0, "N = {N}: {o:?}");
    count
}

#[test]
fn arm_plant_tick_allocates_nothing() {
    for policy in [RangePolicy::Clamp, RangePolicy::Reject] {
        assert_eq!(arm_ticks_allocate::<1>(policy), 0, "N = 1, {policy:?}");
        assert_eq!(arm_ticks_allocate::<2>(policy), 0, "N = 2, {policy:?}");
        assert_eq!(arm_ticks_allocate::<6>(policy), 0, "N = 6, {policy:?}");
        assert_eq!(arm_ticks_allocate::<8>(policy), 0, "N = 8, {policy:?}");
    }
}

/// The tool pose commanded at tick `k`: a slow circle of the tool point with a wobbling tilt.
fn pose(k: u64) -> ToolPose {
    let t = k as f64 * 4e-3;
    ToolPose {
        position_m: [0.05 * t.cos(), 0.05 * t.sin(), 0.01 * (3.0 * t).sin()],
        tilt_rad: [0.02 * (2.0 * t).sin(), -0.01 * t.cos()],
    }
}

#[test]
fn flexible_load_tick_allocates_nothing() {
    let dt = 4e-3;
    let rejected = ToolPose { position_m: [f64::NAN, 0.0, 0.0], ..ToolPose::default() };
    let mut plant = FlexibleLoad::new(FlexibleConfig::default(), pose(0)).unwrap();
    for k in 1..100 {
        plant.step(&pose(k), dt).unwrap();
        black_box(plant.output());
    }
    assert!(plant.step(&rejected, dt).is_err());
    let mut tip_error_m: f64 = 0.0;
    let count = allocations_in(|| {
        for k in 100..5000 {
            plant.step(black_box(&pose(k)), dt).unwrap();
            tip_error_m = tip_error_m.max(black_box(plant.output()).tip_error_norm_m());
            // A non-finite command is refused (a typed error, nothing formatted).
            if k % 97 == 0 {
                assert!(plant.step(black_box(&rejected), dt).is_err());
            }
        }
    });
    assert!(tip_error_m > 1e-4 && tip_error_m.is_finite(), "the load barely moved: {tip_error_m}");
    assert_eq!(count, 0, "the flexible load allocated {count} times in 4900 ticks");
}

/// The counter does count: an allocation inside the counted region is seen, once per call.
#[test]
fn the_counter_sees_allocations() {
    assert_eq!(allocations_in(|| drop(black_box(Box::new(7u64)))), 1);
    assert_eq!(allocations_in(|| drop(black_box(vec![0u8; 64]))), 1);
    assert_eq!(allocations_in(|| black_box(())), 0);
    // Growing a Vec reallocates: counted too.
    let mut v = Vec::<u64>::with_capacity(1);
    assert!(allocations_in(|| v.extend(black_box(0..1000))) > 0);
}
