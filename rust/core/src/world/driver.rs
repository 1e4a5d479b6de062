//! Human drivers: `constant` (the paper's u_m = 0), the Intelligent Driver Model, a cooperative
//! IDM driver that yields at the merge, and one that refuses; any of them may have a hard-braking
//! event. Each driver owns its formula and its leader search (highway-env's `IDMVehicle` does the
//! same). What a driver is and what it can do lives here; how it drives among the vehicles
//! ([`Driver::accel`], the leader search) is in `world/traffic.rs`, which reads the vehicles: a
//! vehicle holds its driver, so this file does not import the vehicle.

use serde::{Deserialize, Serialize};

use super::road::Lane;
use crate::filter::AccBounds;

/// The longitudinal model of a human-driven vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum DriverKind {
    /// Zero acceleration: the paper's assumption u_m = 0.
    #[default]
    Constant,
    /// Intelligent Driver Model (Treiber et al. 2000) following the nearest vehicle ahead on its path.
    Idm,
    /// IDM that also yields at the merge: a vehicle on the other lane before the merge point,
    /// projected ahead of it, that reaches the merge point in less than c times its own time is
    /// followed as a leader too (the cooperative IDM of Bouton et al., ITSC 2019, with
    /// cooperation level c ∈ [0, 1]: 0 never yields, 1 yields to whoever arrives first).
    Cooperative,
    /// IDM that refuses to let the ego in: while the ego is on the other lane before the merge
    /// point within [`REFUSE_RANGE`] of it, it speeds up, within its a_max, to its refusing speed,
    /// closing the gap ahead of it.
    Refusing,
}

/// How near (m, projected along the lanes) the ego must be for a refusing driver to close up.
pub const REFUSE_RANGE: f64 = 40.0;

/// IDM parameters (documented defaults are the common highway values).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IdmParams {
    /// Maximum acceleration a (m/s²).
    pub a_max: f64,
    /// Comfortable deceleration b (m/s²).
    pub b_comf: f64,
    /// Time headway T (s).
    pub headway: f64,
    /// Jam distance s0 (m).
    pub s0: f64,
    /// Acceleration exponent δ.
    pub delta: f64,
    /// Hardest braking the model may command (m/s², positive).
    pub b_max: f64,
}

impl Default for IdmParams {
    fn default() -> Self {
        IdmParams {
            a_max: 1.5,
            b_comf: 2.0,
            headway: 1.5,
            s0: 2.0,
            delta: 4.0,
            b_max: 8.0,
        }
    }
}

impl IdmParams {
    /// IDM acceleration at speed `v` with desired speed `v0` and, if any, a leader at bumper gap
    /// `gap` moving at `v_lead`.
    pub fn accel(&self, v: f64, v0: f64, leader: Option<(f64, f64)>) -> f64 {
        let free = 1.0 - (v / v0.max(0.1)).powf(self.delta);
        let interaction = match leader {
            Some((gap, v_lead)) => {
                let s_star = self.s0
                    + (v * self.headway
                        + v * (v - v_lead) / (2.0 * (self.a_max * self.b_comf).sqrt()))
                    .max(0.0);
                (s_star / gap.max(0.1)).powi(2)
            }
            None => 0.0,
        };
        (self.a_max * (free - interaction)).clamp(-self.b_max, self.a_max)
    }
}

/// A hard-braking event: from `start` (s into the episode) for `duration` (s), the driver brakes
/// at `decel` (m/s², positive; at most its b_max), then resumes its model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BrakeEvent {
    pub start: f64,
    pub duration: f64,
    pub decel: f64,
}

impl BrakeEvent {
    #[inline]
    pub(super) fn active(&self, t: f64) -> bool {
        self.start <= t && t < self.start + self.duration
    }
}

/// One human driver: its model and the model's parameters (drawn per vehicle in a randomized
/// scenario).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Driver {
    pub kind: DriverKind,
    pub idm: IdmParams,
    /// The IDM's desired speed v0 (m/s).
    pub v_desired: f64,
    /// [`DriverKind::Cooperative`]: the cooperation level c ∈ [0, 1].
    pub cooperation: f64,
    /// [`DriverKind::Refusing`]: the desired speed while it refuses (m/s).
    pub refuse_speed: f64,
    /// Its hard-braking event, if it has one.
    pub braking: Option<BrakeEvent>,
    /// Whether drivers like it may brake hard at any time (its population has braking events):
    /// what the filter is told, whether or not this one's event has come.
    pub may_brake: bool,
}

impl Driver {
    /// A driver that keeps its speed.
    pub fn constant(v: f64) -> Self {
        Driver {
            kind: DriverKind::Constant,
            idm: IdmParams::default(),
            v_desired: v,
            cooperation: 0.0,
            refuse_speed: v,
            braking: None,
            may_brake: false,
        }
    }

    /// What its model can do at speed `v`, the bounds the simulator gives the filter: the IDM
    /// family brakes at most at b_max and accelerates at most at a_max, up to its desired speed
    /// (its refusing speed for a refusing driver); a constant driver keeps its speed, or may
    /// brake at its b_max if its population has braking events.
    pub fn bounds(&self, v: f64) -> AccBounds {
        let brake = if self.may_brake || self.kind != DriverKind::Constant {
            -self.idm.b_max
        } else {
            0.0
        };
        match self.kind {
            DriverKind::Constant => AccBounds {
                lo: brake,
                hi: 0.0,
                v_max: v,
                reacts: false,
            },
            DriverKind::Idm | DriverKind::Cooperative => AccBounds {
                lo: brake,
                hi: self.idm.a_max,
                v_max: v.max(self.v_desired),
                reacts: true,
            },
            DriverKind::Refusing => AccBounds {
                lo: brake,
                hi: self.idm.a_max,
                v_max: v.max(self.v_desired).max(self.refuse_speed),
                reacts: true,
            },
        }
    }
}

/// Whether `lane` at `s` is the main road (the ramp joins it at s = 0).
#[inline]
pub fn on_main_road(lane: Lane, s: f64) -> bool {
    lane == Lane::Main || s >= 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn idm_free_road_and_following() {
        let p = IdmParams::default();
        assert!((p.accel(0.0, 20.0, None) - p.a_max).abs() < 1e-12);
        assert!(p.accel(20.0, 20.0, None).abs() < 1e-12);
        // Close behind a slower leader: brakes.
        assert!(p.accel(20.0, 20.0, Some((5.0, 10.0))) < -1.0);
        // Far behind: nearly free.
        assert!(p.accel(10.0, 20.0, Some((500.0, 10.0))) > 0.9 * p.a_max * (1.0 - 0.5f64.powi(4)));
    }

    #[test]
    fn a_constant_driver_keeps_its_speed_unless_its_kind_brakes() {
        let mut c = Driver::constant(20.0);
        assert_eq!(
            c.bounds(20.0),
            AccBounds {
                lo: 0.0,
                hi: 0.0,
                v_max: 20.0,
                reacts: false
            }
        );
        c.may_brake = true;
        assert_eq!(c.bounds(20.0).lo, -8.0);
    }
}
