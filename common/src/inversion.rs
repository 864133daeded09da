//! Stable inversion of a non-minimum-phase output through a minimum-phase one.
//!
//! The target output y = T·α (α1, say) has right-half-plane zeros, so computed-torque control of
//! it diverges. A minimum-phase output q = J·α can be controlled; about a static point, with one
//! tendon b active, both are driven by the same input f_b and
//!
//! ```text
//! y/q = G∞ · Π(s − z_i) / Π(s − p_j)      z_i: zeros of y/f_b, p_j: zeros of q/f_b,
//! ```
//!
//! G∞ = T·B/J·B with B = M⁻¹·Z_b (the ratio of the two high-frequency gains). Its inverse, in
//! partial fractions, is the map this module filters with:
//!
//! ```text
//! q − q0 = d0·u + Σ_i r_i/(s − z_i)·u,   u = y_d − y0,   d0 = 1/G∞,
//! r_i = d0·Π_j(z_i − p_j) / Π_{k≠i}(z_i − z_k).
//! ```
//!
//! The modes with Re z_i < 0 run causally; the ones with Re z_i > 0 are solved backwards in time
//! (the bounded solution x(t) = −∫_t^∞ e^{z(t−τ)}·r·u(τ) dτ), over a preview window of H seconds of
//! future samples, the future past H taken as held at its last previewed value. That keeps the
//! steady gain exact (1/G0) and leaves an error that decays as e^{−z₊H}. Everything is
//! discretized exactly for a piecewise-linear u (first-order-hold integrals).
//!
//! [`InversionPlan::new`] designs the map of an experiment on the controller's model (the row
//! J, the static point, the gains); [`InversionReference`] turns it into q's reference and the
//! target y_d, sample by sample — the one generator of both the shaper process and the offline
//! run, so the two publish the same bits.
//!
//! [`InversionFilter::push`] and [`InversionReference::next_sample`] allocate nothing;
//! construction and the analysis do.

use crate::analysis::{ComplexPair, Linearization, Tendon, equilibrium, is_minimum_phase, linearize};
use crate::reference::{Quintic, ReferenceProfile, ReferenceSample};
use crate::{JointVector, ModelError, Output, TendonArm, TendonVector};
use nalgebra::{Complex, DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Zeros closer than this (relative to their size) to each other, or to the imaginary axis,
/// cannot be split into separate first-order modes.
const SEPARATION: f64 = 1e-9;
/// Below |z·h| of this the first-order-hold integrals use their power series, which has no
/// cancellation.
const SERIES_BELOW: f64 = 0.5;

/// One first-order mode r/(s − z) of a partial-fraction expansion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirstOrderMode {
    /// The pole of the mode (a zero of y/f_b for the inverse map) (1/s).
    pub root: Complex<f64>,
    /// Its residue.
    pub residue: Complex<f64>,
    /// 1 for a real root; 2 for the representative (Im > 0) of a conjugate pair, whose partner is
    /// left out: the pair's sum is twice the real part of one.
    pub weight: f64,
}

/// d + Σ r_i/(s − z_i), conjugate pairs kept once (see [`FirstOrderMode::weight`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PartialFraction {
    /// The direct term d (value at s → ∞).
    pub direct: f64,
    /// The first-order modes.
    pub modes: Vec<FirstOrderMode>,
}

impl PartialFraction {
    /// d + Σ r_i/(s − z_i) at `s`, conjugate partners included.
    pub fn eval(&self, s: Complex<f64>) -> Complex<f64> {
        self.modes.iter().fold(Complex::new(self.direct, 0.0), |acc, m| {
            let term = m.residue / (s - m.root);
            if m.weight > 1.0 { acc + term + (m.residue.conj() / (s - m.root.conj())) } else { acc + term }
        })
    }

    /// The value at s = 0: d − Σ r_i/z_i.
    pub fn steady_gain(&self) -> f64 {
        self.eval(Complex::new(0.0, 0.0)).re
    }

    /// d·Π_j(s − b_j)/Π_i(s − a_i) in partial fractions over the distinct roots `a`.
    fn from_roots(
        direct: f64,
        numerator: &[Complex<f64>],
        denominator: &[Complex<f64>],
    ) -> Result<Self, ModelError> {
        let scale = denominator.iter().chain(numerator).map(|z| z.norm()).fold(1.0, f64::max);
        let mut modes = Vec::new();
        for (i, &a) in denominator.iter().enumerate() {
            if a.re.abs() <= SEPARATION * scale {
                return Err(ModelError::Singular("zero on the imaginary axis: no stable inverse"));
            }
            if a.im < -SEPARATION * scale {
                continue;
            }
            let mut residue = Complex::new(direct, 0.0);
            for &b in numerator {
                residue *= a - b;
            }
            for (k, &other) in denominator.iter().enumerate() {
                if k != i {
                    let gap = a - other;
                    if gap.norm() <= SEPARATION * scale {
                        return Err(ModelError::Singular("repeated zeros: no first-order expansion"));
                    }
                    residue /= gap;
                }
            }
            let real = a.im.abs() <= SEPARATION * scale;
            let (root, residue) =
                if real { (Complex::new(a.re, 0.0), Complex::new(residue.re, 0.0)) } else { (a, residue) };
            modes.push(FirstOrderMode { root, residue, weight: if real { 1.0 } else { 2.0 } });
        }
        Ok(Self { direct, modes })
    }
}

