//! Human driver models: `constant` (the paper's u_m = 0) and the Intelligent Driver Model.

use serde::{Deserialize, Serialize};

use super::road::Road;
use super::vehicle::Vehicle;

/// The longitudinal model of a human-driven vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum DriverKind {
    /// Zero acceleration: the paper's assumption u_m = 0.
    #[default]
    Constant,
    /// Intelligent Driver Model (Treiber et al. 2000) following the nearest vehicle ahead on its path.
    Idm,
}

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

/// The IDM's leader of `me`: the nearest of `candidates` ahead of it on its path (the same lane,
/// or already on the shared main road), as (bumper gap, speed) for vehicles of length `length`.
/// Of equally near ones, the first.
pub fn leader<'a>(
    me: &Vehicle,
    candidates: impl IntoIterator<Item = &'a Vehicle>,
    length: f64,
) -> Option<(f64, f64)> {
    candidates
        .into_iter()
        .filter(|o| o.s > me.s && Road::shares_path(me.lane, o.lane, o.s))
        .min_by(|a, b| a.s.total_cmp(&b.s))
        .map(|o| (o.s - me.s - length, o.v))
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
    fn the_leader_is_the_nearest_vehicle_ahead_on_the_path() {
        use crate::world::road::Lane;
        use crate::world::scenario::VehicleConfig;
        let at = |lane, s, v| {
            Vehicle::from_config(&VehicleConfig {
                lane,
                s,
                v,
                ..VehicleConfig::default()
            })
        };
        let me = at(Lane::Ramp, -30.0, 20.0);
        let others = [
            at(Lane::Main, -20.0, 15.0), // main road before the merge point: not on the path
            at(Lane::Ramp, -5.0, 18.0),  // on the ramp ahead
            at(Lane::Main, 10.0, 25.0),  // on the shared main road, farther
            at(Lane::Ramp, -40.0, 30.0), // behind
        ];
        assert_eq!(leader(&me, &others, 5.0), Some((20.0, 18.0)));
        assert_eq!(leader(&me, &others[2..], 5.0), Some((35.0, 25.0)));
        assert_eq!(leader(&me, [&others[0], &others[3]], 5.0), None);
    }
}
