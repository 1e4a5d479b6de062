//! Tensors in and out: settings values, action tensors (shape inference and broadcasting as the
//! protocol defines them), and observation tensors.

use crate::error::RpcError;
use crate::proto::{array, DataType, Payload, SpecPayload, SpecValue, Tensor, TensorSpec};

/// The protocol's name of a payload's element type (for error messages).
pub fn dtype_name(p: Option<&Payload>) -> &'static str {
    match p {
        None => "no payload",
        Some(Payload::Floats(_)) => "float",
        Some(Payload::Doubles(_)) => "double",
        Some(Payload::Int8s(_)) => "int8",
        Some(Payload::Int32s(_)) => "int32",
        Some(Payload::Int64s(_)) => "int64",
        Some(Payload::Uint8s(_)) => "uint8",
        Some(Payload::Uint32s(_)) => "uint32",
        Some(Payload::Uint64s(_)) => "uint64",
        Some(Payload::Bools(_)) => "bool",
        Some(Payload::Strings(_)) => "string",
        Some(Payload::Protos(_)) => "proto",
    }
}

fn payload_len(p: &Payload) -> usize {
    match p {
        Payload::Floats(a) => a.array.len(),
        Payload::Doubles(a) => a.array.len(),
        Payload::Int8s(a) | Payload::Uint8s(a) => a.array.len(),
        Payload::Int32s(a) => a.array.len(),
        Payload::Int64s(a) => a.array.len(),
        Payload::Uint32s(a) => a.array.len(),
        Payload::Uint64s(a) => a.array.len(),
        Payload::Bools(a) => a.array.len(),
        Payload::Strings(a) => a.array.len(),
        Payload::Protos(a) => a.array.len(),
    }
}

/// The shape a tensor stands for: its declared shape with at most one negative dimension
/// inferred from the payload's length. Whether a one-element payload is broadcast is the
/// caller's business (`broadcast` in the result).
pub fn resolve_shape(name: &str, t: &Tensor) -> Result<(Vec<usize>, bool), RpcError> {
    let len = t.payload.as_ref().map_or(0, payload_len);
    let negatives = t.shape.iter().filter(|&&d| d < 0).count();
    if negatives > 1 {
        return Err(RpcError::invalid(format!(
            "`{name}`: shape {:?} has more than one variable (negative) dimension",
            t.shape
        )));
    }
    let known: usize = t
        .shape
        .iter()
        .filter(|&&d| d >= 0)
        .map(|&d| d as usize)
        .product();
    let shape: Vec<usize> = if negatives == 1 {
        if known == 0 || !len.is_multiple_of(known) {
            return Err(RpcError::invalid(format!(
                "`{name}`: a payload of {len} elements does not fit shape {:?}",
                t.shape
            )));
        }
        let inferred = len / known;
        t.shape
            .iter()
            .map(|&d| if d < 0 { inferred } else { d as usize })
            .collect()
    } else {
        t.shape.iter().map(|&d| d as usize).collect()
    };
    let size: usize = shape.iter().product();
    if len == size {
        Ok((shape, false))
    } else if len == 1 {
        Ok((shape, true))
    } else {
        Err(RpcError::invalid(format!(
            "`{name}`: a payload of {len} elements does not fit shape {:?}",
            t.shape
        )))
    }
}

/// An action tensor of float64 elements in shape `want` (broadcasting a single element),
/// every element finite and within [lo, hi].
pub fn action_values(
    name: &str,
    t: &Tensor,
    want: &[usize],
    (lo, hi): (f64, f64),
) -> Result<Vec<f64>, RpcError> {
    let values = match &t.payload {
        Some(Payload::Doubles(a)) => &a.array,
        other => {
            return Err(RpcError::invalid(format!(
                "`{name}`: dtype {}, expected double (float64)",
                dtype_name(other.as_ref())
            )))
        }
    };
    let (shape, broadcast) = resolve_shape(name, t)?;
    if shape != want {
        return Err(RpcError::invalid(format!(
            "`{name}`: shape {shape:?}, expected {want:?} (num_envs × action dim)"
        )));
    }
    let size: usize = want.iter().product();
    let out = if broadcast {
        vec![values[0]; size]
    } else {
        values.clone()
    };
    let cols = want.last().copied().unwrap_or(1).max(1);
    if let Some(k) = out
        .iter()
        .position(|a| !(a.is_finite() && lo <= *a && *a <= hi))
    {
        let what = if out[k].is_finite() {
            format!("outside the action's bounds [{lo}, {hi}]")
        } else {
            "not a finite number".to_string()
        };
        return Err(RpcError::invalid(format!(
            "`{name}[{}, {}]` = {} is {what}",
            k / cols,
            k % cols,
            out[k]
        )));
    }
    Ok(out)
}

