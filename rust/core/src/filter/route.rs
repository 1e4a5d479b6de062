//! Routes: where each vehicle goes from its current position, for rules that look ahead. The
//! simulator fills them from the road (a ramp vehicle's route bends onto the main road at the
//! merge point); the standalone filter has none, and a rule then derives straight lines
//! ([`super::Context::ego_route`], [`super::Context::other_route`]).

use super::cbf::Vec2;

/// A vehicle's predicted route from its current position: along `dir` for `len` metres (∞ for a straight lane), then along `then` (a ramp joining the main road). Points along it by path length σ ≥ 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Route {
    pub start: Vec2,
    pub dir: Vec2,
    pub len: f64,
    pub then: Vec2,
}

impl Route {
    /// A straight route from `start` along the unit direction `dir`.
    pub fn straight(start: Vec2, dir: Vec2) -> Self {
        Route {
            start,
            dir,
            len: f64::INFINITY,
            then: dir,
        }
    }

    /// The point at path length `sigma` along the route (σ < 0 extends the first leg backwards).
    #[inline]
    pub fn at(&self, sigma: f64) -> Vec2 {
        if sigma <= self.len {
            self.start + self.dir * sigma
        } else {
            self.start + self.dir * self.len + self.then * (sigma - self.len)
        }
    }
}

impl Route {
    /// The direction of travel at path length `sigma` (the second leg's at and past the corner).
    #[inline]
    pub fn dir_at(&self, sigma: f64) -> Vec2 {
        if sigma < self.len {
            self.dir
        } else {
            self.then
        }
    }

    /// The point where the second leg starts (+∞ away for a straight route).
    #[inline]
    pub fn corner(&self) -> Vec2 {
        self.start + self.dir * self.len
    }

    /// The squared distance from `p` to the route's points with path length in [`a`, `b`]
    /// (a ≤ b): the nearest point of each leg's part, in closed form.
    #[inline]
    pub fn distance2_to_span(&self, p: Vec2, a: f64, b: f64) -> f64 {
        self.distance2_to_probe(p, &self.span_probe(a, b))
    }

    /// What [`Self::distance2_to_span`] takes from the span alone (each leg's part of it), so that
    /// a check that measures many points against one span computes it once.
    #[inline]
    pub fn span_probe(&self, a: f64, b: f64) -> SpanProbe {
        SpanProbe {
            first: (a <= self.len).then(|| (a, b.min(self.len))),
            second: (b > self.len).then(|| (a.max(self.len) - self.len, b - self.len)),
        }
    }

    /// The squared distance from `p` to the span `probe` of this route ([`Self::span_probe`]).
    #[inline]
    pub fn distance2_to_probe(&self, p: Vec2, probe: &SpanProbe) -> f64 {
        let mut best = f64::INFINITY;
        if let Some((lo, hi)) = probe.first {
            let t = (p - self.start).dot(&self.dir).clamp(lo, hi);
            best = (p - self.start - self.dir * t).norm_squared();
        }
        if let Some((lo, hi)) = probe.second {
            let c = self.corner();
            let t = (p - c).dot(&self.then).clamp(lo, hi);
            best = best.min((p - c - self.then * t).norm_squared());
        }
        best
    }

    /// The point at path length `q` as a base and an offset from it, such that
    /// `((p - base) - off).norm_squared()` is `distance2_to_span(p, q, q)` to the last bit (the
    /// same operations, for a finite `p`): for a check that measures many points against one.
    #[inline]
    pub fn point_probe(&self, q: f64) -> (Vec2, Vec2) {
        if q <= self.len {
            (self.start, self.dir * q)
        } else {
            (self.corner(), self.then * (q - self.len))
        }
    }
}

/// A span of a route as each leg holds it ([`Route::span_probe`]): the path lengths along the
/// first leg, and along the second from its corner (None: the span misses that leg).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpanProbe {
    first: Option<(f64, f64)>,
    second: Option<(f64, f64)>,
}

