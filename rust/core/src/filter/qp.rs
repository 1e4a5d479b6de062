//! The filter's quadratic programs.
//!
//! * 1-D (the paper's reduction): minimize (a − ū)² over an interval intersection, solved exactly.
//! * The smallest feasible α over all constraints together, exactly (pairwise crossings).
//! * The least-violation action when no α works: an exact minimax of lines on an interval.
//! * n-D (the planar form): a box- and halfspace-constrained QP solved by Clarabel, the planar
//!   feasibility check, and the planar least violation (a Clarabel program).

use super::cbf::{PairTerm, Vec2};

/// Relative tolerance for calling an interval non-empty; absorbs rounding at α = α*.
pub const REL_TOL: f64 = 1e-9;

/// The set {a ∈ [lo, hi] : A_m·a ≤ b_m(α) ∀m} at one α.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
    /// All constraints with A = 0 hold (they do not depend on a).
    pub zero_slope_ok: bool,
    /// Rounding slack (in a) of the binding bounds: each is (αh − T)/A, which cancels near
    /// α = α*, so its error scales with (|αh| + |T|)/|A|, not with the bound itself.
    pub slack: f64,
}

impl Interval {
    /// Non-empty up to rounding.
    pub fn is_nonempty(&self) -> bool {
        self.zero_slope_ok
            && self.lo <= self.hi + REL_TOL * (1.0 + self.lo.abs() + self.hi.abs()) + self.slack
    }
    /// The point of the interval closest to `u` (the 1-D QP's solution); at a rounding-level
    /// empty interval, its midpoint.
    pub fn project(&self, u: f64) -> f64 {
        if self.lo <= self.hi {
            u.clamp(self.lo, self.hi)
        } else {
            0.5 * (self.lo + self.hi)
        }
    }
}

/// Relative rounding bound of b = α·h − T against |α·h| + |T| (α* itself carries a few ulps).
const CANCEL_TOL: f64 = 64.0 * f64::EPSILON;

/// Intersects the box [lo, hi] with every constraint A·a ≤ α·h − T.
pub fn feasible_interval(terms: &[PairTerm], alpha: f64, lo: f64, hi: f64) -> Interval {
    let (mut l, mut u, mut ok) = (lo, hi, true);
    let (mut slack_l, mut slack_u) = (0.0, 0.0);
    for c in terms {
        let b = c.b(alpha);
        let slack = || CANCEL_TOL * ((alpha * c.h).abs() + c.t.abs()) / c.a.abs();
        if c.a > 0.0 {
            let v = b / c.a;
            if v < u {
                (u, slack_u) = (v, slack());
            }
        } else if c.a < 0.0 {
            let v = b / c.a;
            if v > l {
                (l, slack_l) = (v, slack());
            }
        } else {
            ok &= b >= -REL_TOL * (1.0 + (alpha * c.h).abs() + c.t.abs());
        }
    }
    Interval {
        lo: l,
        hi: u,
        zero_slope_ok: ok,
        slack: slack_l + slack_u,
    }
}

/// The exact smallest α ≥ 0 at which the constraint set is non-empty, or +∞ when none exists
/// (some h ≤ 0). With h > 0 every bound a ≤ (αh − T)/A (A > 0) rises and every bound
/// a ≥ (αh − T)/A (A < 0) falls as α grows, so each (upper, lower) pair, box included, is one
/// linear inequality in α with positive slope: α* is the largest of their crossing points.
pub fn alpha_min(terms: &[PairTerm], lo: f64, hi: f64) -> f64 {
    let mut best = 0.0_f64;
    for ci in terms {
        if ci.h <= 0.0 {
            return f64::INFINITY;
        }
        // Against the box (A = 0 included: α ≥ T/h). This is the paper's α_feasible.
        let bound = if ci.a >= 0.0 { lo } else { hi };
        best = best.max((bound * ci.a + ci.t) / ci.h);
        if ci.a <= 0.0 {
            continue;
        }
        // Upper bound i against every lower bound j: (αh_i − T_i)/A_i ≥ (αh_j − T_j)/A_j.
        // Multiplying by A_i·A_j < 0 gives the cancellation-free form below (denominator < 0).
        for cj in terms.iter().filter(|c| c.a < 0.0) {
            let num = ci.t * cj.a - cj.t * ci.a;
            let den = ci.h * cj.a - cj.h * ci.a;
            best = best.max(num / den);
        }
    }
    best
}

