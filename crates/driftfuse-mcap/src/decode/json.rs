//! `json` messages, with a `jsonschema` schema or none.
//!
//! Paths are checked against the schema's `properties` when it has them; schemaless channels are
//! checked against the messages themselves. Numbers keep their integer type; `true`/`false` read
//! as 1/0 and `null` as NaN (JSON has no NaN).

use serde_json::Value;

use super::{parse_path, DecodeError, FieldExtractor, MessageDecoder, Num, Seg};

pub(crate) fn factory(_name: &str, schema: &[u8]) -> Result<Box<dyn MessageDecoder>, DecodeError> {
    let schema =
        if schema.is_empty() {
            None
        } else {
            Some(serde_json::from_slice::<Value>(schema).map_err(|e| {
                DecodeError::Schema(format!("the JSON schema is not valid JSON ({e})"))
            })?)
        };
    Ok(Box::new(JsonDecoder { schema }))
}

struct JsonDecoder {
    schema: Option<Value>,
}

fn is_numeric_type(t: &Value) -> bool {
    match t {
        Value::String(s) => matches!(s.as_str(), "number" | "integer" | "boolean"),
        Value::Array(a) => a.iter().any(is_numeric_type),
        _ => false,
    }
}

fn list_schema(schema: &Value, prefix: &str, out: &mut Vec<String>, depth: usize) {
    if depth > 32 {
        return;
    }
    let Some(props) = schema.get("properties").and_then(Value::as_object) else {
        return;
    };
    for (name, sub) in props {
        let path = if prefix.is_empty() {
            name.clone()
        } else {
            format!("{prefix}.{name}")
        };
        if sub.get("type").is_some_and(is_numeric_type) {
            out.push(path);
        } else {
            list_schema(sub, &path, out, depth + 1);
        }
    }
}

fn list_value(v: &Value, prefix: &str, out: &mut Vec<String>, depth: usize) {
    if depth > 32 {
        return;
    }
    match v {
        Value::Number(_) | Value::Bool(_) => out.push(prefix.to_string()),
        Value::Object(map) => {
            for (k, sub) in map {
                let path = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                list_value(sub, &path, out, depth + 1);
            }
        }
        Value::Array(items) if items.len() <= 64 => {
            for (i, sub) in items.iter().enumerate() {
                list_value(sub, &format!("{prefix}[{i}]"), out, depth + 1);
            }
        }
        _ => {}
    }
}

fn kind_of(v: &Value) -> &'static str {
    match v {
        Value::String(_) => "a string",
        Value::Object(_) => "an object",
        Value::Array(_) => "an array",
        Value::Null => "null",
        Value::Bool(_) => "a bool",
        Value::Number(_) => "a number",
    }
}

impl JsonDecoder {
    fn schema_fields(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Some(s) = &self.schema {
            list_schema(s, "", &mut out, 0);
        }
        out
    }

    /// Checks `segs` against the schema's properties where it has them.
    fn check(&self, path: &str, segs: &[Seg]) -> Result<(), DecodeError> {
        let Some(mut node) = self.schema.as_ref() else {
            return Ok(());
        };
        for seg in segs {
            match seg {
                Seg::Name(n) => {
                    let Some(props) = node.get("properties").and_then(Value::as_object) else {
                        return Ok(());
                    };
                    node = props.get(n).ok_or_else(|| DecodeError::FieldNotFound {
                        field: path.to_string(),
                        available: self.schema_fields(),
                    })?;
                }
                Seg::Index(_) => match node.get("items") {
                    Some(items) => node = items,
                    None => return Ok(()),
                },
            }
        }
        match node.get("type").and_then(Value::as_str) {
            Some(t @ ("object" | "string" | "array")) => Err(DecodeError::NotNumeric {
                field: path.to_string(),
                kind: format!("of JSON type {t}"),
                available: self.schema_fields(),
            }),
            _ => Ok(()),
        }
    }
}

