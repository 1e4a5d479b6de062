//! Seeded episodes of a scenario (default `random`, SafeMerge-v0's) per policy and filter mode,
//! in parallel: collisions (and of them the ego-responsible ones: the ego hit a vehicle ahead on
//! its path), episodes below R_safe, success, mean |u − ū|, and the seeds that collide. Episode
//! i is seeded seed + i, as env i of a batch; the random policy's stream is seeded per episode,
//! so any split gives the same rows. With both `adaptive` and `backup`, a line per policy counts
//! the starts that `backup` loses and `adaptive` does not. Policies: `constant` (ū = 0),
//! `random`, `full` (throttle). The scenario is a built-in name or a TOML path (the kinds of human: `envs/humans/*.toml`,
//! `interactive`).
//!
//!     cargo run --release -p safemerge-core --example safety_study -- 1000000 0 adaptive,backup
//!     cargo run --release -p safemerge-core --example safety_study -- \
//!         1000000 1000000 adaptive,backup random,constant,full envs/humans/braking.toml
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use safemerge_core::*;

const POLICIES: [&str; 3] = ["constant", "random", "full"];

/// One episode's outcome.
struct Outcome {
    /// The collision's kind (0: none; `Contact::code`).
    kind: i64,
    /// The first step was feasible (in mode `backup`: a valid plan existed at the start under
    /// the envelope, so the start had a way out).
    first_feasible: bool,
    below: bool,
    success: bool,
    sum_du: f64,
    steps: u64,
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: u64 = args.get(1).map_or(20_000, |s| s.parse().expect("episodes"));
    let seed0: u64 = args.get(2).map_or(0, |s| s.parse().expect("seed"));
    let modes: Vec<FilterMode> = args
        .get(3)
        .map_or("adaptive,backup", |s| s.as_str())
        .split(',')
        .map(|m| FilterMode::parse(m).expect("mode"))
        .collect();
    let policies: Vec<String> = args
        .get(4)
        .map_or("constant,random", |s| s.as_str())
        .split(',')
        .map(String::from)
        .collect();
    if let Some(p) = policies.iter().find(|p| !POLICIES.contains(&p.as_str())) {
        panic!("policy {p:?}: choose from {POLICIES:?}");
    }
    let scenario = args.get(5).map_or("random", |s| s.as_str());
    let base = if scenario.ends_with(".toml") {
        Scenario::load(scenario)
    } else {
        Scenario::named(scenario)
    }
    .unwrap_or_else(|e| panic!("scenario {scenario:?}: {e}"));
    let ahead = Contact::Ahead.code();
    println!("scenario {}", base.name);
    // from_way_out (mode backup): collisions in episodes whose first step had a valid plan.
    println!("policy    mode       episodes  collisions  ego_resp  below_R_safe  success  |u-ū|    wall_s  from_way_out  colliding seeds (first 30)");
    for policy in &policies {
        // Per mode, which episodes collided: to count the starts one mode loses and another not.
        let mut collided: Vec<(FilterMode, Vec<bool>)> = Vec::new();
        for &mode in &modes {
            let mut scn = base.clone();
            scn.filter.mode = mode;
            let (lo, hi) = (scn.filter.u_min, scn.filter.u_max);
            let t = std::time::Instant::now();
            let res: Vec<Outcome> = (0..n)
                .into_par_iter()
                .map_init(
                    || MergeEnv::new(scn.clone(), EnvConfig::default(), seed0).unwrap(),
                    |env, i| {
                        let seed = seed0 + i;
                        let mut obs = vec![0f32; env.obs_dim()];
                        env.reset(Some(seed), &mut obs);
                        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                        let mut o = Outcome {
                            kind: 0,
                            first_feasible: false,
                            below: false,
                            success: false,
                            sum_du: 0.0,
                            steps: 0,
                        };
                        loop {
                            let a = match policy.as_str() {
                                "random" => rng.random_range(-1.0..=1.0),
                                "full" => 1.0,
                                _ => 2.0 * (0.0 - lo) / (hi - lo) - 1.0, // ū = 0
                            };
                            let tr = env.step(&[a], &mut obs).unwrap();
                            if o.steps == 0 {
                                o.first_feasible = tr.info.filter.feasible;
                            }
                            if tr.info.collision && o.kind == 0 {
                                o.kind = tr.info.collision_kind;
                            }
                            o.below |= tr.info.cost > 0.0;
                            o.success |= tr.info.success;
                            o.sum_du += (tr.info.filter.u - tr.info.u_nominal).abs();
                            o.steps += 1;
                            if tr.terminated || tr.truncated {
                                break;
                            }
                        }
                        o
                    },
                )
                .collect();
            let count = |f: &dyn Fn(&Outcome) -> bool| res.iter().filter(|r| f(r)).count();
            let du: f64 = res.iter().map(|r| r.sum_du).sum();
            let steps: u64 = res.iter().map(|r| r.steps).sum();
            let seeds: Vec<u64> = res
                .iter()
                .enumerate()
                .filter(|(_, r)| r.kind != 0)
                .map(|(i, _)| seed0 + i as u64)
                .take(30)
                .collect();
            println!(
                "{policy:9} {:9} {n:9} {:11} {:9} {:13} {:8.4} {:7.4} {:7.1}  {:>12}  {seeds:?}",
                mode.name(),
                count(&|r| r.kind != 0),
                count(&|r| r.kind == ahead),
                count(&|r| r.below),
                count(&|r| r.success) as f64 / n as f64,
                du / steps as f64,
                t.elapsed().as_secs_f64(),
                if mode == FilterMode::Backup {
                    count(&|r| r.kind != 0 && r.first_feasible).to_string()
                } else {
                    "-".into()
                },
            );
            collided.push((mode, res.iter().map(|r| r.kind != 0).collect()));
        }
        let of = |m: FilterMode| collided.iter().find(|c| c.0 == m).map(|c| &c.1);
        if let (Some(a), Some(b)) = (of(FilterMode::Adaptive), of(FilterMode::Backup)) {
            let only: Vec<u64> = (0..n as usize)
                .filter(|&i| b[i] && !a[i])
                .map(|i| seed0 + i as u64)
                .collect();
            println!(
                "{policy:9} backup collides on {} starts where adaptive does not (first 30: {:?})",
                only.len(),
                &only[..only.len().min(30)]
            );
        }
    }
}
