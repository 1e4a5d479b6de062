//! Steps one env many times; a target for `perf record` / `valgrind --tool=callgrind`.
//! `cargo run -p safemerge-core --release --example profile_env -- 1000000`
use safemerge_core::{EnvConfig, MergeEnv, Scenario};

fn main() {
    let steps: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000);
    let mut env =
        MergeEnv::new(Scenario::named("random").unwrap(), EnvConfig::default(), 0).unwrap();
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
        "{steps} steps in {dt:.3} s: {:.1} ns/step (checksum {acc:.3}; {:.1} % of steps infeasible)",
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