/// The linearized map between the target output y = T·α and the controlled output q = J·α at
/// one static point, with one tendon active.
#[derive(Debug, Clone, PartialEq)]
pub struct InversionMap {
    /// y at the static point (rad).
    pub y0: f64,
    /// q at the static point (rad).
    pub q0: f64,
    /// The active tendon b.
    pub tendon: Tendon,
    /// G∞ = T·B/J·B, the high-frequency gain of y/q.
    pub gain_infinity: f64,
    /// G0 = (T·K⁻¹·Z_b)/(J·K⁻¹·Z_b), the static gain of y/q.
    pub gain_static: f64,
    /// Zeros z_i of y/f_b (1/s), sorted by decreasing real part.
    pub target_zeros: Vec<Complex<f64>>,
    /// Zeros p_j of q/f_b (1/s), sorted by decreasing real part.
    pub via_zeros: Vec<Complex<f64>>,
    /// The inverse q/y = d0 + Σ r_i/(s − z_i), d0 = 1/G∞.
    pub inverse: PartialFraction,
    /// The forward y/q = G∞ + Σ ρ_j/(s − p_j) (what the plant does to q).
    pub forward: PartialFraction,
}

fn complex(pairs: &[ComplexPair]) -> Vec<Complex<f64>> {
    pairs.iter().map(|[re, im]| Complex::new(*re, *im)).collect()
}

impl InversionMap {
    /// The map of target row `target` through row `via` at the static point `alpha0` of `lin`,
    /// with tendon `tendon` active.
    pub fn new<const N: usize>(
        lin: &Linearization<N>,
        alpha0: &JointVector<N>,
        target: &JointVector<N>,
        via: &JointVector<N>,
        tendon: Tendon,
    ) -> Result<Self, ModelError> {
        if N < 2 {
            return Err(ModelError::InvalidOutput("via".into(), "inversion needs at least 2 joints"));
        }
        let column = lin.tendon.column(tendon_index(tendon)).into_owned();
        let mass = lin.mass.cholesky().ok_or(ModelError::Singular("mass matrix"))?;
        let input = mass.solve(&column);
        let gain_infinity = target.dot(&input) / via.dot(&input);
        let statics = static_response(lin, tendon)?;
        let gain_static = target.dot(&statics) / via.dot(&statics);
        if !(gain_infinity.is_finite()
            && gain_infinity != 0.0
            && gain_static.is_finite()
            && gain_static != 0.0)
        {
            return Err(ModelError::Singular("y/q has no finite nonzero gain (T·B or J·B is 0)"));
        }
        let target_zeros = complex(&lin.zeros(target, tendon)?);
        let via_zeros = complex(&lin.zeros(via, tendon)?);
        let inverse = PartialFraction::from_roots(1.0 / gain_infinity, &via_zeros, &target_zeros)?;
        let forward = PartialFraction::from_roots(gain_infinity, &target_zeros, &via_zeros)?;
        Ok(Self {
            y0: target.dot(alpha0),
            q0: via.dot(alpha0),
            tendon,
            gain_infinity,
            gain_static,
            target_zeros,
            via_zeros,
            inverse,
            forward,
        })
    }

    /// The map at the static point held by `tensions` (Newton from α = 0), with the tendon that
    /// moves y statically toward `direction`'s sign active (the other one stays at its floor).
    pub fn at_rest<const N: usize>(
        arm: &TendonArm<N>,
        tensions: &TendonVector,
        target: &JointVector<N>,
        via: &JointVector<N>,
        direction: f64,
    ) -> Result<Self, ModelError> {
        let eq = equilibrium(arm, tensions, &JointVector::zeros())?;
        let lin = linearize(arm, &eq.alpha, tensions);
        let tendon = active_tendon(&lin, target, direction)?;
        Self::new(&lin, &eq.alpha, target, via, tendon)
    }

    /// 1/G∞, the direct term of q/y.
    pub fn d0(&self) -> f64 {
        self.inverse.direct
    }

    /// The right-half-plane zero with the smallest real part (what sets the preview needed), if
    /// any.
    pub fn slowest_unstable_zero(&self) -> Option<Complex<f64>> {
        self.target_zeros.iter().copied().filter(|z| z.re > 0.0).min_by(|a, b| a.re.total_cmp(&b.re))
    }
}

fn tendon_index(tendon: Tendon) -> usize {
    match tendon {
        Tendon::Left => 0,
        Tendon::Right => 1,
    }
}

/// The tendon whose pull moves y = T·α statically in the direction of `direction`'s sign: the one
/// the minimum-tension distribution raises for that move.
pub fn active_tendon<const N: usize>(
    lin: &Linearization<N>,
    target: &JointVector<N>,
    direction: f64,
) -> Result<Tendon, ModelError> {
    let left = target.dot(&static_response(lin, Tendon::Left)?);
    Ok(if left * direction >= 0.0 { Tendon::Left } else { Tendon::Right })
}

/// K⁻¹·Z_b: the static deflection per newton of tendon b.
fn static_response<const N: usize>(
    lin: &Linearization<N>,
    tendon: Tendon,
) -> Result<JointVector<N>, ModelError> {
    let k = DMatrix::from_fn(N, N, |r, c| lin.stiffness[(r, c)]);
    let z = DVector::from_fn(N, |r, _| lin.tendon[(r, tendon_index(tendon))]);
    let v = k.lu().solve(&z).ok_or(ModelError::Singular("stiffness K"))?;
    Ok(JointVector::from_fn(|r, _| v[r]))
}

