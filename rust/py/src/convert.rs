//! Python ↔ core conversions. Errors are the core's (named field and value), raised through
//! [`py_err`].

use numpy::{
    AllowTypeChange, PyArray1, PyArrayDyn, PyArrayLikeDyn, PyArrayMethods, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::sync::GILOnceCell;
use pyo3::types::{PyBool, PyBytes, PyDict, PyString, PyTuple};
use pyo3::PyClass;
use serde::de::DeserializeOwned;

use crate::error::py_err;
use safemerge_core as smc;
use smc::error::{check_all_finite, check_cov};
use smc::{Error, Fields, Mat2, Value, Vec2};

/// `repr(obj)`, for messages about a Python value.
pub fn repr(obj: &Bound<'_, PyAny>) -> String {
    obj.repr()
        .map(|r| r.to_string())
        .unwrap_or_else(|_| "<unrepresentable>".into())
}

/// Any array-like of numbers as (values in row-major order, shape), finite or not.
fn numbers(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<(Vec<f64>, Vec<usize>)> {
    // The contiguous float32 and float64 arrays that spaces and policies produce are read
    // directly: numpy's general cast costs more than a single env's step.
    if let Some(read) = contiguous::<f32>(obj).or_else(|| contiguous::<f64>(obj)) {
        return Ok(read);
    }
    let a: PyArrayLikeDyn<'_, f64, AllowTypeChange> = obj
        .extract()
        .map_err(|_| py_err(Error::param(name, repr(obj), "an array of numbers")))?;
    Ok((a.as_array().iter().copied().collect(), a.shape().to_vec()))
}

/// A C-contiguous numpy array of `T` as (f64 values, shape); None for anything else.
fn contiguous<T: numpy::Element + Copy + Into<f64>>(
    obj: &Bound<'_, PyAny>,
) -> Option<(Vec<f64>, Vec<usize>)> {
    let a = obj.downcast::<PyArrayDyn<T>>().ok()?;
    // `as_slice` also takes Fortran order, whose memory order is not the row-major one.
    if !a.is_c_contiguous() {
        return None;
    }
    // SAFETY: the values are copied out at once while the GIL is held, and this crate holds no
    // borrow of a caller's array. numpy's borrow registry, skipped here, would also catch another
    // Rust extension writing the array from a thread without the GIL (numpy's own loops are not
    // in it either); that check costs as much as the rest of this conversion.
    let values = unsafe { a.as_slice() }.ok()?;
    Some((
        values.iter().map(|&x| x.into()).collect(),
        a.shape().to_vec(),
    ))
}

/// Any array-like of finite numbers as (values, shape).
fn array(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let (values, shape) = numbers(name, obj)?;
    check_all_finite(name, &values).map_err(py_err)?;
    Ok((values, shape))
}

/// A shape as Python writes it: (), (3,), (1, 1).
fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

fn shape_err(name: &str, got: &[usize], expected: &str) -> PyErr {
    py_err(Error::shape(name, shape_text(got), expected))
}

pub fn vec2(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec2> {
    let (v, s) = array(name, obj)?;
    if s != [2] {
        return Err(shape_err(name, &s, "(2,)"));
    }
    Ok(Vec2::new(v[0], v[1]))
}

/// An unsigned int argument (a seed, a count, an index): any Python or numpy int in
/// [0, 2⁶⁴), not a bool; anything else is a `ValueError` naming the argument and the value. Every
/// unsigned argument of the bindings goes through here, so that `steps=-1` reads as what it is
/// (rather than PyO3's nameless `OverflowError`).
pub fn unsigned<T: TryFrom<u64>>(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<T> {
    let value = if obj.is_instance_of::<PyBool>() {
        None
    } else {
        obj.extract::<u64>().ok().and_then(|v| T::try_from(v).ok())
    };
    value.ok_or_else(|| py_err(Error::param(name, repr(obj), "an int in [0, 2**64)")))
}

/// [`unsigned`] for an optional argument (None stays None).
pub fn opt_unsigned<T: TryFrom<u64>>(
    name: &str,
    obj: Option<&Bound<'_, PyAny>>,
) -> PyResult<Option<T>> {
    obj.map(|o| unsigned(name, o)).transpose()
}

/// A seed ([`unsigned`]).
pub fn seed_value(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<u64> {
    unsigned(name, obj)
}

/// A constructor's seed: an int ([`unsigned`]) as given, so that a seeded object reproduces
/// bit for bit; None draws a fresh one from the OS's entropy, as Gymnasium and numpy read
/// `seed=None` (two objects made without a seed are independent).
pub fn seed_or_entropy(name: &str, obj: Option<&Bound<'_, PyAny>>) -> PyResult<u64> {
    Ok(opt_unsigned(name, obj)?.unwrap_or_else(rand::random))
}

/// One env's action under Gymnasium's `Box` contract: an array-like of shape (d,) exactly (a
/// list or tuple is cast, as `Box.contains` casts it; a 0-d scalar and shape (1, 1) are not of
/// the space and are refused, the shape named). Finiteness is the core's check.
pub fn action(name: &str, obj: &Bound<'_, PyAny>, d: usize) -> PyResult<Vec<f64>> {
    let (values, shape) = numbers(name, obj)?;
    if shape != [d] {
        return Err(shape_err(name, &shape, &format!("({d},)")));
    }
    Ok(values)
}

/// The actions of a batch of `n` envs, each of dimension `d`: shape (n, d), or (n,) when d = 1.
/// Finiteness is the core's check (it names the env and the component).
pub fn batch_actions(name: &str, obj: &Bound<'_, PyAny>, n: usize, d: usize) -> PyResult<Vec<f64>> {
    let (values, shape) = numbers(name, obj)?;
    if shape != [n, d] && !(d == 1 && shape == [n]) {
        let expected = if d == 1 {
            format!("({n}, 1) or ({n},)")
        } else {
            format!("({n}, {d})")
        };
        return Err(shape_err(name, &shape, &expected));
    }
    Ok(values)
}

/// A sequence of bools (a mask).
/// A sequence of exactly `n` Python or numpy ints (not bools, not floats).
pub fn ints(name: &str, obj: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<i64>> {
    let bad = || {
        py_err(Error::param(
            name,
            repr(obj),
            format!("a sequence of {n} ints"),
        ))
    };
    if obj.is_instance_of::<PyBool>() || obj.is_instance_of::<pyo3::types::PyString>() {
        return Err(bad());
    }
    let items: Vec<Bound<'_, PyAny>> = obj
        .try_iter()
        .map_err(|_| bad())?
        .collect::<PyResult<_>>()?;
    if items.len() != n {
        return Err(shape_err(name, &[items.len()], &format!("({n},)")));
    }
    items
        .iter()
        .enumerate()
        .map(|(i, x)| {
            let is_int = !x.is_instance_of::<PyBool>() && x.hasattr("__index__").unwrap_or(false);
            is_int
                .then(|| x.extract::<i64>().ok())
                .flatten()
                .ok_or_else(|| py_err(Error::param(format!("{name}[{i}]"), repr(x), "an int")))
        })
        .collect()
}

pub fn bools(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<bool>> {
    obj.extract()
        .map_err(|_| py_err(Error::param(name, repr(obj), "a sequence of bools")))
}

fn cov_of(name: &str, v: &[f64]) -> PyResult<Mat2> {
    check_cov(name, [[v[0], v[1]], [v[2], v[3]]]).map_err(py_err)?;
    Ok(Mat2::new(v[0], v[1], v[2], v[3]))
}

pub fn mat2(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Mat2> {
    let (v, s) = array(name, obj)?;
    if s != [2, 2] {
        return Err(shape_err(name, &s, "(2, 2)"));
    }
    cov_of(name, &v)
}

/// Rows of 2-vectors, shape (M, 2); an empty sequence is M = 0. `m` fixes M when known.
pub fn rows2(name: &str, obj: &Bound<'_, PyAny>, m: Option<usize>) -> PyResult<Vec<Vec2>> {
    let (v, s) = array(name, obj)?;
    let rows = match s.as_slice() {
        [0] => 0,
        [r, 2] => *r,
        _ => {
            return Err(shape_err(
                name,
                &s,
                &m.map_or("(M, 2)".into(), |m| format!("({m}, 2)")),
            ))
        }
    };
    if let Some(m) = m {
        if rows != m {
            return Err(shape_err(name, &s, &format!("({m}, 2)")));
        }
    }
    Ok(v.chunks(2).map(|c| Vec2::new(c[0], c[1])).collect())
}

/// M covariances, shape (M, 2, 2).
pub fn mats2(name: &str, obj: &Bound<'_, PyAny>, m: usize) -> PyResult<Vec<Mat2>> {
    let (v, s) = array(name, obj)?;
    let ok = s == [m, 2, 2] || (m == 0 && s == [0]);
    if !ok {
        return Err(shape_err(name, &s, &format!("({m}, 2, 2)")));
    }
    v.chunks(4)
        .enumerate()
        .map(|(i, c)| cov_of(&format!("{name}[{i}]"), c))
        .collect()
}

/// Any serde-serializable core value (configurations, scenarios) as Python dicts and lists.
pub fn to_py<'py, T: serde::Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    pythonize::pythonize(py, value).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// Deserializes a dict into a core config; an error names the path of the bad field under
/// `name` (the path alone when `name` is empty).
pub fn from_py<T: DeserializeOwned>(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<T> {
    smc::error::deserialize(name, &mut pythonize::Depythonizer::from_object(obj)).map_err(py_err)
}

/// A scenario from an embedded name, a path (str or os.PathLike) or a dict, validated.
pub fn scenario_from_py(obj: &Bound<'_, PyAny>) -> PyResult<smc::Scenario> {
    if obj.is_instance_of::<PyDict>() {
        let s: smc::Scenario = from_py("scenario", obj)?;
        s.validate().map_err(py_err)?;
        return Ok(s);
    }
    let text: String = if obj.is_instance_of::<PyString>() {
        obj.extract()?
    } else if obj.hasattr("__fspath__")? {
        obj.call_method0("__fspath__")?.extract()?
    } else {
        return Err(py_err(Error::param(
            "scenario",
            repr(obj),
            "a name, a path or a dict",
        )));
    };
    smc::Scenario::load(&text).map_err(py_err)
}

/// A core field value as a Python scalar.
pub fn value<'py>(py: Python<'py>, v: Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::F64(x) => x.into_pyobject(py)?.into_any(),
        Value::Bool(x) => x.into_pyobject(py)?.to_owned().into_any(),
        Value::Int(x) => x.into_pyobject(py)?.into_any(),
    })
}

/// A record as a dict of Python scalars, one entry per field.
pub fn fields_dict<'py, T: Fields>(py: Python<'py>, record: &T) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let mut result = Ok(());
    record.visit(&mut |name, v| {
        if result.is_ok() {
            result = value(py, v).and_then(|x| d.set_item(name, x));
        }
    });
    result.map(|_| d)
}

/// The field names of `T` as Python strings made once per process, with a dict of those keys,
/// for dicts built every step: a copy of the stored dict has its keys in place (a key made from
/// a `&str` is a new string per entry, and a dict grown entry by entry resizes on the way).
pub struct FieldKeys(GILOnceCell<FieldKeysInner>);

struct FieldKeysInner {
    keys: Vec<(&'static str, Py<PyString>)>,
    template: Py<PyDict>,
}

impl FieldKeys {
    pub const fn new() -> Self {
        FieldKeys(GILOnceCell::new())
    }

    /// [`fields_dict`] of `record`, by a copy of the stored dict (a field visited out of
    /// [`Fields::names`]'s order would get a fresh key: the dict is the same either way).
    pub fn dict<'py, T: Fields + Default>(
        &self,
        py: Python<'py>,
        record: &T,
    ) -> PyResult<Bound<'py, PyDict>> {
        let inner = self.0.get_or_try_init(py, || -> PyResult<_> {
            let keys: Vec<_> = T::names()
                .into_iter()
                .map(|n| (n, PyString::intern(py, n).unbind()))
                .collect();
            let template = PyDict::new(py);
            for (_, k) in &keys {
                template.set_item(k.bind(py), py.None())?;
            }
            Ok(FieldKeysInner {
                keys,
                template: template.unbind(),
            })
        })?;
        let d = inner.template.bind(py).copy()?;
        let mut keys = inner.keys.iter();
        let mut result = Ok(());
        record.visit(&mut |name, v| {
            if result.is_ok() {
                result = value(py, v).and_then(|x| match keys.next() {
                    Some((n, k)) if *n == name => d.set_item(k.bind(py), x),
                    _ => d.set_item(name, x),
                });
            }
        });
        result.map(|_| d)
    }
}

/// Records as a dict of (rows,) numpy arrays, one per field, the rows in order; a column's dtype
/// is its field's type (float64, bool, int64).
pub fn columns_dict<'py, T: Fields + Default>(
    py: Python<'py>,
    rows: &[T],
) -> PyResult<Bound<'py, PyDict>> {
    columns_dict_skipping(py, rows, |_| false)
}

/// [`columns_dict`], where the fields for which `skip_first(name)` holds leave out row 0.
pub fn columns_dict_skipping<'py, T: Fields + Default>(
    py: Python<'py>,
    rows: &[T],
    skip_first: impl Fn(&str) -> bool,
) -> PyResult<Bound<'py, PyDict>> {
    let mut fields = Vec::new();
    T::default().visit(&mut |name, v| fields.push((name, v)));
    let k = fields.len().max(1);
    // Every value's bits row by row (one cheap push per field), then each column by striding.
    let mut bits = Vec::with_capacity(rows.len() * k);
    for r in rows {
        r.visit(&mut |_, v| bits.push(v.to_bits()));
    }
    let d = PyDict::new(py);
    for (j, (name, kind)) in fields.into_iter().enumerate() {
        let first = usize::from(skip_first(name) && !rows.is_empty());
        let col = bits.iter().skip(j).step_by(k).skip(first).copied();
        match kind {
            Value::F64(_) => d.set_item(
                name,
                PyArray1::from_vec(py, col.map(f64::from_bits).collect()),
            )?,
            Value::Bool(_) => {
                d.set_item(name, PyArray1::from_vec(py, col.map(|b| b != 0).collect()))?
            }
            Value::Int(_) => d.set_item(
                name,
                PyArray1::from_vec(py, col.map(|i| i as i64).collect()),
            )?,
        }
    }
    Ok(d)
}