/// The deterministic least-violation action when no α makes the set non-empty:
/// minimizes max_m (A_m·a − b_m)/w_m over [lo, hi], w_m = 2·Δt·‖Δx_m‖ (so each violation is an
/// acceleration), lexicographically: where the maximum is flat (a vehicle alongside, A_m = 0,
/// whose violation no action changes, dominates), that vehicle is set aside and the others'
/// largest violation is minimized over the tie set, and so on; the minimizer nearest `u_nom` of
/// the last stage is taken. Exact: each stage minimizes a convex piecewise-linear maximum of
/// lines, whose minimum lies at an end of the interval or at a crossing of a rising and a falling
/// line; each stage but the last sets aside at least one constant line, so there are at most M + 1.
pub fn least_violation(
    terms: &[PairTerm],
    alpha: f64,
    dt: f64,
    lo: f64,
    hi: f64,
    u_nom: f64,
) -> f64 {
    let line = |c: &PairTerm| {
        let w = (2.0 * dt * c.dist).max(f64::MIN_POSITIVE);
        (c.a / w, -c.b(alpha) / w) // g(a) = slope·a + offset
    };
    // The first stage alone is the common case: no allocation, nothing set aside.
    let (mut l, mut u) = (lo, hi);
    let mut aside: Vec<bool> = Vec::new();
    loop {
        let stage = if aside.is_empty() {
            minimax_stage(terms, line, |_| false, l, u)
        } else {
            minimax_stage(terms, line, |i| aside[i], l, u)
        };
        let Some(Stage { tl, tu, flat_floor }) = stage else {
            return u_nom.clamp(l, u); // every vehicle set aside
        };
        if tl > tu {
            return 0.5 * (tl + tu);
        }
        let Some(floor) = flat_floor else {
            return u_nom.clamp(tl, tu);
        };
        aside.resize(terms.len(), false);
        for (i, c) in terms.iter().enumerate() {
            aside[i] |= is_flat_at(line(c), floor);
        }
        (l, u) = (tl, tu);
    }
}

/// One stage of [`least_violation`]: the tie set [tl, tu] of the minimum of the largest violation
/// over [l, u] (vehicles with `skip(i)` left out) and, when the maximum is flat there (a flat
/// line at the minimum), the floor at or above which flat lines are set aside next.
struct Stage {
    tl: f64,
    tu: f64,
    flat_floor: Option<f64>,
}

/// Whether the line (slope, offset) is flat (a vehicle abreast of the ego: slope −cos 90° = 0,
/// up to rounding) at or above `floor`.
fn is_flat_at((s, o): (f64, f64), floor: f64) -> bool {
    s.abs() <= 1e-12 && o >= floor
}

fn minimax_stage(
    terms: &[PairTerm],
    line: impl Fn(&PairTerm) -> (f64, f64),
    skip: impl Fn(usize) -> bool,
    l: f64,
    u: f64,
) -> Option<Stage> {
    let kept = || {
        terms
            .iter()
            .enumerate()
            .filter(|&(i, _)| !skip(i))
            .map(|(_, c)| line(c))
    };
    kept().next()?;
    let worst = |a: f64| kept().fold(f64::NEG_INFINITY, |m, (s, o)| m.max(s * a + o));
    let mut best_v = worst(l).min(worst(u));
    for (si, oi) in kept() {
        if si <= 0.0 {
            continue;
        }
        for (sj, oj) in kept() {
            if sj < 0.0 {
                let a = (oj - oi) / (si - sj);
                if a >= l && a <= u {
                    best_v = best_v.min(worst(a));
                }
            }
        }
    }
    // Every point where the worst violation is within rounding of the minimum.
    let tol = REL_TOL * (1.0 + best_v.abs());
    let (mut tl, mut tu) = (l, u);
    for (s, o) in kept() {
        let rhs = best_v + tol - o;
        if s > 0.0 {
            tu = tu.min(rhs / s);
        } else if s < 0.0 {
            tl = tl.max(rhs / s);
        }
    }
    // The maximum is flat over the tie set when a flat line is at the minimum.
    let floor = best_v - tol;
    let flat = tl < tu && kept().any(|ln| is_flat_at(ln, floor));
    Some(Stage {
        tl,
        tu,
        flat_floor: flat.then_some(floor),
    })
}

