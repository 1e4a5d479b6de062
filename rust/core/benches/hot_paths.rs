//! criterion benches of the hot paths: `cargo bench -p safemerge-core`.

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion};
use safemerge_core::{
    Agent, Autoreset, BatchEnv, EnvConfig, FilterConfig, FilterInput, FilterMode, FilterStep,
    MergeEnv, SafetyFilter, Scenario, Vec2,
};

/// M other vehicles spread around the ego, some ahead, some behind, on the ramp and the main road.
fn others(m: usize) -> Vec<Agent> {
    (0..m)
        .map(|i| {
            let k = i as f64;
            let mut a = Agent::new(
                Vec2::new(-40.0 + 23.0 * k, -3.0 * (k % 3.0)),
                Vec2::new(18.0 + k, 1.0),
            );
            a.noise_cov = safemerge_core::Mat2::new(0.04, 0.01, 0.01, 0.04);
            a
        })
        .collect()
}

/// M other vehicles around the ego on its lane and the next one, at gaps that leave the
/// look-ahead a valid plan (in `others`, the third vehicle starts 8.5 m from the ego, inside
/// R_safe plus the margin: every call of mode `backup` there finds no plan valid).
fn spaced_others(m: usize) -> Vec<Agent> {
    (0..m)
        .map(|i| {
            let k = i as f64;
            let (x, y, v) = match i % 3 {
                0 => (40.0 + 30.0 * k, 0.0, 19.0),  // ahead on the ego's lane
                1 => (-35.0 - 30.0 * k, 0.0, 20.0), // behind on it
                _ => (10.0 - 20.0 * k, -9.0, 20.0), // beside, on the next lane
            };
            let mut a = Agent::new(Vec2::new(x, y), Vec2::new(v, 0.0));
            a.noise_cov = safemerge_core::Mat2::new(0.04, 0.01, 0.01, 0.04);
            a
        })
        .collect()
}

/// One 1-D filter call along +x with ū = 1, the unit every filter bench times.
fn filter_once(flt: &mut SafetyFilter, ego: &Agent, others: &[Agent]) -> FilterStep {
    flt.filter(black_box(&FilterInput {
        ego,
        dir: Vec2::x(),
        others,
        u_nominal: 1.0,
        alpha_nominal: None,
        routes: None,
        others_bounds: None,
        others_id: safemerge_core::Ids::Unknown,
    }))
}

fn filter_1d(c: &mut Criterion) {
    for mode in [FilterMode::Adaptive, FilterMode::Backup] {
        let mut g = c.benchmark_group(format!("filter_1d_{}", mode.name()));
        let ego = Agent::new(Vec2::new(0.0, 0.0), Vec2::new(20.0, 0.0));
        for m in [1usize, 3, 8] {
            let os = others(m);
            let mut flt = SafetyFilter::new(FilterConfig {
                mode,
                ..FilterConfig::default()
            })
            .unwrap();
            g.bench_with_input(BenchmarkId::from_parameter(m), &m, |b, _| {
                b.iter(|| filter_once(&mut flt, &ego, &os))
            });
        }
        g.finish();
    }
    // Mode `backup` where a plan is valid (the calls a merge makes at almost every step).
    let mut g = c.benchmark_group("filter_1d_backup_valid");
    let ego = Agent::new(Vec2::new(0.0, 0.0), Vec2::new(20.0, 0.0));
    for m in [1usize, 3, 8] {
        let os = spaced_others(m);
        let mut flt = SafetyFilter::new(FilterConfig {
            mode: FilterMode::Backup,
            ..FilterConfig::default()
        })
        .unwrap();
        assert!(
            filter_once(&mut flt, &ego, &os).feasible,
            "M = {m}: no valid plan"
        );
        g.bench_with_input(BenchmarkId::from_parameter(m), &m, |b, _| {
            b.iter(|| filter_once(&mut flt, &ego, &os))
        });
    }
    g.finish();
}

fn random_scenario(mode: FilterMode) -> Scenario {
    let mut scn = Scenario::named("random").unwrap();
    scn.filter.mode = mode;
    scn
}

/// The infeasible path: fixed α = 1 against a squeeze (one vehicle ahead, one behind) that no
/// action satisfies, so every call ends in the least-violation action.
fn filter_least_violation(c: &mut Criterion) {
    let ego = Agent::new(Vec2::new(0.0, 0.0), Vec2::new(20.0, 0.0));
    let os = [
        Agent::new(Vec2::new(8.0, 6.0), Vec2::new(17.35, 0.0)),
        Agent::new(Vec2::new(-20.0, 0.0), Vec2::new(28.6, 0.0)),
        Agent::new(Vec2::new(60.0, -3.0), Vec2::new(20.0, 0.0)),
    ];
    let mut flt = SafetyFilter::new(FilterConfig {
        mode: FilterMode::Fixed,
        ..FilterConfig::default()
    })
    .unwrap();
    c.bench_function("filter_1d_least_violation/3", |b| {
        b.iter(|| filter_once(&mut flt, &ego, &os))
    });
}

fn filter_planar(c: &mut Criterion) {
    let ego = Agent::new(Vec2::new(0.0, 0.0), Vec2::new(20.0, 0.0));
    let os = others(3);
    let mut flt = SafetyFilter::new(FilterConfig::default()).unwrap();
    c.bench_function("filter_planar_clarabel/3", |b| {
        b.iter(|| flt.filter_planar(black_box(&ego), &os, Vec2::new(1.0, 0.0), None))
    });
}

fn env_step(c: &mut Criterion) {
    for (name, mode) in [
        ("env_step", FilterMode::Adaptive),
        ("env_step_backup", FilterMode::Backup),
    ] {
        let mut env = MergeEnv::new(random_scenario(mode), EnvConfig::default(), 0).unwrap();
        let mut obs = vec![0.0f32; env.obs_dim()];
        env.reset(Some(0), &mut obs);
        c.bench_function(name, |b| {
            b.iter(|| {
                let tr = env.step_unchecked(black_box(&[0.3]), &mut obs);
                if tr.terminated || tr.truncated {
                    env.reset(None, &mut obs);
                }
            })
        });
    }
}

fn batch_step(c: &mut Criterion) {
    batch_step_mode(c, "batch_step", FilterMode::Adaptive, &[64, 1024, 4096]);
    batch_step_mode(c, "batch_step_backup", FilterMode::Backup, &[4096]);
}

fn batch_step_mode(c: &mut Criterion, group: &str, mode: FilterMode, sizes: &[usize]) {
    let mut g = c.benchmark_group(group);
    for &n in sizes {
        let scn = random_scenario(mode);
        let mut env = BatchEnv::new(n, scn, EnvConfig::default(), 0, Autoreset::NextStep).unwrap();
        let mut buf = env.buffers();
        let actions = vec![0.3; n];
        env.reset(Some(0), &mut buf.obs).unwrap();
        g.throughput(criterion::Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| env.step(&actions, buf.out()).unwrap())
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    filter_1d,
    filter_least_violation,
    filter_planar,
    env_step,
    batch_step
);
criterion_main!(benches);
