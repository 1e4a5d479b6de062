//! The ego's plan in closed form.

use super::{Limits, SPEED_EPS};

/// The ego's sampled profile in closed form: the first action, then full-rate steps towards the
/// target (U_max or U_min; the speed limits bind only at the target, which lies within them),
/// one partial step onto it, then holding it. Path length after k steps of the semi-implicit
/// update σ⁺ = σ + v⁺·Δt.
#[derive(Debug, Clone, Copy)]
pub(super) struct EgoProfile {
    dt: f64,
    v1: f64,
    /// Speed change per full step (signed) and how many full steps follow the first.
    dv: f64,
    n_full: usize,
    /// The first step at which the target is held, and the speed held.
    pub(super) k_hold: usize,
    v_hold: f64,
    s_hold: f64,
}

impl EgoProfile {
    /// None when the closed form does not apply (a speed outside the limits, or bounds that
    /// cannot move the speed towards the target): the caller steps instead.
    pub(super) fn new(lim: &Limits, v0: f64, u: f64, target: f64) -> Option<Self> {
        let dt = lim.dt;
        let v1 = lim.next_speed(v0, u);
        if !(lim.v_min <= v1 && v1 <= lim.v_max && lim.v_min <= target && target <= lim.v_max) {
            return None;
        }
        let gap = target - v1;
        let mut p = EgoProfile {
            dt,
            v1,
            dv: 0.0,
            n_full: 0,
            k_hold: 1,
            v_hold: v1,
            s_hold: v1 * dt,
        };
        if gap.abs() <= SPEED_EPS {
            return Some(p);
        }
        let rate = if gap > 0.0 { lim.u_max } else { lim.u_min };
        if rate * gap <= 0.0 {
            return None;
        }
        p.dv = rate * dt;
        p.n_full = (gap / p.dv) as usize;
        let v_full = v1 + p.n_full as f64 * p.dv;
        let k_full = 1 + p.n_full;
        if (target - v_full).abs() > SPEED_EPS {
            p.k_hold = k_full + 1;
            p.v_hold = target;
            p.s_hold = p.s_accel(k_full) + target * dt;
        } else {
            p.k_hold = k_full;
            p.v_hold = v_full;
            p.s_hold = p.s_accel(k_full);
        }
        Some(p)
    }

    /// Path length after k ≤ 1 + n_full steps.
    #[inline]
    fn s_accel(&self, k: usize) -> f64 {
        let j = (k - 1) as f64;
        self.dt * (self.v1 + j * self.v1 + self.dv * j * (j + 1.0) * 0.5)
    }

    /// Path length after k ≥ 1 steps.
    #[inline]
    pub(super) fn s(&self, k: usize) -> f64 {
        if k >= self.k_hold {
            self.s_hold + self.v_hold * self.dt * (k - self.k_hold) as f64
        } else {
            self.s_accel(k)
        }
    }

    /// Speed after k ≥ 1 steps.
    #[inline]
    pub(super) fn v(&self, k: usize) -> f64 {
        if k >= self.k_hold {
            self.v_hold
        } else {
            self.v1 + (k - 1) as f64 * self.dv
        }
    }
}
