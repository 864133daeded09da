//! Identification of vibration modes (ω_n, ξ, amplitude) from a recorded free vibration, e.g. the
//! residual vibration of Table I case 1, a camera track or an accelerometer record.
//!
//! Model: x(t) = a + b·t + Σ_k c_k·e^{s_k t}, a sum of damped exponentials (a conjugate pair per
//! oscillation) over an offset and a linear trend. Real records carry drift, offsets and more than
//! one mode; a single damped sine fitted to them returns a compromise of all three, so here they
//! are fitted together:
//!
//! 1. the record (evenly sampled) is detrended by its least-squares line;
//! 2. the poles z_k = e^{s_k h} come from the matrix pencil of the record's Hankel matrix: the
//!    dominant right singular vectors V (from the eigenvectors of the Hankel matrix's Gram matrix,
//!    formed in O(N·L) from the Hankel structure) are shift-invariant, V₂ = V₁·Z, and the
//!    eigenvalues of V₁⁺V₂ are the poles. The order is the number of singular values above the
//!    noise floor (the median of the lower half of the spectrum);
//! 3. the amplitudes of a + b·t and of every pole's real basis functions are a linear least-squares
//!    fit (SVD) to the whole record, which gives the residual and the explained variance.
//!
//! A conjugate pair is a vibration mode when it completes at least two damped periods within the
//! record and ξ < 0.5; real poles and slower or heavier-damped pairs are trend (drift). A fit that
//! explains less than [`IdentifySettings::min_explained_variance`] of the record's variance, or
//! finds no mode, is refused with the reason.

use crate::error::{ShaperError, in_range};
use crate::stage::ModeEstimate;
use nalgebra::{Complex, DMatrix, DVector, SymmetricEigen};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Fewest samples of a record.
pub const MIN_SAMPLES: usize = 16;
/// Most samples of a record (the least-squares basis holds N × (order + 2) values).
pub const MAX_SAMPLES: usize = 200_000;
/// Largest relative deviation of one sampling step from the mean step.
pub const MAX_STEP_DEVIATION: f64 = 0.05;
/// Largest pencil parameter L (columns of the Hankel matrix less one): bounds the eigenproblem
/// at (L+1)² while N/3 is the usual choice for noisy records.
const MAX_PENCIL: usize = 400;
/// Largest model order (poles) fitted.
const MAX_ORDER: usize = 24;
/// A singular value counts as signal when its square exceeds this many times the noise floor
/// (the median eigenvalue of the lower half of the Gram spectrum). White noise spreads its
/// eigenvalues up to ≈ 3.6 times their median for the Hankel shapes used here.
const NOISE_FACTOR: f64 = 10.0;
/// Singular values below this fraction of the largest are rounding, not signal.
const RELATIVE_FLOOR: f64 = 1e-6;
/// Fewest damped periods a mode completes within the record.
const MIN_PERIODS: f64 = 2.0;
/// Heaviest damping of a vibration mode; heavier pairs are trend.
const MAX_MODE_DAMPING: f64 = 0.5;

/// What an identification accepts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IdentifySettings {
    /// Smallest fraction of the record's variance (about its mean) the fitted model must explain,
    /// in [0, 1). Default 0.5: below it the record is mostly noise or not a sum of decaying
    /// oscillations, and its "modes" would be guesses.
    pub min_explained_variance: f64,
}

impl Default for IdentifySettings {
    fn default() -> Self {
        Self { min_explained_variance: 0.5 }
    }
}

/// One identified vibration mode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentifiedMode {
    /// Natural frequency, Hz.
    pub freq_hz: f64,
    /// Damping ratio (negative if the oscillation grows over the record).
    pub damping: f64,
    /// Oscillation amplitude at the first sample, in the signal's unit.
    pub amplitude: f64,
    /// Mean square of this mode over the record, as a fraction of the record's variance.
    pub variance_share: f64,
}

impl IdentifiedMode {
    /// The mode as a shaper's estimate; a slightly growing oscillation (noise on an undamped mode)
    /// is taken as undamped.
    pub fn estimate(&self) -> ModeEstimate {
        ModeEstimate { freq_hz: self.freq_hz, damping: self.damping.max(0.0) }
    }
}

