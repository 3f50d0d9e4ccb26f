//! Message decoders, keyed by `(message_encoding, schema_encoding)`.
//!
//! A [`MessageDecoder`] is built once per channel from its schema. It lists the numeric field
//! paths it knows ([`MessageDecoder::numeric_fields`], for `inspect` and for error messages) and
//! compiles a set of wanted paths into a [`FieldExtractor`], the per-message fast path that pulls
//! out only those numbers. Field paths are dot-separated names with `[i]` for array elements:
//! `angular_velocity.z`, `orientation_covariance[0]`.

mod cdr;
mod json;
mod protobuf;
mod ros2msg;

pub use ros2msg::dependencies as ros2msg_dependencies;

use std::collections::BTreeMap;

use crate::reader::ChannelInfo;

/// A number pulled out of a message, kept exact until the caller picks a type.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Num {
    /// A floating-point field.
    F64(f64),
    /// A signed integer (or bool) field.
    I64(i64),
    /// An unsigned integer field.
    U64(u64),
}

impl Num {
    /// The value as `f64` (integers above 2^53 round).
    pub fn as_f64(self) -> f64 {
        match self {
            Num::F64(v) => v,
            Num::I64(v) => v as f64,
            Num::U64(v) => v as f64,
        }
    }
    /// The value as integer nanoseconds (floats truncate toward zero, saturating).
    pub fn as_i64(self) -> i64 {
        match self {
            Num::F64(v) => v as i64,
            Num::I64(v) => v,
            Num::U64(v) => i64::try_from(v).unwrap_or(i64::MAX),
        }
    }
}

/// What a decoder can get wrong; the caller adds file, topic and offset.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// The schema itself cannot be parsed.
    #[error("{0}")]
    Schema(String),
    /// A wanted path does not exist.
    #[error("field `{field}` not found")]
    FieldNotFound {
        /// The path.
        field: String,
        /// Numeric paths that do exist.
        available: Vec<String>,
    },
    /// A wanted path exists but is not a number.
    #[error("field `{field}` is {kind}, not a number")]
    NotNumeric {
        /// The path.
        field: String,
        /// What it is.
        kind: String,
        /// Numeric paths that do exist.
        available: Vec<String>,
    },
    /// The message bytes do not fit the schema.
    #[error("{0}")]
    Data(String),
}

/// Most numeric field paths a listing holds ([`MessageDecoder::numeric_fields`] and the
/// `available` lists of errors): nested fixed arrays multiply paths exponentially.
pub const MAX_LISTED_FIELDS: usize = 10_000;

/// The entry that ends a listing capped at [`MAX_LISTED_FIELDS`]: `… (N more)`.
pub(crate) fn more_marker(more: u64) -> String {
    format!("… ({more} more)")
}

/// The entry that ends a capped listing whose full size is not known: `… (more)`.
pub(crate) fn more_marker_unknown() -> String {
    "… (more)".to_string()
}

/// A channel's decoder, built once from its schema.
pub trait MessageDecoder: Send {
    /// Numeric field paths, from the schema and (where the schema says little, as for
    /// schemaless JSON) from decoding `sample`, one message of the channel. Decoding the sample
    /// also checks the schema matches the data. At most [`MAX_LISTED_FIELDS`] paths, then, when
    /// there are more, one last entry `… (N more)` (or `… (more)` where N is not known).
    fn numeric_fields(&self, sample: Option<&[u8]>) -> Result<Vec<String>, DecodeError>;
    /// Compiles `paths` into an extractor writing `out[i]` for `paths[i]`.
    fn compile(&self, paths: &[String]) -> Result<Box<dyn FieldExtractor>, DecodeError>;
}

/// The per-message fast path compiled from a set of field paths.
pub trait FieldExtractor: Send {
    /// Decodes `data` and writes one number per compiled path into `out` (same length).
    fn extract(&mut self, data: &[u8], out: &mut [Num]) -> Result<(), DecodeError>;
}

/// Builds a decoder from a schema name and schema bytes.
pub type DecoderFactory =
    fn(schema_name: &str, schema: &[u8]) -> Result<Box<dyn MessageDecoder>, DecodeError>;