/// A class whose whole state is a core value the core saves ([`smc::snapshot`]): its copies
/// (`copy.deepcopy`, `pickle`, `copy.copy`) are the one implementation of [`deep_copy`],
/// [`reduce`] and [`from_state`]. Each class's `__deepcopy__`, `__reduce__` and `_from_state`
/// are one-line calls of them: PyO3 wants every Python method written in the class's one
/// `#[pymethods]` block, and does not expand a macro there.
pub trait Saved: Sized + PyClass {
    /// The core value that is the whole state.
    type Core: Clone + serde::Serialize + DeserializeOwned;
    /// The name the saved state carries (a `MergeEnv`'s bytes do not restore a `Simulator`).
    const KIND: &'static str;
    fn core(&self) -> &Self::Core;
    fn from_core(core: Self::Core) -> Self;
}

/// `impl Saved for $class` of a class holding its core value in `inner`; `|$v| $make` builds the
/// class from a core value (e.g. `|inner| PySimulator { inner }`).
macro_rules! saved {
    ($class:ty, $core:ty, $kind:literal, |$v:ident| $make:expr) => {
        impl $crate::convert::Saved for $class {
            type Core = $core;
            const KIND: &'static str = $kind;
            fn core(&self) -> &$core {
                &self.inner
            }
            fn from_core($v: $core) -> Self {
                $make
            }
        }
    };
}
pub(crate) use saved;

