//! An identification excitation: a tension sequence that makes every fitted arm parameter show in
//! the record. Steps to distinct equilibria (both tendons dominant, several levels) give the
//! statics (r, k, l0) and, by their ringing, the modes; a multisine then shakes the arm over a
//! band for the masses and the pivot friction.
//!
//! [`ExcitationConfig`] is the `[excitation]` section of an experiment; [`ExcitationConfig::sequence`]
//! precomputes a [`TensionSequence`] whose [`TensionSequence::tension_at`] allocates nothing.

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;
use xneck_common::TendonVector;

/// Longest excitation (s): one hour.
pub const MAX_DURATION_S: f64 = 3_600.0;
/// Most multisine components.
pub const MAX_COMPONENTS: usize = 1_000;
/// Share of the multisine's duration faded in at its start and out at its end (raised cosine), so
/// it starts and ends at its mean without a jump.
pub const MULTISINE_FADE_SHARE: f64 = 0.1;
/// Grid on which the multisine's peak is found, in samples per period of its highest component.
const PEAK_GRID_PER_PERIOD: f64 = 32.0;

/// One step of the sequence: jump to `tension_n` and hold it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExcitationStep {
    /// Tensions [f_L, f_R] held (N), within the plant's range.
    pub tension_n: [f64; 2],
    /// How long they are held (s), > 0.
    pub hold_s: f64,
}

impl Default for ExcitationStep {
    fn default() -> Self {
        Self { tension_n: [10.0, 10.0], hold_s: 1.0 }
    }
}

/// A multisine on both tendons: `components` sines log-spaced over [min, max] Hz, seeded random
/// phases (independent per tendon, so the common and the differential tension both vary), scaled
/// so that each tendon's deviation from its mean peaks at exactly its `amplitude_n`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MultisineConfig {
    /// Mean tensions [f_L, f_R] (N).
    pub mean_tension_n: [f64; 2],
    /// Peak deviation from the mean per tendon (N), ≥ 0: the tensions stay within mean ± amplitude.
    pub amplitude_n: [f64; 2],
    /// Lowest component (Hz), > 0.
    pub min_frequency_hz: f64,
    /// Highest component (Hz), ≥ min_frequency_hz.
    pub max_frequency_hz: f64,
    /// Number of components, 1..=1000.
    pub components: usize,
    /// Duration (s), > 0; the first and last [`MULTISINE_FADE_SHARE`] of it fade in and out.
    pub duration_s: f64,
    /// Seed of the phases.
    pub seed: u64,
}

impl Default for MultisineConfig {
    fn default() -> Self {
        Self {
            mean_tension_n: [30.0, 30.0],
            amplitude_n: [18.0, 18.0],
            min_frequency_hz: 10.0,
            max_frequency_hz: 40.0,
            components: 12,
            duration_s: 3.5,
            seed: 1,
        }
    }
}

/// The `[excitation]` section of an experiment: the steps in order, then the multisine. A section
/// in a file plays what it lists (an absent `steps` is none, an absent `multisine` none); without
/// the section, [`ExcitationConfig::default`] plays.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExcitationConfig {
    /// Steps played first, in order. The first one is the rest the arm starts from.
    #[serde(default)]
    pub steps: Vec<ExcitationStep>,
    /// Then, optionally, a multisine.
    #[serde(default)]
    pub multisine: Option<MultisineConfig>,
}

