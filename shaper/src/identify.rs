//! Identification of the dominant mode (ω_n, ξ) from a recorded free vibration, e.g. the residual
//! vibration of Table I case 1.
//!
//! Model: x(t) = e^(−σt)·(A·cos ω_d t + B·sin ω_d t) + c. For a given (σ, ω_d) the best A, B, c are a
//! linear least-squares problem (3×3 normal equations), so only (σ, ω_d) are searched (variable
//! projection): ω_d on a grid of ±20% around the zero-crossing estimate, then golden-section refinement
//! of ω_d and σ in turn. ω_n = sqrt(ω_d² + σ²), ξ = σ/ω_n.

use crate::error::ShaperError;
use nalgebra::{Matrix3, Vector3};
use serde::Serialize;
use std::f64::consts::PI;

/// The identified mode and how well the model fits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IdentifiedMode {
    /// Natural frequency, Hz.
    pub freq_hz: f64,
    /// Damping ratio.
    pub damping: f64,
    /// Oscillation amplitude at the first sample, in the signal's unit.
    pub amplitude: f64,
    /// RMS of the fit residual, in the signal's unit.
    pub rms_residual: f64,
    /// Samples used.
    pub samples: usize,
}

/// Sum of squared residuals and amplitude of the best linear fit for (σ, ω_d).
fn fit(t: &[f64], x: &[f64], sigma: f64, wd: f64) -> (f64, f64) {
    let mut m = Matrix3::zeros();
    let mut rhs = Vector3::zeros();
    let t0 = t[0];
    let basis = |ti: f64| {
        let d = (-sigma * (ti - t0)).exp();
        let (s, c) = (wd * (ti - t0)).sin_cos();
        Vector3::new(d * c, d * s, 1.0)
    };
    for (&ti, &xi) in t.iter().zip(x) {
        let b = basis(ti);
        m += b * b.transpose();
        rhs += b * xi;
    }
    let Some(coef) = m.lu().solve(&rhs) else {
        return (f64::INFINITY, 0.0);
    };
    let sse = t.iter().zip(x).map(|(&ti, &xi)| (xi - basis(ti).dot(&coef)).powi(2)).sum();
    (sse, coef[0].hypot(coef[1]))
}

/// Golden-section minimum of `f` on [a, b].
fn golden(mut a: f64, mut b: f64, f: impl Fn(f64) -> f64) -> f64 {
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..80 {
        if fc < fd {
            (b, d, fd) = (d, c, fc);
            c = b - g * (b - a);
            fc = f(c);
        } else {
            (a, c, fc) = (c, d, fd);
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    0.5 * (a + b)
}

/// Estimates the dominant mode of the free vibration `x` sampled at increasing times `t` (s).
pub fn identify_mode(t: &[f64], x: &[f64]) -> Result<IdentifiedMode, ShaperError> {
    let fail = |m: &str| Err(ShaperError::Identification(m.to_owned()));
    if t.len() != x.len() || t.len() < 16 {
        return fail("need at least 16 samples and as many times as values");
    }
    if t.iter().chain(x).any(|v| !v.is_finite()) || t.windows(2).any(|w| w[1] <= w[0]) {
        return fail("times must increase and every value must be finite");
    }
    let mean = x.iter().sum::<f64>() / x.len() as f64;
    let peak = x.iter().map(|v| (v - mean).abs()).fold(0.0, f64::max);
    if peak == 0.0 {
        return fail("the signal is constant");
    }
    // Zero crossings with a hysteresis of 20% of the peak, so that noise does not add crossings.
    let mut side = 0i8;
    let mut crossings = Vec::new();
    for (&ti, &xi) in t.iter().zip(x) {
        let s = if xi - mean > 0.2 * peak {
            1
        } else if xi - mean < -0.2 * peak {
            -1
        } else {
            0
        };
        if s != 0 && s != side {
            if side != 0 {
                crossings.push(ti);
            }
            side = s;
        }
    }
    if crossings.len() < 3 {
        return fail("fewer than 2 oscillation periods in the record");
    }
    let half_periods = (crossings.len() - 1) as f64;
    let wd0 = PI * half_periods / (crossings[crossings.len() - 1] - crossings[0]);
    let sse = |sigma: f64, wd: f64| fit(t, x, sigma, wd).0;
    let mut wd = (0..=400)
        .map(|i| wd0 * (0.8 + 0.4 * i as f64 / 400.0))
        .min_by(|a, b| sse(0.0, *a).total_cmp(&sse(0.0, *b)))
        .unwrap_or(wd0);
    let mut sigma = 0.0;
    let span = t[t.len() - 1] - t[0];
    for _ in 0..4 {
        let dw = 0.002 * wd0;
        wd = golden(wd - dw, wd + dw, |w| sse(sigma, w));
        // Up to a decay of e^20 over the record; negative σ (growth) is not a mode.
        sigma = golden(0.0, 20.0 / span, |s| sse(s, wd));
    }
    let (best, amplitude) = fit(t, x, sigma, wd);
    let wn = wd.hypot(sigma);
    Ok(IdentifiedMode {
        freq_hz: wn / (2.0 * PI),
        damping: sigma / wn,
        amplitude,
        rms_residual: (best / x.len() as f64).sqrt(),
        samples: x.len(),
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

    fn record(f: f64, xi: f64, seconds: f64) -> (Vec<f64>, Vec<f64>) {
        let (w, h) = (2.0 * PI * f, 0.004);
        let wd = w * (1.0 - xi * xi).sqrt();
        let t: Vec<f64> = (0..(seconds / h) as usize).map(|k| 3.0 + k as f64 * h).collect();
        let x = t
            .iter()
            .map(|&ti| 0.012 * (-xi * w * (ti - 3.0)).exp() * (wd * (ti - 3.0) + 0.7).cos() + 0.001)
            .collect();
        (t, x)
    }

    #[test]
    fn identifies_frequency_within_one_percent_with_one_percent_noise() {
        for (f, xi) in [(2.2, 0.001), (2.0, 0.02), (5.3, 0.05)] {
            let (t, mut x) = record(f, xi, 4.0);
            add_noise(&mut x, 0.01, 7);
            let m = identify_mode(&t, &x).unwrap();
            assert!((m.freq_hz / f - 1.0).abs() < 0.01, "{f} Hz: got {}", m.freq_hz);
            assert!((m.damping - xi).abs() < 0.005, "xi {xi}: got {}", m.damping);
        }
    }

    #[test]
    fn rejects_records_it_cannot_use() {
        assert!(identify_mode(&[0.0; 4], &[0.0; 4]).is_err());
        let (t, x) = record(2.2, 0.0, 0.5);
        assert!(identify_mode(&t, &x).is_err());
        let (t, _) = record(2.2, 0.0, 4.0);
        assert!(identify_mode(&t, &vec![1.0; t.len()]).is_err());
    }
}