impl MessageDecoder for JsonDecoder {
    fn numeric_fields(&self, sample: Option<&[u8]>) -> Result<Vec<String>, DecodeError> {
        match sample {
            Some(data) => {
                let v: Value = serde_json::from_slice(data)
                    .map_err(|e| DecodeError::Data(format!("message is not valid JSON ({e})")))?;
                let mut out = Vec::new();
                list_value(&v, "", &mut out, 0);
                Ok(out)
            }
            None => Ok(self.schema_fields()),
        }
    }

    fn compile(&self, paths: &[String]) -> Result<Box<dyn FieldExtractor>, DecodeError> {
        let mut parsed = Vec::new();
        for p in paths {
            let segs = parse_path(p).map_err(|_| DecodeError::FieldNotFound {
                field: p.clone(),
                available: self.schema_fields(),
            })?;
            self.check(p, &segs)?;
            parsed.push((p.clone(), segs));
        }
        Ok(Box::new(JsonExtractor { paths: parsed }))
    }
}

struct JsonExtractor {
    paths: Vec<(String, Vec<Seg>)>,
}

fn lookup<'v>(mut v: &'v Value, segs: &[Seg]) -> Option<&'v Value> {
    for seg in segs {
        v = match seg {
            Seg::Name(n) => v.get(n.as_str())?,
            Seg::Index(i) => v.get(*i)?,
        };
    }
    Some(v)
}

impl FieldExtractor for JsonExtractor {
    fn extract(&mut self, data: &[u8], out: &mut [Num]) -> Result<(), DecodeError> {
        let v: Value = serde_json::from_slice(data)
            .map_err(|e| DecodeError::Data(format!("message is not valid JSON ({e})")))?;
        for (slot, (path, segs)) in self.paths.iter().enumerate() {
            let Some(field) = lookup(&v, segs) else {
                let mut available = Vec::new();
                list_value(&v, "", &mut available, 0);
                return Err(DecodeError::FieldNotFound {
                    field: path.clone(),
                    available,
                });
            };
            let num = match field {
                Value::Number(n) => {
                    if let Some(i) = n.as_i64() {
                        Num::I64(i)
                    } else if let Some(u) = n.as_u64() {
                        Num::U64(u)
                    } else {
                        Num::F64(n.as_f64().unwrap_or(f64::NAN))
                    }
                }
                Value::Bool(b) => Num::I64(i64::from(*b)),
                Value::Null => Num::F64(f64::NAN),
                other => {
                    let mut available = Vec::new();
                    list_value(&v, "", &mut available, 0);
                    return Err(DecodeError::NotNumeric {
                        field: path.clone(),
                        kind: kind_of(other).into(),
                        available,
                    });
                }
            };
            if let Some(o) = out.get_mut(slot) {
                *o = num;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemaless_paths_and_types() {
        let dec = factory("", b"").unwrap();
        let msg = br#"{"a":{"b":[1,2.5]},"n":-3,"ok":true,"s":"x"}"#;
        let fields = dec.numeric_fields(Some(msg)).unwrap();
        assert_eq!(fields, vec!["a.b[0]", "a.b[1]", "n", "ok"]);
        let paths: Vec<String> = ["a.b[1]", "n", "ok"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let mut ex = dec.compile(&paths).unwrap();
        let mut out = [Num::F64(0.0); 3];
        ex.extract(msg, &mut out).unwrap();
        assert_eq!(out, [Num::F64(2.5), Num::I64(-3), Num::I64(1)]);
        let mut ex = dec.compile(&["s".to_string()]).unwrap();
        assert!(matches!(
            ex.extract(msg, &mut out),
            Err(DecodeError::NotNumeric { .. })
        ));
    }

    #[test]
    fn schema_checks_paths() {
        let schema = br#"{"type":"object","properties":{"t":{"type":"object","properties":{"sec":{"type":"integer"}}},"v":{"type":"number"}}}"#;
        let dec = factory("x", schema).unwrap();
        assert_eq!(dec.numeric_fields(None).unwrap(), vec!["t.sec", "v"]);
        assert!(matches!(
            dec.compile(&["w".to_string()]),
            Err(DecodeError::FieldNotFound { .. })
        ));
        assert!(matches!(
            dec.compile(&["t".to_string()]),
            Err(DecodeError::NotNumeric { .. })
        ));
    }
}
