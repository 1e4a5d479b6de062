//! The plan check against every vehicle's span of positions (some vehicle is not checked at its
//! constant speed): every step until every speed is constant, then the rest of the window in
//! closed form.

use super::{
    relative_speed, Check, EgoProfile, PlanCheck, Scene, Score, Scratch, SpanPair, Tally, Until,
    Window, REACTING_SCORE_STEPS, SPEED_EPS,
};
use crate::filter::route::Route;

/// [`check_plan`] against every vehicle's span of positions, every step of the window, to the
/// first violation or on to the end (for the [`Score`]; the scores are minima, so once the score
/// is not better than the rival's it will not become so, and the check stops).
pub(super) fn check_spans(
    chk: &Check,
    scene: &Scene<'_>,
    u: f64,
    target: f64,
    window: Window,
    scratch: &mut Scratch,
    until: Until<'_>,
) -> (PlanCheck, Score) {
    let Window { steps: n, aged } = window;
    let lim = &chk.limits;
    let dt = lim.dt;
    if scene.others.is_empty() || n == 0 {
        return Tally::new(until).end();
    }
    let Scratch {
        ego_s,
        ego_v,
        pairs,
        known,
        ..
    } = scratch;
    // The ego's path length and speed at every step: closed form when it applies, else
    // stepped; and the step from which it holds its target.
    let profile = EgoProfile::new(lim, scene.v, u, target);
    let mut ego_hold = n;
    if profile.is_none() {
        ego_s.clear();
        ego_v.clear();
        ego_s.push(0.0);
        ego_v.push(scene.v);
        let inv_dt = 1.0 / dt;
        let (mut v, mut s, mut a) = (scene.v, 0.0, u);
        for k in 1..=n {
            v = lim.next_speed(v, a);
            s += v * dt;
            ego_s.push(s);
            ego_v.push(v);
            a = lim.toward_fast(v, target, inv_dt);
            if ego_hold == n && ((v - target).abs() <= SPEED_EPS || a == 0.0) {
                ego_hold = k;
            }
        }
    }
    let s_at = |k: usize| profile.map_or_else(|| ego_s[k], |p| p.s(k));
    let v_at = |k: usize| profile.map_or_else(|| ego_v[k], |p| p.v(k));
    if let Some(p) = &profile {
        ego_hold = p.k_hold.min(n);
    }
    let v1 = lim.next_speed(scene.v, u);
    let ve = (scene.v.min(v1).min(target), scene.v.max(v1).max(target));
    let t_end = n as f64 * dt;
    let n_end = (n + aged) as f64;
    // The fresh window's steps and the committed plan's (aged) are kept apart.
    let known = &mut known[usize::from(aged > 0)];
    known.prepare(scene, aged, chk.r_safe, chk.margin, dt);
    let spans = known.spans(scene);
    pairs.clear();
    for (m, t) in scene.others.iter().enumerate() {
        // The distance to a span changes no faster than to either end, or than the ego moves
        // across the route's line (the normal part of any relative velocity along it): so at
        // most the largest relative speed over the speeds the ends reach.
        let rel = relative_speed(&scene.ego, ve, &t.route, spans[m].speeds());
        let d0 = (scene.ego.start - t.route.start).norm();
        let c_end = chk.margin + t.spread * n_end.sqrt() + t.drift * n_end;
        if d0 - rel * t_end > chk.r_safe + c_end {
            continue;
        }
        pairs.push(SpanPair {
            m,
            next: 1,
            lip: rel * dt + t.spread + t.drift,
            // From here on every speed is constant, and the rest of the window has a closed
            // form. A score samples on to the end: the credit it gives a violation needs its
            // step.
            steady: match until {
                Until::Violation => ego_hold
                    .max(spans[m].low.steady_step())
                    .max(spans[m].high.steady_step())
                    .min(n),
                Until::End(_) => n,
            },
            horizon: match until {
                Until::End(_) if t.bounds.reacts => REACTING_SCORE_STEPS.min(n),
                _ => n,
            },
        });
    }
    let mut tally = Tally::new(until);
    // In step order across the pairs (the first of equals in the scene's order): the earliest
    // violation ends the check first.
    while !pairs.is_empty() {
        let mut i = 0;
        for (j, q) in pairs.iter().enumerate().skip(1) {
            if q.next < pairs[i].next {
                i = j;
            }
        }
        let p = &mut pairs[i];
        let (m, k) = (p.m, p.next);
        if k > n {
            break;
        }
        let t = &scene.others[m];
        if k > p.horizon {
            p.next = usize::MAX;
            continue;
        }
        if k > p.steady {
            // The rest of the window in continuous time, with the margin of its end.
            let ks = p.steady;
            let sp = &known.spans(scene)[m];
            let (low, high) = (&sp.low, &sp.high);
            let d = tail_min_span_distance(
                &scene.ego,
                (s_at(ks), v_at(ks)),
                &t.route,
                (low.s(ks), low.v(ks)),
                (high.s(ks), high.v(ks)),
                (n - ks) as f64 * dt,
            );
            let need = chk.r_safe + chk.margin + t.spread * n_end.sqrt() + t.drift * n_end;
            if tally.sample(t.responds(), d * d, need, ks as f64 * dt) {
                break;
            }
            p.next = usize::MAX;
            continue;
        }
        let st = known.step(scene, m, k);
        let pe = scene.ego.at(s_at(k));
        let d2 = t.route.distance2_to_probe(pe, &st.probe);
        let need = st.need;
        if tally.sample(t.responds(), d2, need, st.at) {
            break;
        }
        // Truncation (not `floor`, a libm call without SSE4.1); 1 step while violated. Through
        // i64 (one instruction, where usize takes a dozen): the same below 2⁵², and any step
        // past the window ends the pair alike.
        let x = (d2.sqrt() - need) / p.lip;
        let due = if x >= TRUNC_EXACT {
            usize::MAX
        } else if x >= 1.0 {
            k.saturating_add(x as i64 as usize)
        } else {
            k + 1
        };
        p.next = if k < p.steady { due.min(p.steady) } else { due };
    }
    tally.end()
}

