//! PyO3 bindings of safemerge-core, one file per core module; they convert types, the core
//! decides. This file is the module's init.

mod batch;
mod convert;
mod env;
mod error;
mod filter;
mod serve;
mod sim;
mod study;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    filter::register(m)?;
    sim::register(m)?;
    env::register(m)?;
    batch::register(m)?;
    study::register(m)?;
    serve::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
