//! The one mapping of the core's error to Python.

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::PyErr;
use safemerge_core as smc;

/// `ValueError` naming the field and the value; `RuntimeError` for a call in the wrong state.
pub fn py_err(e: smc::Error) -> PyErr {
    match e {
        smc::Error::State(m) => PyRuntimeError::new_err(m),
        other => PyValueError::new_err(other.to_string()),
    }
}

/// A Python callback's error or the core's, for core loops that call back into Python.
pub struct CallbackErr(pub PyErr);

impl From<smc::Error> for CallbackErr {
    fn from(e: smc::Error) -> Self {
        CallbackErr(py_err(e))
    }
}

impl From<PyErr> for CallbackErr {
    fn from(e: PyErr) -> Self {
        CallbackErr(e)
    }
}