impl Default for ExcitationConfig {
    /// 10 s of held steps within [10, 50] N (`experiments/identify_excitation.toml`): a rest at
    /// [10, 10] N, the two widest equilibria ([50, 10] and [10, 50] N, where the springs'
    /// nonlinearity tells k from l0) held 1.25 s each and reached by a staircase of 0.25 s steps
    /// of at most 10 N, then ten 0.5 s steps to levels spread over the range (both tendons
    /// dominant, common modes from 23 to 43 N), each of which re-excites both modes of the 2-X
    /// arm (2.9 and 23 Hz: the masses, the friction).
    ///
    /// The staircase is what keeps the arm in its range: it is lightly damped and overshoots a
    /// step by about its static angle, and a direct 40 N step swung α₁ through a full turn. With
    /// it no joint swings more than 15° past the widest rest, on the default arm and on arms 20 %
    /// softer with 20 % larger pulleys and half the friction
    /// (`the_default_excitation_swings_the_arm_little_past_its_widest_rest`). Gentler steps that
    /// stay within ±48° leave k and l0 indistinguishable (correlation 0.9998, measured).
    ///
    /// No multisine: measured on the 2-X arm with σ = 0.1 N on the recorded tensions, a held
    /// step's noise averages out in the fit, a multisine's does not, and 3.5 s of it (10–40 Hz)
    /// tripled the spread of l0 (0.6 % against 0.1 % standard error).
    fn default() -> Self {
        let step = |tension_n, hold_s| ExcitationStep { tension_n, hold_s };
        let levels = [
            [34.0, 24.0],
            [42.0, 32.0],
            [34.0, 40.0],
            [26.0, 36.0],
            [20.0, 26.0],
            [30.0, 22.0],
            [40.0, 28.0],
            [48.0, 38.0],
            [38.0, 48.0],
            [28.0, 40.0],
        ];
        let mut steps = vec![
            step([10.0, 10.0], 0.5),
            step([20.0, 10.0], 0.25),
            step([30.0, 10.0], 0.25),
            step([40.0, 10.0], 0.25),
            step([50.0, 10.0], 1.25),
            step([40.0, 16.0], 0.25),
            step([30.0, 24.0], 0.25),
            step([20.0, 32.0], 0.25),
            step([10.0, 40.0], 0.25),
            step([10.0, 50.0], 1.25),
            step([18.0, 40.0], 0.25),
        ];
        steps.extend(levels.into_iter().map(|f| step(f, 0.5)));
        Self { steps, multisine: None }
    }
}

/// An excitation setting that breaks its rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid excitation setting `{field}`: {rule} (got {value})")]
pub struct ExcitationError {
    /// Field, as written in the experiment file (`excitation.steps[2].tension_n`).
    pub field: String,
    /// The rule.
    pub rule: String,
    /// Offending value.
    pub value: f64,
}

fn broken(field: impl Into<String>, rule: impl Into<String>, value: f64) -> ExcitationError {
    ExcitationError { field: field.into(), rule: rule.into(), value }
}

impl ExcitationConfig {
    /// Checks every rule; every tension the sequence can reach must lie within
    /// [`min_tension_n`, `max_tension_n`]. The error names the first field that breaks one.
    pub fn validate(&self, min_tension_n: f64, max_tension_n: f64) -> Result<(), ExcitationError> {
        if !(min_tension_n.is_finite() && min_tension_n >= 0.0) {
            return Err(broken("min_tension_n", "must be finite and >= 0", min_tension_n));
        }
        if !(max_tension_n.is_finite() && max_tension_n >= min_tension_n) {
            return Err(broken("max_tension_n", "must be finite and >= min_tension_n", max_tension_n));
        }
        let range = format!("must be within [{min_tension_n}, {max_tension_n}] N");
        let within = |f: f64| f.is_finite() && (min_tension_n..=max_tension_n).contains(&f);
        if self.steps.is_empty() && self.multisine.is_none() {
            return Err(broken("excitation.steps", "needs at least one step or a multisine", 0.0));
        }
        for (i, s) in self.steps.iter().enumerate() {
            if let Some(f) = s.tension_n.into_iter().find(|f| !within(*f)) {
                return Err(broken(format!("excitation.steps[{i}].tension_n"), range, f));
            }
            if !(s.hold_s.is_finite() && s.hold_s > 0.0) {
                return Err(broken(
                    format!("excitation.steps[{i}].hold_s"),
                    "must be finite and > 0",
                    s.hold_s,
                ));
            }
        }
        if let Some(m) = &self.multisine {
            m.validate(&range, within)?;
        }
        let total = self.duration_s();
        if total > MAX_DURATION_S {
            return Err(broken("excitation", format!("must last at most {MAX_DURATION_S} s"), total));
        }
        Ok(())
    }

