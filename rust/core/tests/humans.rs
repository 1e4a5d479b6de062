//! Mode `backup` among humans who do not drive as the look-ahead's nominal prediction has it
//! (docs/design.md, "Humans who react"): the start the issue reported, a braking leader, the
//! kinds of collision, and what a scenario's population gives the filter.

use safemerge_core::{Contact, EnvConfig, FilterMode, MergeEnv, Scenario, Simulator};

/// One episode of `scenario` seeded `seed` under `mode` with the constant ū = `u` (m/s²):
/// (smallest distance, collided).
fn episode(scenario: Scenario, mode: FilterMode, seed: u64, u: f64) -> (f64, bool) {
    let mut scn = scenario;
    scn.filter.mode = mode;
    let (lo, hi) = (scn.filter.u_min, scn.filter.u_max);
    let mut env = MergeEnv::new(scn, EnvConfig::default(), seed).unwrap();
    let mut obs = vec![0f32; env.obs_dim()];
    env.reset(Some(seed), &mut obs);
    let action = [2.0 * (u - lo) / (hi - lo) - 1.0];
    let (mut min_d, mut collided) = (f64::INFINITY, false);
    loop {
        let tr = env.step(&action, &mut obs).unwrap();
        min_d = min_d.min(tr.info.min_distance);
        collided |= tr.info.collision;
        if tr.terminated || tr.truncated {
            return (min_d, collided);
        }
    }
}

/// The start the issue reported: SafeMerge-v0's seed 42021 with IDM humans and ū = 0. The
/// earlier rule (constant-speed prediction, following a stale commitment when no plan was valid)
/// collided at step 25 while `adaptive` kept 13.6 m. Now neither collides.
#[test]
fn the_reported_idm_start_is_survived() {
    let idm = Scenario::named("idm").unwrap();
    let (d_adaptive, c_adaptive) = episode(idm.clone(), FilterMode::Adaptive, 42021, 0.0);
    let (d_backup, c_backup) = episode(idm, FilterMode::Backup, 42021, 0.0);
    assert!(!c_adaptive && d_adaptive > 13.0, "adaptive {d_adaptive}");
    assert!(!c_backup && d_backup > 8.0, "backup {d_backup}");
}

/// A ramp vehicle that joins ahead of the ego brakes at 8 m/s² (its IDM b_max, behind a
/// main-lane vehicle braking at 7.1 m/s²) to a stop just past the merge point (`braking`'s seed
/// 44753, ū = 0). Braking from 20 m/s at U_min = -5 m/s², the ego stops
/// 4 s later. When the contingency's credit (1 m per second ahead) was uncapped, its required
/// distance fell below a vehicle length by then, and the ego ran into the stopped vehicle at
/// 1.6 m/s. Capped at 3 m, it stays clear.
#[test]
fn a_lead_that_brakes_to_a_stop_is_not_hit() {
    let braking = Scenario::named("braking").unwrap();
    let (d, collided) = episode(braking, FilterMode::Backup, 44753, 0.0);
    assert!(!collided && d > 5.0, "backup came to {d} m");
}

const BRAKING_LEAD: &str = r#"
    steps = 300
    [filter]
    alpha = 0.5
    [ego]
    s = -80.0
    v = 20.0
    noise = { cov = [[0.0, 0.0], [0.0, 0.0]] }
    [[vehicles]]
    lane = "main"
    s = -55.0
    v = 20.0
    driver = "idm"
    braking = { start = 2.0, duration = 4.0, decel = 7.0 }
    noise = { cov = [[0.0, 0.0], [0.0, 0.0]] }
"#;

