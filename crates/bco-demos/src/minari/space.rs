//! Minari's space serialization (`minari.serialization.serialize_space` and
//! `deserialize_space`), for the spaces bco has.

use bco_envs::Space;
use serde_json::Value;

use super::pyjson;
use crate::ObservationDtype;

/// `minari.serialization.serialize_space`, as a JSON string, of a float32 Box or a Discrete.
pub fn serialize_space(space: &Space) -> String {
    serialize_space_as(space, ObservationDtype::Float32)
}

/// [`serialize_space`] of a Box whose values are of `dtype` (a Discrete is int64 whatever
/// `dtype` says).
pub(crate) fn serialize_space_as(space: &Space, dtype: ObservationDtype) -> String {
    match space {
        Space::Discrete { n } => pyjson::object(&[
            ("type", pyjson::string("Discrete")),
            ("dtype", pyjson::string("int64")),
            ("start", "0".to_string()),
            ("n", n.to_string()),
        ]),
        Space::Box { low, high, shape } => {
            let list = |v: &[f32]| {
                let items: Vec<String> = v.iter().map(|&x| pyjson::float(f64::from(x))).collect();
                nest(&items, shape)
            };
            let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
            pyjson::object(&[
                ("type", pyjson::string("Box")),
                ("dtype", pyjson::string(dtype.name())),
                ("shape", format!("[{}]", dims.join(", "))),
                ("low", list(low)),
                ("high", list(high)),
            ])
        }
    }
}

/// numpy's `tolist()` of flat row-major values with `shape`: nested lists, a bare number for
/// shape `()`.
fn nest(items: &[String], shape: &[usize]) -> String {
    match shape {
        [] => items.first().cloned().unwrap_or_else(|| "0.0".to_string()),
        [_] => format!("[{}]", items.join(", ")),
        [first, rest @ ..] => {
            let step: usize = rest.iter().product();
            let parts: Vec<String> = (0..*first)
                .map(|k| nest(&items[k * step..(k + 1) * step], rest))
                .collect();
            format!("[{}]", parts.join(", "))
        }
    }
}

/// `minari.serialization.deserialize_space`, for the spaces bco has (`Discrete` starting at
/// 0, `Box` of float32 or float64, its bounds as float32).
pub fn deserialize_space(text: &str) -> Result<Space, String> {
    parse_space(text).map(|(space, _)| space)
}

/// [`deserialize_space`], and the dtype of a Box's values (float32 for a Discrete).
pub(crate) fn parse_space(text: &str) -> Result<(Space, ObservationDtype), String> {
    let v: Value = serde_json::from_str(&pyjson::sanitize(text))
        .map_err(|e| format!("not valid JSON: {e}"))?;
    let kind = v
        .get("type")
        .and_then(Value::as_str)
        .ok_or("no `type`".to_string())?;
    match kind {
        "Discrete" => {
            let n = v
                .get("n")
                .and_then(Value::as_u64)
                .and_then(|n| usize::try_from(n).ok())
                .filter(|&n| n > 0)
                .ok_or("Discrete without a positive `n`".to_string())?;
            let start = v.get("start").map_or(Some(0), Value::as_i64);
            if start != Some(0) {
                return Err(format!(
                    "Discrete space starting at {}: only start 0 is supported",
                    v.get("start").map_or(String::new(), Value::to_string)
                ));
            }
            Ok((Space::Discrete { n }, ObservationDtype::Float32))
        }
        "Box" => {
            let dtype = match v.get("dtype").and_then(Value::as_str).unwrap_or("float32") {
                "float32" => ObservationDtype::Float32,
                "float64" => ObservationDtype::Float64,
                other => {
                    return Err(format!(
                        "Box of dtype {other}: bco reads float32 and float64 boxes"
                    ));
                }
            };
            let shape: Option<Vec<usize>> =
                v.get("shape").and_then(Value::as_array).and_then(|a| {
                    a.iter()
                        .map(|d| d.as_u64().and_then(|d| usize::try_from(d).ok()))
                        .collect()
                });
            let shape = shape.ok_or("Box without a `shape` list".to_string())?;
            let size = shape
                .iter()
                .try_fold(1usize, |acc, &d| acc.checked_mul(d))
                .ok_or(format!("Box of impossible shape {shape:?}"))?;
            let bound = |key: &str| -> Result<Vec<f32>, String> {
                let mut out = Vec::new();
                let b = v.get(key).ok_or(format!("Box without `{key}`"))?;
                flatten_floats(b, &mut out).map_err(|e| format!("`{key}`: {e}"))?;
                if out.len() != size {
                    return Err(format!(
                        "`{key}` has {} values but shape {shape:?} has {size}",
                        out.len()
                    ));
                }
                Ok(out)
            };
            let low = bound("low")?;
            let high = bound("high")?;
            Ok((Space::Box { low, high, shape }, dtype))
        }
        other => Err(format!(
            "{other} spaces are not supported (only Discrete and Box)"
        )),
    }
}

