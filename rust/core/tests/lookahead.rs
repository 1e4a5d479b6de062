//! The look-ahead of mode `backup` (docs/design.md, "Look-ahead"): the plan check against a
//! brute-force rollout, the closed-form tail against a fine grid, one interval of valid first
//! actions per backup, recursive feasibility without noise, the noise margin by Monte Carlo, and
//! a hand-built squeeze.

use proptest::prelude::*;
use safemerge_core::filter::lookahead::*;
use safemerge_core::{Route, Vec2};

const DT: f64 = 0.1;
const WINDOW: usize = 150;

fn lim() -> Limits {
    Limits {
        dt: DT,
        u_min: -5.0,
        u_max: 3.0,
        v_min: 0.0,
        v_max: 40.0,
    }
}
fn chk() -> Check {
    Check {
        limits: lim(),
        r_safe: 8.0,
        margin: 0.3,
    }
}

/// A tiny noise-free copy of the simulator's geometry: main road along +x, ramp from below at 15°.
#[derive(Clone, Copy, Debug)]
struct Car {
    ramp: bool,
    s: f64,
    v: f64,
}

fn ramp_dir() -> Vec2 {
    let th = 15f64.to_radians();
    Vec2::new(th.cos(), th.sin())
}
fn pos(c: &Car) -> Vec2 {
    if c.ramp && c.s < 0.0 {
        ramp_dir() * c.s
    } else {
        Vec2::new(c.s, 0.0)
    }
}
fn route(c: &Car) -> Route {
    if c.ramp && c.s < 0.0 {
        Route {
            start: pos(c),
            dir: ramp_dir(),
            len: -c.s,
            then: Vec2::x(),
        }
    } else {
        Route::straight(pos(c), Vec2::x())
    }
}
const RESPONSE: Response = Response {
    steps: 10,
    brake: 4.0,
};

/// The prediction of `others` seen from `ego`, each with its bounds.
fn tracks_with(ego: &Car, others: &[Car], bounds: &[AccBounds], spread: f64) -> Prediction {
    let re = route(ego);
    let mut p = Prediction::default();
    p.tracks = others
        .iter()
        .zip(bounds)
        .map(|(c, b)| {
            let r = route(c);
            Track::new(r, c.v, *b, role(&re, &r), spread, 0.0, &RESPONSE)
        })
        .collect();
    p
}
/// The prediction of vehicles that keep their speed.
fn tracks(ego: &Car, others: &[Car], spread: f64) -> Prediction {
    tracks_with(
        ego,
        others,
        &vec![AccBounds::CONSTANT; others.len()],
        spread,
    )
}
fn scene<'a>(ego: &Car, p: &'a mut Prediction) -> Scene<'a> {
    p.scene(route(ego), ego.v, Ids::Index, DT)
}
/// One noise-free step of the simulator: the ego with `u`, the others at constant speed.
fn step(ego: &mut Car, others: &mut [Car], u: f64) {
    let l = lim();
    ego.v = (ego.v + u * DT).clamp(l.v_min.min(ego.v), l.v_max.max(ego.v));
    ego.s += ego.v * DT;
    for c in others {
        c.s += c.v * DT;
    }
}

#[test]
fn route_turns_at_its_corner() {
    let c = Car {
        ramp: true,
        s: -10.0,
        v: 20.0,
    };
    let r = route(&c);
    assert!((r.at(10.0) - Vec2::zeros()).norm() < 1e-12);
    assert!((r.at(13.0) - Vec2::new(3.0, 0.0)).norm() < 1e-12);
    assert!((r.at(4.0) - ramp_dir() * -6.0).norm() < 1e-12);
}

/// Brute force of the definition for others that keep their speed: every step sampled, the tail
/// on a fine grid.
fn brute(chk: &Check, sc: &Scene<'_>, u: f64, target: f64, window: usize, sub: usize) -> f64 {
    let l = chk.limits;
    let (mut v, mut s) = (sc.v, 0.0);
    let mut sm: Vec<f64> = vec![0.0; sc.others.len()];
    let vm: Vec<f64> = sc.others.iter().map(|t| t.v).collect();
    let mut clearance = f64::INFINITY;
    let mut steady_at = None;
    let mut a = u;
    for k in 1..=window {
        v = (v + a * l.dt).clamp(l.v_min.min(v), l.v_max.max(v));
        s += v * l.dt;
        for m in 0..sc.others.len() {
            sm[m] += vm[m] * l.dt;
        }
        if steady_at.is_none() {
            for (m, t) in sc.others.iter().enumerate() {
                let d = (sc.ego.at(s) - t.route.at(sm[m])).norm();
                clearance =
                    clearance.min(d - chk.r_safe - chk.margin - t.spread * (k as f64).sqrt());
            }
        }
        a = ((target - v) / l.dt).clamp(l.bounds(v).0, l.bounds(v).1);
        if steady_at.is_none() && k < window && ((v - target).abs() <= 1e-9 || a == 0.0) {
            steady_at = Some((k, s, v, sm.clone(), vm.clone()));
        }
    }
    if let Some((k, s0, v0, sm0, vm0)) = steady_at {
        let n = (window - k) * sub;
        for j in 0..=n {
            let t = j as f64 * l.dt / sub as f64;
            for (m, tr) in sc.others.iter().enumerate() {
                let d = (sc.ego.at(s0 + v0 * t) - tr.route.at(sm0[m] + vm0[m] * t)).norm();
                let c = chk.margin + tr.spread * (window as f64).sqrt();
                clearance = clearance.min(d - chk.r_safe - c);
            }
        }
    }
    clearance
}