/// The decoders known to a read, keyed by `(message_encoding, schema_encoding)`.
#[derive(Clone)]
pub struct DecoderRegistry {
    factories: BTreeMap<(String, String), DecoderFactory>,
    /// Only the built-in decoders, as [`DecoderRegistry::builtin`] made them.
    builtin: bool,
}

impl std::fmt::Debug for DecoderRegistry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.factories.keys()).finish()
    }
}

impl Default for DecoderRegistry {
    fn default() -> Self {
        Self::builtin()
    }
}

impl DecoderRegistry {
    /// The built-in decoders: `json` (+ `jsonschema` or no schema), `cdr` + `ros2msg`,
    /// `protobuf` + `protobuf` (a FileDescriptorSet).
    pub fn builtin() -> Self {
        let mut r = DecoderRegistry::empty();
        r.register("json", "jsonschema", json::factory);
        r.register("json", "", json::factory);
        r.register("cdr", "ros2msg", cdr::factory);
        r.register("protobuf", "protobuf", protobuf::factory);
        r.builtin = true;
        r
    }

    /// Whether this is [`DecoderRegistry::builtin`] as made, with nothing registered since:
    /// then what a read decodes is this crate's alone (what lets a [`crate::SignalCache`]
    /// keep it).
    pub fn is_builtin(&self) -> bool {
        self.builtin
    }

    /// A registry without decoders, for a caller that registers only its own.
    pub fn empty() -> Self {
        DecoderRegistry {
            factories: BTreeMap::new(),
            builtin: false,
        }
    }

    /// Adds or replaces the decoder for an encoding pair (`schema_encoding` empty: no schema).
    pub fn register(
        &mut self,
        message_encoding: &str,
        schema_encoding: &str,
        factory: DecoderFactory,
    ) {
        self.builtin = false;
        self.factories.insert(
            (message_encoding.to_string(), schema_encoding.to_string()),
            factory,
        );
    }

    /// Supported pairs, for error messages.
    pub fn supported(&self) -> String {
        self.factories
            .keys()
            .map(|(m, s)| {
                if s.is_empty() {
                    format!("{m} (no schema)")
                } else {
                    format!("{m}+{s}")
                }
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The decoder for a channel: `None` when no factory fits, `Some(Err)` when the schema is bad.
    pub fn decoder_for(
        &self,
        channel: &ChannelInfo,
    ) -> Option<Result<Box<dyn MessageDecoder>, DecodeError>> {
        let key = (
            channel.message_encoding.clone(),
            channel.schema_encoding().to_string(),
        );
        let factory = self.factories.get(&key)?;
        let (name, data): (&str, &[u8]) = match &channel.schema {
            Some(s) => (&s.name, &s.data),
            None => ("", &[]),
        };
        Some(factory(name, data))
    }
}

/// One step of a field path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Seg {
    /// A named member.
    Name(String),
    /// An array element.
    Index(usize),
}

/// Parses `a.b[2].c` into segments.
pub(crate) fn parse_path(path: &str) -> Result<Vec<Seg>, DecodeError> {
    let bad = || DecodeError::FieldNotFound {
        field: path.to_string(),
        available: Vec::new(),
    };
    let mut segs = Vec::new();
    for part in path.split('.') {
        let (name, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if name.is_empty() {
            return Err(bad());
        }
        segs.push(Seg::Name(name.to_string()));
        while !rest.is_empty() {
            let close = rest.find(']').ok_or_else(bad)?;
            let idx: usize = rest[1..close].trim().parse().map_err(|_| bad())?;
            segs.push(Seg::Index(idx));
            rest = &rest[close + 1..];
            if !rest.is_empty() && !rest.starts_with('[') {
                return Err(bad());
            }
        }
    }
    Ok(segs)
}

/// Renders segments back into a path.
pub(crate) fn render_path(segs: &[Seg]) -> String {
    let mut s = String::new();
    for seg in segs {
        match seg {
            Seg::Name(n) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(n);
            }
            Seg::Index(i) => {
                s.push_str(&format!("[{i}]"));
            }
        }
    }
    s
}
