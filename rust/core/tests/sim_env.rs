//! Simulator, env and batch: determinism, batch/single equivalence, scenario errors.

use safemerge_core::{
    Autoreset, BatchEnv, EnvConfig, Error, FilterMode, MergeEnv, Scenario, Simulator,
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
        let actions: Vec<f64> = (0..n)
            .map(|i| ((k * 7 + i * 3) % 11) as f64 / 5.0 - 1.0)
            .collect();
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
    let (lo, hi) = (scn.random.unwrap().ego_s, scn.random.unwrap().ego_v);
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