/// The modes of a record and how well the model fits it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModalFit {
    /// Vibration modes, the largest variance share first (never empty).
    pub modes: Vec<IdentifiedMode>,
    /// Components that are not vibration modes (real poles, pairs slower than two periods per
    /// record or with ξ ≥ 0.5), besides the offset and linear trend.
    pub trend_components: usize,
    /// Mean square of the offset, linear trend and trend components about the record's mean, as a
    /// fraction of the record's variance.
    pub trend_share: f64,
    /// 1 − (sum of squared residuals)/(sum of squares about the mean).
    pub explained_variance: f64,
    /// RMS of the fit residual, in the signal's unit.
    pub rms_residual: f64,
    /// RMS residual over the RMS of the record about its mean.
    pub relative_rms_residual: f64,
    /// Poles fitted (a conjugate pair counts two).
    pub order: usize,
    /// Samples used.
    pub samples: usize,
    /// Mean sampling step, s.
    pub sample_period_s: f64,
}

impl ModalFit {
    /// The mode with the largest variance share.
    pub fn dominant(&self) -> &IdentifiedMode {
        &self.modes[0]
    }
}

fn refuse<T>(reason: impl Into<String>) -> Result<T, ShaperError> {
    Err(ShaperError::Identification(reason.into()))
}

/// Checks the record and returns its mean sampling step.
fn sampling_step(t: &[f64], x: &[f64]) -> Result<f64, ShaperError> {
    if t.len() != x.len() {
        return refuse(format!("{} times but {} values", t.len(), x.len()));
    }
    if t.len() < MIN_SAMPLES {
        return refuse(format!("{} samples; at least {MIN_SAMPLES} needed", t.len()));
    }
    if t.len() > MAX_SAMPLES {
        return refuse(format!("{} samples; at most {MAX_SAMPLES} (cut or decimate the record)", t.len()));
    }
    if let Some(i) = t.iter().zip(x).position(|(a, b)| !a.is_finite() || !b.is_finite()) {
        return refuse(format!("sample {i} is not finite"));
    }
    let h = (t[t.len() - 1] - t[0]) / (t.len() - 1) as f64;
    if h <= 0.0 {
        return refuse("times must increase");
    }
    if let Some(i) = t.windows(2).position(|w| ((w[1] - w[0]) / h - 1.0).abs() > MAX_STEP_DEVIATION) {
        return refuse(format!(
            "times must increase evenly: sample {} is {:.6} s after the previous, the mean step is {h:.6} s \
             (±{:.0}% allowed)",
            i + 1,
            t[i + 1] - t[i],
            100.0 * MAX_STEP_DEVIATION
        ));
    }
    Ok(h)
}

/// The Gram matrix YᵀY of the Hankel matrix Y[i][j] = y[i+j] (rows 0..m, columns 0..n): the first
/// row directly, then G[j+1][k+1] = G[j][k] + y[m+j]·y[m+k] − y[j]·y[k].
fn hankel_gram(y: &[f64], n: usize) -> DMatrix<f64> {
    let m = y.len() + 1 - n;
    let mut g = DMatrix::zeros(n, n);
    for k in 0..n {
        g[(0, k)] = (0..m).map(|i| y[i] * y[i + k]).sum();
    }
    for j in 0..n - 1 {
        for k in j..n - 1 {
            g[(j + 1, k + 1)] = g[(j, k)] + y[m + j] * y[m + k] - y[j] * y[k];
        }
    }
    for j in 0..n {
        for k in 0..j {
            g[(j, k)] = g[(k, j)];
        }
    }
    g
}

/// The signal poles (discrete, z = e^{s h}) of the detrended record `y`, by matrix pencil.
fn pencil_poles(y: &[f64]) -> Result<Vec<Complex<f64>>, ShaperError> {
    let pencil = (y.len() / 3).clamp(2, MAX_PENCIL);
    let n = pencil + 1;
    let eig = SymmetricEigen::new(hankel_gram(y, n));
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let lambda: Vec<f64> = order.iter().map(|&i| eig.eigenvalues[i].max(0.0)).collect();
    let mut lower = lambda[n / 2..].to_vec();
    lower.sort_by(f64::total_cmp);
    let noise = lower[lower.len() / 2];
    let threshold = (NOISE_FACTOR * noise).max(RELATIVE_FLOOR * RELATIVE_FLOOR * lambda[0]);
    let rank = lambda.iter().take_while(|&&l| l > threshold).count().min(MAX_ORDER).min(n / 2);
    if rank == 0 {
        return refuse(format!(
            "no component stands above the noise (largest singular value {:.3e}, noise floor {:.3e})",
            lambda[0].sqrt(),
            noise.sqrt()
        ));
    }
    let v = DMatrix::from_fn(n, rank, |i, k| eig.eigenvectors[(i, order[k])]);
    let v1 = v.rows(0, n - 1).into_owned();
    let v2 = v.rows(1, n - 1).into_owned();
    let svd = v1.svd(true, true);
    let f = svd.solve(&v2, 1e-12).map_err(|e| ShaperError::Identification(format!("matrix pencil: {e}")))?;
    let Some(schur) = nalgebra::Schur::try_new(f, f64::EPSILON, 1000 * rank) else {
        return refuse("matrix pencil: the eigenvalue iteration did not converge");
    };
    Ok(schur.complex_eigenvalues().iter().copied().collect())
}

