//! The core's single error type. The bindings map every variant to `ValueError`.

use std::fmt;

/// Everything that can go wrong on user input. Each variant names the field and the value.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// A parameter has a value outside its domain.
    InvalidParam {
        field: String,
        value: String,
        expected: String,
    },
    /// An array has the wrong shape.
    Shape {
        field: String,
        got: String,
        expected: String,
    },
    /// A configuration (TOML, a dict) could not be read: `field` is the path of the bad field
    /// (e.g. `road.ramp_angle_deg`), `message` what was wrong with it.
    Parse { field: String, message: String },
    /// The operation needs a state that is not there (e.g. `step` before `reset`).
    State(String),
}

impl Error {
    pub fn param(
        field: impl Into<String>,
        value: impl fmt::Display,
        expected: impl Into<String>,
    ) -> Self {
        Error::InvalidParam {
            field: field.into(),
            value: value.to_string(),
            expected: expected.into(),
        }
    }
    pub fn shape(
        field: impl Into<String>,
        got: impl Into<String>,
        expected: impl Into<String>,
    ) -> Self {
        Error::Shape {
            field: field.into(),
            got: got.into(),
            expected: expected.into(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::InvalidParam {
                field,
                value,
                expected,
            } => {
                write!(
                    f,
                    "invalid value for `{field}`: {value} (expected {expected})"
                )
            }
            Error::Shape {
                field,
                got,
                expected,
            } => {
                write!(
                    f,
                    "wrong shape for `{field}`: got {got}, expected {expected}"
                )
            }
            Error::Parse { field, message } => {
                write!(f, "invalid value for `{field}`: {message}")
            }
            Error::State(msg) => write!(f, "{msg}"),
        }
    }
}

impl std::error::Error for Error {}

pub type Result<T> = std::result::Result<T, Error>;

/// Deserializes a configuration; an error names the path of the bad field, under `name` (the
/// path alone when `name` is empty, `name` alone when the error is at the top).
pub fn deserialize<'de, T, D>(name: &str, de: D) -> Result<T>
where
    T: serde::Deserialize<'de>,
    D: serde::Deserializer<'de>,
    D::Error: fmt::Display,
{
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let field = match (name.is_empty(), path == "." || path.is_empty()) {
            (_, true) => name.to_string(),
            (true, false) => path,
            (false, false) => format!("{name}.{path}"),
        };
        Error::Parse {
            field,
            message: e.into_inner().to_string(),
        }
    })
}

/// Checks that `x` is finite; names the field otherwise.
pub fn check_finite(field: &str, x: f64) -> Result<()> {
    if x.is_finite() {
        Ok(())
    } else {
        Err(Error::param(field, x, "a finite number"))
    }
}

/// Checks that every element of `xs` is finite, naming the first bad index.
pub fn check_all_finite(field: &str, xs: &[f64]) -> Result<()> {
    match xs.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::param(
            format!("{field}[{i}]"),
            xs[i],
            "a finite number",
        )),
    }
}

/// Checks that a 2×2 covariance [[a, b], [c, d]] is finite, symmetric and positive semidefinite.
pub fn check_cov(field: &str, m: [[f64; 2]; 2]) -> Result<()> {
    let [[a, b], [c, d]] = m;
    let show = || format!("[[{a}, {b}], [{c}, {d}]]");
    if ![a, b, c, d].iter().all(|x| x.is_finite()) {
        return Err(Error::param(field, show(), "a finite matrix"));
    }
    let scale = 1.0 + a.abs().max(d.abs());
    if (b - c).abs() > 1e-9 * scale {
        return Err(Error::param(field, show(), "a symmetric matrix"));
    }
    let tol = 1e-12 * scale * scale;
    if a < -tol || d < -tol || a * d - b * c < -tol {
        return Err(Error::param(
            field,
            show(),
            "a positive semidefinite matrix",
        ));
    }
    Ok(())
}
