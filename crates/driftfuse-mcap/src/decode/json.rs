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
        Ok(Box::new(JsonExtractor::new(parsed)))
    }
}

/// The compiled plan: a tree of the wanted keys and indices.
#[derive(Debug, Default)]
struct Node {
    keys: Vec<(String, Node)>,
    indices: Vec<(usize, Node)>,
    slot: Option<usize>,
}

impl Node {
    fn insert(&mut self, segs: &[Seg], slot: usize) {
        let Some((first, rest)) = segs.split_first() else {
            self.slot = Some(slot);
            return;
        };
        let child = match first {
            Seg::Name(n) => {
                let i = match self.keys.iter().position(|(k, _)| k == n) {
                    Some(i) => i,
                    None => {
                        self.keys.push((n.clone(), Node::default()));
                        self.keys.len() - 1
                    }
                };
                &mut self.keys[i].1
            }
            Seg::Index(i) => {
                let j = match self.indices.iter().position(|(k, _)| k == i) {
                    Some(j) => j,
                    None => {
                        self.indices.push((*i, Node::default()));
                        self.indices.len() - 1
                    }
                };
                &mut self.indices[j].1
            }
        };
        child.insert(rest, slot);
    }
}

/// Reads only the wanted paths while parsing: no `Value` tree, no allocation for skipped parts.
struct JsonExtractor {
    paths: Vec<(String, Vec<Seg>)>,
    root: Node,
    found: Vec<Option<Num>>,
}

impl JsonExtractor {
    fn new(paths: Vec<(String, Vec<Seg>)>) -> Self {
        let mut root = Node::default();
        for (slot, (_, segs)) in paths.iter().enumerate() {
            root.insert(segs, slot);
        }
        let n = paths.len();
        JsonExtractor {
            paths,
            root,
            found: vec![None; n],
        }
    }
}

mod fast {
    use std::fmt;

    use serde::de::{
        DeserializeSeed, Deserializer, Error, IgnoredAny, MapAccess, SeqAccess, Visitor,
    };

    use super::{Node, Num};

    /// Set when a wanted path holds something that is not a number: (slot, what it is).
    pub(super) struct NotNumber(pub(super) usize, pub(super) &'static str);

    pub(super) struct Walk<'n, 'o> {
        pub(super) node: &'n Node,
        pub(super) out: &'o mut [Option<Num>],
        pub(super) bad: &'o mut Option<NotNumber>,
    }

    struct Key<'n>(&'n [(String, Node)]);

    impl<'de> DeserializeSeed<'de> for Key<'_> {
        type Value = Option<usize>;
        fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
            d.deserialize_str(self)
        }
    }

    impl Visitor<'_> for Key<'_> {
        type Value = Option<usize>;
        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("a key")
        }
        fn visit_str<E: Error>(self, v: &str) -> Result<Self::Value, E> {
            Ok(self.0.iter().position(|(k, _)| k == v))
        }
    }

    impl<'de> DeserializeSeed<'de> for Walk<'_, '_> {
        type Value = ();
        fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
            d.deserialize_any(self)
        }
    }

    impl Walk<'_, '_> {
        fn put(self, v: Num) {
            if let Some(slot) = self.node.slot {
                self.out[slot] = Some(v);
            }
        }
        fn not_number(self, kind: &'static str) {
            if let Some(slot) = self.node.slot {
                *self.bad = Some(NotNumber(slot, kind));
            }
        }
    }

    impl<'de> Visitor<'de> for Walk<'_, '_> {
        type Value = ();
        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("a JSON value")
        }
        fn visit_bool<E: Error>(self, v: bool) -> Result<(), E> {
            self.put(Num::I64(i64::from(v)));
            Ok(())
        }
        fn visit_i64<E: Error>(self, v: i64) -> Result<(), E> {
            self.put(Num::I64(v));
            Ok(())
        }
        fn visit_u64<E: Error>(self, v: u64) -> Result<(), E> {
            self.put(match i64::try_from(v) {
                Ok(i) => Num::I64(i),
                Err(_) => Num::U64(v),
            });
            Ok(())
        }
        fn visit_f64<E: Error>(self, v: f64) -> Result<(), E> {
            self.put(Num::F64(v));
            Ok(())
        }
        fn visit_unit<E: Error>(self) -> Result<(), E> {
            self.put(Num::F64(f64::NAN));
            Ok(())
        }
        fn visit_str<E: Error>(self, _: &str) -> Result<(), E> {
            self.not_number("a string");
            Ok(())
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
            if let Some(s) = self.node.slot {
                *self.bad = Some(NotNumber(s, "an object"));
            }
            while let Some(k) = map.next_key_seed(Key(&self.node.keys))? {
                match k {
                    Some(i) => map.next_value_seed(Walk {
                        node: &self.node.keys[i].1,
                        out: &mut *self.out,
                        bad: &mut *self.bad,
                    })?,
                    None => {
                        map.next_value::<IgnoredAny>()?;
                    }
                }
            }
            Ok(())
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
            if let Some(s) = self.node.slot {
                *self.bad = Some(NotNumber(s, "an array"));
            }
            let mut i = 0;
            loop {
                let more = match self.node.indices.iter().find(|(k, _)| *k == i) {
                    Some((_, node)) => seq
                        .next_element_seed(Walk {
                            node,
                            out: &mut *self.out,
                            bad: &mut *self.bad,
                        })?
                        .is_some(),
                    None => seq.next_element::<IgnoredAny>()?.is_some(),
                };
                if !more {
                    return Ok(());
                }
                i += 1;
            }
        }
    }
}

fn available_in(data: &[u8]) -> Vec<String> {
    let mut available = Vec::new();
    if let Ok(v) = serde_json::from_slice::<Value>(data) {
        list_value(&v, "", &mut available, 0);
    }
    available
}

impl FieldExtractor for JsonExtractor {
    fn extract(&mut self, data: &[u8], out: &mut [Num]) -> Result<(), DecodeError> {
        self.found.iter_mut().for_each(|f| *f = None);
        let mut bad = None;
        let mut de = serde_json::Deserializer::from_slice(data);
        serde::de::DeserializeSeed::deserialize(
            fast::Walk {
                node: &self.root,
                out: &mut self.found,
                bad: &mut bad,
            },
            &mut de,
        )
        .and_then(|()| de.end())
        .map_err(|e| DecodeError::Data(format!("message is not valid JSON ({e})")))?;
        if let Some(fast::NotNumber(slot, kind)) = bad {
            return Err(DecodeError::NotNumeric {
                field: self.paths[slot].0.clone(),
                kind: kind.into(),
                available: available_in(data),
            });
        }
        for (slot, f) in self.found.iter().enumerate() {
            let Some(v) = f else {
                return Err(DecodeError::FieldNotFound {
                    field: self.paths[slot].0.clone(),
                    available: available_in(data),
                });
            };
            if let Some(o) = out.get_mut(slot) {
                *o = *v;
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
