//! Bindings of `safemerge_server`: `serve`, the dm_env_rpc server, and the Rust client's step
//! timing for the benchmark. Both run with the GIL released.

use std::io::Write;

use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use safemerge_server as sms;

fn at_least_one(name: &str, v: Option<usize>, default: usize) -> PyResult<usize> {
    match v {
        None => Ok(default),
        Some(0) => Err(PyValueError::new_err(format!(
            "invalid value for `{name}`: 0 (expected an int >= 1)"
        ))),
        Some(n) => Ok(n),
    }
}

/// Serves dm_env_rpc v1 on host:port (port 0: a free one) until Ctrl-C (KeyboardInterrupt) or
/// another signal whose Python handler raises; prints the address it listens on first. A world
/// is a batch of envs created from the `gym.make` keywords plus `num_envs` and `seed`.
#[pyfunction]
#[pyo3(signature = (host="127.0.0.1", port=50051, *, max_worlds=None, max_num_envs=None, max_message_bytes=None))]
fn serve(
    py: Python<'_>,
    host: &str,
    port: u16,
    max_worlds: Option<usize>,
    max_num_envs: Option<usize>,
    max_message_bytes: Option<usize>,
) -> PyResult<()> {
    let d = sms::Limits::default();
    let config = sms::Config {
        host: host.to_string(),
        port,
        limits: sms::Limits {
            max_worlds: at_least_one("max_worlds", max_worlds, d.max_worlds)?,
            max_num_envs: at_least_one("max_num_envs", max_num_envs, d.max_num_envs)?,
            max_message_bytes: at_least_one(
                "max_message_bytes",
                max_message_bytes,
                d.max_message_bytes,
            )?,
        },
        handle_signals: false,
    };
    let mut raised: Option<PyErr> = None;
    let result = py.allow_threads(|| {
        sms::run(
            &config,
            |addr| {
                let mut out = std::io::stdout();
                let _ = writeln!(out, "safemerge serve: dm_env_rpc v1 on {addr}");
                let _ = out.flush();
            },
            // Python runs its signal handlers here (this is the thread that called serve).
            || {
                Python::with_gil(|py| py.check_signals())
                    .map_err(|e| raised = Some(e))
                    .is_err()
            },
        )
    });
    if let Some(e) = raised {
        return Err(e);
    }
    result.map_err(PyOSError::new_err)
}

/// Seconds per step round trip of the Rust client on a world of `num_envs` envs at `addr`
/// (host:port), after `warmup` steps, over `steps` steps.
#[pyfunction]
#[pyo3(signature = (addr, num_envs=1, warmup=100, steps=1000))]
fn client_step_seconds(
    py: Python<'_>,
    addr: &str,
    num_envs: usize,
    warmup: usize,
    steps: usize,
) -> PyResult<f64> {
    py.allow_threads(|| sms::bench::time_steps(addr, num_envs, warmup, steps))
        .map_err(PyOSError::new_err)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(serve, m)?)?;
    m.add_function(wrap_pyfunction!(client_step_seconds, m)?)?;
    Ok(())
}