/// A setting's value: a scalar of any numeric type, a bool or a string, or a 1-D array of
/// them; as a TOML value so that the core's keyword parsing reads it.
pub fn setting_value(name: &str, t: &Tensor) -> Result<toml::Value, RpcError> {
    use toml::Value as V;
    let (shape, broadcast) = resolve_shape(name, t)?;
    let ints = |xs: Vec<i64>| xs.into_iter().map(V::Integer).collect::<Vec<_>>();
    let list: Vec<V> = match &t.payload {
        None => {
            return Err(RpcError::invalid(format!(
                "`{name}`: the tensor has no payload"
            )))
        }
        Some(Payload::Floats(a)) => a.array.iter().map(|&x| V::Float(x.into())).collect(),
        Some(Payload::Doubles(a)) => a.array.iter().map(|&x| V::Float(x)).collect(),
        Some(Payload::Int8s(a)) => ints(a.array.iter().map(|&b| b as i8 as i64).collect()),
        Some(Payload::Uint8s(a)) => ints(a.array.iter().map(|&b| b as i64).collect()),
        Some(Payload::Int32s(a)) => ints(a.array.iter().map(|&x| x as i64).collect()),
        Some(Payload::Int64s(a)) => ints(a.array.clone()),
        Some(Payload::Uint32s(a)) => ints(a.array.iter().map(|&x| x as i64).collect()),
        Some(Payload::Uint64s(a)) => a
            .array
            .iter()
            .map(|&x| {
                i64::try_from(x).map(V::Integer).map_err(|_| {
                    RpcError::invalid(format!("`{name}`: {x} is too large (at most 2^63 - 1)"))
                })
            })
            .collect::<Result<_, _>>()?,
        Some(Payload::Bools(a)) => a.array.iter().map(|&b| V::Boolean(b)).collect(),
        Some(Payload::Strings(a)) => a.array.iter().map(|s| V::String(s.clone())).collect(),
        Some(Payload::Protos(_)) => {
            return Err(RpcError::invalid(format!(
                "`{name}`: proto tensors are not a setting's type"
            )))
        }
    };
    match shape.len() {
        0 => Ok(list.into_iter().next().expect("a scalar has one element")),
        1 if broadcast => Ok(V::Array(vec![list[0].clone(); shape[0]])),
        1 => Ok(V::Array(list)),
        _ => Err(RpcError::invalid(format!(
            "`{name}`: shape {shape:?}; a setting is a scalar or a 1-D array"
        ))),
    }
}

/// Observation tensors, shape `shape`.
pub fn floats(shape: &[usize], values: Vec<f32>) -> Tensor {
    tensor(shape, Payload::Floats(array::Floats { array: values }))
}
pub fn doubles(shape: &[usize], values: Vec<f64>) -> Tensor {
    tensor(shape, Payload::Doubles(array::Doubles { array: values }))
}
pub fn bools(shape: &[usize], values: Vec<bool>) -> Tensor {
    tensor(shape, Payload::Bools(array::Bools { array: values }))
}
pub fn int64s(shape: &[usize], values: Vec<i64>) -> Tensor {
    tensor(shape, Payload::Int64s(array::Int64s { array: values }))
}

fn tensor(shape: &[usize], payload: Payload) -> Tensor {
    Tensor {
        payload: Some(payload),
        shape: shape.iter().map(|&d| d as i32).collect(),
    }
}

