//! How the human drivers drive among the vehicles: a driver's acceleration at a state
//! ([`Driver::accel`]) and the IDM's leader search. What a driver is (its kind, its parameters,
//! its bounds) is in `world/driver.rs`; this file reads the vehicles, which hold their drivers.

use super::driver::{Driver, DriverKind, REFUSE_RANGE};
use super::road::Road;
use super::vehicle::Vehicle;

impl Driver {
    /// Its acceleration at time `t` (s) for vehicle `me`, among `others` (every other vehicle,
    /// the ego included) of which `ego` is the ego, for vehicles of length `length`.
    pub fn accel<'a>(
        &self,
        me: &Vehicle,
        ego: &Vehicle,
        others: impl Iterator<Item = &'a Vehicle> + Clone,
        t: f64,
        length: f64,
    ) -> f64 {
        if let Some(e) = &self.braking {
            if e.active(t) {
                return -e.decel;
            }
        }
        let v0 = self.v_desired;
        match self.kind {
            DriverKind::Constant => 0.0,
            DriverKind::Idm => self.idm.accel(me.v, v0, leader(me, others, length)),
            DriverKind::Cooperative => {
                let mut a = self.idm.accel(me.v, v0, leader(me, others.clone(), length));
                if let Some(own) = time_to_merge(me) {
                    for o in others.filter(|o| merging_ahead(me, o)) {
                        let theirs = time_to_merge(o).unwrap_or(f64::INFINITY);
                        if theirs < self.cooperation * own {
                            let gap = o.s - me.s - length;
                            a = a.min(self.idm.accel(me.v, v0, Some((gap, o.v))));
                        }
                    }
                }
                a
            }
            DriverKind::Refusing => {
                let refusing = time_to_merge(me).is_some()
                    && merging_near(me, ego)
                    && (ego.s - me.s).abs() <= REFUSE_RANGE;
                let v0 = if refusing { self.refuse_speed } else { v0 };
                self.idm.accel(me.v, v0, leader(me, others, length))
            }
        }
    }
}

/// Time for a vehicle to reach the merge point at its speed (None: past it).
fn time_to_merge(v: &Vehicle) -> Option<f64> {
    (v.s < 0.0).then(|| -v.s / v.v.max(0.1))
}

/// Whether `o` is on the other lane than `me`, before the merge point (both lanes measure s from
/// it, so s is also the projection onto `me`'s lane).
fn merging_near(me: &Vehicle, o: &Vehicle) -> bool {
    o.lane != me.lane && o.s < 0.0
}

