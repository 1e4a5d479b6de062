//! A lane-following vehicle: path coordinate s, speed v ≥ 0 along its lane, lateral offset d, and
//! a Gaussian velocity disturbance ε ~ N(ε̂, Σ) in the world frame.

use rand::Rng;
use rand_distr::StandardNormal;

use crate::cbf::{Agent, Mat2, Vec2};
use crate::driver::DriverKind;
use crate::road::{Lane, Road};
use crate::scenario::{EgoConfig, NoiseConfig, VehicleConfig};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vehicle {
    pub lane: Lane,
    pub s: f64,
    pub v: f64,
    pub d: f64,
    pub driver: DriverKind,
    pub v_desired: f64,
    /// The driver model's acceleration for the coming step (m/s²; 0 for the ego, whose
    /// acceleration comes from the filter).
    pub acc: f64,
    pub noise_mean: Vec2,
    pub noise_cov: Mat2,
    /// Lower-triangular L with L·Lᵀ = Σ, for sampling.
    noise_chol: Mat2,
}

impl Vehicle {
    pub fn from_config(c: &VehicleConfig) -> Self {
        let v_desired = if c.v_desired > 0.0 { c.v_desired } else { c.v };
        Self::build(c.lane, c.s, c.v, c.d, c.driver, v_desired, &c.noise)
    }

    pub fn ego(c: &EgoConfig) -> Self {
        Self::build(c.lane, c.s, c.v, c.d, DriverKind::Constant, c.v, &c.noise)
    }

    fn build(
        lane: Lane,
        s: f64,
        v: f64,
        d: f64,
        driver: DriverKind,
        v_desired: f64,
        n: &NoiseConfig,
    ) -> Self {
        let cov = Mat2::new(n.cov[0][0], n.cov[0][1], n.cov[1][0], n.cov[1][1]);
        Vehicle {
            lane,
            s,
            v,
            d,
            driver,
            v_desired,
            acc: 0.0,
            noise_mean: Vec2::new(n.mean[0], n.mean[1]),
            noise_cov: cov,
            noise_chol: psd_cholesky(&cov),
        }
    }

    #[inline]
    pub fn position(&self, road: &Road) -> Vec2 {
        road.position(self.lane, self.s, self.d)
    }

    #[inline]
    pub fn tangent(&self, road: &Road) -> Vec2 {
        road.tangent(self.lane, self.s)
    }

    /// The vehicle as the filter sees it. The lateral lane-keeping drift is not part of the model.
    #[inline]
    pub fn agent(&self, road: &Road) -> Agent {
        Agent {
            pos: self.position(road),
            vel: self.tangent(road) * self.v,
            noise_mean: self.noise_mean,
            noise_cov: self.noise_cov,
            acc: Vec2::zeros(),
        }
    }

    /// One step: v⁺ = clamp(v + a·Δt, v_lo, v_hi), ε ~ N(ε̂, Σ), s⁺ = s + (v⁺ + εᵀt)·Δt,
    /// d⁺ = d + (εᵀn)·Δt − (d/τ)·Δt. Always draws two normals, so streams stay aligned.
    #[inline]
    #[allow(clippy::too_many_arguments)] // the step's physical parameters, all scalars
    pub fn advance<R: Rng>(
        &mut self,
        road: &Road,
        a: f64,
        dt: f64,
        v_lo: f64,
        v_hi: f64,
        tau: f64,
        rng: &mut R,
    ) {
        let xi = Vec2::new(rng.sample(StandardNormal), rng.sample(StandardNormal));
        let eps = self.noise_mean + self.noise_chol * xi;
        let (t, n) = (
            road.tangent(self.lane, self.s),
            road.normal(self.lane, self.s),
        );
        self.v = (self.v + a * dt).clamp(v_lo, v_hi);
        self.s += (self.v + eps.dot(&t)) * dt;
        self.d += (eps.dot(&n) - self.d / tau) * dt;
    }
}

/// Cholesky factor of a symmetric PSD 2×2 matrix, tolerating singular ones.
pub fn psd_cholesky(m: &Mat2) -> Mat2 {
    let l11 = m[(0, 0)].max(0.0).sqrt();
    let l21 = if l11 > 0.0 { m[(1, 0)] / l11 } else { 0.0 };
    let l22 = (m[(1, 1)] - l21 * l21).max(0.0).sqrt();
    Mat2::new(l11, 0.0, l21, l22)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_reproduces_psd_matrices() {
        for m in [
            Mat2::new(4.0, 1.0, 1.0, 3.0),
            Mat2::new(0.0, 0.0, 0.0, 2.0),
            Mat2::new(1.0, 1.0, 1.0, 1.0),
            Mat2::zeros(),
        ] {
            let l = psd_cholesky(&m);
            assert!((l * l.transpose() - m).norm() < 1e-12, "{m}");
        }
    }
}