/// One plan (first action at `frac` of the bounds, the backup `which`) checked against the
/// brute force, the others keeping their speed.
fn check_against_brute_force(
    ego: &Car,
    others: &[Car],
    frac: f64,
    which: usize,
    window: usize,
) -> Result<(), TestCaseError> {
    let mut tr = tracks(ego, others, 0.05);
    let sc = scene(ego, &mut tr);
    let l = lim();
    let (lo, hi) = l.bounds(ego.v);
    let u = lo + frac * (hi - lo);
    let target = match which {
        0 => l.v_min,
        1 => l.v_max,
        k => others[(k - 2) % others.len()].v,
    };
    let mut scratch = Scratch::default();
    let got = check_plan(&chk(), &sc, u, target, Window::fresh(window), &mut scratch);
    let clearance = brute(&chk(), &sc, u, target, window, 50);
    // The grid samples the tail every 2 ms: relative speed ≤ 75 m/s moves 0.075 m between samples.
    if got.valid {
        prop_assert!(
            clearance >= -1e-9,
            "check says valid, brute force clearance {clearance}"
        );
    } else {
        prop_assert!(
            clearance < 0.08,
            "check says invalid, brute force clearance {clearance}"
        );
    }
    Ok(())
}

fn car() -> impl Strategy<Value = Car> {
    (any::<bool>(), -120.0..60.0f64, 0.0..35.0f64).prop_map(|(ramp, s, v)| Car { ramp, s, v })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn tail_minimum_matches_a_fine_grid(a in car(), b in car(), dur in 0.1..20.0f64) {
        let (ra, rb) = (route(&a), route(&b));
        let got = tail_min_distance(&ra, 0.0, a.v, &rb, 0.0, b.v, dur);
        let n = 20_000;
        let grid = (0..=n).map(|j| {
            let t = dur * j as f64 / n as f64;
            (ra.at(a.v * t) - rb.at(b.v * t)).norm()
        }).fold(f64::INFINITY, f64::min);
        // The closed form is the exact minimum: never above the grid, and the grid's spacing
        // (relative speed ≤ 70 m/s) bounds how far below it can be.
        prop_assert!(got <= grid + 1e-9, "closed form {got} above grid {grid}");
        prop_assert!(got >= grid - 70.0 * dur / n as f64, "closed form {got} far below grid {grid}");
    }

    #[test]
    fn plan_check_matches_brute_force(ego in car(), others in prop::collection::vec(car(), 1..4),
                                      frac in 0.0..1.0f64, which in 0usize..6, window in 1usize..150) {
        check_against_brute_force(&ego, &others, frac, which, window)?;
    }

    /// The bisection relies on it: for each backup, the first actions after which it is valid
    /// form one interval.
    #[test]
    fn valid_first_actions_form_one_interval(ego in car(), others in prop::collection::vec(car(), 1..4),
                                             which in 0usize..6) {
        let mut tr = tracks(&ego, &others, 0.05);
        let sc = scene(&ego, &mut tr);
        let l = lim();
        let (lo, hi) = l.bounds(ego.v);
        let target = match which { 0 => l.v_min, 1 => l.v_max, k => others[(k - 2) % others.len()].v };
        let mut scratch = Scratch::default();
        let n = 400;
        let valid: Vec<bool> = (0..=n).map(|j| {
            let u = lo + (hi - lo) * j as f64 / n as f64;
            check_plan(&chk(), &sc, u, target, Window::fresh(80), &mut scratch).valid
        }).collect();
        let runs_of_valid = valid.windows(2).filter(|w| !w[0] && w[1]).count() + usize::from(valid[0]);
        prop_assert!(runs_of_valid <= 1, "valid set {}",
            valid.iter().map(|&b| if b { '1' } else { '0' }).collect::<String>());
    }
}

