//! `protobuf` messages with a FileDescriptorSet schema, through `prost-reflect`.

use prost_reflect::prost::Message as _;
use prost_reflect::prost_types::FileDescriptorSet;
use prost_reflect::{
    DescriptorPool, DynamicMessage, FieldDescriptor, Kind, MessageDescriptor, Value,
};

use super::{
    more_marker_unknown, parse_path, DecodeError, FieldExtractor, MessageDecoder, Num, Seg,
    MAX_LISTED_FIELDS,
};

/// Most fields a listing visits (numeric or not): sub-messages reused by several fields make the
/// tree of paths exponential in the nesting depth.
const LIST_VISITS_MAX: usize = 10 * MAX_LISTED_FIELDS;

pub(crate) fn factory(name: &str, schema: &[u8]) -> Result<Box<dyn MessageDecoder>, DecodeError> {
    let pool = descriptor_pool(schema)?;
    let desc = pool.get_message_by_name(name).ok_or_else(|| {
        DecodeError::Schema(format!(
            "the FileDescriptorSet has no message `{name}` (it has: {})",
            pool.all_messages()
                .map(|m| m.full_name().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ))
    })?;
    Ok(Box::new(ProtoDecoder { desc }))
}

/// Builds the descriptor pool of a schema, checking first what prost-reflect 0.16.5 trips on.
///
/// The set is decoded with prost's own `FileDescriptorSet` type (length-delimited fields are
/// bounded by the input there) and each file's `syntax` is checked: prost-reflect accepts only
/// an absent field, `proto2` and `proto3`, and on anything else its error path indexes the file
/// list before the file is added (`DescriptorError` label, error.rs:782 via build/names.rs:60)
/// and panics (issue 12). An explicitly empty `syntax` means proto2 (descriptor.proto) and is
/// cleared so prost-reflect accepts it; any other value is a schema error naming it.
fn descriptor_pool(schema: &[u8]) -> Result<DescriptorPool, DecodeError> {
    let mut set = FileDescriptorSet::decode(schema).map_err(|e| {
        DecodeError::Schema(format!("the schema is not a valid FileDescriptorSet ({e})"))
    })?;
    for file in &mut set.file {
        match file.syntax.as_deref() {
            None | Some("proto2") | Some("proto3") => {}
            Some("") => file.syntax = None,
            Some(other) => {
                let name = match file.name() {
                    "" => "(unnamed)".to_string(),
                    n => format!("`{}`", n.escape_debug()),
                };
                return Err(DecodeError::Schema(format!(
                    "file {name} of the FileDescriptorSet declares syntax `{}`; supported: \
                     proto2, proto3 (or none, meaning proto2)",
                    other.escape_debug()
                )));
            }
        }
    }
    let pool = contain_panic("building the protobuf descriptor pool", move || {
        DescriptorPool::from_file_descriptor_set(set)
    })?;
    pool.map_err(|e| {
        DecodeError::Schema(format!("the schema is not a valid FileDescriptorSet ({e})"))
    })
}

/// Runs `f`, turning a panic into a schema error: the last resort around a dependency that is
/// fed untrusted input (prost-reflect on a file's descriptor set).
///
/// The checks in [`descriptor_pool`] reject the known trigger; this guard makes sure that an
/// unknown one costs the channel its decoder, not the process. Limits: the panic hook still
/// runs, so the panic message is printed to stderr before the error is returned; with
/// `panic = "abort"` in a profile nothing is caught. `f` owns its input and its result is
/// dropped on a panic, so no broken state is observed afterwards (hence `AssertUnwindSafe`).
fn contain_panic<T>(what: &str, f: impl FnOnce() -> T) -> Result<T, DecodeError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|payload| {
        let msg = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "no message".into());
        DecodeError::Schema(format!(
            "{what} panicked inside a dependency ({msg}); the schema is invalid"
        ))
    })
}

struct ProtoDecoder {
    desc: MessageDescriptor,
}

fn numeric_kind(k: &Kind) -> bool {
    !matches!(k, Kind::String | Kind::Bytes | Kind::Message(_))
}