/// (∫_0^h e^{zσ} dσ, ∫_0^h e^{zσ}·σ/h dσ): the first-order-hold integrals of one step.
fn hold_integrals(z: Complex<f64>, h: f64) -> (Complex<f64>, Complex<f64>) {
    let x = z * h;
    if x.norm() < SERIES_BELOW {
        // φ = h·Σ xⁿ/(n+1)!, ψ = h·Σ xⁿ/(n!·(n+2)): no cancellation for small |x|.
        let (mut phi, mut psi) = (Complex::new(0.0, 0.0), Complex::new(0.0, 0.0));
        let mut power = Complex::new(1.0, 0.0); // xⁿ/n!
        for n in 0..30 {
            let n = f64::from(n);
            phi += power / (n + 1.0);
            psi += power / (n + 2.0);
            power *= x / (n + 1.0);
        }
        (phi * h, psi * h)
    } else {
        let e = x.exp();
        let phi = (e - 1.0) / z;
        let psi = e / z - (e - 1.0) / (z * z * h);
        (phi, psi)
    }
}

/// The causal part of one signal's filter: one complex state per stable mode.
#[derive(Debug, Clone)]
struct CausalState {
    states: Vec<Complex<f64>>,
    previous: f64,
    started: bool,
}

impl CausalMode {
    /// The first-order-hold discretization at step `step_s` of the stable mode r/(s − z),
    /// counted `weight` times.
    fn new(z: Complex<f64>, r: Complex<f64>, weight: f64, step_s: f64) -> Self {
        let (phi, psi) = hold_integrals(z, step_s);
        Self { a: (z * step_s).exp(), b0: r * psi, b1: r * (phi - psi), steady: -r / z, weight }
    }
}

impl CausalState {
    /// Steps every mode with the input `u` (the first sample starts them at their steady state)
    /// and returns `sum` plus the modes' outputs.
    fn advance(&mut self, modes: &[CausalMode], u: f64, mut sum: f64) -> f64 {
        for (x, mode) in self.states.iter_mut().zip(modes) {
            *x = if self.started {
                mode.a * *x + mode.b0 * self.previous + mode.b1 * u
            } else {
                mode.steady * u
            };
            sum += mode.weight * x.re;
        }
        self.previous = u;
        self.started = true;
        sum
    }
}

/// Discretized coefficients of one stable mode: x⁺ = a·x + b0·u_k + b1·u_{k+1}.
#[derive(Debug, Clone, Copy)]
struct CausalMode {
    a: Complex<f64>,
    b0: Complex<f64>,
    b1: Complex<f64>,
    steady: Complex<f64>,
    weight: f64,
}

/// The stable-inversion filter with preview: y_d samples in, q_d samples out `preview_steps`
/// samples later. Position, velocity and acceleration go through the same filter.
#[derive(Debug, Clone)]
pub struct InversionFilter {
    y0: f64,
    q0: f64,
    direct: f64,
    causal: Vec<CausalMode>,
    /// Real FIR kernel of the anti-causal modes over the window: q_k ∋ Σ_m kernel[m]·u_{k+m}.
    kernel: Vec<f64>,
    /// The last preview_steps + 1 samples (u, u̇, ü), oldest at `head`.
    window: Vec<[f64; 3]>,
    head: usize,
    filled: usize,
    signals: [CausalState; 3],
}

impl InversionFilter {
    /// The filter of `map.inverse` at step `step_s` with `preview_s` of future samples
    /// (rounded to whole steps).
    pub fn new(map: &InversionMap, step_s: f64, preview_s: f64) -> Result<Self, ModelError> {
        if !(step_s > 0.0 && step_s.is_finite()) {
            return Err(ModelError::InvalidParameter {
                field: "step_s",
                rule: "must be > 0 and finite",
                value: step_s,
            });
        }
        if !(preview_s >= 0.0 && preview_s.is_finite()) {
            return Err(ModelError::InvalidParameter {
                field: "preview_s",
                rule: "must be >= 0 and finite",
                value: preview_s,
            });
        }
        let steps = (preview_s / step_s).round() as usize;
        let h = step_s;
        let mut kernel = vec![0.0; steps + 1];
        let mut causal = Vec::new();
        for mode in &map.inverse.modes {
            let (z, r, w) = (mode.root, mode.residue, mode.weight);
            if z.re < 0.0 {
                causal.push(CausalMode::new(z, r, w, h));
            } else {
                // x_k = −r·Σ_{m<M} e^{−z·m·h}·(g0·u_{k+m} + g1·u_{k+m+1}) − r·e^{−z·M·h}/z·u_{k+M}.
                let (phi, psi) = hold_integrals(-z, h);
                let (g0, g1) = (phi - psi, psi);
                let decay = (-z * h).exp();
                let mut factor = Complex::new(1.0, 0.0);
                for m in 0..steps {
                    kernel[m] -= w * (r * factor * g0).re;
                    kernel[m + 1] -= w * (r * factor * g1).re;
                    factor *= decay;
                }
                kernel[steps] -= w * (r * factor / z).re;
            }
        }
        let state =
            CausalState { states: vec![Complex::new(0.0, 0.0); causal.len()], previous: 0.0, started: false };
        Ok(Self {
            y0: map.y0,
            q0: map.q0,
            direct: map.d0(),
            causal,
            kernel,
            window: vec![[0.0; 3]; steps + 1],
            head: 0,
            filled: 0,
            signals: [state.clone(), state.clone(), state],
        })
    }

    /// Samples between a y_d sample going in and its q_d coming out.
    pub fn preview_steps(&self) -> usize {
        self.window.len() - 1
    }