/// A squeeze: a slower lead ahead, a faster ramp vehicle from behind. Going on at speed or
/// following either is not a way out; braking early to let the ramp vehicle in is.
#[test]
fn squeeze_keeps_the_stop_backup_until_it_is_needed() {
    let ego = Car {
        ramp: false,
        s: -70.0,
        v: 22.0,
    };
    let others = [
        Car {
            ramp: false,
            s: -30.0,
            v: 18.0,
        },
        Car {
            ramp: true,
            s: -85.0,
            v: 25.0,
        },
    ];
    let mut tr = tracks(&ego, &others, 0.05);
    let sc = scene(&ego, &mut tr);
    let mut scratch = Scratch::default();
    let c = chk();
    let valid = |target: f64, s: &mut Scratch| {
        check_plan(
            &c,
            &sc,
            lim().toward(ego.v, target),
            target,
            Window::fresh(80),
            s,
        )
        .valid
    };
    assert!(!valid(40.0, &mut scratch), "fastest drives into the lead");
    assert!(
        valid(0.0, &mut scratch),
        "stopping early lets the ramp vehicle in"
    );
    assert!(backup_exists(&c, &sc, 80, &mut scratch));
    // Full throttle now and every step: the look-ahead overrides it before the way out is gone.
    let (mut e, mut o) = (ego, others);
    let mut la = Lookahead::default();
    let mut min_d = f64::INFINITY;
    for _ in 0..200 {
        let mut tr = tracks(&e, &o, 0.05);
        let d = la.decide(
            &c,
            &scene(&e, &mut tr),
            lim().bounds(e.v).1,
            80,
            &mut Work::default(),
        );
        assert!(d.valid);
        step(&mut e, &mut o, d.u);
        for m in &o {
            min_d = min_d.min((pos(&e) - pos(m)).norm());
        }
    }
    assert!(min_d >= 8.0, "min distance {min_d}");
}

/// Random merges around the ego: ramp vehicles and a lead close enough to interact.
fn random_world(rng: &mut impl rand::Rng) -> (Car, Vec<Car>) {
    let ego = Car {
        ramp: false,
        s: rng.random_range(-90.0..-30.0),
        v: rng.random_range(12.0..28.0),
    };
    let n = rng.random_range(1..=3);
    let mut others = Vec::new();
    let mut s = rng.random_range(-90.0..-20.0);
    for _ in 0..n {
        others.push(Car {
            ramp: true,
            s,
            v: rng.random_range(14.0..28.0),
        });
        s -= rng.random_range(12.0..40.0);
    }
    if rng.random_bool(0.5) {
        others.push(Car {
            ramp: false,
            s: ego.s + rng.random_range(20.0..60.0),
            v: rng.random_range(12.0..26.0),
        });
    }
    (ego, others)
}

/// Noise-free, once a backup is valid the filter always keeps one, whatever the first stage
/// proposes (random actions in the bounds, and full throttle or full braking for a while).
#[test]
fn recursively_feasible_without_noise() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let c = chk();
    let (mut episodes, mut rejected, mut followed_anchor) = (0, 0, 0);
    // One set of buffers for every decision of every episode, as a batch's thread shares them.
    let mut work = Work::default();
    for _ in 0..3000 {
        let (mut ego, mut others) = random_world(&mut rng);
        let mut la = Lookahead::default();
        let mut had_backup = false;
        let style = rng.random_range(0..3);
        // A window's worth of steps: a plan is promised for that long after its last fresh check
        // (beyond it, two humans that never react, one faster behind and one slower ahead,
        // squeeze any controller).
        for _ in 0..WINDOW {
            let mut tr = tracks(&ego, &others, 0.05);
            let sc = scene(&ego, &mut tr);
            let (lo, hi) = c.limits.bounds(ego.v);
            let u0 = match style {
                0 => rng.random_range(lo..=hi),
                1 => hi,
                _ => lo,
            };
            let d = la.decide(&c, &sc, u0, WINDOW, &mut work);
            if had_backup {
                assert!(d.valid, "lost the backup at {ego:?} {others:?}: {d:?}");
            }
            had_backup |= d.valid;
            rejected += usize::from(d.valid && !d.accepted);
            followed_anchor += usize::from(d.valid && !d.accepted && d.u != u0);
            assert!(d.u >= lo - 1e-12 && d.u <= hi + 1e-12);
            step(&mut ego, &mut others, d.u);
        }
        episodes += usize::from(had_backup);
    }
    // The test means something only if the look-ahead had to override the proposals often.
    assert!(
        episodes > 2500 && rejected > 1000 && followed_anchor > 1000,
        "{episodes} {rejected} {followed_anchor}"
    );
}

