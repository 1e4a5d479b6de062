//! Saved states (what Python's `pickle` stores for the env, the simulator and the filter): the
//! value with its kind and a format version, encoded as CBOR. CBOR because it is binary and
//! compact, self-describing (every serde attribute of the configurations works as in TOML), and
//! exact for every f64, NaN and ±∞ included (JSON has neither).
//!
//! A restored value continues bit for bit as the saved one would have: the RNG stream, the rule's
//! state and the episode's progress are part of the state; scratch buffers and derived values
//! (distances, the road, k·Φ⁻¹(η)) are rebuilt. A state that does not decode, or decodes to values
//! that fail the configuration checks, is an [`Error`], never a panic.
//!
//! This file is the format (the envelope, its version, the errors); what each value's state holds
//! is written beside the value, as a private `…State` struct its `#[serde(into, try_from)]`
//! names (`FilterState` in filter/safety.rs, `SimState` in world/sim.rs, `EnvState` in
//! env/merge.rs). They stay there on purpose: the conversions read and check the value's
//! private fields, and here they would make this file import the filter, the world and the env
//! while those name their state structs from here, a circle (tests/rust_module_cycles.py).

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

const FORMAT: &str = "safemerge-state";
/// Bumped when a saved state of the previous layout no longer decodes to the same value.
const VERSION: u32 = 1;

#[derive(Serialize)]
struct Envelope<'a, T> {
    format: &'a str,
    version: u32,
    kind: &'a str,
    state: &'a T,
}

#[derive(Deserialize)]
struct Opened {
    format: String,
    version: u32,
    kind: String,
    state: ciborium::Value,
}

fn bad(message: impl std::fmt::Display) -> Error {
    Error::Parse {
        field: "state".into(),
        message: message.to_string(),
    }
}

/// What is wrong with bytes that do not open as a saved state.
fn not_a_state<E: std::fmt::Debug>(e: ciborium::de::Error<E>) -> Error {
    bad(match e {
        ciborium::de::Error::Semantic(_, m) => format!("not a saved state ({m})"),
        ciborium::de::Error::Syntax(at) => format!("not a saved state (bad byte at offset {at})"),
        ciborium::de::Error::Io(_) => "not a saved state (truncated)".into(),
        ciborium::de::Error::RecursionLimitExceeded => "not a saved state (nested too deep)".into(),
    })
}

/// `value` saved as a state of `kind` (e.g. "MergeEnv").
pub fn save<T: Serialize>(kind: &str, value: &T) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    ciborium::into_writer(
        &Envelope {
            format: FORMAT,
            version: VERSION,
            kind,
            state: value,
        },
        &mut out,
    )
    .map_err(|e| Error::State(format!("cannot save the {kind} state: {e}")))?;
    Ok(out)
}

/// A value of `kind` restored from [`save`]'s bytes; every configuration is validated again.
pub fn restore<T: DeserializeOwned>(kind: &str, bytes: &[u8]) -> Result<T> {
    let opened: Opened = ciborium::from_reader(bytes).map_err(not_a_state)?;
    if opened.format != FORMAT {
        return Err(bad(format!(
            "not a saved state (format {:?})",
            opened.format
        )));
    }
    if opened.version != VERSION {
        return Err(bad(format!(
            "a state of format version {}, this build reads version {VERSION}",
            opened.version
        )));
    }
    if opened.kind != kind {
        return Err(bad(format!(
            "a saved {} state, expected a {kind} state",
            opened.kind
        )));
    }
    opened.state.deserialized().map_err(|e| match e {
        ciborium::value::Error::Custom(m) => bad(m),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Probe {
        x: f64,
        y: Vec<f64>,
    }

    #[test]
    fn round_trip_is_exact_for_every_float() {
        let p = Probe {
            x: f64::NAN,
            y: vec![
                f64::INFINITY,
                -0.0,
                0.1 + 0.2,
                f64::MIN_POSITIVE / 3.0,
                -1e308,
            ],
        };
        let back: Probe = restore("Probe", &save("Probe", &p).unwrap()).unwrap();
        assert!(back.x.is_nan());
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back.y), bits(&p.y));
    }

    #[test]
    fn wrong_kind_garbage_and_truncation_are_errors() {
        let bytes = save("Probe", &Probe { x: 1.0, y: vec![] }).unwrap();
        let err = restore::<Probe>("Other", &bytes).unwrap_err().to_string();
        assert!(err.contains("`state`") && err.contains("Probe"), "{err}");
        for junk in [&b""[..], b"garbage", &bytes[..bytes.len() / 2]] {
            let err = restore::<Probe>("Probe", junk).unwrap_err().to_string();
            assert!(err.starts_with("invalid value for `state`"), "{err}");
        }
    }
}