    /// Feeds y_d at step k; returns q_d at step k − preview_steps once that many samples are in.
    /// Allocates nothing.
    pub fn push(&mut self, y: &ReferenceSample) -> Option<ReferenceSample> {
        let len = self.window.len();
        let slot = (self.head + self.filled) % len;
        self.window[slot] = [y.position - self.y0, y.velocity, y.acceleration];
        if self.filled < len {
            self.filled += 1;
            if self.filled < len {
                return None;
            }
        } else {
            self.head = (self.head + 1) % len;
        }
        let mut out = [0.0; 3];
        for (signal, value) in out.iter_mut().enumerate() {
            let now = self.window[self.head][signal];
            let mut sum = self.direct * now;
            for (m, k) in self.kernel.iter().enumerate() {
                sum += k * self.window[(self.head + m) % len][signal];
            }
            *value = self.signals[signal].advance(&self.causal, now, sum);
        }
        Some(ReferenceSample { position: self.q0 + out[0], velocity: out[1], acceleration: out[2] })
    }
}

/// A causal filter of a partial fraction d + Σ r/(s − z) with all Re z < 0, for a
/// piecewise-linear input: what the linear plant does to q (y = y0 + G(s)·(q − q0)).
#[derive(Debug, Clone)]
pub struct CausalFilter {
    direct: f64,
    modes: Vec<CausalMode>,
    state: CausalState,
}

impl CausalFilter {
    /// The filter of `fraction` at step `step_s`; every mode must be stable.
    pub fn new(fraction: &PartialFraction, step_s: f64) -> Result<Self, ModelError> {
        let mut modes = Vec::new();
        for mode in &fraction.modes {
            let (z, r) = (mode.root, mode.residue);
            if z.re >= 0.0 {
                return Err(ModelError::Singular("causal filter of an unstable mode"));
            }
            modes.push(CausalMode::new(z, r, mode.weight, step_s));
        }
        let state =
            CausalState { states: vec![Complex::new(0.0, 0.0); modes.len()], previous: 0.0, started: false };
        Ok(Self { direct: fraction.direct, modes, state })
    }

    /// The output for the next input sample (the first sample starts the filter at rest).
    pub fn push(&mut self, u: f64) -> f64 {
        self.state.advance(&self.modes, u, self.direct * u)
    }
}

/// What the search for a controlled row found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ViaChoice {
    /// The row J (last entry 1).
    pub row: Vec<f64>,
    /// Smallest damping ratio −Re p/|p| of its zeros over the checked static points.
    pub min_damping: f64,
    /// Largest real part of its zeros over the checked static points (1/s), < 0.
    pub max_zero_real: f64,
}

/// Smallest damping ratio and largest real part of `via`'s zeros (for the tendon active in
/// `direction`) over `points`; `None` when some zero is not in the open left half-plane.
pub fn via_quality<const N: usize>(
    points: &[(Linearization<N>, JointVector<N>)],
    target: &JointVector<N>,
    via: &JointVector<N>,
    direction: f64,
) -> Option<(f64, f64)> {
    let mut worst = (f64::INFINITY, f64::NEG_INFINITY);
    for (lin, _) in points {
        let tendon = active_tendon(lin, target, direction).ok()?;
        let zeros = lin.zeros(via, tendon).ok()?;
        if !is_minimum_phase(&zeros) {
            return None;
        }
        let input = lin.mass.cholesky()?.solve(&lin.tendon.column(tendon_index(tendon)).into_owned());
        // The controlled output must be driven the way the target is at high frequency, else the
        // map y/q has no finite nonzero gain.
        if via.dot(&input).abs() <= 1e-9 * via.norm() * input.norm() {
            return None;
        }
        for [re, im] in zeros {
            worst.0 = worst.0.min(-re / re.hypot(im));
            worst.1 = worst.1.max(re);
        }
    }
    Some(worst)
}

/// Picks a minimum-phase row J = [a_1, …, a_{N−1}, 1] for the target: coordinate search from
/// γ = [1, …, 1] maximizing the smallest damping ratio of J's zeros over `points` (the move's
/// start, middle and end), each entry in [−`bound`, `bound`]. Deterministic.
pub fn choose_via<const N: usize>(
    points: &[(Linearization<N>, JointVector<N>)],
    target: &JointVector<N>,
    direction: f64,
) -> Result<ViaChoice, ModelError> {
    const BOUND: f64 = 8.0;
    let score = |row: &JointVector<N>| via_quality(points, target, row, direction);
    let mut row = JointVector::<N>::from_element(1.0);
    let mut best = score(&row).ok_or(ModelError::InvalidOutput(
        "via".into(),
        "gamma is not minimum-phase over the move: no starting row for the search",
    ))?;
    let mut step = 0.5;
    while step >= 1.0 / 64.0 {
        let mut improved = false;
        for i in 0..N - 1 {
            for sign in [1.0, -1.0] {
                let mut trial = row;
                trial[i] += sign * step;
                if trial[i].abs() > BOUND {
                    continue;
                }
                if let Some(quality) = score(&trial)
                    && quality.0 > best.0 + 1e-9
                {
                    row = trial;
                    best = quality;
                    improved = true;
                }
            }
        }
        if !improved {
            step *= 0.5;
        }
    }
    Ok(ViaChoice { row: row.iter().copied().collect(), min_damping: best.0, max_zero_real: best.1 })
}

