//! Steps one env, or a batch, many times; a target for `perf record` / `valgrind --tool=callgrind`.
//! `cargo run -p safemerge-core --release --example profile_env -- STEPS [MODE] [N]`:
//! STEPS env-steps with filter MODE (default `adaptive`), one env, or a `BatchEnv` of N envs
//! (STEPS / N batch steps). Callgrind's instruction count divided by STEPS is the per-env-step
//! cost that does not move with the machine's load.
use safemerge_core::{Autoreset, BatchEnv, EnvConfig, FilterMode, MergeEnv, Scenario};

fn main() {
    let arg = |i: usize| std::env::args().nth(i);
    let steps: usize = arg(1).and_then(|s| s.parse().ok()).unwrap_or(1_000_000);
    let mode = FilterMode::parse(arg(2).as_deref().unwrap_or("adaptive")).unwrap();
    let batch: usize = arg(3).and_then(|s| s.parse().ok()).unwrap_or(0);
    let mut scn = Scenario::named("random").unwrap();
    scn.filter.mode = mode;
    if batch > 0 {
        profile_batch(scn, steps, batch);
        return;
    }
    let mut env = MergeEnv::new(scn, EnvConfig::default(), 0).unwrap();
    let mut obs = vec![0.0f32; env.obs_dim()];
    env.reset(Some(0), &mut obs);
    let t0 = std::time::Instant::now();
    let (mut acc, mut infeasible) = (0.0, 0usize);
    for k in 0..steps {
        let a = [((k * 7) % 11) as f64 / 5.0 - 1.0];
        let tr = env.step_unchecked(&a, &mut obs);
        acc += tr.reward;
        infeasible += usize::from(!tr.info.filter.feasible);
        if tr.terminated || tr.truncated {
            env.reset(None, &mut obs);
        }
    }
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "{steps} steps ({}) in {dt:.3} s: {:.1} ns/step (checksum {acc:.3}; {:.1} % of steps infeasible)",
        mode.name(),
        dt * 1e9 / steps as f64,
        100.0 * infeasible as f64 / steps as f64
    );
    println!(
        "size_of: MergeEnv {} B, Simulator {} B, Scenario {} B, SafetyFilter {} B, ChaCha8Rng {} B",
        std::mem::size_of::<MergeEnv>(),
        std::mem::size_of::<safemerge_core::Simulator>(),
        std::mem::size_of::<Scenario>(),
        std::mem::size_of::<safemerge_core::SafetyFilter>(),
        std::mem::size_of::<rand_chacha::ChaCha8Rng>()
    );
    let resets = 20_000;
    let t0 = std::time::Instant::now();
    for _ in 0..resets {
        env.reset(None, &mut obs);
    }
    let dt = t0.elapsed().as_secs_f64();
    println!("{resets} resets: {:.2} us/reset", dt * 1e6 / resets as f64);
}

/// `steps` env-steps of a batch of `n` envs (the same action pattern as the single env).
fn profile_batch(scn: Scenario, steps: usize, n: usize) {
    let mode = scn.filter.mode;
    let mut env = BatchEnv::new(n, scn, EnvConfig::default(), 0, Autoreset::NextStep).unwrap();
    let mut buf = env.buffers();
    env.reset(Some(0), &mut buf.obs).unwrap();
    let rounds = steps.div_ceil(n);
    let mut actions = vec![0.0; n * env.action_dim()];
    let t0 = std::time::Instant::now();
    let mut acc = 0.0;
    for k in 0..rounds {
        for (i, a) in actions.iter_mut().enumerate() {
            *a = (((k + i) * 7) % 11) as f64 / 5.0 - 1.0;
        }
        env.step(&actions, buf.out()).unwrap();
        acc += buf.reward.iter().sum::<f64>();
    }
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "{} env-steps ({}, batch of {n}) in {dt:.3} s: {:.1} ns/env-step (checksum {acc:.3})",
        rounds * n,
        mode.name(),
        dt * 1e9 / (rounds * n) as f64
    );
}
