//! Simulator, env and batch: determinism, batch/single equivalence, scenario errors.

use proptest::prelude::*;
use safemerge_core::{
    Autoreset, BatchEnv, EnvConfig, Error, Fields, FilterMode, MergeEnv, Scenario, Simulator,
    StepInfo,
};

#[test]
fn every_embedded_scenario_parses() {
    for (name, _) in safemerge_core::world::scenario::EMBEDDED {
        let s = Scenario::named(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(s.steps > 0);
    }
}

#[test]
fn unknown_and_ill_typed_fields_are_rejected_with_their_name() {
    let e = Scenario::from_toml("stepz = 3").unwrap_err();
    assert!(e.to_string().contains("stepz"), "{e}");
    let e = Scenario::from_toml("[filter]\neta = \"high\"").unwrap_err();
    assert!(
        matches!(&e, Error::Parse { field, .. } if field == "scenario.filter.eta"),
        "{e}"
    );
    let e = Scenario::from_toml("[[vehicles]]\n[[vehicles]]\nlane = \"sidewalk\"").unwrap_err();
    assert!(
        e.to_string()
            .starts_with("invalid value for `scenario.vehicles[1].lane`"),
        "{e}"
    );
    let e = Scenario::from_toml("[filter]\neta = 1.5").unwrap_err();
    assert!(
        matches!(&e, Error::InvalidParam { field, .. } if field == "filter.eta"),
        "{e}"
    );
    let e = Scenario::from_toml("[[vehicles]]\nnoise = { cov = [[1.0, 0.0], [0.0, -1.0]] }")
        .unwrap_err();
    assert!(e.to_string().contains("vehicles[0].noise.cov"), "{e}");
}

#[test]
fn seeded_runs_are_bit_identical_and_seeds_matter() {
    let run = |seed| {
        let mut sim = Simulator::new(Scenario::named("random").unwrap(), seed).unwrap();
        (0..200)
            .map(|k| {
                sim.step_unchecked((k % 7) as f64 - 3.0, None)
                    .min_distance
                    .to_bits()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
}

#[test]
fn batch_env_i_is_the_single_env_seeded_seed_plus_i() {
    let (n, seed) = (5usize, 40u64);
    let scn = Scenario::named("random").unwrap();
    let cfg = EnvConfig::default();
    let mut batch = BatchEnv::new(n, scn.clone(), cfg, seed, Autoreset::SameStep).unwrap();
    let d = batch.obs_dim();
    let mut singles: Vec<MergeEnv> = (0..n)
        .map(|i| MergeEnv::new(scn.clone(), cfg, seed + i as u64).unwrap())
        .collect();
    let mut buf = batch.buffers();
    batch.reset(Some(seed), &mut buf.obs).unwrap();
    let mut single_obs = vec![0.0f32; d];
    let mut ended = 0;
    for k in 0..600 {
        let actions = pattern_actions(n, k);
        batch.step(&actions, buf.out()).unwrap();
        let b = &buf;
        for (i, e) in singles.iter_mut().enumerate() {
            let tr = e.step(&actions[i..i + 1], &mut single_obs).unwrap();
            assert_eq!(b.reward[i].to_bits(), tr.reward.to_bits());
            assert_eq!(
                (b.terminated[i], b.truncated[i]),
                (tr.terminated, tr.truncated)
            );
            if tr.terminated || tr.truncated {
                assert!(b.reset_flag[i]);
                assert_eq!(&b.final_obs[i * d..(i + 1) * d], &single_obs[..]);
                e.reset(None, &mut single_obs);
                ended += 1;
            }
            assert_eq!(
                &b.obs[i * d..(i + 1) * d],
                &single_obs[..],
                "env {i} step {k}"
            );
        }
    }
    assert!(ended >= n, "the comparison should cross autoresets");
}

/// Every info field's bits, in order (NaN and ±∞ compare by their bits).
/// Step `k`'s actions for `n` envs: a fixed pattern over [-1, 1], different per env and step.
fn pattern_actions(n: usize, k: usize) -> Vec<f64> {
    (0..n)
        .map(|i| ((k * 7 + i * 3) % 11) as f64 / 5.0 - 1.0)
        .collect()
}

fn info_bits(info: &StepInfo) -> Vec<u64> {
    let mut out = Vec::new();
    info.visit(&mut |_, v| out.push(v.to_bits()));
    out
}

/// Steps a batch of `n` envs seeded `seed` (filter `mode`, autoreset `auto`) and `n` single
/// envs seeded `seed + i` side by side for `steps` steps with the same actions, and checks that
/// every output of env i (observation, reward, flags, every info field, the final observation)
/// is the single env's, bit for bit, across autoresets. Returns the episodes ended.
fn check_batch_against_singles(
    n: usize,
    seed: u64,
    mode: FilterMode,
    auto: Autoreset,
    steps: usize,
    action_seed: u64,
) -> usize {
    let mut scn = Scenario::named("random").unwrap();
    scn.filter.mode = mode;
    // Short episodes, so that a few steps cross autoresets (truncation by the time limit).
    scn.steps = 40;
    let cfg = EnvConfig::default();
    let mut batch = BatchEnv::new(n, scn.clone(), cfg, seed, auto).unwrap();
    let d = batch.obs_dim();
    let mut singles: Vec<MergeEnv> = (0..n)
        .map(|i| MergeEnv::new(scn.clone(), cfg, seed.wrapping_add(i as u64)).unwrap())
        .collect();
    let mut buf = batch.buffers();
    let mut single_obs = vec![0.0f32; d];
    // The batch starts where `new` left it; the singles too: compare the first observation.
    batch
        .reset_masked(None, &vec![false; n], &mut buf.obs)
        .unwrap();
    for (i, e) in singles.iter_mut().enumerate() {
        e.observe(&mut single_obs);
        assert_eq!(
            &buf.obs[i * d..(i + 1) * d],
            &single_obs[..],
            "start of env {i}"
        );
    }
    let mut ended = 0;
    let mut x = action_seed | 1;
    for k in 0..steps {
        // A cheap deterministic stream of actions in [-1.2, 1.2] (some clipped).
        let actions: Vec<f64> = (0..n)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                (x % 2401) as f64 / 1000.0 - 1.2
            })
            .collect();
        batch.step(&actions, buf.out()).unwrap();
        for (i, e) in singles.iter_mut().enumerate() {
            let row = i * d..(i + 1) * d;
            let what = format!("env {i} of {n}, seed {seed}, {}, step {k}", mode.name());
            if auto == Autoreset::NextStep && e.done() {
                e.reset(None, &mut single_obs);
                assert!(buf.reset_flag[i], "{what}");
                assert_eq!(buf.reward[i], 0.0, "{what}");
                assert_eq!(&buf.obs[row], &single_obs[..], "{what}");
                continue;
            }
            let tr = e.step(&actions[i..i + 1], &mut single_obs).unwrap();
            assert_eq!(buf.reward[i].to_bits(), tr.reward.to_bits(), "{what}");
            assert_eq!(
                (buf.terminated[i], buf.truncated[i]),
                (tr.terminated, tr.truncated),
                "{what}"
            );
            assert_eq!(info_bits(&buf.info[i]), info_bits(&tr.info), "{what}");
            let ends = tr.terminated || tr.truncated;
            ended += usize::from(ends);
            if auto == Autoreset::SameStep {
                assert_eq!(buf.reset_flag[i], ends, "{what}");
                if ends {
                    assert_eq!(&buf.final_obs[row.clone()], &single_obs[..], "{what}");
                    e.reset(None, &mut single_obs);
                }
            } else {
                assert!(!buf.reset_flag[i], "{what}");
            }
            assert_eq!(&buf.obs[row], &single_obs[..], "{what}");
        }
    }
    ended
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Env i of a batch seeded s is the single env seeded s + i, bit for bit, whatever the seed,
    /// the batch size, the filter mode (`backup` included) and the autoreset mode.
    #[test]
    fn batch_env_i_is_single_env_s_plus_i_for_any_seed_size_and_filter(
        seed in any::<u64>(),
        n in 1usize..7,
        mode in prop::sample::select(FilterMode::ALL.to_vec()),
        same_step in any::<bool>(),
        action_seed in any::<u64>(),
    ) {
        let auto = if same_step { Autoreset::SameStep } else { Autoreset::NextStep };
        let ended = check_batch_against_singles(n, seed, mode, auto, 90, action_seed);
        prop_assert!(ended >= n, "90 steps of 40-step episodes end at least one episode per env");
    }
}

/// The same equivalence for a batch large enough to be stepped in parallel chunks (rayon), in
/// both autoreset modes and with `backup`.
#[test]
fn a_parallel_batch_is_the_single_envs_too() {
    for (mode, auto) in [
        (FilterMode::Adaptive, Autoreset::NextStep),
        (FilterMode::Backup, Autoreset::SameStep),
    ] {
        let ended = check_batch_against_singles(300, u64::MAX - 150, mode, auto, 45, 7);
        assert!(ended >= 300);
    }
}

/// The info columns a step writes (`InfoOut::Columns`, what the vector envs return) hold the
/// values of the rows a twin batch writes (`InfoOut::Rows`), bit for bit, for a selection of
/// keys out of their order, on one thread (n = 5) and split across the pool's chunks (n = 700).
#[test]
fn info_columns_written_by_the_step_are_the_rows() {
    use safemerge_core::env::{Column, InfoKeys, InfoOut};
    let chosen = ["success", "backup", "u_safe", "collision", "min_distance"];
    let keys = InfoKeys::select(&chosen).unwrap();
    let field = |name: &str| StepInfo::names().iter().position(|n| *n == name).unwrap();
    for n in [5usize, 700] {
        let mut scn = Scenario::named("random").unwrap();
        scn.filter.mode = FilterMode::Backup;
        let mut rows =
            BatchEnv::new(n, scn.clone(), EnvConfig::default(), 7, Autoreset::SameStep).unwrap();
        let mut cols = BatchEnv::new(n, scn, EnvConfig::default(), 7, Autoreset::SameStep).unwrap();
        let (mut rb, mut cb) = (rows.buffers(), cols.buffers());
        let (mut success, mut backup, mut u, mut collision, mut dist) = (
            vec![true; n],
            vec![-1i64; n],
            vec![f64::NAN; n],
            vec![true; n],
            vec![f64::NAN; n],
        );
        let mut steps_with_success = 0;
        for k in 0..120 {
            let actions = pattern_actions(n, k);
            rows.step(&actions, rb.out()).unwrap();
            let out = cb.out();
            let info = InfoOut::Columns(
                &keys,
                vec![
                    Column::Bool(&mut success),
                    Column::Int(&mut backup),
                    Column::F64(&mut u),
                    Column::Bool(&mut collision),
                    Column::F64(&mut dist),
                ],
            );
            cols.step(&actions, safemerge_core::BatchOut { info, ..out })
                .unwrap();
            assert_eq!(cb.obs, rb.obs, "n = {n}, step {k}");
            for (i, r) in rb.info.iter().enumerate() {
                let want = info_bits(r);
                let what = format!("n = {n}, step {k}, env {i}");
                assert_eq!(success[i] as u64, want[field("success")], "{what}");
                assert_eq!(backup[i] as u64, want[field("backup")], "{what}");
                assert_eq!(u[i].to_bits(), want[field("u_safe")], "{what}");
                assert_eq!(collision[i] as u64, want[field("collision")], "{what}");
                assert_eq!(dist[i].to_bits(), want[field("min_distance")], "{what}");
            }
            steps_with_success += usize::from(success.iter().any(|&s| s));
        }
        assert!(
            steps_with_success > 0,
            "n = {n}: no episode succeeded, the bools went untested"
        );
    }
}

/// A masked reset resets the masked envs and writes the current observation of the others
/// (what their last step wrote), so the whole buffer holds the batch's observation.
#[test]
fn a_masked_reset_writes_every_row() {
    let scn = Scenario::named("random").unwrap();
    let mut batch = BatchEnv::new(4, scn, EnvConfig::default(), 9, Autoreset::NextStep).unwrap();
    let mut buf = batch.buffers();
    batch.reset(Some(9), &mut buf.obs).unwrap();
    for _ in 0..5 {
        batch.step(&[0.3, -0.2, 1.0, 0.0], buf.out()).unwrap();
    }
    let stepped = buf.obs.clone();
    let mut obs = vec![f32::NAN; stepped.len()];
    batch
        .reset_masked(Some(100), &[false, true, false, false], &mut obs)
        .unwrap();
    let d = batch.obs_dim();
    let mut fresh = MergeEnv::new(
        Scenario::named("random").unwrap(),
        EnvConfig::default(),
        101,
    )
    .unwrap();
    let mut want = vec![0.0; d];
    fresh.reset(Some(101), &mut want);
    assert_eq!(&obs[d..2 * d], &want[..], "env 1 is the env seeded 100 + 1");
    for i in [0, 2, 3] {
        assert_eq!(
            &obs[i * d..(i + 1) * d],
            &stepped[i * d..(i + 1) * d],
            "env {i}"
        );
    }
    let mut obs2 = vec![f32::NAN; stepped.len()];
    batch
        .reset_seeds(
            &[None, None, Some(5), None],
            Some(&[false, false, true, false]),
            &mut obs2,
        )
        .unwrap();
    assert_eq!(&obs2[..2 * d], &obs[..2 * d]);
    assert_eq!(&obs2[3 * d..], &obs[3 * d..]);
}

#[test]
fn bad_actions_leave_the_batch_untouched() {
    let scn = Scenario::named("random").unwrap();
    let mut batch = BatchEnv::new(3, scn, EnvConfig::default(), 0, Autoreset::NextStep).unwrap();
    let mut buf = batch.buffers();
    batch.reset(Some(0), &mut buf.obs).unwrap();
    let before: Vec<f64> = batch.envs().iter().map(|e| e.sim().ego().s).collect();
    let err = batch.step(&[0.0, f64::NAN, 0.0], buf.out()).unwrap_err();
    assert!(err.to_string().contains("actions[1, 0]"), "{err}");
    let after: Vec<f64> = batch.envs().iter().map(|e| e.sim().ego().s).collect();
    assert_eq!(before, after);
}

#[test]
fn adaptive_filter_keeps_the_default_scenario_safe_where_none_collides() {
    let run = |mode| {
        let mut scn = Scenario::named("default").unwrap();
        scn.filter.mode = mode;
        let mut sim = Simulator::new(scn, 0).unwrap();
        let u = sim.scenario_u_nominal();
        (0..300)
            .map(|_| sim.step_unchecked(u, None))
            .fold(f64::INFINITY, |m, r| m.min(r.min_distance))
    };
    // Adaptive keeps R_safe (8 m) at this seed, not merely clear of a collision (5 m).
    assert!(run(FilterMode::Adaptive) > 8.0);
    assert!(run(FilterMode::None) < 5.0);
}

#[test]
fn randomized_starts_draw_s_and_v_and_keep_the_rest_of_the_ego() {
    let mut scn = Scenario::named("random").unwrap();
    scn.ego.noise.cov = [[0.5, 0.1], [0.1, 0.3]];
    scn.ego.d = 0.25;
    let (lo, hi) = (
        scn.random.as_ref().unwrap().ego_s,
        scn.random.as_ref().unwrap().ego_v,
    );
    let mut sim = Simulator::new(scn, 3).unwrap();
    for seed in 0..20 {
        sim.reset(Some(seed));
        let ego = sim.ego();
        assert_eq!(ego.noise_cov.m11, 0.5);
        assert_eq!(ego.noise_cov.m12, 0.1);
        assert_eq!(ego.noise_cov.m22, 0.3);
        assert_eq!(ego.d, 0.25);
        assert!((lo[0]..lo[1]).contains(&ego.s) && (hi[0]..hi[1]).contains(&ego.v));
    }
}

#[test]
fn routes_start_at_each_vehicle_and_follow_its_lane() {
    use safemerge_core::world::Lane;
    let mut sim = Simulator::new(Scenario::named("two_vehicles_case1").unwrap(), 0).unwrap();
    for _ in 0..3 {
        sim.step_unchecked(0.0, None);
    }
    let (ego, others) = sim.routes();
    let road = *sim.road();
    assert_eq!(ego.start, sim.ego().position(&road));
    assert_eq!(ego.dir, sim.ego().tangent(&road));
    assert_eq!(others.len(), sim.others().len());
    for (r, m) in others.iter().zip(sim.others()) {
        assert_eq!((r.start, r.dir), (m.position(&road), m.tangent(&road)));
        let on_ramp = m.lane == Lane::Ramp && m.s < 0.0;
        assert_eq!(r.len, if on_ramp { -m.s } else { f64::INFINITY });
        // Beyond the merge point the route runs along the main road at the vehicle's offset.
        let p = r.at(r.len.min(1e3) + 10.0);
        assert!(
            (p.y - m.d
                * if on_ramp {
                    road.normal(m.lane, m.s).y
                } else {
                    1.0
                })
            .abs()
                < 1e-9
        );
    }
}

#[test]
fn scenarios_round_trip_through_toml() {
    for (name, _) in safemerge_core::world::scenario::EMBEDDED {
        let s = Scenario::named(name).unwrap();
        let text = s.to_toml().unwrap();
        assert_eq!(Scenario::from_toml(&text).unwrap(), s, "{name}");
    }
}