/// Solves (M·s² + D·s + K)·v = Z_b at a complex `s` and returns (T·v)/(J·v): the exact y/q of
/// the linearization, for checking a partial fraction against the physics.
pub fn transfer_ratio<const N: usize>(
    lin: &Linearization<N>,
    target: &JointVector<N>,
    via: &JointVector<N>,
    tendon: Tendon,
    s: Complex<f64>,
) -> Option<Complex<f64>> {
    let c = |m: f64| Complex::new(m, 0.0);
    let system = DMatrix::<Complex<f64>>::from_fn(N, N, |r, k| {
        c(lin.mass[(r, k)]) * s * s + c(lin.damping[(r, k)]) * s + c(lin.stiffness[(r, k)])
    });
    let rhs = DVector::<Complex<f64>>::from_fn(N, |r, _| c(lin.tendon[(r, tendon_index(tendon))]));
    let v = system.lu().solve(&rhs)?;
    let dot = |row: &JointVector<N>| (0..N).fold(c(0.0), |acc, i| acc + c(row[i]) * v[i]);
    Some(dot(target) / dot(via))
}

/// Moves larger than this are linearized at their middle rather than at their start.
pub const MID_MOVE_ABOVE_RAD: f64 = 20.0 * std::f64::consts::PI / 180.0;
/// Largest tension searched for a static point of the move (N).
const SEARCH_MAX_TENSION_N: f64 = 400.0;
/// Longest preview window an experiment may ask for (s).
pub const MAX_PREVIEW_S: f64 = 1.0;
/// Largest outer-integral gain an experiment may ask for (1/s).
pub const MAX_OUTER_KI_PER_S: f64 = 100.0;

/// Which row to control in the target's place.
#[derive(Debug, Clone, PartialEq)]
pub enum Via {
    /// The search of [`choose_via`] over the move's start, middle and end.
    Auto,
    /// This row.
    Row(Vec<f64>),
}

/// The inversion of an experiment (the `[inversion]` section): what the shaper and the
/// controller processes each rebuild the same [`InversionPlan`] from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InversionSettings {
    /// The target output y = T·α: `alpha<i>`, `gamma` or `row:T1,...,TN`. Default `alpha1`.
    pub target: String,
    /// The controlled row: `auto` (the search of [`choose_via`], the default), or `gamma`,
    /// `alpha<i>`, `row:J1,...,JN`.
    pub via: String,
    /// Preview window H (s). Default 0.15; 0..=1.
    pub preview_s: f64,
    /// ki of the outer integral ξ̇ = (ki/G0)·(y_d − y) (1/s). Default 6; 0 turns it off;
    /// 0..=100.
    pub outer_ki_per_s: f64,
}

impl Default for InversionSettings {
    fn default() -> Self {
        Self { target: "alpha1".into(), via: "auto".into(), preview_s: 0.15, outer_ki_per_s: 6.0 }
    }
}

impl InversionSettings {
    /// Checks every rule for an N-joint arm; the error names the field.
    pub fn validate<const N: usize>(&self) -> Result<(), ModelError> {
        self.target_row::<N>()?;
        self.via_row::<N>()?;
        if !(0.0..=MAX_PREVIEW_S).contains(&self.preview_s) {
            return Err(ModelError::InvalidParameter {
                field: "preview_s",
                rule: "must be within 0..=1 s",
                value: self.preview_s,
            });
        }
        if !(0.0..=MAX_OUTER_KI_PER_S).contains(&self.outer_ki_per_s) {
            return Err(ModelError::InvalidParameter {
                field: "outer_ki_per_s",
                rule: "must be within 0..=100 /s",
                value: self.outer_ki_per_s,
            });
        }
        Ok(())
    }

    /// The target row T.
    pub fn target_row<const N: usize>(&self) -> Result<JointVector<N>, ModelError> {
        let output: Output = self.target.parse()?;
        output.row::<N>()
    }

    /// The controlled row as asked for.
    pub fn via_row<const N: usize>(&self) -> Result<Via, ModelError> {
        if self.via == "auto" {
            return Ok(Via::Auto);
        }
        let output: Output = self.via.parse()?;
        Ok(Via::Row(output.row::<N>()?.iter().copied().collect()))
    }
}

/// The static point of `arm` where y = T·α equals `y`, with tendon `tendon` raised and the other
/// at `floor_n` (bisection on the raised tension; y is monotonic in it over the move).
pub fn static_point_at<const N: usize>(
    arm: &TendonArm<N>,
    target: &JointVector<N>,
    tendon: Tendon,
    floor_n: f64,
    y: f64,
) -> Result<(Linearization<N>, JointVector<N>), ModelError> {
    let tensions = |f: f64| match tendon {
        Tendon::Left => TendonVector::new(f, floor_n),
        Tendon::Right => TendonVector::new(floor_n, f),
    };
    let mut start = JointVector::zeros();
    let value = |f: f64, start: &mut JointVector<N>| -> Result<f64, ModelError> {
        let eq = equilibrium(arm, &tensions(f), start)?;
        *start = eq.alpha;
        Ok(target.dot(&eq.alpha))
    };
    // Walk up from the floor (warm-started Newton) until y passes the value, then bisect.
    let y_lo = value(floor_n, &mut start)?;
    let (mut hi, mut step) = (floor_n, 1.0);
    let (lo, lo_start) = loop {
        let (lo, lo_start) = (hi, start);
        hi = (hi + step).min(SEARCH_MAX_TENSION_N);
        let y_hi = value(hi, &mut start)?;
        if (y_hi - y) * (y_lo - y) <= 0.0 {
            break (lo, lo_start);
        }
        if hi >= SEARCH_MAX_TENSION_N {
            return Err(ModelError::InvalidParameter {
                field: "target_deg",
                rule: "no static point reaches it with tensions up to 400 N",
                value: y.to_degrees(),
            });
        }
        step *= 1.5;
    };
    let mut lo = lo;
    let y_hi = value(hi, &mut start)?;
    start = lo_start;
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if (value(mid, &mut start)? - y) * (y_hi - y_lo) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let f = tensions(0.5 * (lo + hi));
    let eq = equilibrium(arm, &f, &start)?;
    Ok((linearize(arm, &eq.alpha, &f), eq.alpha))
}