/// Routes of the ego and of each other vehicle (same order as `FilterInput::others`).
#[derive(Debug, Clone, Copy)]
pub struct Routes<'a> {
    pub ego: Route,
    pub others: &'a [Route],
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Vec2, b: Vec2) {
        assert!((a - b).norm() < 1e-12, "{a} vs {b}");
    }

    /// 20 m up a 30° ramp to the merge point at the origin, then along +x; and the ramp's
    /// direction.
    fn ramp_30() -> (Route, Vec2) {
        let th = 30f64.to_radians();
        let dir = Vec2::new(th.cos(), th.sin());
        let r = Route {
            start: -dir * 20.0,
            dir,
            len: 20.0,
            then: Vec2::x(),
        };
        (r, dir)
    }

    #[test]
    fn a_straight_route_is_a_line() {
        let r = Route::straight(Vec2::new(1.0, 2.0), Vec2::new(0.6, 0.8));
        close(r.at(0.0), Vec2::new(1.0, 2.0));
        close(r.at(10.0), Vec2::new(7.0, 10.0));
        close(r.at(1e6), Vec2::new(1.0 + 6e5, 2.0 + 8e5));
        assert_eq!(r.len, f64::INFINITY);
    }

    #[test]
    fn a_ramp_route_bends_onto_the_main_road() {
        let (r, dir) = ramp_30();
        close(r.at(0.0), -dir * 20.0);
        close(r.at(5.0), -dir * 15.0);
        close(r.at(20.0), Vec2::zeros());
        close(r.at(27.5), Vec2::new(7.5, 0.0));
        // Path length is preserved on both legs: the point moves by σ in total.
        let (a, b) = (r.at(12.0), r.at(20.0));
        assert!(((b - a).norm() - 8.0).abs() < 1e-12);
        // Continuous at the bend.
        assert!((r.at(20.0 - 1e-9) - r.at(20.0 + 1e-9)).norm() < 3e-9);
    }

    /// The closed form against the nearest of 20,001 points of the span.
    #[test]
    fn distance_to_a_span_is_the_nearest_point_of_it() {
        let (r, _) = ramp_30();
        let spans = [
            (0.0, 5.0),
            (3.0, 20.0),
            (15.0, 35.0),
            (20.0, 40.0),
            (25.0, 26.0),
            (7.0, 7.0),
        ];
        let points = [
            Vec2::new(0.0, 0.0),
            Vec2::new(-5.0, 3.0),
            Vec2::new(10.0, -4.0),
            Vec2::new(-30.0, -20.0),
            Vec2::new(30.0, 8.0),
        ];
        for (a, b) in spans {
            for p in points {
                let n = 20_000;
                let grid = (0..=n)
                    .map(|j| (r.at(a + (b - a) * j as f64 / n as f64) - p).norm_squared())
                    .fold(f64::INFINITY, f64::min);
                let got = r.distance2_to_span(p, a, b);
                assert!(got <= grid + 1e-9, "{a}..{b} {p}: {got} above {grid}");
                assert!(
                    got.sqrt() >= grid.sqrt() - (b - a) / n as f64 - 1e-9,
                    "{a}..{b} {p}"
                );
            }
        }
        // A straight route: the distance to a point of it.
        let s = Route::straight(Vec2::zeros(), Vec2::x());
        assert!((s.distance2_to_span(Vec2::new(3.0, 4.0), 0.0, 0.0) - 25.0).abs() < 1e-12);
        assert!((s.distance2_to_span(Vec2::new(3.0, 4.0), 1.0, 10.0) - 16.0).abs() < 1e-12);
    }

    /// The contingency's cached probes must give the distance to the bit (the bisection's
    /// answers, and so every `backup` decision, depend on it).
    #[test]
    fn a_point_probe_gives_distance2_to_span_to_the_bit() {
        let (ramp, _) = ramp_30();
        let straight = Route::straight(Vec2::new(-3.0, 1.5), Vec2::x());
        for r in [ramp, straight] {
            for i in 0..400 {
                let q = -5.0 + 0.137 * i as f64;
                let p = Vec2::new(-25.0 + 0.31 * i as f64, 7.0 - 0.043 * i as f64);
                let (base, off) = r.point_probe(q);
                let want = r.distance2_to_span(p, q, q);
                let got = (p - base - off).norm_squared();
                assert_eq!(got.to_bits(), want.to_bits(), "q {q} p {p}");
            }
        }
    }

    #[test]
    fn a_route_of_length_zero_starts_on_its_second_leg() {
        let r = Route {
            start: Vec2::new(3.0, 0.0),
            dir: Vec2::new(0.0, 1.0),
            len: 0.0,
            then: Vec2::x(),
        };
        close(r.at(0.0), Vec2::new(3.0, 0.0));
        close(r.at(2.0), Vec2::new(5.0, 0.0));
    }
}
