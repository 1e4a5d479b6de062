//! A lane-following vehicle: path coordinate s, speed v ≥ 0 along its lane, lateral offset d, and
//! a Gaussian velocity disturbance ε ~ N(ε̂, Σ) in the world frame.

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::driver::{Driver, IdmParams};
use super::road::{Lane, Road};
use super::scenario::{EgoConfig, NoiseConfig, VehicleConfig};
use crate::filter::{Agent, Mat2, Route, Vec2};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Vehicle {
    pub lane: Lane,
    pub s: f64,
    pub v: f64,
    pub d: f64,
    /// The human driver (the ego's is a constant one and unused: the filter drives the ego).
    pub driver: Driver,
    /// The driver model's acceleration for the coming step (m/s²; 0 for the ego, whose
    /// acceleration comes from the filter).
    pub acc: f64,
    pub noise_mean: Vec2,
    pub noise_cov: Mat2,
    /// Lower-triangular L with L·Lᵀ = Σ, for sampling.
    noise_chol: Mat2,
}

impl Vehicle {
    /// A human-driven vehicle; `idm`: the scenario's IDM parameters, for a vehicle that has none
    /// of its own.
    pub fn from_config(c: &VehicleConfig, idm: &IdmParams) -> Self {
        Self::build(c.lane, c.s, c.v, c.d, c.driver(idm), &c.noise)
    }

    pub fn ego(c: &EgoConfig) -> Self {
        Self::build(c.lane, c.s, c.v, c.d, Driver::constant(c.v), &c.noise)
    }

    fn build(lane: Lane, s: f64, v: f64, d: f64, driver: Driver, n: &NoiseConfig) -> Self {
        let cov = Mat2::new(n.cov[0][0], n.cov[0][1], n.cov[1][0], n.cov[1][1]);
        Vehicle {
            lane,
            s,
            v,
            d,
            driver,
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

    /// Its predicted route along its lane ([`Road::route`]).
    #[inline]
    pub fn route(&self, road: &Road) -> Route {
        road.route(self.lane, self.s, self.d)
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
    fn one_step_of_the_dynamics_by_hand() {
        use crate::world::road::{Lane, Road};
        use crate::world::scenario::VehicleConfig;
        use rand::SeedableRng;
        // Zero covariance: ε is the mean (0.3, 0.2) exactly, whatever the stream draws.
        let cfg = |lane| VehicleConfig {
            lane,
            s: -10.0,
            v: 20.0,
            d: 0.5,
            noise: NoiseConfig {
                mean: [0.3, 0.2],
                cov: [[0.0, 0.0], [0.0, 0.0]],
            },
            ..VehicleConfig::default()
        };
        let road = Road::new(15.0);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let close = |got: f64, want: f64, what: &str| {
            assert!((got - want).abs() < 1e-12, "{what}: got {got}, want {want}")
        };
        // Main road: t = (1, 0), n = (0, 1). v⁺ = 20 + 2·0.1 = 20.2; s⁺ = −10 + (20.2 + 0.3)·0.1;
        // d⁺ = 0.5 + (0.2 − 0.5/1)·0.1.
        let idm = crate::world::driver::IdmParams::default();
        let mut m = Vehicle::from_config(&cfg(Lane::Main), &idm);
        m.advance(&road, 2.0, 0.1, 0.0, 40.0, 1.0, &mut rng);
        close(m.v, 20.2, "main v");
        close(m.s, -7.95, "main s");
        close(m.d, 0.47, "main d");
        // Ramp before the merge point: t = (cos 15°, sin 15°), n = (−sin 15°, cos 15°); the speed
        // clamped at v_hi = 20.1.
        let (c, sn) = (15f64.to_radians().cos(), 15f64.to_radians().sin());
        let mut r = Vehicle::from_config(&cfg(Lane::Ramp), &idm);
        r.advance(&road, 2.0, 0.1, 0.0, 20.1, 1.0, &mut rng);
        close(r.v, 20.1, "ramp v (clamped)");
        close(r.s, -10.0 + (20.1 + 0.3 * c + 0.2 * sn) * 0.1, "ramp s");
        close(r.d, 0.5 + (-0.3 * sn + 0.2 * c - 0.5) * 0.1, "ramp d");
    }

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