/// A leader 25 m ahead brakes at 7 m/s² for 4 s (harder than the ego's U_min = -5 m/s²) while
/// the policy asks for full throttle. The one-step CBF closes in and collides; so does the
/// look-ahead when it assumes the leader keeps its speed, or brakes at most at 5 m/s². Assuming
/// its braking (the envelope's default -8 m/s²), braking from the next step is always kept
/// possible, and the ego stays behind it.
#[test]
fn a_braking_leader_is_survived_when_its_braking_is_assumed() {
    let run = |mode: FilterMode, envelope: [f64; 2]| {
        let mut scn = Scenario::from_toml(BRAKING_LEAD).unwrap();
        scn.filter.mode = mode;
        scn.filter.others_acc_bounds = envelope;
        let mut sim = Simulator::new(scn, 0).unwrap();
        let (mut min_d, mut kind) = (f64::INFINITY, Contact::None.code());
        for _ in 0..300 {
            let rec = sim.step(3.0, None).unwrap();
            min_d = min_d.min(rec.min_distance);
            if rec.collision {
                kind = rec.collision_kind;
                break;
            }
        }
        (min_d, kind)
    };
    let ahead = Contact::Ahead.code();
    assert_eq!(run(FilterMode::Adaptive, [-8.0, 0.0]).1, ahead);
    assert_eq!(run(FilterMode::Backup, [0.0, 0.0]).1, ahead);
    assert_eq!(run(FilterMode::Backup, [-5.0, 0.0]).1, ahead);
    let (d, kind) = run(FilterMode::Backup, [-8.0, 0.0]);
    assert_eq!(kind, Contact::None.code());
    assert!(d > 6.0, "{d}");
}

/// Each kind of contact by hand: the nearest vehicle ahead on the ego's path, behind on it, and
/// on the ramp before the merge point.
#[test]
fn collisions_are_classified_by_where_the_other_was() {
    let crash = |lane: &str, s: f64, v: f64, ego_v: f64| {
        let toml = format!(
            r#"
            [ego]
            s = -40.0
            v = {ego_v}
            noise = {{ cov = [[0.0, 0.0], [0.0, 0.0]] }}
            [[vehicles]]
            lane = "{lane}"
            s = {s}
            v = {v}
            noise = {{ cov = [[0.0, 0.0], [0.0, 0.0]] }}
            "#
        );
        let mut scn = Scenario::from_toml(&toml).unwrap();
        scn.filter.mode = FilterMode::None;
        let mut sim = Simulator::new(scn, 0).unwrap();
        for _ in 0..200 {
            let rec = sim.step(0.0, None).unwrap();
            if rec.collision {
                return Contact::ALL[rec.collision_kind as usize];
            }
        }
        Contact::None
    };
    // The ego runs into a slower vehicle ahead on the main road.
    assert_eq!(crash("main", -20.0, 10.0, 20.0), Contact::Ahead);
    // A faster one from behind runs into the ego.
    assert_eq!(crash("main", -60.0, 30.0, 20.0), Contact::Behind);
    // A ramp vehicle reaching the merge point beside the ego.
    assert_eq!(crash("ramp", -40.0, 20.0, 20.0), Contact::Side);
}

/// What a randomized scenario's population gives the filter: every human's bounds come from its
/// drawn driver (IDM family: brakes at its b_max, accelerates at its a_max up to its desired
/// speed; never beyond what the drawn parameters allow).
#[test]
fn a_population_draws_drivers_within_its_ranges() {
    let scn = Scenario::named("interactive").unwrap();
    let ranges = scn.random.clone().unwrap().drivers;
    let mut sim = Simulator::new(scn, 0).unwrap();
    let mut kinds = std::collections::HashSet::new();
    let mut followers = 0;
    for seed in 0..300 {
        sim.reset(Some(seed));
        for m in sim.others() {
            let d = &m.driver;
            kinds.insert(format!("{:?}", d.kind));
            let r = ranges.iter().find(|r| r.driver == d.kind).unwrap();
            for (x, [lo, hi]) in [
                (d.idm.a_max, r.a_max),
                (d.idm.b_max, r.b_max),
                (d.idm.headway, r.headway),
                (d.cooperation, r.cooperation),
            ] {
                assert!(
                    lo <= x && x <= hi,
                    "{x} outside [{lo}, {hi}] for {:?}",
                    d.kind
                );
            }
            if let Some(e) = d.braking {
                assert!(e.decel <= d.idm.b_max);
            }
            assert!(d.may_brake, "every kind may brake in this population");
            let b = d.bounds(m.v);
            assert_eq!(b.lo, -d.idm.b_max);
            followers +=
                usize::from(m.lane == safemerge_core::world::Lane::Main && m.s < sim.ego().s);
        }
    }
    assert_eq!(kinds.len(), 3, "{kinds:?}");
    // Drawn half the time; the start rule turns down some of the starts it makes (measured: 96
    // of 300 starts keep one).
    assert!(followers > 60, "{followers} followers in 300 starts");
}