/// The inversion of one move, designed on the controller's model: the controlled row, the map
/// the filter inverts and where it was linearized.
#[derive(Debug, Clone, PartialEq)]
pub struct InversionPlan {
    /// The target output y = T·α.
    pub target: Output,
    /// The controlled output q = J·α (a row).
    pub via: Output,
    /// The search chose the row (`false`: it was given).
    pub via_searched: bool,
    /// Smallest damping ratio of J's zeros at the move's start, middle and end (search only).
    pub via_min_damping: Option<f64>,
    /// The map was linearized at the middle of the move (else at its start).
    pub mid_move: bool,
    /// The map y → q.
    pub map: InversionMap,
}

impl InversionPlan {
    /// The plan of a move of y = `target`·α to `target_rad` from the model's rest under
    /// [`floor_n`, `floor_n`] (the tension floor of the controller), on `model`: the model's rest,
    /// middle and end static points, the row J (searched over them or given), the map at the
    /// start (or the middle, for moves above [`MID_MOVE_ABOVE_RAD`]). Deterministic.
    pub fn new<const N: usize>(
        model: &TendonArm<N>,
        target: &JointVector<N>,
        via: &Via,
        target_rad: f64,
        floor_n: f64,
    ) -> Result<Self, ModelError> {
        if !target_rad.is_finite() {
            return Err(ModelError::InvalidParameter {
                field: "target_deg",
                rule: "must be finite",
                value: target_rad,
            });
        }
        let rest = TendonVector::from_element(floor_n);
        let model_rest = equilibrium(model, &rest, &JointVector::zeros())?;
        let rest_lin = linearize(model, &model_rest.alpha, &rest);
        let y_model_rest = target.dot(&model_rest.alpha);
        let direction = (target_rad - y_model_rest).signum();
        let tendon = active_tendon(&rest_lin, target, direction)?;
        let middle = static_point_at(model, target, tendon, floor_n, 0.5 * (y_model_rest + target_rad))?;
        let end = static_point_at(model, target, tendon, floor_n, target_rad)?;
        let points = [(rest_lin, model_rest.alpha), middle, end];
        let (row, via_searched, via_min_damping) = match via {
            Via::Auto => {
                let choice = choose_via(&points, target, direction)?;
                (JointVector::from_column_slice(&choice.row), true, Some(choice.min_damping))
            }
            Via::Row(row) => (Output::Row(row.clone()).row::<N>()?, false, None),
        };
        let mid_move = (target_rad - y_model_rest).abs() > MID_MOVE_ABOVE_RAD;
        let (lin, alpha0) = if mid_move { &points[1] } else { &points[0] };
        let map = InversionMap::new(lin, alpha0, target, &row, tendon)?;
        Ok(Self {
            target: Output::Row(target.iter().copied().collect()),
            via: Output::Row(row.iter().copied().collect()),
            via_searched,
            via_min_damping,
            mid_move,
            map,
        })
    }
}

/// One sample of an inversion's reference.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TargetedSample {
    /// q's reference (rad, rad/s, rad/s²).
    pub q: ReferenceSample,
    /// The target's y_d (rad, rad/s, rad/s²).
    pub y_d: ReferenceSample,
    /// y_d is at rest for good (the move is over).
    pub target_at_rest: bool,
}

/// q's reference and y_d of a quintic rest-to-rest move of y, sample k for t = k·T on the k-th
/// call. The move starts one preview window after t = 0 (q moves before y_d does), from y at the
/// first state; q's reference starts at q of that state (the plant's own rest, which a wrong
/// model does not predict).
#[derive(Debug, Clone)]
pub struct InversionReference {
    filter: InversionFilter,
    move_: Quintic,
    period_s: f64,
    lead: u64,
    next_index: u64,
    shift: f64,
    first: Option<ReferenceSample>,
    move_end_s: f64,
}

impl InversionReference {
    /// The reference of `plan` for the move of y to `target_rad` in `move_time_s`, from the
    /// joint angles `alpha_start` of the first state, sampled every `period_s` with `preview_s`
    /// of preview.
    pub fn new(
        plan: &InversionPlan,
        alpha_start: &[f64],
        target_rad: f64,
        move_time_s: f64,
        preview_s: f64,
        period_s: f64,
    ) -> Result<Self, ModelError> {
        if !(move_time_s > 0.0 && move_time_s.is_finite()) {
            return Err(ModelError::InvalidParameter {
                field: "move_time_s",
                rule: "must be > 0 and finite",
                value: move_time_s,
            });
        }
        let y_start = plan.target.value(alpha_start)?;
        let q_start = plan.via.value(alpha_start)?;
        let mut filter = InversionFilter::new(&plan.map, period_s, preview_s)?;
        let lead = filter.preview_steps();
        let lead_s = lead as f64 * period_s;
        let move_ = Quintic { from: y_start, to: target_rad, start_s: lead_s, duration_s: move_time_s };
        for k in 0..lead {
            filter.push(&move_.sample(k as f64 * period_s));
        }
        let first = filter.push(&move_.sample(lead as f64 * period_s)).expect("the window is primed");
        Ok(Self {
            filter,
            move_,
            period_s,
            lead: lead as u64,
            next_index: 0,
            // The filter's first q is the map's prediction of q at y_start (the model's rest, or
            // the linear extrapolation from mid-move); the outer integral removes what is left.
            shift: q_start - first.position,
            first: Some(first),
            move_end_s: lead_s + move_time_s,
        })
    }