/// Whether {u ∈ [lo, hi]² : r_k·u ≤ g_k ∀k} is non-empty (up to rounding), exactly: for each
/// u_x the rows bound u_y from below and above by lines in u_x, so the set is non-empty iff
/// max(lower lines) − min(upper lines), a convex piecewise-linear function of u_x, is ≤ 0
/// somewhere on the u_x interval; its minimum lies at an end or a breakpoint. O(K³), no solver.
pub fn planar_feasible(rows: &[[f64; 2]], g: &[f64], lo: f64, hi: f64) -> bool {
    let tol = REL_TOL * (1.0 + lo.abs() + hi.abs());
    // Rows without a u_y part bound u_x alone.
    let (mut xl, mut xh) = (lo, hi);
    // Lines u_y ≥ c + s·u_x (lower) and u_y ≤ c + s·u_x (upper), as (c, s).
    let mut lower = vec![(lo, 0.0)];
    let mut upper = vec![(hi, 0.0)];
    for (r, &gk) in rows.iter().zip(g) {
        let [ax, ay] = *r;
        if ay.abs() <= 1e-12 * ax.abs() || ay == 0.0 {
            if ax > 0.0 {
                xh = xh.min(gk / ax);
            } else if ax < 0.0 {
                xl = xl.max(gk / ax);
            } else if gk < -tol {
                return false;
            }
        } else if ay > 0.0 {
            upper.push((gk / ay, -ax / ay));
        } else {
            lower.push((gk / ay, -ax / ay));
        }
    }
    if xl > xh + tol {
        return false;
    }
    if xl > xh {
        let mid = 0.5 * (xl + xh);
        (xl, xh) = (mid, mid);
    }
    let gap = |x: f64| {
        let top = upper
            .iter()
            .map(|(c, s)| c + s * x)
            .fold(f64::INFINITY, f64::min);
        let bottom = lower
            .iter()
            .map(|(c, s)| c + s * x)
            .fold(f64::NEG_INFINITY, f64::max);
        bottom - top
    };
    let mut best = gap(xl).min(gap(xh));
    for lines in [&lower, &upper] {
        for (i, (ci, si)) in lines.iter().enumerate() {
            for (cj, sj) in &lines[i + 1..] {
                if si != sj {
                    let x = (cj - ci) / (si - sj);
                    if x > xl && x < xh {
                        best = best.min(gap(x));
                    }
                }
            }
        }
    }
    best <= tol
}

/// A QP: minimize ‖x − x_nom‖² subject to lo ≤ x ≤ hi and G·x ≤ g (rows of G given densely).
#[derive(Debug, Clone, PartialEq)]
pub struct QpProblem {
    pub x_nom: Vec<f64>,
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    pub g_rows: Vec<Vec<f64>>,
    pub g: Vec<f64>,
}

/// The outcome of a QP.
#[derive(Debug, Clone, PartialEq)]
pub enum QpOutcome {
    Solved(Vec<f64>),
    Infeasible,
    /// The solver stopped for another reason (iteration limit, numerical trouble).
    Failed(String),
}

