//! Python's `json` module: its `NaN`/`Infinity` tokens, and its `", "`/`": "` separators.

use serde_json::Value;

/// Replace the bare tokens `NaN`, `Infinity` and `-Infinity` that Python's `json` writes
/// (and serde_json rejects) with the strings `"NaN"`, `"Infinity"`, `"-Infinity"`; text
/// inside strings is left alone. Read them back with [`as_f64`].
pub fn sanitize(text: &str) -> String {
    let mut out = String::with_capacity(text.len() + 16);
    let mut in_string = false;
    let mut escaped = false;
    let mut rest = text;
    while let Some(c) = rest.chars().next() {
        if in_string {
            if escaped {
                escaped = false;
            } else if c == '\\' {
                escaped = true;
            } else if c == '"' {
                in_string = false;
            }
        } else if c == '"' {
            in_string = true;
        } else {
            let token = ["-Infinity", "Infinity", "NaN"]
                .into_iter()
                .find(|t| rest.starts_with(t));
            if let Some(token) = token {
                out.push('"');
                out.push_str(token);
                out.push('"');
                rest = &rest[token.len()..];
                continue;
            }
        }
        out.push(c);
        rest = &rest[c.len_utf8()..];
    }
    out
}

/// A number, or one of [`sanitize`]'s stand-ins for Python's non-finite tokens.
pub fn as_f64(v: &Value) -> Option<f64> {
    match v {
        Value::Number(n) => n.as_f64(),
        Value::String(s) => match s.as_str() {
            "Infinity" => Some(f64::INFINITY),
            "-Infinity" => Some(f64::NEG_INFINITY),
            "NaN" => Some(f64::NAN),
            _ => None,
        },
        _ => None,
    }
}

/// A float as Python's `json` writes it: shortest round-trip digits, always with a `.` or
/// an exponent, and `Infinity`/`-Infinity`/`NaN` for the non-finite.
pub fn float(x: f64) -> String {
    if x.is_nan() {
        "NaN".into()
    } else if x == f64::INFINITY {
        "Infinity".into()
    } else if x == f64::NEG_INFINITY {
        "-Infinity".into()
    } else {
        let s = serde_json::to_string(&x).unwrap_or_else(|_| format!("{x:?}"));
        if s.contains(['.', 'e', 'E']) {
            s
        } else {
            format!("{s}.0")
        }
    }
}

/// A JSON string literal.
pub fn string(s: &str) -> String {
    serde_json::to_string(s).unwrap_or_else(|_| format!("{s:?}"))
}

/// `{"k": v, ...}` from rendered values, in the given order.
pub fn object(fields: &[(&str, String)]) -> String {
    let parts: Vec<String> = fields
        .iter()
        .map(|(k, v)| format!("{}: {v}", string(k)))
        .collect();
    format!("{{{}}}", parts.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sanitize_replaces_tokens_outside_strings_only() {
        let text = r#"{"low": [-Infinity, 1.0, NaN], "s": "Infinity \"NaN\"", "h": Infinity}"#;
        let v: Value = serde_json::from_str(&sanitize(text)).unwrap();
        let low = v["low"].as_array().unwrap();
        assert_eq!(as_f64(&low[0]), Some(f64::NEG_INFINITY));
        assert_eq!(as_f64(&low[1]), Some(1.0));
        assert!(as_f64(&low[2]).unwrap().is_nan());
        assert_eq!(v["s"], "Infinity \"NaN\"");
        assert_eq!(as_f64(&v["h"]), Some(f64::INFINITY));
    }

    #[test]
    fn floats_are_written_as_python_does() {
        assert_eq!(float(8.0), "8.0");
        assert_eq!(float(-110.0), "-110.0");
        assert_eq!(float(f64::from(-1.2f32)), "-1.2000000476837158");
        assert_eq!(float(f64::NEG_INFINITY), "-Infinity");
    }
}