/// The margin's noise part: after k steps, the distance of a pair falls more than
/// z·Δt·√(k·λ_max(S)) below its noise-free prediction with probability at most 1 − η.
#[test]
fn noise_margin_holds_with_probability_eta() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let eta: f64 = 0.99;
    let z = 2.326_347_874_040_841; // Φ⁻¹(0.99)
                                   // Ego noise 0.01·I, the other's anisotropic and correlated.
    let s = nalgebra::Matrix2::new(0.01 + 0.09, 0.03, 0.03, 0.01 + 0.04);
    let l = nalgebra::Cholesky::new(s).unwrap().l();
    let g = spread(z, DT, &s);
    let (trials, steps) = (100_000, 60);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut below = vec![0usize; steps + 1];
    let mut ever = 0usize;
    for _ in 0..trials {
        // The ego overtakes a vehicle on a parallel line 9 m away: the line of centres turns.
        let mut delta = Vec2::zeros();
        let mut any = false;
        for (k, count) in below.iter_mut().enumerate().skip(1) {
            let xi = Vec2::new(
                StandardNormal.sample(&mut rng),
                StandardNormal.sample(&mut rng),
            );
            delta += l * xi * DT;
            let t = k as f64 * DT;
            let mean = Vec2::new(-6.0 + 4.0 * t, 9.0);
            let fell = mean.norm() - (mean + delta).norm();
            if fell > g * (k as f64).sqrt() {
                *count += 1;
                any = true;
            }
        }
        ever += usize::from(any);
    }
    let p = 1.0 - eta;
    let sigma = (p * (1.0 - p) / trials as f64).sqrt();
    let mut worst = 0.0f64;
    for (k, &n) in below.iter().enumerate().skip(1) {
        let f = n as f64 / trials as f64;
        assert!(f <= p + 4.0 * sigma, "step {k}: {f} above 1 - eta");
        worst = worst.max(f);
    }
    // Not vacuous: where the line of centres turns through S's major axis (about t = 5.3 s) the
    // bound is nearly tight.
    assert!(worst >= 0.7 * p, "at most {worst}: the margin is loose");
    // Over the whole window the union bound allows 60 %; the walk's steps are correlated, so
    // far fewer trials ever go below (reported, not asserted beyond the union bound).
    let f_ever = ever as f64 / trials as f64;
    assert!(f_ever <= steps as f64 * p);
    eprintln!("fell below the margin at some step: {f_ever}");
}

/// The same squeeze in the simulator, through the filter: the one-step CBF holds both constraints
/// until no action is left and collides; the look-ahead brakes in time and lets the ramp vehicle in.
#[test]
fn a_squeeze_adaptive_loses_and_backup_survives() {
    use safemerge_core::{FilterMode, Scenario, Simulator};
    let toml = r#"
        steps = 300
        [ego]
        s = -70.0
        v = 22.0
        noise = { cov = [[0.0, 0.0], [0.0, 0.0]] }
        [[vehicles]]
        lane = "main"
        s = -30.0
        v = 18.0
        noise = { cov = [[0.0, 0.0], [0.0, 0.0]] }
        [[vehicles]]
        lane = "ramp"
        s = -85.0
        v = 25.0
        noise = { cov = [[0.0, 0.0], [0.0, 0.0]] }
    "#;
    let run = |mode: FilterMode, u_nominal: f64| {
        let mut scn = Scenario::from_toml(toml).unwrap();
        scn.filter.mode = mode;
        let mut sim = Simulator::new(scn, 0).unwrap();
        let (mut min_d, mut collided) = (f64::INFINITY, false);
        for _ in 0..300 {
            let rec = sim.step(u_nominal, None).unwrap();
            min_d = min_d.min(rec.min_distance);
            collided |= rec.collision;
            if rec.collision || rec.ego_s >= sim.scenario().road.merge_end {
                break;
            }
        }
        (min_d, collided)
    };
    for u_nominal in [0.0, 3.0] {
        let (d_adaptive, c_adaptive) = run(FilterMode::Adaptive, u_nominal);
        let (d_backup, c_backup) = run(FilterMode::Backup, u_nominal);
        assert!(
            c_adaptive,
            "ū = {u_nominal}: adaptive should lose this squeeze ({d_adaptive})"
        );
        assert!(
            !c_backup && d_backup >= 8.0,
            "ū = {u_nominal}: backup {d_backup}"
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 600, ..ProptestConfig::default() })]

    /// The closed-form minimum distance to a moving span against a fine grid.
    #[test]
    fn span_tail_minimum_matches_a_fine_grid(e in car(), m in car(), dv_lo in 0.0..20.0f64, dv_hi in 0.0..10.0f64,
                                             width in 0.0..40.0f64, dur in 0.1..15.0f64) {
        let (re, rm) = (route(&e), route(&m));
        // The span's ends: low at speed m.v − dv_lo (≥ 0), high from `width` ahead at m.v + dv_hi.
        let (va, vb) = ((m.v - dv_lo).max(0.0), m.v + dv_hi);
        let got = tail_min_span_distance(&re, (0.0, e.v), &rm, (0.0, va), (width, vb), dur);
        let n = 4000;
        let grid = (0..=n).map(|j| {
            let t = dur * j as f64 / n as f64;
            rm.distance2_to_span(re.at(e.v * t), va * t, width + vb * t).sqrt()
        }).fold(f64::INFINITY, f64::min);
        // Exact: never above the grid, and at most the grid's spacing below it.
        prop_assert!(got <= grid + 1e-7, "closed form {got} above grid {grid}");
        prop_assert!(got >= grid - 80.0 * dur / n as f64 - 1e-7, "closed form {got} far below grid {grid}");
    }
}

