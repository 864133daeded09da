//! Fixed-step integration on an injected step; no wall clock anywhere.

use std::ops::{Add, Mul};

/// One classical Runge–Kutta (RK4) step of ẋ = f(x) over `dt`.
pub fn rk4_step<S>(x: &S, dt: f64, mut f: impl FnMut(&S) -> S) -> S
where
    S: Copy + Add<Output = S> + Mul<f64, Output = S>,
{
    let k1 = f(x);
    let k2 = f(&(*x + k1 * (0.5 * dt)));
    let k3 = f(&(*x + k2 * (0.5 * dt)));
    let k4 = f(&(*x + k3 * dt));
    *x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rk4_is_fourth_order_on_exponential_decay() {
        // ẋ = −x from 1 to t = 1: error shrinks 16× per halving of dt.
        let error = |steps: usize| {
            let dt = 1.0 / steps as f64;
            let mut x = 1.0_f64;
            for _ in 0..steps {
                x = rk4_step(&x, dt, |x| -x);
            }
            (x - (-1.0_f64).exp()).abs()
        };
        let ratio = error(10) / error(20);
        assert!((ratio - 16.0).abs() < 1.0, "convergence ratio {ratio}");
    }
}