/// One column family of the linear fit.
#[derive(Debug, Clone, Copy)]
enum Term {
    /// The offset.
    Offset,
    /// The linear trend.
    Slope,
    /// e^{s t}, s real.
    Real(f64),
    /// e^{−σt}·cos ω t and e^{−σt}·sin ω t.
    Pair { sigma: f64, omega: f64 },
}

impl Term {
    fn columns(self) -> usize {
        if matches!(self, Term::Pair { .. }) { 2 } else { 1 }
    }

    fn values(self, t: f64, out: &mut [f64]) {
        match self {
            Term::Offset => out[0] = 1.0,
            Term::Slope => out[0] = t,
            Term::Real(s) => out[0] = (s * t).exp(),
            Term::Pair { sigma, omega } => {
                let d = (-sigma * t).exp();
                let (s, c) = (omega * t).sin_cos();
                out[0] = d * c;
                out[1] = d * s;
            }
        }
    }
}

/// Continuous-time terms of the discrete poles `z` at step `h` over a record of `span` s: one per
/// real pole, one per pair (the pole of positive frequency), after the offset and slope.
fn terms(z: &[Complex<f64>], h: f64, span: f64) -> Vec<Term> {
    let mut terms = vec![Term::Offset, Term::Slope];
    for p in z {
        let (r, angle) = (p.norm(), p.arg());
        // A pole at 0 is no exponential; a non-finite one or one growing e^50-fold over the
        // record (an artefact of a degenerate pencil) would overflow the basis.
        if !(r > 0.0 && r.is_finite() && angle.is_finite()) || r.ln() * (span / h) > 50.0 {
            continue;
        }
        let (sigma, omega) = (-r.ln() / h, angle / h);
        if p.im.abs() <= 1e-12 * r {
            if p.re > 0.0 {
                terms.push(Term::Real(-sigma));
            } else {
                // A negative real pole alternates every sample: an oscillation at the Nyquist rate.
                terms.push(Term::Pair { sigma, omega: PI / h });
            }
        } else if p.im > 0.0 {
            terms.push(Term::Pair { sigma, omega });
        }
    }
    terms
}