    /// Duration of the whole sequence (s).
    pub fn duration_s(&self) -> f64 {
        self.steps.iter().map(|s| s.hold_s).sum::<f64>()
            + self.multisine.as_ref().map_or(0.0, |m| m.duration_s)
    }

    /// The sequence, precomputed (the only place that allocates). Expects a validated config.
    pub fn sequence(&self) -> TensionSequence {
        let mut start_s = 0.0;
        let steps = self
            .steps
            .iter()
            .map(|s| {
                start_s += s.hold_s;
                (start_s, TendonVector::from(s.tension_n))
            })
            .collect();
        let multisine = self.multisine.as_ref().map(|m| Multisine::new(m, start_s));
        TensionSequence { steps, multisine, duration_s: self.duration_s() }
    }
}

impl MultisineConfig {
    fn validate(&self, range: &str, within: impl Fn(f64) -> bool) -> Result<(), ExcitationError> {
        let field = |name: &str| format!("excitation.multisine.{name}");
        for (mean, amplitude) in self.mean_tension_n.into_iter().zip(self.amplitude_n) {
            if !within(mean) {
                return Err(broken(field("mean_tension_n"), range, mean));
            }
            if !(amplitude.is_finite() && amplitude >= 0.0) {
                return Err(broken(field("amplitude_n"), "must be finite and >= 0", amplitude));
            }
            for reach in [mean - amplitude, mean + amplitude] {
                if !within(reach) {
                    return Err(broken(field("amplitude_n"), format!("mean ± amplitude {range}"), reach));
                }
            }
        }
        if !(self.min_frequency_hz.is_finite() && self.min_frequency_hz > 0.0) {
            return Err(broken(field("min_frequency_hz"), "must be finite and > 0", self.min_frequency_hz));
        }
        if !(self.max_frequency_hz.is_finite() && self.max_frequency_hz >= self.min_frequency_hz) {
            return Err(broken(
                field("max_frequency_hz"),
                "must be finite and >= min_frequency_hz",
                self.max_frequency_hz,
            ));
        }
        if !(1..=MAX_COMPONENTS).contains(&self.components) {
            return Err(broken(
                field("components"),
                format!("must be 1..={MAX_COMPONENTS}"),
                self.components as f64,
            ));
        }
        if !(self.duration_s.is_finite() && self.duration_s > 0.0 && self.duration_s <= MAX_DURATION_S) {
            return Err(broken(
                field("duration_s"),
                format!("must be finite, > 0 and at most {MAX_DURATION_S}"),
                self.duration_s,
            ));
        }
        // The peak search samples the highest component 32 times a period over the duration.
        let grid = self.duration_s * self.max_frequency_hz * PEAK_GRID_PER_PERIOD;
        if grid > 1e8 {
            return Err(broken(field("max_frequency_hz"), "times duration_s must be at most 3e6", grid));
        }
        Ok(())
    }
}

/// A precomputed tension sequence ([`ExcitationConfig::sequence`]).
#[derive(Debug, Clone, PartialEq)]
pub struct TensionSequence {
    /// (end time (s), tensions) of each step.
    steps: Vec<(f64, TendonVector)>,
    multisine: Option<Multisine>,
    duration_s: f64,
}

impl TensionSequence {
    /// The tensions at `time_s` (s from the start): the step held then, or the multisine; before
    /// the start the first value, after the end the last. Allocates nothing.
    pub fn tension_at(&self, time_s: f64) -> TendonVector {
        // A step holds over [start, end): the step that ends at t is already over.
        let i = self.steps.partition_point(|(end_s, _)| *end_s <= time_s);
        if let Some((_, f)) = self.steps.get(i) {
            return *f;
        }
        match (&self.multisine, self.steps.last()) {
            (Some(m), _) => m.at(time_s),
            (None, Some((_, f))) => *f,
            (None, None) => TendonVector::zeros(),
        }
    }

    /// Duration (s).
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }
}

