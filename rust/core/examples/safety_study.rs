//! Seeded episodes of SafeMerge-v0 (the `random` scenario) per policy and filter mode, in
//! parallel: collisions, episodes below R_safe, success, mean |u − ū|, and the seeds that
//! collide. Episode i is seeded seed + i, as env i of a batch; the random policy's stream is
//! seeded per episode, so any split gives the same rows.
//!
//!     cargo run --release -p safemerge-core --example safety_study -- 1000000 0 adaptive,backup
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use safemerge_core::*;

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
    println!("policy    mode       episodes  collisions  below_R_safe  success  |u-ū|    wall_s  colliding seeds (first 30)");
    for policy in &policies {
        for &mode in &modes {
            let mut scn = Scenario::named("random").unwrap();
            scn.filter.mode = mode;
            let (lo, hi) = (scn.filter.u_min, scn.filter.u_max);
            let t = std::time::Instant::now();
            let res: Vec<(bool, bool, bool, f64, u64)> = (0..n)
                .into_par_iter()
                .map_init(
                    || MergeEnv::new(scn.clone(), EnvConfig::default(), seed0).unwrap(),
                    |env, i| {
                        let seed = seed0 + i;
                        let mut obs = vec![0f32; env.obs_dim()];
                        env.reset(Some(seed), &mut obs);
                        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                        let (mut col, mut vio, mut suc, mut du, mut steps) =
                            (false, false, false, 0.0, 0u64);
                        loop {
                            let a = match policy.as_str() {
                                "random" => rng.random_range(-1.0..=1.0),
                                _ => 2.0 * (0.0 - lo) / (hi - lo) - 1.0, // ū = 0
                            };
                            let tr = env.step(&[a], &mut obs).unwrap();
                            col |= tr.info.collision;
                            vio |= tr.info.cost > 0.0;
                            suc |= tr.info.success;
                            du += (tr.info.filter.u - tr.info.u_nominal).abs();
                            steps += 1;
                            if tr.terminated || tr.truncated {
                                break;
                            }
                        }
                        (col, vio, suc, du, steps)
                    },
                )
                .collect();
            let count =
                |f: fn(&(bool, bool, bool, f64, u64)) -> bool| res.iter().filter(|r| f(r)).count();
            let du: f64 = res.iter().map(|r| r.3).sum();
            let steps: u64 = res.iter().map(|r| r.4).sum();
            let seeds: Vec<u64> = res
                .iter()
                .enumerate()
                .filter(|(_, r)| r.0)
                .map(|(i, _)| seed0 + i as u64)
                .take(30)
                .collect();
            println!(
                "{policy:9} {:9} {n:9} {:11} {:13} {:8.4} {:7.4} {:7.1}  {seeds:?}",
                mode.name(),
                count(|r| r.0),
                count(|r| r.1),
                count(|r| r.2) as f64 / n as f64,
                du / steps as f64,
                t.elapsed().as_secs_f64()
            );
        }
    }
}