/// A spec of `dtype` and `shape`, with scalar bounds when given.
pub fn spec(
    name: &str,
    dtype: DataType,
    shape: &[usize],
    bounds: Option<(f64, f64)>,
) -> TensorSpec {
    let bound = |x: f64| {
        let payload = match dtype {
            DataType::Float => SpecPayload::Floats(array::Floats {
                array: vec![x as f32],
            }),
            _ => SpecPayload::Doubles(array::Doubles { array: vec![x] }),
        };
        SpecValue {
            payload: Some(payload),
        }
    };
    TensorSpec {
        name: name.to_string(),
        shape: shape.iter().map(|&d| d as i32).collect(),
        dtype: dtype as i32,
        min: bounds.map(|b| bound(b.0)),
        max: bounds.map(|b| bound(b.1)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doubles_tensor(values: Vec<f64>, shape: Vec<i32>) -> Tensor {
        Tensor {
            payload: Some(Payload::Doubles(array::Doubles { array: values })),
            shape,
        }
    }

    #[test]
    fn shapes_infer_one_dimension_and_broadcast_one_element() {
        let t = doubles_tensor(vec![0.0; 6], vec![-1, 2]);
        assert_eq!(resolve_shape("a", &t).unwrap(), (vec![3, 2], false));
        let t = doubles_tensor(vec![0.5], vec![3, 2]);
        assert_eq!(resolve_shape("a", &t).unwrap(), (vec![3, 2], true));
        assert_eq!(
            action_values("a", &t, &[3, 2], (-1.0, 1.0)).unwrap(),
            vec![0.5; 6]
        );
        let t = doubles_tensor(vec![0.0; 6], vec![-1, -1]);
        assert!(resolve_shape("a", &t)
            .unwrap_err()
            .message
            .contains("more than one"));
        let t = doubles_tensor(vec![0.0; 5], vec![3, 2]);
        assert!(resolve_shape("a", &t)
            .unwrap_err()
            .message
            .contains("5 elements"));
    }

    #[test]
    fn actions_name_the_bad_element() {
        let t = doubles_tensor(vec![0.0, 0.1, f64::NAN, 0.0], vec![2, 2]);
        let e = action_values("action", &t, &[2, 2], (-1.0, 1.0)).unwrap_err();
        assert!(
            e.message
                .contains("`action[1, 0]` = NaN is not a finite number"),
            "{}",
            e.message
        );
        let t = doubles_tensor(vec![0.0, 1.5], vec![2, 1]);
        let e = action_values("action", &t, &[2, 1], (-1.0, 1.0)).unwrap_err();
        assert!(
            e.message.contains("`action[1, 0]` = 1.5 is outside"),
            "{}",
            e.message
        );
        let t = doubles_tensor(vec![0.0, 0.0], vec![2, 1, 1]);
        let e = action_values("action", &t, &[2, 1], (-1.0, 1.0)).unwrap_err();
        assert!(
            e.message.contains("shape [2, 1, 1], expected [2, 1]"),
            "{}",
            e.message
        );
        let t = Tensor {
            payload: Some(Payload::Floats(array::Floats { array: vec![0.0] })),
            shape: vec![1, 1],
        };
        let e = action_values("action", &t, &[1, 1], (-1.0, 1.0)).unwrap_err();
        assert!(
            e.message.contains("dtype float, expected double"),
            "{}",
            e.message
        );
    }

    #[test]
    fn settings_become_toml_values() {
        let t = Tensor {
            payload: Some(Payload::Int32s(array::Int32s { array: vec![7] })),
            shape: vec![],
        };
        assert_eq!(setting_value("k", &t).unwrap(), toml::Value::Integer(7));
        let t = doubles_tensor(vec![0.5, 2.0], vec![2]);
        assert_eq!(
            setting_value("r", &t).unwrap(),
            toml::Value::Array(vec![0.5.into(), 2.0.into()])
        );
        let t = doubles_tensor(vec![0.0; 4], vec![2, 2]);
        assert!(setting_value("m", &t).is_err());
    }
}
