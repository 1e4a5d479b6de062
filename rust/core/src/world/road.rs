//! Road geometry: the main road along +x (centre line y = 0) and a straight on-ramp joining it at
//! the merge point x = 0 from below at angle θ_r. Ramp vehicles continue on the main road.

use serde::{Deserialize, Serialize};

use crate::filter::{Route, Vec2};

/// Which lane a vehicle follows. Both lanes share the main road for s ≥ 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Lane {
    #[default]
    Main,
    Ramp,
}

/// The geometry of a road with one on-ramp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Road {
    /// Unit tangent of the ramp (cos θ_r, sin θ_r).
    ramp_dir: Vec2,
}

impl Road {
    pub fn new(ramp_angle_deg: f64) -> Self {
        let th = ramp_angle_deg.to_radians();
        Road {
            ramp_dir: Vec2::new(th.cos(), th.sin()),
        }
    }

    /// Unit tangent t(s) of `lane` at path coordinate `s`.
    #[inline]
    pub fn tangent(&self, lane: Lane, s: f64) -> Vec2 {
        match lane {
            Lane::Ramp if s < 0.0 => self.ramp_dir,
            _ => Vec2::x(),
        }
    }

    /// Unit left normal n(s).
    #[inline]
    pub fn normal(&self, lane: Lane, s: f64) -> Vec2 {
        let t = self.tangent(lane, s);
        Vec2::new(-t.y, t.x)
    }

    /// World position c(s) + d·n(s).
    #[inline]
    pub fn position(&self, lane: Lane, s: f64, d: f64) -> Vec2 {
        self.tangent(lane, s) * s + self.normal(lane, s) * d
    }

    /// The predicted route of a vehicle on `lane` at `s` with lateral offset `d`: from its
    /// position along the lane's tangent, a ramp's bending onto the main road (+x) at the merge
    /// point after −s metres.
    pub fn route(&self, lane: Lane, s: f64, d: f64) -> Route {
        let len = if lane == Lane::Ramp && s < 0.0 {
            -s
        } else {
            f64::INFINITY
        };
        Route {
            start: self.position(lane, s, d),
            dir: self.tangent(lane, s),
            len,
            then: Vec2::x(),
        }
    }

    /// Whether a vehicle at `s_j` on `lane_j` is on the path ahead of one on `lane_i`: the same
    /// lane, or already on the shared main-road section.
    #[inline]
    pub fn shares_path(lane_i: Lane, lane_j: Lane, s_j: f64) -> bool {
        lane_i == lane_j || s_j >= 0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_meets_main_road_at_merge_point_from_below() {
        let road = Road::new(30.0);
        let p = road.position(Lane::Ramp, -10.0, 0.0);
        assert!((p.x + 10.0 * 30f64.to_radians().cos()).abs() < 1e-12);
        assert!(p.y < 0.0 && (p.y + 5.0).abs() < 1e-12);
        assert_eq!(road.position(Lane::Ramp, 0.0, 0.0), Vec2::zeros());
        assert_eq!(
            road.position(Lane::Ramp, 12.0, 0.0),
            road.position(Lane::Main, 12.0, 0.0)
        );
        // The left normal of the main road points to +y.
        assert_eq!(road.position(Lane::Main, 3.0, 1.5), Vec2::new(3.0, 1.5));
    }

    #[test]
    fn routes_follow_the_lanes() {
        let road = Road::new(15.0);
        // A ramp vehicle's route passes the lane's points: the merge point after −s metres, then
        // the main road at the same path coordinate.
        let r = road.route(Lane::Ramp, -30.0, 0.0);
        assert_eq!(r.len, 30.0);
        for sigma in [0.0, 12.0, 30.0, 45.0] {
            let want = road.position(Lane::Ramp, -30.0 + sigma, 0.0);
            assert!((r.at(sigma) - want).norm() < 1e-12, "{sigma}");
        }
        // Past the merge point, and on the main road, a route is straight along +x.
        for lane in [Lane::Ramp, Lane::Main] {
            let r = road.route(lane, 5.0, 0.5);
            assert_eq!((r.len, r.dir), (f64::INFINITY, Vec2::x()));
            assert_eq!(r.at(10.0), Vec2::new(15.0, 0.5));
        }
    }
}