/// The ego's path length after each step of the plan "u, then `target` as fast as the bounds
/// allow", stepped as the simulator steps it.
fn ego_steps(v0: f64, u: f64, target: f64, n: usize) -> Vec<f64> {
    let l = lim();
    let (mut v, mut s, mut a) = (v0, 0.0, u);
    let mut out = vec![0.0];
    for _ in 0..n {
        v = (v + a * l.dt).clamp(l.v_min.min(v), l.v_max.max(v));
        s += v * l.dt;
        out.push(s);
        a = ((target - v) / l.dt).clamp(l.bounds(v).0, l.bounds(v).1);
    }
    out
}

/// Another vehicle's path length after each step under the accelerations `acc(k)` (its speed
/// within [0, cap]).
fn other_steps(v0: f64, cap: f64, n: usize, mut acc: impl FnMut(usize, f64) -> f64) -> Vec<f64> {
    let (mut v, mut s) = (v0, 0.0);
    let mut out = vec![0.0];
    for k in 0..n {
        v = (v + acc(k, v) * DT).clamp(0.0, cap.max(v0));
        s += v * DT;
        out.push(s);
    }
    out
}

fn bounds_strategy() -> impl Strategy<Value = AccBounds> {
    (-8.0..0.0f64, 0.0..2.5f64, 0.0..8.0f64, any::<bool>()).prop_map(|(lo, hi, extra, reacts)| {
        AccBounds {
            lo,
            hi,
            v_max: 15.0 + extra * 3.0,
            reacts,
        }
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    /// The plan check against rollouts of the others under random acceleration profiles within
    /// what the prediction assumes of each ([`Track::span`]): a vehicle not on the ego's path
    /// accelerates anywhere in [0, a_hi] up to its cap (it is checked from its speed up to its
    /// highest profile); one behind that responds accelerates at most a_hi within the response
    /// time, then brakes at least as it owes; one ahead keeps its speed (its braking is the
    /// contingency's, tested below). A valid plan keeps every rollout clear at every step; an
    /// invalid one is violated by some rollout of a grid, up to the slack of the continuous-time
    /// tail (half the largest relative speed times Δt, and its window-end margin).
    #[test]
    fn plan_check_agrees_with_rollouts_within_the_bounds(
        ego in car(), others in prop::collection::vec((car(), bounds_strategy()), 1..4),
        frac in 0.0..1.0f64, which in 0usize..5, seed in any::<u64>(),
    ) {
        use rand::{Rng, SeedableRng};
        let cars: Vec<Car> = others.iter().map(|(c, _)| *c).collect();
        let bounds: Vec<AccBounds> = others.iter().map(|(_, b)| *b).collect();
        let mut pred = tracks_with(&ego, &cars, &bounds, 0.05);
        let tracks = pred.tracks.clone();
        let sc = scene(&ego, &mut pred);
        let l = lim();
        let (lo, hi) = l.bounds(ego.v);
        let u = lo + frac * (hi - lo);
        let target = match which { 0 => l.v_min, 1 => l.v_max, k => cars[(k - 2) % cars.len()].v };
        let n = 80;
        let got = check_plan(&chk(), &sc, u, target, Window::fresh(n), &mut Scratch::default());
        let es = ego_steps(ego.v, u, target, n);
        let re = route(&ego);
        let c = chk();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        // The smallest clearance over the steps of one rollout of vehicle m.
        let clearance = |m: usize, os: &[f64]| {
            let t = &tracks[m];
            (1..=n).map(|k| {
                let d = (re.at(es[k]) - t.route.at(os[k])).norm();
                d - c.r_safe - c.margin - t.spread * (k as f64).sqrt()
            }).fold(f64::INFINITY, f64::min)
        };
        let mut worst = f64::INFINITY;
        let mut rel_max: f64 = 0.0;
        for (m, t) in tracks.iter().enumerate() {
            let b = t.bounds;
            let cap = b.v_max;
            rel_max = rel_max.max(40.0 + cap.max(t.v));
            let mut rollouts: Vec<Vec<f64>> = Vec::new();
            match (t.role, t.responds()) {
                (Role::Behind, true) => {
                    // Within the response time at most a_hi; then at most the braking owed.
                    let owed = b.hi.min(b.lo.max(-RESPONSE.brake));
                    for j in 0..6 {
                        rollouts.push(other_steps(t.v, cap, n, |k, _| {
                            let top = if k < RESPONSE.steps { b.hi } else { owed };
                            if j == 0 { top } else { rng.random_range(b.lo..=top.max(b.lo)) }
                        }));
                    }
                }
                (Role::Merging { .. }, _) | (Role::Behind, false) => {
                    let top = if t.is_constant() { 0.0 } else { b.hi.max(0.0) };
                    for j in 0..=20 {
                        let a = top * j as f64 / 20.0;
                        rollouts.push(other_steps(t.v, cap, n, |_, _| a));
                    }
                    for _ in 0..6 {
                        rollouts.push(other_steps(t.v, cap, n, |_, _| rng.random_range(0.0..=top.max(1e-12))));
                    }
                }
                (Role::Ahead, _) => rollouts.push(other_steps(t.v, cap, n, |_, _| 0.0)),
            }
            for os in &rollouts {
                worst = worst.min(clearance(m, os));
            }
        }
        if got.valid {
            prop_assert!(worst >= -1e-9, "valid, but a rollout comes {worst} m too close");
        } else {
            let slack = 0.5 * rel_max * DT + 0.05 * (n as f64).sqrt() + 0.1;
            prop_assert!(worst < slack, "invalid, but every rollout keeps {worst} m");
        }
    }

    /// The contingency against rollouts of a braking leader: when it can be kept, after the
    /// first action at its bound and braking from the next step, the ego stays clear (less the
    /// credit for how far ahead) of the leader under any braking within its bounds.
    #[test]
    fn the_contingency_holds_against_any_braking_within_the_bounds(
        gap in 8.0..60.0f64, v_e in 5.0..30.0f64, v_m in 0.0..30.0f64, lo_m in -8.0..-0.5f64,
        seed in any::<u64>(),
    ) {
        use rand::{Rng, SeedableRng};
        let ego = Car { ramp: false, s: -80.0, v: v_e };
        let lead = Car { ramp: false, s: -80.0 + gap, v: v_m };
        let mut pred = tracks_with(&ego, &[lead], &[AccBounds::new(lo_m, 0.0)], 0.0);
        let sc = scene(&ego, &mut pred);
        prop_assert_eq!(sc.leaders.len(), 1);
        let l = lim();
        let (lo, hi) = l.bounds(ego.v);
        let n = 120;
        let (cap, kept) = contingency_bound(&chk(), &sc, lo, hi, n);
        prop_assert!((lo..=hi).contains(&cap));
        if !kept {
            prop_assert_eq!(cap, lo);
            return Ok(());
        }
        let c = chk();
        // The smallest clearance (less the credit) of the ego braking from the next step after
        // `u`, behind the leader under the braking `acc`.
        let clearance = |u: f64, acc: &mut dyn FnMut() -> f64| {
            let es = ego_steps(ego.v, u, l.v_min, n);
            let os = other_steps(v_m, f64::INFINITY, n, |_, _| acc());
            (1..=n)
                .map(|k| {
                    // The credit: 1 m per second ahead, at most 3 m (contingency.rs).
                    let need = c.r_safe + c.margin - (1.0 * k as f64 * DT).min(3.0);
                    let d = gap + os[k] - es[k];
                    if need > 0.0 { d - need } else { f64::INFINITY }
                })
                .fold(f64::INFINITY, f64::min)
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        for j in 0..8 {
            let mut acc = || if j == 0 { lo_m } else { rng.random_range(lo_m..=0.0) };
            let worst = clearance(cap, &mut acc);
            prop_assert!(worst >= -1e-9, "{worst} m too close behind a leader braking (rollout {j})");
        }
        // The one-check test the decision runs first agrees with the bound: every action up to
        // it keeps the contingency, and none beyond it (past the bisection's tolerance) does.
        for j in 0..=10 {
            let u = lo + (cap - lo) * j as f64 / 10.0;
            prop_assert!(contingency_holds(&c, &sc, u, n), "{u} <= cap {cap} breaks it");
        }
        if cap < hi - 2e-3 {
            prop_assert!(!contingency_holds(&c, &sc, cap + 2e-3, n), "cap {cap} is not the largest");
        }
        // The bound is the largest such action: a little more, and the hardest braking gets the
        // ego too close.
        if cap < hi - 0.01 {
            let worst = clearance(cap + 0.01, &mut || lo_m);
            prop_assert!(worst < 0.01, "{} m/s² more still keeps {worst} m", 0.01);
        }
    }

    /// The bound keeps what earlier checks of the bisection showed (contingency.rs, `Known`):
    /// its answer must be, to the bit, that of a plain bisection over single checks, on the
    /// main road and for a ramp vehicle that joins ahead, with and without noise.
    #[test]
    fn the_contingency_bound_is_a_plain_bisection_over_single_checks(
        gap in 3.0..70.0f64, v_e in 0.0..35.0f64, v_m in 0.0..30.0f64, lo_m in -9.0..-0.5f64,
        ramp in any::<bool>(), spread in prop_oneof![Just(0.0), 0.0..0.3f64],
    ) {
        let ego = Car { ramp: false, s: -80.0, v: v_e };
        let lead = if ramp {
            Car { ramp: true, s: -30.0 + 0.5 * gap, v: v_m }
        } else {
            Car { ramp: false, s: -80.0 + gap, v: v_m }
        };
        let mut pred = tracks_with(&ego, &[lead], &[AccBounds::new(lo_m, 0.0)], spread);
        let sc = scene(&ego, &mut pred);
        if sc.leaders.len() != 1 {
            return Ok(());
        }
        let c = chk();
        let (lo, hi) = lim().bounds(ego.v);
        let n = 120;
        let ok = |u: f64| contingency_holds(&c, &sc, u, n);
        // contingency_bound's algorithm for one leader, every answer a single check.
        let want = if ok(hi) {
            (hi, true)
        } else if !ok(lo) {
            (lo, false)
        } else {
            let (mut good, mut bad) = (lo, hi);
            while bad - good > 1e-3 {
                let mid = 0.5 * (good + bad);
                if ok(mid) { good = mid } else { bad = mid }
            }
            (good, true)
        };
        let got = contingency_bound(&c, &sc, lo, hi, n);
        prop_assert_eq!(got.0.to_bits(), want.0.to_bits(), "cap {} against {}", got.0, want.0);
        prop_assert_eq!(got.1, want.1);
    }

    /// The spans check keeps each vehicle's span and required distance per step over the checks
    /// of one scene (plan/known.rs, `KnownSpans`): one scratch kept over scenes (one prediction's
    /// buffers refilled, as the filter does), window ages, margins and checks must answer to the
    /// bit as a fresh scratch per check, where every value is computed where it is needed. Some
    /// scenes start a vehicle inside R_safe (no plan valid: every candidate is scored), and a
    /// run of decisions commits plans whose aged windows are checked at the next steps.
    #[test]
    fn the_spans_check_with_kept_steps_is_the_check_computed_afresh(
        worlds in prop::collection::vec(
            (car(), prop::collection::vec((car(), bounds_strategy()), 1..4), any::<bool>()), 1..4),
        plans in prop::collection::vec((0.0..1.0f64, 0usize..5, 0usize..60, any::<bool>(), any::<bool>()), 1..10),
    ) {
        let bits = |pc: &PlanCheck| (pc.valid, pc.min_distance.to_bits());
        let score_bits = |r: &Option<(Score, f64)>| r.map(|(sc, d)| {
            (sc.ahead.to_bits(), sc.behind.to_bits(), sc.clearance.to_bits(), d.to_bits())
        });
        let mut pred = Prediction::default();
        let mut kept = Scratch::default();
        let mut work = Work::default();
        for (ego, others, close) in &worlds {
            let (mut ego, mut cars) = (*ego, others.iter().map(|(c, _)| *c).collect::<Vec<_>>());
            let bounds: Vec<AccBounds> = others.iter().map(|(_, b)| *b).collect();
            if *close {
                // 4 m ahead on the ego's lane: inside R_safe, no plan is valid.
                cars[0] = Car { ramp: ego.ramp, s: ego.s + 4.0, v: cars[0].v };
            }
            // Single checks and scores, each against a fresh scratch.
            pred.tracks = tracks_with(&ego, &cars, &bounds, 0.05).tracks;
            let sc = scene(&ego, &mut pred);
            let l = lim();
            let (lo, hi) = l.bounds(ego.v);
            let mut rival: Option<Score> = None;
            for &(frac, which, aged, wide, score) in &plans {
                let c = Check { margin: if wide { 0.5 } else { 0.3 }, ..chk() };
                let u = lo + frac * (hi - lo);
                let target = match which { 0 => l.v_min, 1 => l.v_max, k => cars[(k - 2) % cars.len()].v };
                let w = Window { steps: 80 - aged, aged };
                if score {
                    let got = score_plan(&c, &sc, u, target, w, &mut kept, rival.as_ref());
                    let want = score_plan(&c, &sc, u, target, w, &mut Scratch::default(), rival.as_ref());
                    prop_assert_eq!(score_bits(&got), score_bits(&want));
                    if let Some((s, _)) = got {
                        rival = Some(s);
                    }
                } else {
                    let got = check_plan(&c, &sc, u, target, w, &mut kept);
                    let want = check_plan(&c, &sc, u, target, w, &mut Scratch::default());
                    prop_assert_eq!(bits(&got), bits(&want));
                }
            }
            // Decisions over a few steps (the committed plan checked over its aged window),
            // kept buffers against fresh ones.
            let mut la = Lookahead::default();
            for _ in 0..6 {
                pred.tracks = tracks_with(&ego, &cars, &bounds, 0.05).tracks;
                let sc = scene(&ego, &mut pred);
                let mut fresh = la.clone();
                let u0 = l.bounds(ego.v).1;
                let got = la.decide(&chk(), &sc, u0, 80, &mut work);
                let want = fresh.decide(&chk(), &sc, u0, 80, &mut Work::default());
                prop_assert_eq!(
                    (got.u.to_bits(), got.maneuver, got.accepted, got.valid, got.min_distance.to_bits()),
                    (want.u.to_bits(), want.maneuver, want.accepted, want.valid, want.min_distance.to_bits())
                );
                step(&mut ego, &mut cars, got.u);
            }
        }
    }
}

/// The prediction of `others` with every one's bounds [-8, 0] m/s² (the default envelope).
fn braking_tracks(ego: &Car, others: &[Car]) -> Prediction {
    tracks_with(
        ego,
        others,
        &vec![AccBounds::new(-8.0, 0.0); others.len()],
        0.0,
    )
}

/// A ramp vehicle almost beside the ego, about to join ahead of it: full throttle keeps the
/// contingency (the ego passes ahead of the joiner's hardest braking), braking hard does not
/// (the ego falls in behind it, too close). The actions that keep it are not an interval from
/// U_min, so the bound says nothing of the actions below it, and a decision that applies one
/// of them must not report it valid.
#[test]
fn a_joiner_ahead_kept_by_full_throttle_and_broken_by_braking() {
    let ego = Car {
        ramp: false,
        s: -58.0,
        v: 25.3,
    };
    let joiner = Car {
        ramp: true,
        s: -52.0,
        v: 23.2,
    };
    let mut pred = braking_tracks(&ego, &[joiner]);
    let sc = scene(&ego, &mut pred);
    assert_eq!(sc.leaders.len(), 1, "the joiner is owed the contingency");
    assert!(matches!(sc.others[0].role, Role::Merging { ahead: true }));
    let (c, n) = (chk(), 120);
    let (lo, hi) = lim().bounds(ego.v);
    assert!(contingency_holds(&c, &sc, hi, n), "full throttle keeps it");
    assert!(!contingency_holds(&c, &sc, lo, n), "braking hard breaks it");
    assert_eq!(contingency_bound(&c, &sc, lo, hi, n), (hi, true));
    assert!(!joiners_kept(&c, &sc, lo, n));
    let d = Lookahead::default().decide(&c, &sc, lo, n, &mut Work::default());
    assert_eq!(d.u, lo, "the action stays as decided");
    assert!(
        d.accepted,
        "a backup is valid after braking hard: only the contingency is broken"
    );
    assert!(
        !d.valid,
        "braking hard breaks the joiner's contingency, yet reported valid"
    );
}

/// Whatever the first stage proposes, a decision reported valid applies an action that keeps
/// the contingency owed to every leader, ramp vehicles joining ahead among them (seeded scenes
/// near the merge point: the ego on the main road, one or two ramp vehicles about as far from
/// it, some behind it). Each scene is decided afresh and then over a few steps with the plan
/// committed, so that the committed plan's paths are taken too.
#[test]
fn a_valid_decision_keeps_every_contingency() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let (c, n) = (chk(), 120);
    let (mut valid, mut joiners, mut committed) = (0, 0, 0);
    for _ in 0..4000 {
        let ego = Car {
            ramp: false,
            s: rng.random_range(-80.0..-20.0),
            v: rng.random_range(5.0..30.0),
        };
        let others: Vec<Car> = (0..rng.random_range(1..=2))
            .map(|_| Car {
                ramp: true,
                s: (ego.s + rng.random_range(-10.0..25.0)).min(-1.0),
                v: rng.random_range(0.0..30.0),
            })
            .collect();
        let mut pred = braking_tracks(&ego, &others);
        let sc = scene(&ego, &mut pred);
        joiners += usize::from(!sc.leaders.is_empty());
        let (lo, hi) = lim().bounds(ego.v);
        for j in 0..=8 {
            let u0 = lo + (hi - lo) * j as f64 / 8.0;
            let d = Lookahead::default().decide(&c, &sc, u0, n, &mut Work::default());
            if d.valid {
                valid += 1;
                assert!(
                    contingency_holds(&c, &sc, d.u, n),
                    "valid, but u = {} breaks a contingency: ego {ego:?}, others {others:?}, u0 {u0}",
                    d.u
                );
            }
        }
        // A few steps with the plan committed, the first stage proposing a random action.
        let (mut ego, mut cars) = (ego, others.clone());
        let mut la = Lookahead::default();
        for _ in 0..4 {
            let mut pred = braking_tracks(&ego, &cars);
            let sc = scene(&ego, &mut pred);
            let (lo, hi) = lim().bounds(ego.v);
            let u0 = rng.random_range(lo..=hi);
            let had_commit = la.committed(&sc).is_some();
            let d = la.decide(&c, &sc, u0, n, &mut Work::default());
            if d.valid {
                committed += usize::from(had_commit);
                assert!(
                    contingency_holds(&c, &sc, d.u, n),
                    "valid, but u = {} breaks a contingency: ego {ego:?}, others {cars:?}, u0 {u0} (committed)",
                    d.u
                );
            }
            step(&mut ego, &mut cars, d.u);
        }
    }
    // The scenes exercise what they test.
    assert!(
        joiners > 1000 && valid > 5000 && committed > 1000,
        "joiners {joiners}, valid {valid}, committed {committed}"
    );
}
