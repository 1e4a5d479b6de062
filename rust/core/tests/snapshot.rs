//! Saved states (`safemerge_core::snapshot`, Python's pickles): a restored env, simulator or
//! filter continues bit for bit as the original, and a damaged state is an error, not a panic.

use proptest::prelude::*;
use safemerge_core::snapshot::{restore, save};
use safemerge_core::{
    Agent, EnvConfig, FilterConfig, FilterInput, FilterMode, MergeEnv, SafetyFilter, Scenario,
    Simulator, Transition, Vec2,
};

fn env(scenario: &str, mode: FilterMode, seed: u64) -> MergeEnv {
    let mut scn = Scenario::named(scenario).unwrap();
    scn.filter.mode = mode;
    MergeEnv::new(scn, EnvConfig::default(), seed).unwrap()
}

/// A deterministic action sequence that brakes and accelerates.
fn action(k: usize) -> [f64; 1] {
    [((k as f64) * 0.37).sin()]
}

/// `n` steps from step `from` on; an episode's end resets without a seed (the stream continues).
fn run(e: &mut MergeEnv, from: usize, n: usize) -> Vec<(Vec<u32>, Transition)> {
    let mut obs = vec![0f32; e.obs_dim()];
    (from..from + n)
        .map(|k| {
            if e.done() {
                e.reset(None, &mut obs);
            }
            let tr = e.step(&action(k), &mut obs).unwrap();
            (obs.iter().map(|x| x.to_bits()).collect(), tr)
        })
        .collect()
}

fn same_bits(a: &[(Vec<u32>, Transition)], b: &[(Vec<u32>, Transition)]) {
    assert_eq!(a.len(), b.len());
    for (k, (x, y)) in a.iter().zip(b).enumerate() {
        assert_eq!(x.0, y.0, "observation at step {k}");
        assert_eq!(
            x.1.reward.to_bits(),
            y.1.reward.to_bits(),
            "reward at step {k}"
        );
        // PartialEq on the info would call NaN unequal; compare the debug text, which is exact.
        assert_eq!(format!("{:?}", x.1), format!("{:?}", y.1), "step {k}");
    }
}

#[test]
fn a_restored_env_continues_bit_for_bit_through_resets() {
    for mode in [FilterMode::Adaptive, FilterMode::Paper, FilterMode::Backup] {
        let mut a = env("random", mode, 3);
        run(&mut a, 0, 57);
        let bytes = save("MergeEnv", &a).unwrap();
        let mut b: MergeEnv = restore("MergeEnv", &bytes).unwrap();
        // 400 steps cross several episode ends: the resets draw from the saved stream.
        same_bits(&run(&mut a, 57, 400), &run(&mut b, 57, 400));
    }
}

#[test]
fn a_restored_simulator_keeps_its_stream_and_progress() {
    let mut a = Simulator::new(Scenario::named("random").unwrap(), 11).unwrap();
    for k in 0..30 {
        a.step(action(k)[0], None).unwrap();
    }
    let mut b: Simulator = restore("Simulator", &save("Simulator", &a).unwrap()).unwrap();
    assert_eq!(b.steps_done(), 30);
    assert_eq!(format!("{:?}", a.last()), format!("{:?}", b.last()));
    for _ in 0..3 {
        for k in 0..50 {
            let (x, y) = (
                a.step(action(k)[0], None).unwrap(),
                b.step(action(k)[0], None).unwrap(),
            );
            assert_eq!(format!("{x:?}"), format!("{y:?}"));
            assert_eq!(a.distances(), b.distances());
        }
        a.reset(None);
        b.reset(None);
        assert_eq!(a.ego(), b.ego());
    }
}

/// The paper rule's α predicted for the next step is state: a restored filter applies it.
#[test]
fn a_restored_filter_keeps_its_rules_state() {
    let cfg = FilterConfig {
        mode: FilterMode::Paper,
        ..FilterConfig::default()
    };
    let mut a = SafetyFilter::new(cfg).unwrap();
    let ego = Agent::new(Vec2::new(0.0, 0.0), Vec2::new(20.0, 0.0));
    let other = |x: f64| [Agent::new(Vec2::new(x, 0.0), Vec2::new(15.0, 0.0))];
    let call = |f: &mut SafetyFilter, x: f64| {
        f.filter(&FilterInput {
            ego: &ego,
            dir: Vec2::x(),
            others: &other(x),
            u_nominal: 2.0,
            // Below the α* of these states: the carried prediction raises α.
            alpha_nominal: Some(0.1),
            routes: None,
            others_bounds: None,
            others_id: safemerge_core::Ids::Unknown,
        })
    };
    let first = call(&mut a, 20.0);
    let mut b: SafetyFilter = restore("SafetyFilter", &save("SafetyFilter", &a).unwrap()).unwrap();
    let fresh = call(&mut SafetyFilter::new(cfg).unwrap(), 14.0);
    let (x, y) = (call(&mut a, 14.0), call(&mut b, 14.0));
    assert_eq!(format!("{x:?}"), format!("{y:?}"));
    // The carried prediction matters here: without it the decision differs.
    assert_ne!(x.alpha, fresh.alpha, "{first:?} {x:?} {fresh:?}");
}

#[test]
fn a_state_of_another_kind_or_inconsistent_settings_is_refused() {
    let e = env("default", FilterMode::Adaptive, 0);
    let bytes = save("MergeEnv", &e).unwrap();
    let err = restore::<Simulator>("Simulator", &bytes)
        .unwrap_err()
        .to_string();
    assert!(err.contains("MergeEnv"), "{err}");
    // A filter whose rule is not its mode's.
    let f = SafetyFilter::new(FilterConfig::default()).unwrap();
    let mut v: ciborium::Value =
        ciborium::from_reader(&save("SafetyFilter", &f).unwrap()[..]).unwrap();
    let text = format!("{v:?}").replace("Text(\"Adaptive\")", "Text(\"Fixed\")");
    assert_ne!(
        text,
        format!("{v:?}"),
        "the rule's tag is where the test expects it"
    );
    if let ciborium::Value::Map(top) = &mut v {
        for (k, val) in top.iter_mut() {
            if k.as_text() == Some("state") {
                if let ciborium::Value::Map(st) = val {
                    for (k2, v2) in st.iter_mut() {
                        if k2.as_text() == Some("rule") {
                            *v2 = ciborium::Value::Text("Fixed".into());
                        }
                    }
                }
            }
        }
    }
    let mut bad = Vec::new();
    ciborium::into_writer(&v, &mut bad).unwrap();
    let err = restore::<SafetyFilter>("SafetyFilter", &bad)
        .unwrap_err()
        .to_string();
    assert!(err.contains("filter.rule"), "{err}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    /// Any damaged byte gives an error or a valid value, never a panic; a value that decodes
    /// steps without panicking.
    #[test]
    fn damaged_states_never_panic(at in 0.0f64..1.0, byte in any::<u8>(), cut in any::<bool>()) {
        let mut e = env("random", FilterMode::Backup, 1);
        run(&mut e, 0, 20);
        let mut bytes = save("MergeEnv", &e).unwrap();
        let i = ((bytes.len() as f64 * at) as usize).min(bytes.len() - 1);
        if cut {
            bytes.truncate(i);
        } else {
            bytes[i] = byte;
        }
        if let Ok(mut back) = restore::<MergeEnv>("MergeEnv", &bytes) {
            let mut obs = vec![0f32; back.obs_dim()];
            back.reset(None, &mut obs);
            let _ = back.step(&[0.0], &mut obs);
        }
    }
}