fn flatten_floats(v: &Value, out: &mut Vec<f32>) -> Result<(), String> {
    match v {
        Value::Array(items) => items.iter().try_for_each(|x| flatten_floats(x, out)),
        other => {
            let x = pyjson::as_f64(other).ok_or(format!("{other} is not a number"))?;
            out.push(x as f32);
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spaces_round_trip_including_infinite_bounds() {
        let boxed = Space::Box {
            low: vec![-4.8, f32::NEG_INFINITY, -0.418_879, f32::NEG_INFINITY],
            high: vec![4.8, f32::INFINITY, 0.418_879, f32::INFINITY],
            shape: vec![4],
        };
        let text = serialize_space(&boxed);
        assert!(text.contains("-Infinity"), "{text}");
        assert_eq!(deserialize_space(&text).unwrap(), boxed);
        let grid = Space::Box {
            low: vec![0.0; 6],
            high: vec![1.0; 6],
            shape: vec![2, 3],
        };
        let text = serialize_space(&grid);
        assert!(
            text.contains("[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]"),
            "{text}"
        );
        assert_eq!(deserialize_space(&text).unwrap(), grid);
        let d = Space::Discrete { n: 3 };
        assert_eq!(
            serialize_space(&d),
            r#"{"type": "Discrete", "dtype": "int64", "start": 0, "n": 3}"#
        );
        assert_eq!(deserialize_space(&serialize_space(&d)).unwrap(), d);
    }

    #[test]
    fn python_written_spaces_parse() {
        // As minari.serialization.serialize_space writes MountainCar-v0's and CartPole-v1's.
        let mc = r#"{"type": "Box", "dtype": "float32", "shape": [2], "low": [-1.2000000476837158, -0.07000000029802322], "high": [0.6000000238418579, 0.07000000029802322]}"#;
        assert_eq!(
            deserialize_space(mc).unwrap(),
            Space::boxed(vec![-1.2, -0.07], vec![0.6, 0.07])
        );
        let cp = r#"{"type": "Box", "dtype": "float32", "shape": [4], "low": [-4.800000190734863, -Infinity, -0.41887903213500977, -Infinity], "high": [4.800000190734863, Infinity, 0.41887903213500977, Infinity]}"#;
        let s = deserialize_space(cp).unwrap();
        assert_eq!(s.flat_dim(), 4);
        assert!(deserialize_space(r#"{"type": "Discrete", "n": 3, "start": 1}"#).is_err());
        // Gymnasium's MuJoCo envs: float64, kept as the dtype, bounds as float32.
        let f64_box = r#"{"type": "Box", "dtype": "float64", "shape": [2], "low": [-Infinity, 0.5], "high": [Infinity, 1.0]}"#;
        assert_eq!(
            parse_space(f64_box).unwrap(),
            (
                Space::boxed(vec![f32::NEG_INFINITY, 0.5], vec![f32::INFINITY, 1.0]),
                ObservationDtype::Float64
            )
        );
        let space = deserialize_space(f64_box).unwrap();
        assert_eq!(
            parse_space(&serialize_space_as(&space, ObservationDtype::Float64)).unwrap(),
            (space, ObservationDtype::Float64)
        );
        let err = deserialize_space(
            r#"{"type": "Box", "dtype": "int8", "shape": [1], "low": [0], "high": [1]}"#,
        )
        .unwrap_err();
        assert!(err.contains("int8"), "{err}");
        assert!(
            deserialize_space(r#"{"type": "Box", "shape": [2], "low": [0.0], "high": [1.0, 1.0]}"#)
                .is_err()
        );
    }
}