/// Identifies the vibration modes of the record `x` sampled at the evenly spaced, increasing
/// times `t` (s).
pub fn identify_modes(t: &[f64], x: &[f64], settings: &IdentifySettings) -> Result<ModalFit, ShaperError> {
    in_range("min_explained_variance", settings.min_explained_variance, 0.0, 1.0)?;
    let h = sampling_step(t, x)?;
    let n = x.len();
    let tau: Vec<f64> = t.iter().map(|ti| ti - t[0]).collect();
    let mean = x.iter().sum::<f64>() / n as f64;
    let sst: f64 = x.iter().map(|v| (v - mean).powi(2)).sum();
    if sst == 0.0 {
        return refuse("the signal is constant");
    }
    let tau_mean = tau.iter().sum::<f64>() / n as f64;
    let stt: f64 = tau.iter().map(|v| (v - tau_mean).powi(2)).sum();
    let slope = tau.iter().zip(x).map(|(a, b)| (a - tau_mean) * (b - mean)).sum::<f64>() / stt;
    let detrended: Vec<f64> = tau.iter().zip(x).map(|(a, b)| b - mean - slope * (a - tau_mean)).collect();

    let span = tau[n - 1];
    let terms = terms(&pencil_poles(&detrended)?, h, span);
    let width: usize = terms.iter().map(|k| k.columns()).sum();
    let mut basis = DMatrix::zeros(n, width);
    let mut row = vec![0.0; width];
    for (i, &ti) in tau.iter().enumerate() {
        let mut c = 0;
        for term in &terms {
            term.values(ti, &mut row[c..c + term.columns()]);
            c += term.columns();
        }
        for (j, v) in row.iter().enumerate() {
            basis[(i, j)] = *v;
        }
    }
    // Columns scaled to unit norm, so that the SVD's cut-off is relative to each term.
    let norms: Vec<f64> = basis.column_iter().map(|c| c.norm().max(f64::MIN_POSITIVE)).collect();
    for (j, s) in norms.iter().enumerate() {
        basis.column_mut(j).unscale_mut(*s);
    }
    let svd = basis.clone().svd(true, true);
    let cut = 1e-10 * svd.singular_values.max();
    let coef = svd
        .solve(&DVector::from_column_slice(x), cut)
        .map_err(|e| ShaperError::Identification(format!("least squares: {e}")))?;
    let fitted = &basis * &coef;
    let sse: f64 = x.iter().zip(fitted.iter()).map(|(a, b)| (a - b).powi(2)).sum();

    let mut modes = Vec::new();
    let mut trend = DVector::zeros(n);
    let mut trend_components = 0;
    let mut c = 0;
    for term in &terms {
        let cols = term.columns();
        let part = basis.columns(c, cols) * coef.rows(c, cols);
        let coef_at_0: Vec<f64> = (0..cols).map(|k| coef[c + k] / norms[c + k]).collect();
        c += cols;
        if let Term::Pair { sigma, omega } = *term {
            let wn = sigma.hypot(omega);
            let damping = sigma / wn;
            if omega * span / (2.0 * PI) >= MIN_PERIODS && damping < MAX_MODE_DAMPING {
                modes.push(IdentifiedMode {
                    freq_hz: wn / (2.0 * PI),
                    damping,
                    amplitude: coef_at_0[0].hypot(coef_at_0[1]),
                    variance_share: part.norm_squared() / sst,
                });
                continue;
            }
        }
        if matches!(term, Term::Real(_) | Term::Pair { .. }) {
            trend_components += 1;
        }
        trend += part;
    }
    let trend_share = trend.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / sst;
    let explained_variance = 1.0 - sse / sst;
    if explained_variance < settings.min_explained_variance {
        return refuse(format!(
            "the fit explains {:.1}% of the record's variance, less than the {:.1}% required \
             (min_explained_variance): the record is mostly noise or not a sum of decaying oscillations",
            100.0 * explained_variance,
            100.0 * settings.min_explained_variance
        ));
    }
    if modes.is_empty() {
        return refuse(format!(
            "no vibration mode: no oscillation completes {MIN_PERIODS} periods within the {span:.3} s record \
             with damping below {MAX_MODE_DAMPING}"
        ));
    }
    modes.sort_by(|a, b| b.variance_share.total_cmp(&a.variance_share));
    Ok(ModalFit {
        modes,
        trend_components,
        trend_share,
        explained_variance,
        rms_residual: (sse / n as f64).sqrt(),
        relative_rms_residual: (sse / sst).sqrt(),
        order: terms.iter().map(|k| k.columns()).sum::<usize>() - 2,
        samples: n,
        sample_period_s: h,
    })
}