/// The return type of `__reduce__`: `(cls._from_state, (state bytes,))`.
pub type Reduced<'py> = (Bound<'py, PyAny>, (Bound<'py, PyBytes>,));

/// `__deepcopy__`: the core value cloned in Rust (faster than the pickle round trip of
/// `__reduce__`, the same state).
pub fn deep_copy<T: Saved>(obj: &T) -> T {
    T::from_core(obj.core().clone())
}

/// `__reduce__`: `(cls._from_state, (state bytes,))`, so that `pickle` stores the whole state
/// and `_from_state` ([`from_state`]) restores it.
pub fn reduce<'py, T: Saved>(slf: &Bound<'py, T>) -> PyResult<Reduced<'py>> {
    let bytes = smc::snapshot::save(T::KIND, slf.borrow().core()).map_err(py_err)?;
    Ok((
        slf.as_any().get_type().getattr("_from_state")?,
        (PyBytes::new(slf.py(), &bytes),),
    ))
}

/// `_from_state`: the object [`reduce`] saved; a damaged or foreign state is a `ValueError`
/// naming `state`.
pub fn from_state<T: Saved>(state: &Bound<'_, PyAny>) -> PyResult<T> {
    Ok(T::from_core(restore(T::KIND, state)?))
}

/// A value saved by [`reduce`]: a damaged or foreign state is a `ValueError` naming `state`.
fn restore<T: DeserializeOwned>(kind: &str, state: &Bound<'_, PyAny>) -> PyResult<T> {
    let bytes = state.downcast::<PyBytes>().map_err(|_| {
        py_err(Error::param(
            "state",
            repr(state),
            format!("the bytes of a saved {kind}"),
        ))
    })?;
    smc::snapshot::restore(kind, bytes.as_bytes()).map_err(py_err)
}

/// A tuple of names (a module constant).
pub fn names<'py>(py: Python<'py>, xs: &[&str]) -> PyResult<Bound<'py, PyTuple>> {
    PyTuple::new(py, xs)
}