/// Solves a [`QpProblem`] with Clarabel (interior point), used by the planar filter and as the
/// reference the exact 1-D solution is tested against.
pub fn solve_clarabel(p: &QpProblem) -> QpOutcome {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{
        DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
    };

    let n = p.x_nom.len();
    // ½xᵀ(2I)x − 2x_nomᵀx has the same minimizer as ‖x − x_nom‖².
    let pm = CscMatrix::new(n, n, (0..=n).collect(), (0..n).collect(), vec![2.0; n]);
    let q: Vec<f64> = p.x_nom.iter().map(|x| -2.0 * x).collect();
    // Rows of G implied by the box (max over the box of rᵀx ≤ g) can never be active and are
    // dropped: far-away vehicles give such rows with g ≫ the box, and with them Clarabel 0.11
    // can stall (MaxIterations) on trivial feasible problems.
    let keep: Vec<usize> = (0..p.g_rows.len())
        .filter(|&k| {
            let r = &p.g_rows[k];
            let worst: f64 = (0..n).map(|i| (r[i] * p.lo[i]).max(r[i] * p.hi[i])).sum();
            // NaN-safe: keep the row unless it is provably implied by the box.
            !matches!(
                worst.partial_cmp(&p.g[k]),
                Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
            )
        })
        .collect();
    // Rows: G (m rows), then x ≤ hi (n rows), then −x ≤ −lo (n rows); all in the non-negative cone.
    let m = keep.len();
    let rows = m + 2 * n;
    let mut dense = vec![vec![0.0; n]; rows];
    let mut b = Vec::with_capacity(rows);
    for (k, &j) in keep.iter().enumerate() {
        dense[k][..n].copy_from_slice(&p.g_rows[j][..n]);
        b.push(p.g[j]);
    }
    for i in 0..n {
        dense[m + i][i] = 1.0;
        b.push(p.hi[i]);
    }
    for i in 0..n {
        dense[m + n + i][i] = -1.0;
        b.push(-p.lo[i]);
    }
    let am = CscMatrix::from(&dense);
    let cones = [SupportedConeT::NonnegativeConeT(rows)];
    // Equilibration on first; if the solver still stalls, once more without it (a known
    // Clarabel failure mode on small QPs, oxfordcontrol/Clarabel.rs#217).
    let mut outcome = QpOutcome::Failed(String::new());
    for equilibrate in [true, false] {
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .tol_gap_abs(1e-10)
            .tol_gap_rel(1e-10)
            .tol_feas(1e-10)
            .equilibrate_enable(equilibrate)
            .build()
            .expect("static Clarabel settings are valid");
        let mut solver = match DefaultSolver::new(&pm, &q, &am, &b, &cones, settings) {
            Ok(s) => s,
            Err(e) => return QpOutcome::Failed(format!("{e:?}")),
        };
        solver.solve();
        outcome = match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                QpOutcome::Solved(solver.solution.x.clone())
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                QpOutcome::Infeasible
            }
            s => QpOutcome::Failed(format!("{s:?}")),
        };
        if !matches!(outcome, QpOutcome::Failed(_)) {
            break;
        }
    }
    outcome
}

/// Planar least violation: minimize s subject to (A_m·u − b_m)/w_m ≤ s and the box, with a tiny
/// pull toward ū so that the minimizer is unique. Solved by Clarabel; ū clipped if it fails.
pub fn planar_least_violation(
    rows: &[[f64; 2]],
    terms: &[PairTerm],
    alpha: f64,
    dt: f64,
    lo: f64,
    hi: f64,
    u_nom: Vec2,
) -> Vec2 {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{
        DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
    };
    let clipped = Vec2::new(u_nom.x.clamp(lo, hi), u_nom.y.clamp(lo, hi));
    let reg = 1e-6;
    let pm = CscMatrix::new(
        3,
        3,
        vec![0, 1, 2, 2],
        vec![0, 1],
        vec![2.0 * reg, 2.0 * reg],
    );
    let q = [-2.0 * reg * u_nom.x, -2.0 * reg * u_nom.y, 1.0];
    let mut dense: Vec<Vec<f64>> = Vec::new();
    let mut b = Vec::new();
    for (r, t) in rows.iter().zip(terms) {
        let w = (2.0 * dt * t.dist).max(f64::MIN_POSITIVE);
        dense.push(vec![r[0] / w, r[1] / w, -1.0]);
        b.push(t.b(alpha) / w);
    }
    for i in 0..2 {
        let mut up = vec![0.0; 3];
        up[i] = 1.0;
        dense.push(up);
        b.push(hi);
        let mut down = vec![0.0; 3];
        down[i] = -1.0;
        dense.push(down);
        b.push(-lo);
    }
    let am = CscMatrix::from(&dense);
    let cones = [SupportedConeT::NonnegativeConeT(b.len())];
    let Ok(settings) = DefaultSettingsBuilder::default().verbose(false).build() else {
        return clipped;
    };
    let Ok(mut solver) = DefaultSolver::new(&pm, &q, &am, &b, &cones, settings) else {
        return clipped;
    };
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            let x = &solver.solution.x;
            Vec2::new(x[0].clamp(lo, hi), x[1].clamp(lo, hi))
        }
        _ => clipped,
    }
}