/// Adds reproducible Gaussian noise of standard deviation `relative`·max|x| (splitmix64 and Box–Muller
/// from `seed`), to test identification on recorded-like data.
pub fn add_noise(x: &mut [f64], relative: f64, seed: u64) {
    let sd = relative * x.iter().map(|v| v.abs()).fold(0.0, f64::max);
    let mut state = seed;
    let mut uniform = || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    for v in x.iter_mut() {
        let (u1, u2) = (uniform().max(f64::MIN_POSITIVE), uniform());
        *v += sd * (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A free vibration of `modes` (freq Hz, ξ, amplitude, phase) plus a drift (freq Hz, amplitude)
    /// and an offset, sampled at 250 Hz from t = 3 s.
    fn record(modes: &[(f64, f64, f64, f64)], drift: (f64, f64), seconds: f64) -> (Vec<f64>, Vec<f64>) {
        let h = 0.004;
        let t: Vec<f64> = (0..(seconds / h).round() as usize).map(|k| 3.0 + k as f64 * h).collect();
        let x = t
            .iter()
            .map(|&ti| {
                let s = ti - 3.0;
                let vib: f64 = modes
                    .iter()
                    .map(|&(f, xi, a, phase)| {
                        let w = 2.0 * PI * f;
                        a * (-xi * w * s).exp() * (w * (1.0 - xi * xi).sqrt() * s + phase).cos()
                    })
                    .sum();
                vib + drift.1 * (2.0 * PI * drift.0 * s + 0.4).sin() + 0.001
            })
            .collect();
        (t, x)
    }

    fn identify(t: &[f64], x: &[f64]) -> Result<ModalFit, ShaperError> {
        identify_modes(t, x, &IdentifySettings::default())
    }

    #[test]
    fn identifies_frequency_within_one_percent_with_one_percent_noise() {
        for (f, xi) in [(2.2, 0.001), (2.0, 0.02), (5.3, 0.05)] {
            let (t, mut x) = record(&[(f, xi, 0.012, 0.7)], (0.2, 0.0), 4.0);
            add_noise(&mut x, 0.01, 7);
            let m = *identify(&t, &x).unwrap().dominant();
            assert!((m.freq_hz / f - 1.0).abs() < 0.01, "{f} Hz: got {}", m.freq_hz);
            assert!((m.damping - xi).abs() < 0.005, "xi {xi}: got {}", m.damping);
        }
    }

    /// The record of a new user: 3.1 Hz, ξ = 0.02, a 0.2 Hz drift of 12% of the amplitude, 1% noise,
    /// with and without a second mode at 7 Hz of 30% amplitude.
    #[test]
    fn finds_the_modes_under_drift_offset_and_noise() {
        for (seed, second) in [(11, true), (12, true), (13, true), (14, false)] {
            let modes = [(3.1, 0.02, 1.0, 0.3), (7.0, 0.01, 0.3, 1.1)];
            let (t, mut x) = record(&modes[..1 + second as usize], (0.2, 0.12), 6.0);
            add_noise(&mut x, 0.01, seed);
            let fit = identify(&t, &x).unwrap();
            let near = |f: f64| fit.modes.iter().find(|m| (m.freq_hz / f - 1.0).abs() < 0.01);
            let first = near(3.1).unwrap_or_else(|| panic!("seed {seed}: no 3.1 Hz mode in {fit:?}"));
            assert!((first.damping / 0.02 - 1.0).abs() < 0.1, "seed {seed}: {first:?}");
            assert!((first.amplitude - 1.0).abs() < 0.02, "seed {seed}: {first:?}");
            assert_eq!(fit.dominant(), first);
            if second {
                let m = near(7.0).unwrap_or_else(|| panic!("seed {seed}: no 7 Hz mode in {fit:?}"));
                assert!((m.damping / 0.01 - 1.0).abs() < 0.1, "seed {seed}: {m:?}");
                assert!((m.amplitude / 0.3 - 1.0).abs() < 0.05, "seed {seed}: {m:?}");
            }
            // The drift is fitted as trend, not reported as a mode; what is left is the noise.
            assert!(fit.trend_share > 0.01 && fit.trend_components >= 1, "seed {seed}: {fit:?}");
            assert_eq!(fit.modes.len(), 1 + second as usize, "seed {seed}: {fit:?}");
            assert!(fit.explained_variance > 0.99, "seed {seed}: {fit:?}");
        }
    }

    #[test]
    fn pure_noise_is_refused_with_the_reason() {
        let (t, _) = record(&[], (0.2, 0.0), 6.0);
        for seed in 1..=4 {
            let mut x = vec![1.0; t.len()];
            add_noise(&mut x, 0.01, seed);
            let e = identify(&t, &x).unwrap_err().to_string();
            assert!(e.starts_with("identification: ") && e.contains("noise"), "seed {seed}: {e}");
        }
    }

    #[test]
    fn uneven_sampling_and_bad_settings_are_named() {
        let (mut t, x) = record(&[(3.1, 0.02, 1.0, 0.3)], (0.2, 0.0), 4.0);
        t[100] += 0.001;
        let e = identify(&t, &x).unwrap_err().to_string();
        assert!(e.contains("sample 100 is 0.005000 s after the previous"), "{e}");
        let backwards: Vec<f64> = t.iter().rev().copied().collect();
        assert_eq!(identify(&backwards, &x).unwrap_err().to_string(), "identification: times must increase");
        let bad = IdentifySettings { min_explained_variance: 1.5 };
        let e = identify_modes(&t, &x, &bad).unwrap_err().to_string();
        assert_eq!(e, "min_explained_variance must be in [0, 1) (got 1.5)");
    }

    #[test]
    fn rejects_records_it_cannot_use() {
        let reason = |t: &[f64], x: &[f64]| identify(t, x).unwrap_err().to_string();
        assert!(reason(&[0.0; 4], &[0.0; 4]).contains("at least 16 needed"));
        // 1.1 periods: an oscillation, but not a mode one can trust.
        let (t, x) = record(&[(2.2, 0.0, 0.012, 0.7)], (0.2, 0.0), 0.5);
        assert!(reason(&t, &x).contains("no oscillation completes 2 periods"), "{}", reason(&t, &x));
        let (t, _) = record(&[], (0.2, 0.0), 4.0);
        assert!(reason(&t, &vec![1.0; t.len()]).contains("constant"));
    }
}