    /// The next sample (t = k·T for the k-th call, k = 0 first). Allocates nothing.
    pub fn next_sample(&mut self) -> TargetedSample {
        let k = self.next_index;
        self.next_index += 1;
        let time_s = k as f64 * self.period_s;
        let q = match self.first.take() {
            Some(q) => q,
            None => self
                .filter
                .push(&self.move_.sample((k + self.lead) as f64 * self.period_s))
                .expect("the window is primed"),
        };
        TargetedSample {
            q: ReferenceSample { position: q.position + self.shift, ..q },
            y_d: self.move_.sample(time_s),
            target_at_rest: time_s >= self.move_end_s,
        }
    }

    /// Samples between the start of the run and the start of the move (the preview window).
    pub fn lead_steps(&self) -> u64 {
        self.lead
    }

    /// When y_d comes to rest (s from the run's start).
    pub fn settle_time_s(&self) -> f64 {
        self.move_end_s
    }

    /// y at the start.
    pub fn y_start(&self) -> f64 {
        self.move_.from
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ArmParams;
    use crate::reference::{Quintic, ReferenceProfile};

    /// The reference check of the map: no pulleys, springs unloaded at α = 0, f = [10, 10] N.
    fn simple_map() -> (InversionMap, Linearization<2>) {
        let params = ArmParams {
            pulley_radius_m: 0.0,
            spring_free_length_m: (0.1_f64.powi(2) - 0.05_f64.powi(2)).sqrt(),
            ..ArmParams::default()
        };
        let arm = TendonArm::<2>::new(params).unwrap();
        let f = TendonVector::new(10.0, 10.0);
        let alpha = JointVector::<2>::zeros();
        let lin = linearize(&arm, &alpha, &f);
        let map = InversionMap::new(
            &lin,
            &alpha,
            &JointVector::<2>::new(1.0, 0.0),
            &JointVector::<2>::new(1.0, 1.0),
            Tendon::Left,
        )
        .unwrap();
        (map, lin)
    }

    fn close(value: f64, expected: f64, relative: f64) -> bool {
        (value - expected).abs() <= relative * expected.abs()
    }

    #[test]
    fn the_map_of_alpha1_through_gamma_has_the_expected_numbers() {
        let (map, _) = simple_map();
        assert!(close(map.gain_static, 0.5, 0.01), "G0 = {}", map.gain_static);
        assert!(close(map.gain_infinity, -0.373, 0.01), "G∞ = {}", map.gain_infinity);
        assert!(close(map.d0(), -2.68, 0.01), "d0 = {}", map.d0());
        let z: Vec<f64> = map.target_zeros.iter().map(|z| z.re).collect();
        assert!(map.target_zeros.iter().all(|z| z.im == 0.0), "{:?}", map.target_zeros);
        assert!(close(z[0], 53.7, 0.01) && close(z[1], -24.4, 0.01), "{z:?}");
        let residue = |root: f64| {
            map.inverse.modes.iter().find(|m| (m.root.re - root).abs() < 1e-9).unwrap().residue.re
        };
        assert!(close(residue(z[0]), -172.8, 0.01), "{}", residue(z[0]));
        assert!(close(residue(z[1]), 35.7, 0.01), "{}", residue(z[1]));
        let p = &map.via_zeros;
        assert_eq!(p.len(), 2);
        assert!(close(p[0].re, -10.9, 0.01) && close(p[0].im.abs(), 29.3, 0.01), "{p:?}");
        assert_eq!(p[0], p[1].conj());
        // d0 − Σ r_i/z_i is the static gain of q/y.
        assert!((map.inverse.steady_gain() - 1.0 / map.gain_static).abs() < 1e-9);
        assert!((map.forward.steady_gain() - map.gain_static).abs() < 1e-9);
    }

    #[test]
    fn partial_fractions_match_the_transfer_function_ratio() {
        let (map, lin) = simple_map();
        let (t, j) = (JointVector::<2>::new(1.0, 0.0), JointVector::<2>::new(1.0, 1.0));
        for s in [
            Complex::new(0.0, 5.0),
            Complex::new(3.0, -40.0),
            Complex::new(-7.0, 100.0),
            Complex::new(20.0, 0.0),
        ] {
            let exact = transfer_ratio(&lin, &t, &j, Tendon::Left, s).unwrap();
            let inverse = map.inverse.eval(s);
            assert!((inverse * exact - 1.0).norm() < 1e-9, "s = {s}: {inverse} vs 1/{exact}");
            assert!((map.forward.eval(s) / exact - 1.0).norm() < 1e-9, "s = {s}");
        }
    }

    #[test]
    fn complex_target_zeros_combine_into_real_filters() {
        // γ through α2: γ's zeros are a conjugate pair, so the inverse has complex residues.
        let (_, lin) = simple_map();
        let (t, j) = (JointVector::<2>::new(1.0, 1.0), JointVector::<2>::new(0.0, 1.0));
        let map = InversionMap::new(&lin, &JointVector::zeros(), &t, &j, Tendon::Left).unwrap();
        assert_eq!(map.inverse.modes.len(), 1);
        assert_eq!(map.inverse.modes[0].weight, 2.0);
        for s in [Complex::new(0.0, 5.0), Complex::new(-3.0, 60.0)] {
            let exact = transfer_ratio(&lin, &t, &j, Tendon::Left, s).unwrap();
            assert!((map.inverse.eval(s) * exact - 1.0).norm() < 1e-9);
        }
        assert!((map.inverse.steady_gain() - 1.0 / map.gain_static).abs() < 1e-9);
    }

    fn filter_all(
        filter: &mut InversionFilter,
        reference: &dyn ReferenceProfile,
        h: f64,
        steps: usize,
    ) -> Vec<ReferenceSample> {
        (0..steps + filter.preview_steps())
            .filter_map(|k| filter.push(&reference.sample(k as f64 * h)))
            .collect()
    }

    #[test]
    fn the_filter_has_the_static_gain_one_over_g0() {
        let (map, _) = simple_map();
        let step = Quintic { from: 0.0, to: 0.1, start_s: 0.05, duration_s: 0.2 };
        for preview in [0.0, 0.02, 0.15] {
            let mut filter = InversionFilter::new(&map, 1e-3, preview).unwrap();
            let q = filter_all(&mut filter, &step, 1e-3, 3000);
            let last = q.last().unwrap();
            assert!((last.position - 0.1 / map.gain_static).abs() < 1e-9, "H = {preview}: {}", last.position);
            assert!(last.velocity.abs() < 1e-9 && last.acceleration.abs() < 1e-9);
        }
    }

    /// Largest |y − y_d| when q from the filter goes through the exact linear y/q.
    fn round_trip_error(map: &InversionMap, preview: f64) -> f64 {
        let h = 1e-3;
        let move_ = Quintic { from: 0.0, to: 5f64.to_radians(), start_s: 0.3, duration_s: 0.5 };
        let mut filter = InversionFilter::new(map, h, preview).unwrap();
        let mut plant = CausalFilter::new(&map.forward, h).unwrap();
        let q = filter_all(&mut filter, &move_, h, 1500);
        q.iter()
            .enumerate()
            .map(|(k, q)| {
                (map.y0 + plant.push(q.position - map.q0) - move_.sample(k as f64 * h).position).abs()
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn with_a_long_preview_the_linear_plant_gives_back_y_d() {
        let (map, _) = simple_map();
        // What is left is the first-order hold of q at 1 ms (second order in the step), not the
        // preview: e^{−53.7·0.3} of the move is 1e-7 of it.
        let error = round_trip_error(&map, 0.3);
        assert!(error < 1e-4 * 5f64.to_radians(), "{error}");
    }

    #[test]
    fn the_truncation_error_decays_like_exp_of_minus_z_plus_h() {
        let (map, _) = simple_map();
        let z = map.slowest_unstable_zero().unwrap().re;
        let (e1, e2) = (round_trip_error(&map, 0.04), round_trip_error(&map, 0.08));
        let expected = (-z * 0.04).exp();
        let ratio = e2 / e1;
        assert!(ratio > 0.5 * expected && ratio < 2.0 * expected, "ratio {ratio}, e^(-z·ΔH) = {expected}");
    }

    #[test]
    fn derivative_signals_are_the_derivatives_of_the_position() {
        let (map, _) = simple_map();
        let h = 1e-3;
        let move_ = Quintic { from: 0.0, to: 0.1, start_s: 0.2, duration_s: 0.3 };
        let mut filter = InversionFilter::new(&map, h, 0.15).unwrap();
        let q = filter_all(&mut filter, &move_, h, 800);
        for k in [150, 250, 350, 480] {
            let rate = (q[k + 1].position - q[k - 1].position) / (2.0 * h);
            assert!((rate - q[k].velocity).abs() < 1e-3 * q[k].velocity.abs().max(0.1), "k = {k}");
            let accel = (q[k + 1].velocity - q[k - 1].velocity) / (2.0 * h);
            assert!((accel - q[k].acceleration).abs() < 1e-2 * q[k].acceleration.abs().max(1.0), "k = {k}");
        }
    }

    #[test]
    fn bad_settings_name_the_field() {
        let (map, _) = simple_map();
        let err = InversionFilter::new(&map, 1e-3, -1.0).unwrap_err();
        assert!(err.to_string().contains("preview_s"), "{err}");
        let err = InversionFilter::new(&map, 0.0, 0.1).unwrap_err();
        assert!(err.to_string().contains("step_s"), "{err}");
    }

    fn points<const N: usize>(
        arm: &TendonArm<N>,
        tensions: &[TendonVector],
    ) -> Vec<(Linearization<N>, JointVector<N>)> {
        tensions
            .iter()
            .map(|f| {
                let eq = equilibrium(arm, f, &JointVector::zeros()).unwrap();
                (linearize(arm, &eq.alpha, f), eq.alpha)
            })
            .collect()
    }

    #[test]
    fn the_chosen_row_is_minimum_phase_and_better_damped_than_gamma() {
        let arm = TendonArm::<3>::new(ArmParams::default()).unwrap();
        let pts = points(
            &arm,
            &[TendonVector::new(10.0, 10.0), TendonVector::new(13.0, 10.0), TendonVector::new(16.0, 10.0)],
        );
        let target = JointVector::<3>::new(1.0, 0.0, 0.0);
        let choice = choose_via(&pts, &target, 1.0).unwrap();
        let gamma = via_quality(&pts, &target, &JointVector::from_element(1.0), 1.0).unwrap();
        assert!(choice.max_zero_real < 0.0);
        assert!(choice.min_damping > gamma.0, "{choice:?} vs gamma {gamma:?}");
        // α1 itself is not a candidate: it is the non-minimum-phase output.
        assert!(via_quality(&pts, &target, &target, 1.0).is_none());
    }
}