/// [`merging_near`] and projected ahead of `me`.
fn merging_ahead(me: &Vehicle, o: &Vehicle) -> bool {
    merging_near(me, o) && o.s > me.s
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
    use crate::world::driver::{BrakeEvent, IdmParams};
    use crate::world::road::Lane;
    use crate::world::scenario::VehicleConfig;

    fn at(lane: Lane, s: f64, v: f64, driver: Driver) -> Vehicle {
        let mut veh = Vehicle::from_config(
            &VehicleConfig {
                lane,
                s,
                v,
                ..VehicleConfig::default()
            },
            &IdmParams::default(),
        );
        veh.driver = driver;
        veh
    }

    fn idm(kind: DriverKind, v0: f64) -> Driver {
        Driver {
            kind,
            v_desired: v0,
            cooperation: 1.0,
            refuse_speed: v0 + 6.0,
            ..Driver::constant(v0)
        }
    }

    #[test]
    fn the_leader_is_the_nearest_vehicle_ahead_on_the_path() {
        let c = Driver::constant(0.0);
        let me = at(Lane::Ramp, -30.0, 20.0, c);
        let others = [
            at(Lane::Main, -20.0, 15.0, c), // main road before the merge point: not on the path
            at(Lane::Ramp, -5.0, 18.0, c),  // on the ramp ahead
            at(Lane::Main, 10.0, 25.0, c),  // on the shared main road, farther
            at(Lane::Ramp, -40.0, 30.0, c), // behind
        ];
        assert_eq!(leader(&me, &others, 5.0), Some((20.0, 18.0)));
        assert_eq!(leader(&me, &others[2..], 5.0), Some((35.0, 25.0)));
        assert_eq!(leader(&me, [&others[0], &others[3]], 5.0), None);
    }

    /// A braking event by hand: −6 m/s² from 1.0 s for 1.5 s, then the IDM brings the speed
    /// back towards v0 = 20 m/s. With Δt = 0.1 the speed falls by 0.6 per step for 15 steps.
    #[test]
    fn a_braking_event_brakes_then_resumes() {
        let mut d = idm(DriverKind::Idm, 20.0);
        d.braking = Some(BrakeEvent {
            start: 1.0,
            duration: 1.5,
            decel: 6.0,
        });
        let mut me = at(Lane::Main, -100.0, 20.0, d);
        let ego = at(Lane::Main, -500.0, 20.0, Driver::constant(20.0)); // behind: no leader
        let road = Road::new(15.0);
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let mut speeds = vec![];
        for k in 0..60 {
            let t = k as f64 * 0.1;
            let a = d.accel(&me, &ego, std::iter::once(&ego), t, 5.0);
            if (1.0..2.5).contains(&t) {
                assert_eq!(a, -6.0, "t = {t}");
            } else {
                assert!(a >= 0.0, "t = {t}: {a}");
            }
            me.advance(&road, a, 0.1, 0.0, f64::INFINITY, 1.0, &mut rng);
            speeds.push(me.v);
        }
        // 10 steps at 20, 15 steps down to 11, then up again.
        assert!((speeds[9] - 20.0).abs() < 1e-9);
        assert!((speeds[24] - 11.0).abs() < 1e-9, "{}", speeds[24]);
        assert!(speeds[59] > speeds[30] && speeds[59] < 20.0);
        // Its bounds cover what it did.
        let b = d.bounds(20.0);
        assert_eq!((b.lo, b.hi, b.v_max), (-8.0, 1.5, 20.0));
    }

    /// A cooperative driver on the main road opens a gap for a ramp vehicle that reaches the
    /// merge point first: it brakes as for a leader at the projected gap. With c = 0 it does not.
    #[test]
    fn a_cooperative_driver_yields_to_a_vehicle_arriving_first() {
        let ramp = at(Lane::Ramp, -30.0, 20.0, Driver::constant(20.0)); // 1.5 s to the merge
        let ego = at(Lane::Main, -300.0, 20.0, Driver::constant(20.0)); // behind: no leader
        let others = [ego, ramp];
        let mut coop = idm(DriverKind::Cooperative, 20.0);
        let me = at(Lane::Main, -40.0, 20.0, coop); // 2.0 s to the merge
        let a = coop.accel(&me, &ego, others.iter(), 0.0, 5.0);
        let want = coop.idm.accel(20.0, 20.0, Some((5.0, 20.0)));
        assert!((a - want).abs() < 1e-12 && a < -1.0, "{a} vs {want}");
        // c = 0.5: 1.5 s is not below 0.5 · 2.0 s, it does not yield (free road: 0).
        coop.cooperation = 0.5;
        assert!(coop.accel(&me, &ego, others.iter(), 0.0, 5.0).abs() < 1e-12);
        // A plain IDM driver ignores the ramp vehicle.
        let plain = idm(DriverKind::Idm, 20.0);
        assert!(plain.accel(&me, &ego, others.iter(), 0.0, 5.0).abs() < 1e-12);
        // A vehicle behind it in projection is not yielded to.
        let behind = at(Lane::Ramp, -45.0, 40.0, Driver::constant(40.0));
        coop.cooperation = 1.0;
        assert!(coop.accel(&me, &ego, [ego, behind].iter(), 0.0, 5.0).abs() < 1e-12);
    }

    /// A refusing ramp driver speeds up while the ego is beside it before the merge point, and
    /// drives as a plain IDM driver otherwise.
    #[test]
    fn a_refusing_driver_closes_up_while_the_ego_is_near() {
        let r = idm(DriverKind::Refusing, 20.0);
        let me = at(Lane::Ramp, -50.0, 20.0, r);
        let near = at(Lane::Main, -60.0, 20.0, Driver::constant(20.0));
        let a = r.accel(&me, &near, std::iter::once(&near), 0.0, 5.0);
        assert!(
            (a - r.idm.accel(20.0, 26.0, None)).abs() < 1e-12 && a > 0.5,
            "{a}"
        );
        let far = at(Lane::Main, -150.0, 20.0, Driver::constant(20.0));
        assert!(r.accel(&me, &far, std::iter::once(&far), 0.0, 5.0).abs() < 1e-12);
        // Past the merge point the ego is its leader: a plain IDM driver's following.
        let past = at(Lane::Main, 5.0, 20.0, Driver::constant(20.0));
        let plain = r.idm.accel(20.0, 20.0, Some((50.0, 20.0)));
        assert!((r.accel(&me, &past, std::iter::once(&past), 0.0, 5.0) - plain).abs() < 1e-12);
        let b = r.bounds(20.0);
        assert_eq!((b.lo, b.hi, b.v_max), (-8.0, 1.5, 26.0));
    }
}