/// One multisine, its components drawn and its scale found once.
#[derive(Debug, Clone, PartialEq)]
struct Multisine {
    start_s: f64,
    duration_s: f64,
    mean: TendonVector,
    amplitude: TendonVector,
    /// (angular frequency (rad/s), phase left, phase right (rad)).
    components: Vec<(f64, f64, f64)>,
    /// Per tendon: amplitude / peak of the unit-amplitude sum.
    scale: TendonVector,
}

impl Multisine {
    fn new(c: &MultisineConfig, start_s: f64) -> Self {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(c.seed);
        let n = c.components;
        let ratio = c.max_frequency_hz / c.min_frequency_hz;
        let components = (0..n)
            .map(|k| {
                let share = if n > 1 { k as f64 / (n - 1) as f64 } else { 0.0 };
                let hz = c.min_frequency_hz * ratio.powf(share);
                (TAU * hz, TAU * rng.random::<f64>(), TAU * rng.random::<f64>())
            })
            .collect();
        let mut m = Self {
            start_s,
            duration_s: c.duration_s,
            mean: TendonVector::from(c.mean_tension_n),
            amplitude: TendonVector::from(c.amplitude_n),
            components,
            scale: TendonVector::zeros(),
        };
        let samples = (c.duration_s * c.max_frequency_hz * PEAK_GRID_PER_PERIOD).ceil().max(2.0) as usize;
        let mut peak = TendonVector::zeros();
        for i in 0..=samples {
            let local_s = c.duration_s * i as f64 / samples as f64;
            peak = peak.sup(&m.unit(local_s).abs());
        }
        m.scale = TendonVector::from_fn(|j, _| if peak[j] > 0.0 { m.amplitude[j] / peak[j] } else { 0.0 });
        m
    }

    /// The faded unit-amplitude sum at `local_s` after the multisine's start.
    fn unit(&self, local_s: f64) -> TendonVector {
        let mut sum = TendonVector::zeros();
        for &(omega, left, right) in &self.components {
            sum += TendonVector::new((omega * local_s + left).sin(), (omega * local_s + right).sin());
        }
        let fade_s = MULTISINE_FADE_SHARE * self.duration_s;
        let edge = local_s.min(self.duration_s - local_s).clamp(0.0, fade_s);
        let window = 0.5 - 0.5 * (std::f64::consts::PI * edge / fade_s).cos();
        sum * window
    }