/// Lists numeric paths into `out`; `visits` counts down the fields still allowed to be visited.
/// Returns `false` when a cap (paths or visits) cut the listing short.
fn list(
    desc: &MessageDescriptor,
    prefix: &str,
    out: &mut Vec<String>,
    depth: usize,
    visits: &mut usize,
) -> bool {
    if depth > 8 {
        return true;
    }
    for f in desc.fields() {
        if out.len() >= MAX_LISTED_FIELDS || *visits == 0 {
            return false;
        }
        *visits -= 1;
        let path = if prefix.is_empty() {
            f.name().to_string()
        } else {
            format!("{prefix}.{}", f.name())
        };
        if f.is_list() || f.is_map() {
            continue;
        }
        match f.kind() {
            Kind::Message(m) if !list(&m, &path, out, depth + 1, visits) => return false,
            Kind::Message(_) => {}
            k if numeric_kind(&k) => out.push(path),
            _ => {}
        }
    }
    true
}

/// One step of a compiled path.
#[derive(Clone)]
enum Step {
    Field(FieldDescriptor),
    Index(usize),
}

impl ProtoDecoder {
    fn available(&self) -> Vec<String> {
        let mut v = Vec::new();
        let mut visits = LIST_VISITS_MAX;
        if !list(&self.desc, "", &mut v, 0, &mut visits) {
            v.push(more_marker_unknown());
        }
        v
    }

    fn resolve(&self, path: &str) -> Result<Vec<Step>, DecodeError> {
        let not_found = || DecodeError::FieldNotFound {
            field: path.to_string(),
            available: self.available(),
        };
        let not_numeric = |kind: String| DecodeError::NotNumeric {
            field: path.to_string(),
            kind,
            available: self.available(),
        };
        let segs = parse_path(path).map_err(|_| not_found())?;
        let mut desc = self.desc.clone();
        let mut steps = Vec::new();
        let mut i = 0;
        while i < segs.len() {
            let Seg::Name(n) = &segs[i] else {
                return Err(not_found());
            };
            let f = desc.get_field_by_name(n).ok_or_else(not_found)?;
            steps.push(Step::Field(f.clone()));
            i += 1;
            if f.is_map() {
                return Err(not_numeric("a map".into()));
            }
            if f.is_list() {
                match segs.get(i) {
                    Some(Seg::Index(k)) => {
                        steps.push(Step::Index(*k));
                        i += 1;
                    }
                    _ => {
                        return Err(not_numeric(format!(
                            "a repeated field; pick an element, e.g. `{n}[0]`"
                        )))
                    }
                }
            }
            match f.kind() {
                Kind::Message(m) => {
                    if i == segs.len() {
                        return Err(not_numeric(format!(
                            "a message of type `{}`",
                            m.full_name()
                        )));
                    }
                    desc = m;
                }
                Kind::String => return Err(not_numeric("a string".into())),
                Kind::Bytes => return Err(not_numeric("bytes".into())),
                _ => {
                    if i != segs.len() {
                        return Err(not_found());
                    }
                }
            }
        }
        Ok(steps)
    }
}

impl MessageDecoder for ProtoDecoder {
    fn numeric_fields(&self, sample: Option<&[u8]>) -> Result<Vec<String>, DecodeError> {
        if let Some(data) = sample {
            DynamicMessage::decode(self.desc.clone(), data).map_err(|e| {
                DecodeError::Data(format!(
                    "message does not decode as `{}` ({e})",
                    self.desc.full_name()
                ))
            })?;
        }
        Ok(self.available())
    }

    fn compile(&self, paths: &[String]) -> Result<Box<dyn FieldExtractor>, DecodeError> {
        let steps = paths
            .iter()
            .map(|p| self.resolve(p).map(|s| (p.clone(), s)))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Box::new(ProtoExtractor {
            desc: self.desc.clone(),
            steps,
        }))
    }
}

struct ProtoExtractor {
    desc: MessageDescriptor,
    steps: Vec<(String, Vec<Step>)>,
}

fn to_num(v: &Value) -> Option<Num> {
    Some(match v {
        Value::Bool(b) => Num::I64(i64::from(*b)),
        Value::I32(x) => Num::I64(i64::from(*x)),
        Value::I64(x) => Num::I64(*x),
        Value::U32(x) => Num::U64(u64::from(*x)),
        Value::U64(x) => Num::U64(*x),
        Value::F32(x) => Num::F64(f64::from(*x)),
        Value::F64(x) => Num::F64(*x),
        Value::EnumNumber(x) => Num::I64(i64::from(*x)),
        _ => return None,
    })
}