/// Below this, `x as i64` truncates as `x as usize` does, and a step count lies above any window.
const TRUNC_EXACT: f64 = 4_503_599_627_370_496.0; // 2⁵²

/// The smallest distance over a duration `dur` between a point moving at constant speed along
/// route `re` (path length and speed `ego` at the start) and the span of route `rm` between two
/// points moving at constant speeds (`low` and `high`: path length and speed each, low ≤ high
/// throughout), in closed form. The span's part on each leg of `rm` is a segment of a line whose
/// ends move at constant speed between break points (either end, or the ego, passing a corner);
/// on each piece the squared distance to it is, by where the point projects onto the line,
/// a quadratic in time, so its minimum is at an end of the piece or at the quadratic's vertex.
pub fn tail_min_span_distance(
    re: &Route,
    ego: (f64, f64),
    rm: &Route,
    low: (f64, f64),
    high: (f64, f64),
    dur: f64,
) -> f64 {
    let crossing = |s: f64, v: f64, corner: f64| {
        if s < corner && v > 0.0 {
            let t = (corner - s) / v;
            if t > 0.0 && t < dur {
                return t;
            }
        }
        dur
    };
    let mut cuts = [
        crossing(ego.0, ego.1, re.len),
        crossing(low.0, low.1, rm.len),
        crossing(high.0, high.1, rm.len),
        dur,
    ];
    cuts.sort_by(f64::total_cmp);
    let mut best = f64::INFINITY;
    let mut t0 = 0.0;
    for t1 in cuts {
        if t1 <= t0 {
            continue;
        }
        let mid = 0.5 * (t0 + t1);
        let pe = re.at(ego.0 + ego.1 * t0);
        let we = re.dir_at(ego.0 + ego.1 * mid) * ego.1;
        let (a_mid, b_mid) = (low.0 + low.1 * mid, high.0 + high.1 * mid);
        // Each leg's part of the span: an end of the span, or the leg's end (the corner).
        let legs = [
            (rm.start, rm.dir, f64::NEG_INFINITY, rm.len, 0.0),
            (rm.corner(), rm.then, rm.len, f64::INFINITY, rm.len),
        ];
        for (base, dir, from, to, offset) in legs {
            // (The second leg of a straight route starts infinitely far away.)
            if b_mid < from || a_mid > to || !base.x.is_finite() || !base.y.is_finite() {
                continue;
            }
            // Ends as (value at t0, rate), in path length along this leg from `base`.
            let lo = if a_mid >= from {
                (low.0 + low.1 * t0 - offset, low.1)
            } else {
                (from - offset, 0.0)
            };
            let hi = if b_mid <= to {
                (high.0 + high.1 * t0 - offset, high.1)
            } else {
                (to - offset, 0.0)
            };
            // The ego in this leg's frame: along it (σ) and across it (h), both affine in time.
            let rel = pe - base;
            let sig = (rel.dot(&dir), we.dot(&dir));
            let h = (dir.x * rel.y - dir.y * rel.x, dir.x * we.y - dir.y * we.x);
            best = best.min(min_distance_to_moving_segment(sig, h, lo, hi, t1 - t0));
        }
        t0 = t1;
    }
    best
}