    fn at(&self, time_s: f64) -> TendonVector {
        let local_s = (time_s - self.start_s).clamp(0.0, self.duration_s);
        let deviation = self.unit(local_s).component_mul(&self.scale);
        // The peak was found on a grid; the clamp keeps the promise between its points.
        self.mean + deviation.zip_map(&self.amplitude, |d, a| d.clamp(-a, a))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: (f64, f64) = (10.0, 50.0);

    fn error_of(c: &ExcitationConfig) -> String {
        c.validate(LIMITS.0, LIMITS.1).unwrap_err().to_string()
    }

    /// The default steps, shortened, then the default multisine: 10 s.
    fn with_multisine() -> ExcitationConfig {
        let mut c = ExcitationConfig::default();
        // The two widest rests and three levels: 6.5 s.
        c.steps.truncate(14);
        c.multisine = Some(MultisineConfig::default());
        c
    }

    #[test]
    fn default_lasts_ten_seconds_within_the_limits() {
        let c = ExcitationConfig::default();
        c.validate(LIMITS.0, LIMITS.1).unwrap();
        assert!((c.duration_s() - 10.0).abs() < 1e-12);
        let c = with_multisine();
        c.validate(LIMITS.0, LIMITS.1).unwrap();
        assert!((c.duration_s() - 10.0).abs() < 1e-12);
        let s = c.sequence();
        assert_eq!(s.duration_s(), c.duration_s());
        let m = c.multisine.as_ref().unwrap();
        let (mut lo, mut hi) = (TendonVector::repeat(f64::MAX), TendonVector::repeat(f64::MIN));
        for i in 0..=200_000 {
            let f = s.tension_at(i as f64 * 5e-5);
            assert!(f.iter().all(|f| (LIMITS.0..=LIMITS.1).contains(f)), "{f} at sample {i}");
            if i as f64 * 5e-5 >= 6.5 {
                lo = lo.inf(&f);
                hi = hi.sup(&f);
            }
        }
        // The multisine reaches its promised peak (it is scaled to it), and not beyond.
        for j in 0..2 {
            assert!((hi[j] - m.mean_tension_n[j]).max(m.mean_tension_n[j] - lo[j]) > 0.99 * m.amplitude_n[j]);
        }
    }

    #[test]
    fn steps_hold_for_their_time_then_the_multisine_starts_at_its_mean() {
        let c = with_multisine();
        let s = c.sequence();
        let mut start = 0.0;
        for step in &c.steps {
            let f = TendonVector::from(step.tension_n);
            assert_eq!(s.tension_at(start), f);
            assert_eq!(s.tension_at(start + 0.5 * step.hold_s), f);
            assert_eq!(s.tension_at(start + step.hold_s - 1e-9), f);
            start += step.hold_s;
        }
        let mean = TendonVector::from(c.multisine.as_ref().unwrap().mean_tension_n);
        assert!((s.tension_at(start) - mean).amax() < 1e-12);
        assert!((s.tension_at(c.duration_s()) - mean).amax() < 1e-9, "fades out to its mean");
        assert!((s.tension_at(start + 1.75) - mean).amax() > 0.1, "moves in between");
        assert_eq!(s.tension_at(-1.0), TendonVector::from(c.steps[0].tension_n));
        assert!((s.tension_at(1e6) - mean).amax() < 1e-9);
    }

    #[test]
    fn steps_alone_hold_the_last_after_the_end() {
        let c = ExcitationConfig {
            steps: vec![ExcitationStep { tension_n: [12.0, 20.0], hold_s: 0.5 }],
            multisine: None,
        };
        c.validate(LIMITS.0, LIMITS.1).unwrap();
        assert_eq!(c.sequence().tension_at(3.0), TendonVector::new(12.0, 20.0));
    }

    #[test]
    fn seeds_change_the_phases_reproducibly() {
        let c = with_multisine();
        let mut other = c.clone();
        other.multisine.as_mut().unwrap().seed = 2;
        let t = 8.0;
        assert_eq!(c.sequence().tension_at(t), c.sequence().tension_at(t));
        assert_ne!(c.sequence().tension_at(t), other.sequence().tension_at(t));
        // The tendons' phases differ: the differential tension moves too.
        let s = c.sequence();
        let differential: Vec<f64> =
            (0..100).map(|i| s.tension_at(7.0 + 0.01 * i as f64)).map(|f| f[0] - f[1]).collect();
        assert!(differential.iter().any(|d| d.abs() > 5.0));
    }

    #[test]
    fn validation_names_the_field_and_rule() {
        let mut c = ExcitationConfig::default();
        c.steps[2].tension_n = [55.0, 20.0];
        let e = error_of(&c);
        assert!(e.contains("excitation.steps[2].tension_n") && e.contains("[10, 50]"), "{e}");
        let mut c = ExcitationConfig::default();
        c.steps[1].hold_s = 0.0;
        assert!(error_of(&c).contains("excitation.steps[1].hold_s"));
        type Breaks = fn(&mut MultisineConfig);
        let cases: [(Breaks, &str); 6] = [
            (|m| m.amplitude_n = [25.0, 1.0], "excitation.multisine.amplitude_n"),
            (|m| m.mean_tension_n = [5.0, 30.0], "excitation.multisine.mean_tension_n"),
            (|m| m.min_frequency_hz = 0.0, "excitation.multisine.min_frequency_hz"),
            (|m| m.max_frequency_hz = 0.1, "excitation.multisine.max_frequency_hz"),
            (|m| m.components = 0, "excitation.multisine.components"),
            (|m| m.duration_s = f64::NAN, "excitation.multisine.duration_s"),
        ];
        for (breaks, field) in cases {
            let mut c = with_multisine();
            breaks(c.multisine.as_mut().unwrap());
            let e = error_of(&c);
            assert!(e.contains(field), "{field}: {e}");
        }
        let empty = ExcitationConfig { steps: vec![], multisine: None };
        assert!(error_of(&empty).contains("at least one step"));
    }

    #[test]
    fn toml_round_trips_and_rejects_unknown_keys() {
        for c in [ExcitationConfig::default(), with_multisine()] {
            let text = toml::to_string(&c).unwrap();
            assert_eq!(toml::from_str::<ExcitationConfig>(&text).unwrap(), c);
        }
        let partial: ExcitationConfig = toml::from_str("[[steps]]\ntension_n = [20.0, 10.0]\n").unwrap();
        assert_eq!(partial.steps[0].hold_s, 1.0);
        assert!(partial.multisine.is_none());
        let e = toml::from_str::<ExcitationConfig>("[[steps]]\nhold = 1.0\n").unwrap_err().to_string();
        assert!(e.contains("unknown field"), "{e}");
    }

    #[test]
    fn tension_at_allocates_nothing() {
        let s = with_multisine().sequence();
        let mut sum = TendonVector::zeros();
        let count = allocation_counter::measure(|| {
            for i in 0..20_000 {
                sum += s.tension_at(i as f64 * 5e-4);
            }
        })
        .count_total;
        assert_eq!(count, 0);
        assert!(sum.iter().all(|f| f.is_finite()));
    }

    /// The largest |α_i| (deg) the default excitation drives `params`'s 2-X arm to, and the
    /// largest of its steps' static equilibria.
    fn widest_angles_deg(params: xneck_common::ArmParams) -> (f64, f64) {
        let arm = xneck_common::TendonArm::<2>::new(params).unwrap();
        let config = ExcitationConfig::default();
        let statics = config
            .steps
            .iter()
            .map(|s| {
                let f = TendonVector::from(s.tension_n);
                let eq = xneck_common::analysis::equilibrium(&arm, &f, &Default::default()).unwrap();
                eq.alpha.amax()
            })
            .fold(0.0, f64::max);
        let sequence = config.sequence();
        let (mut plant, _) =
            crate::arm::ArmPlant::at_equilibrium(arm, &TendonVector::new(10.0, 10.0)).unwrap();
        let mut widest: f64 = 0.0;
        for k in 0..(sequence.duration_s() * 1000.0).round() as usize {
            let f = sequence.tension_at(k as f64 * 1e-3);
            for _ in 0..10 {
                plant.step(&f, crate::arm::DEFAULT_STEP_S);
            }
            widest = widest.max(plant.state().alpha.amax());
        }
        (widest.to_degrees(), statics.to_degrees())
    }

    #[test]
    fn the_default_excitation_swings_the_arm_little_past_its_widest_rest() {
        use xneck_common::ArmParams;
        let d = ArmParams::default();
        // The widest swings: larger pulleys (more torque), softer springs, less friction.
        let soft = ArmParams {
            pulley_radius_m: d.pulley_radius_m * 1.2,
            spring_stiffness_n_per_m: d.spring_stiffness_n_per_m * 0.8,
            pivot_friction_nm_s_per_rad: d.pivot_friction_nm_s_per_rad * 0.5,
            ..d
        };
        let arms = [
            d,
            soft,
            ArmParams { spring_free_length_m: d.spring_free_length_m * 1.2, ..soft },
            ArmParams { spring_free_length_m: d.spring_free_length_m * 0.8, ..soft },
            ArmParams {
                top_bar_mass_kg: d.top_bar_mass_kg * 1.2,
                diagonal_mass_kg: d.diagonal_mass_kg * 1.2,
                ..soft
            },
        ];
        for params in arms {
            let (widest, rest) = widest_angles_deg(params);
            assert!(
                widest < rest + 15.0 && widest < 90.0,
                "{params:?}: a joint swings to {widest:.1} deg, the widest rest is {rest:.1} deg"
            );
        }
        // It does move the arm: the widest rests are tens of degrees out.
        assert!(widest_angles_deg(d).1 > 40.0);
    }
}