/// Follows `steps` from `v` by reference (no copies of sub-messages).
fn follow(v: &Value, steps: &[Step], path: &str) -> Result<Num, DecodeError> {
    match (steps.split_first(), v) {
        (None, v) => {
            to_num(v).ok_or_else(|| DecodeError::Data(format!("`{path}` is not a number")))
        }
        (Some((Step::Field(f), rest)), Value::Message(m)) => follow(&m.get_field(f), rest, path),
        (Some((Step::Index(i), rest)), Value::List(items)) => match items.get(*i) {
            Some(item) => follow(item, rest, path),
            None => Err(DecodeError::Data(format!(
                "`{path}`: the repeated field has {} elements",
                items.len()
            ))),
        },
        _ => Err(DecodeError::Data(format!(
            "`{path}` does not fit the message"
        ))),
    }
}

impl FieldExtractor for ProtoExtractor {
    fn extract(&mut self, data: &[u8], out: &mut [Num]) -> Result<(), DecodeError> {
        let msg = DynamicMessage::decode(self.desc.clone(), data).map_err(|e| {
            DecodeError::Data(format!(
                "message does not decode as `{}` ({e})",
                self.desc.full_name()
            ))
        })?;
        for (slot, (path, steps)) in self.steps.iter().enumerate() {
            let num = match steps.split_first() {
                Some((Step::Field(f), rest)) => follow(&msg.get_field(f), rest, path)?,
                _ => {
                    return Err(DecodeError::Data(format!(
                        "`{path}` does not fit the message"
                    )))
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
    use prost_reflect::prost_types::{DescriptorProto, FileDescriptorProto};

    use super::*;

    /// The descriptor set of `tests/data/fuzz/mcap-protobuf-unknown-syntax.mcap`: one file with
    /// `syntax = "x"` (field 12) and nothing else.
    const UNKNOWN_SYNTAX: &[u8] = b"\x0a\x03\x62\x01\x78";

    fn set_with_syntax(syntax: Option<&str>) -> Vec<u8> {
        FileDescriptorSet {
            file: vec![FileDescriptorProto {
                name: Some("m.proto".into()),
                package: Some("p".into()),
                syntax: syntax.map(String::from),
                message_type: vec![DescriptorProto {
                    name: Some("M".into()),
                    ..Default::default()
                }],
                ..Default::default()
            }],
        }
        .encode_to_vec()
    }

    #[test]
    fn unknown_syntax_is_a_schema_error() {
        let Err(DecodeError::Schema(e)) = factory("x", UNKNOWN_SYNTAX) else {
            panic!("accepted");
        };
        assert!(e.contains("declares syntax `x`"), "{e}");
        let Err(DecodeError::Schema(e)) = factory("p.M", &set_with_syntax(Some("editions"))) else {
            panic!("accepted");
        };
        assert!(e.contains("`editions`"), "{e}");
    }

    #[test]
    fn known_syntaxes_build_a_decoder() {
        for syntax in [None, Some(""), Some("proto2"), Some("proto3")] {
            let set = set_with_syntax(syntax);
            assert!(factory("p.M", &set).is_ok(), "{syntax:?}");
        }
    }

    /// The guard holds against the real trigger: unchecked, prost-reflect 0.16.5 panics on this
    /// set. If an upgrade makes it return an error instead, the guard is still harmless.
    #[test]
    fn the_panic_guard_contains_prost_reflect() {
        match contain_panic("decoding", || DescriptorPool::decode(UNKNOWN_SYNTAX)) {
            Err(DecodeError::Schema(e)) => assert!(e.contains("panicked"), "{e}"),
            Ok(Err(_)) => {} // fixed upstream: an error, no panic
            Ok(Ok(_)) => panic!("an unknown syntax was accepted"),
            Err(e) => panic!("{e:?}"),
        }
        let Err(DecodeError::Schema(e)) = contain_panic("x", || -> u8 { panic!("boom {}", 1) })
        else {
            panic!("not contained");
        };
        assert!(e.contains("boom 1"), "{e}");
    }
}