/// The smallest distance over [0, `dur`] from a point at (σ, h) = (sig.0 + sig.1·t,
/// h.0 + h.1·t) in a line's frame to the segment [lo, hi] of the line (each end affine in t,
/// lo ≤ hi): the squared distance is h² plus the squared gap along the line (lo − σ before the
/// segment, σ − hi past it, 0 on it), each regime an interval of t and a quadratic on it.
fn min_distance_to_moving_segment(
    sig: (f64, f64),
    h: (f64, f64),
    lo: (f64, f64),
    hi: (f64, f64),
    dur: f64,
) -> f64 {
    let at = |f: (f64, f64), t: f64| f.0 + f.1 * t;
    // The regimes change where σ crosses an end (each difference is affine: one crossing).
    let root = |f: (f64, f64)| {
        if f.1 != 0.0 {
            let t = -f.0 / f.1;
            if t > 0.0 && t < dur {
                return t;
            }
        }
        dur
    };
    let before = (lo.0 - sig.0, lo.1 - sig.1);
    let past = (sig.0 - hi.0, sig.1 - hi.1);
    let mut cuts = [root(before), root(past), dur];
    cuts.sort_by(f64::total_cmp);
    // min over [t0, t1] of x(t)² + y(t)² with x, y affine.
    let min_sq = |x: (f64, f64), y: (f64, f64), t0: f64, t1: f64| {
        let (a, b) = (x.1 * x.1 + y.1 * y.1, x.0 * x.1 + y.0 * y.1);
        let t = if a > 0.0 { (-b / a).clamp(t0, t1) } else { t0 };
        let (xt, yt) = (at(x, t), at(y, t));
        let (x1, y1) = (at(x, t1), at(y, t1));
        (xt * xt + yt * yt).min(x1 * x1 + y1 * y1)
    };
    let mut best = f64::INFINITY;
    let mut t0 = 0.0;
    for t1 in cuts {
        if t1 < t0 {
            continue;
        }
        let mid = 0.5 * (t0 + t1);
        let gap = if at(before, mid) > 0.0 {
            before
        } else if at(past, mid) > 0.0 {
            past
        } else {
            (0.0, 0.0)
        };
        best = best.min(min_sq(h, gap, t0, t1));
        t0 = t1;
        if t1 >= dur {
            break;
        }
    }
    best.sqrt()
}
