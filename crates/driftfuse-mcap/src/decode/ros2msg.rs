//! Parser for ROS 2 `.msg` schema text as MCAP writers embed it: the root definition, then
//! dependency sections separated by a line of `=` and headed `MSG: pkg/Type`.

use std::collections::HashMap;

use super::DecodeError;

/// The member rosidl adds to a message type that has no fields.
pub(crate) const EMPTY_MEMBER: &str = "structure_needs_at_least_one_member";

/// Deepest nesting of message types accepted (the decoders recurse once per level).
const MAX_DEPTH: usize = 64;
/// Largest fixed array size accepted (`T[N]`): 16 Mi elements. Fixed arrays in real messages
/// are small (covariances, calibration tables); bulk data uses sequences.
pub(crate) const MAX_FIXED_ARRAY: usize = 1 << 24;

/// A primitive type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Prim {
    Bool,
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl Prim {
    pub(crate) fn size(self) -> usize {
        match self {
            Prim::Bool | Prim::I8 | Prim::U8 => 1,
            Prim::I16 | Prim::U16 => 2,
            Prim::I32 | Prim::U32 | Prim::F32 => 4,
            Prim::I64 | Prim::U64 | Prim::F64 => 8,
        }
    }
}

/// A field's element type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Ty {
    Prim(Prim),
    String,
    WString,
    /// Index into [`MsgSet::msgs`].
    Msg(usize),
}

/// Array shape of a field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Arr {
    Scalar,
    Fixed(usize),
    /// A sequence (`T[]`, or `T[<=N]` with its bound): a u32 count precedes the elements.
    Seq(Option<usize>),
}

#[derive(Debug, Clone)]
pub(crate) struct Field {
    pub(crate) name: String,
    pub(crate) ty: Ty,
    pub(crate) arr: Arr,
}

#[derive(Debug, Clone)]
pub(crate) struct MsgDef {
    pub(crate) name: String,
    pub(crate) fields: Vec<Field>,
    /// A lower bound of the encoded size in bytes (no padding counted), saturating. Zero means
    /// the type always encodes to nothing (only zero-length fixed arrays: a type without
    /// fields has rosidl's one-byte member).
    pub(crate) min_size: usize,
}

/// All message definitions of one schema; `msgs[0]` is the root.
#[derive(Debug, Clone)]
pub(crate) struct MsgSet {
    pub(crate) msgs: Vec<MsgDef>,
}

enum RawTy {
    Prim(Prim),
    String,
    WString,
    Named(String),
}

struct RawField {
    name: String,
    ty: RawTy,
    arr: Arr,
}

/// `pkg/msg/Type` and `pkg/Type` both normalise to `pkg/Type`.
fn normalise(name: &str) -> String {
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => name.to_string(),
    }
}

fn package_of(name: &str) -> &str {
    name.split('/').next().unwrap_or("")
}

fn prim_of(name: &str) -> Option<Prim> {
    Some(match name {
        "bool" => Prim::Bool,
        "int8" => Prim::I8,
        "uint8" | "byte" | "char" => Prim::U8,
        "int16" => Prim::I16,
        "uint16" => Prim::U16,
        "int32" => Prim::I32,
        "uint32" => Prim::U32,
        "int64" => Prim::I64,
        "uint64" => Prim::U64,
        "float32" => Prim::F32,
        "float64" => Prim::F64,
        _ => return None,
    })
}

fn parse_type(token: &str, line_no: usize) -> Result<(RawTy, Arr), DecodeError> {
    let bad = |what: &str| DecodeError::Schema(format!("line {line_no}: {what} in type `{token}`"));
    let (base, arr) = match token.find('[') {
        Some(i) => {
            let inner = token[i + 1..]
                .strip_suffix(']')
                .ok_or_else(|| bad("unclosed `[`"))?
                .trim();
            let arr = if inner.is_empty() {
                Arr::Seq(None)
            } else if let Some(bound) = inner.strip_prefix("<=") {
                Arr::Seq(Some(
                    bound
                        .trim()
                        .parse()
                        .map_err(|_| bad("bad sequence bound"))?,
                ))
            } else {
                let n: usize = inner.parse().map_err(|_| bad("bad array size"))?;
                if n > MAX_FIXED_ARRAY {
                    return Err(bad(&format!(
                        "fixed array size {n} over the bound of {MAX_FIXED_ARRAY} elements \
                         (a corrupt schema; large arrays are sequences, `T[]`)"
                    )));
                }
                Arr::Fixed(n)
            };
            (&token[..i], arr)
        }
        None => (token, Arr::Scalar),
    };
    // Bounded strings: `string<=10`.
    let base = base.split("<=").next().unwrap_or(base);
    let ty = match base {
        "string" => RawTy::String,
        "wstring" => RawTy::WString,
        b => match prim_of(b) {
            Some(p) => RawTy::Prim(p),
            None if b.is_empty() => return Err(bad("empty type")),
            None => RawTy::Named(b.to_string()),
        },
    };
    Ok((ty, arr))
}

fn parse_section(text: &[&str], first_line: usize) -> Result<Vec<RawField>, DecodeError> {
    let mut fields = Vec::new();
    for (k, line) in text.iter().enumerate() {
        let line_no = first_line + k;
        let line = match line.find('#') {
            Some(i) => &line[..i],
            None => line,
        }
        .trim();
        if line.is_empty() {
            continue;
        }
        let mut tokens = line.split_whitespace();
        let (Some(ty), Some(name)) = (tokens.next(), tokens.next()) else {
            return Err(DecodeError::Schema(format!(
                "line {line_no}: expected `type name`, found `{line}`"
            )));
        };
        // Constants: `int32 FOO=1` or `int32 FOO = 1`.
        let next = tokens.next();
        if name.contains('=') || next.is_some_and(|t| t.starts_with('=')) {
            continue;
        }
        let (ty, arr) = parse_type(ty, line_no)?;
        fields.push(RawField {
            name: name.to_string(),
            ty,
            arr,
        });
    }
    Ok(fields)
}

/// The message types one definition's fields name (`own`'s own section, no `MSG:` sections),
/// as `pkg/Type`, in field order, each once. Constants, comments and primitive or string fields
/// name none; a bare type is in `own`'s package, except `Header`, which is `std_msgs/Header`
/// (the ROS convention). Lines are read by the decoder's own parser, so what a ROS 2 bag
/// collects as a schema's dependencies is what the decoder will look for.
///
/// # Errors
/// [`DecodeError::Schema`] for a line that is no `type name` or a type that does not parse.
pub fn dependencies(own: &str, section: &str) -> Result<Vec<String>, DecodeError> {
    let lines: Vec<&str> = section.lines().collect();
    let mut out: Vec<String> = Vec::new();
    for f in parse_section(&lines, 1)? {
        let RawTy::Named(n) = f.ty else {
            continue;
        };
        let full = if n.contains('/') {
            normalise(&n)
        } else if n == "Header" {
            "std_msgs/Header".to_string()
        } else {
            format!("{}/{n}", package_of(own))
        };
        if !out.contains(&full) {
            out.push(full);
        }
    }
    Ok(out)
}

/// One section of a schema text: its type name, the line number of its first body line, and
/// its body lines.
type Section<'t> = (String, usize, Vec<&'t str>);

/// The schema text split at its `===` separators; the first section is `root_name`'s.
fn sections<'t>(root_name: &str, text: &'t str) -> Result<Vec<Section<'t>>, DecodeError> {
    let lines: Vec<&str> = text.lines().collect();
    // Split into sections at separator lines.
    let mut sections: Vec<Section<'t>> = vec![(root_name.to_string(), 1, Vec::new())];
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i].trim();
        if line.len() >= 3 && line.chars().all(|c| c == '=') {
            // The next non-empty line names the section.
            let mut j = i + 1;
            while j < lines.len() && lines[j].trim().is_empty() {
                j += 1;
            }
            let header = lines.get(j).map(|l| l.trim()).unwrap_or("");
            let name = header.strip_prefix("MSG:").map(str::trim).ok_or_else(|| {
                DecodeError::Schema(format!(
                    "line {}: expected `MSG: pkg/Type` after a `===` separator, found `{header}`",
                    j + 1
                ))
            })?;
            sections.push((name.to_string(), j + 2, Vec::new()));
            i = j + 1;
            continue;
        }
        if let Some(last) = sections.last_mut() {
            last.2.push(lines[i]);
        }
        i += 1;
    }
    Ok(sections)
}

/// The section a field's type `n` names, as rosidl resolves it: a full name, `Header` in the
/// own package or std_msgs, a bare name in the own package, else the only section of that
/// short name.
fn resolve(
    n: &str,
    field: &str,
    own: &str,
    by_name: &HashMap<String, usize>,
    short: &HashMap<String, Vec<usize>>,
) -> Result<usize, DecodeError> {
    let candidates = if n.contains('/') {
        vec![normalise(n)]
    } else if n == "Header" {
        vec![
            format!("{}/Header", package_of(own)),
            "std_msgs/Header".to_string(),
        ]
    } else {
        vec![format!("{}/{n}", package_of(own))]
    };
    let found = candidates
        .iter()
        .find_map(|c| by_name.get(c).copied())
        .or_else(|| {
            let last = n.rsplit('/').next().unwrap_or(n);
            match short.get(last).map(Vec::as_slice) {
                Some([only]) => Some(*only),
                _ => None,
            }
        });
    found.ok_or_else(|| {
        DecodeError::Schema(format!(
            "type `{n}` of field `{field}` in `{own}` has no `MSG: {n}` section"
        ))
    })
}

/// Parses schema text for the message named `root_name`.
pub(crate) fn parse(root_name: &str, text: &str) -> Result<MsgSet, DecodeError> {
    let sections = sections(root_name, text)?;
    let mut by_name: HashMap<String, usize> = HashMap::new();
    let mut raws = Vec::new();
    for (k, (name, first, body)) in sections.iter().enumerate() {
        by_name.entry(normalise(name)).or_insert(k);
        raws.push(parse_section(body, *first)?);
    }
    let mut short: HashMap<String, Vec<usize>> = HashMap::new();
    for (k, (name, _, _)) in sections.iter().enumerate() {
        let last = name.rsplit('/').next().unwrap_or(name).to_string();
        short.entry(last).or_default().push(k);
    }
    let mut msgs = Vec::new();
    for (k, raw) in raws.into_iter().enumerate() {
        let own = &sections[k].0;
        let mut fields = Vec::new();
        for f in raw {
            let ty = match f.ty {
                RawTy::Prim(p) => Ty::Prim(p),
                RawTy::String => Ty::String,
                RawTy::WString => Ty::WString,
                RawTy::Named(n) => Ty::Msg(resolve(&n, &f.name, own, &by_name, &short)?),
            };
            fields.push(Field {
                name: f.name,
                ty,
                arr: f.arr,
            });
        }
        if fields.is_empty() {
            // rosidl gives a type without fields (std_msgs/Empty, a constants-only type) one
            // member, so every typesupport serializes it as one byte: rosbag2 records
            // std_msgs/Empty as 4 + 1 bytes.
            fields.push(Field {
                name: EMPTY_MEMBER.into(),
                ty: Ty::Prim(Prim::U8),
                arr: Arr::Scalar,
            });
        }
        msgs.push(MsgDef {
            name: own.clone(),
            fields,
            min_size: 0,
        });
    }
    let mut set = MsgSet { msgs };
    set.check_acyclic()?;
    set.compute_min_sizes();
    Ok(set)
}

impl MsgSet {
    /// The lower bound of one element's encoded size.
    pub(crate) fn elem_min_size(&self, ty: &Ty) -> usize {
        match ty {
            Ty::Prim(p) => p.size(),
            // A u32 length, then the characters.
            Ty::String | Ty::WString => 4,
            Ty::Msg(m) => self.msgs[*m].min_size,
        }
    }

    /// Fills [`MsgDef::min_size`] of the types the root reaches (acyclic: checked first).
    /// Linear, memoised.
    fn compute_min_sizes(&mut self) {
        fn size(set: &MsgSet, k: usize, memo: &mut [Option<usize>]) -> usize {
            if let Some(v) = memo[k] {
                return v;
            }
            let mut total = 0usize;
            for f in &set.msgs[k].fields {
                let elem = match f.ty {
                    Ty::Msg(m) => size(set, m, memo),
                    ref ty => set.elem_min_size(ty),
                };
                let field = match f.arr {
                    Arr::Scalar => elem,
                    Arr::Fixed(n) => n.saturating_mul(elem),
                    Arr::Seq(_) => 4,
                };
                total = total.saturating_add(field);
            }
            memo[k] = Some(total);
            total
        }
        // From the root only: sections it does not reach are never decoded, and were not
        // checked for cycles.
        let mut memo = vec![None; self.msgs.len()];
        size(self, 0, &mut memo);
        for (def, v) in self.msgs.iter_mut().zip(memo) {
            def.min_size = v.unwrap_or(0);
        }
    }

    /// Rejects types that contain themselves or nest deeper than [`MAX_DEPTH`] (the decoders
    /// recurse once per level). Linear: each type's height is computed once.
    fn check_acyclic(&self) -> Result<(), DecodeError> {
        fn height(
            set: &MsgSet,
            k: usize,
            depth: usize,
            memo: &mut [Option<usize>],
            on_stack: &mut [bool],
        ) -> Result<usize, DecodeError> {
            if let Some(h) = memo[k] {
                return Ok(h);
            }
            let name = &set.msgs[k].name;
            if on_stack[k] {
                return Err(DecodeError::Schema(format!(
                    "message `{name}` contains itself"
                )));
            }
            if depth > MAX_DEPTH {
                return Err(DecodeError::Schema(format!(
                    "messages nest more than {MAX_DEPTH} deep (at `{name}`)"
                )));
            }
            on_stack[k] = true;
            let mut h = 1;
            for f in &set.msgs[k].fields {
                if let Ty::Msg(m) = f.ty {
                    h = h.max(1 + height(set, m, depth + 1, memo, on_stack)?);
                }
            }
            on_stack[k] = false;
            memo[k] = Some(h);
            Ok(h)
        }
        let n = self.msgs.len();
        height(self, 0, 0, &mut vec![None; n], &mut vec![false; n]).map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const IMU: &str = "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance # row major\n\
geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\n\
float64[9] linear_acceleration_covariance\n\
================================================================================\nMSG: std_msgs/Header\n\
builtin_interfaces/Time stamp\nstring frame_id\n\
================================================================================\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n\
================================================================================\nMSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n\
================================================================================\nMSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";

    #[test]
    fn parses_imu_with_dependency_sections() {
        let set = parse("sensor_msgs/msg/Imu", IMU).unwrap();
        assert_eq!(set.msgs.len(), 5);
        let root = &set.msgs[0];
        assert_eq!(root.fields.len(), 7);
        assert_eq!(root.fields[2].arr, Arr::Fixed(9));
        let Ty::Msg(h) = root.fields[0].ty else {
            panic!()
        };
        assert_eq!(set.msgs[h].name, "std_msgs/Header");
        assert_eq!(set.msgs[h].fields[1].ty, Ty::String);
    }

    #[test]
    fn skips_constants_and_reads_bounds() {
        let set = parse(
            "a/B",
            "int32 FOO=1\nuint8 BAR = 2\nstring<=5 s\nint16[<=3] v\nbyte[4] raw\n",
        )
        .unwrap();
        let f = &set.msgs[0].fields;
        assert_eq!(f.len(), 3);
        assert_eq!(f[1].arr, Arr::Seq(Some(3)));
        assert_eq!(f[2].ty, Ty::Prim(Prim::U8));
    }

    #[test]
    fn huge_fixed_arrays_are_rejected_and_min_sizes_known() {
        let err = parse("p/R", "p/E[1000000000000000] e\n===\nMSG: p/E\n").unwrap_err();
        assert!(err.to_string().contains("fixed array size"), "{err}");
        assert!(parse("p/R", "float64[16777217] v\n").is_err());
        assert!(parse("p/R", "float64[<=x] v\n").is_err());
        let set = parse(
            "p/R",
            "p/E[1000] e\nfloat64 x\nstring s\nint8[] q\np/V[2] v\n===\nMSG: p/E\n\
             ===\nMSG: p/V\nint16 a\nfloat32[0] z\n",
        )
        .unwrap();
        // p/E has no fields: rosidl's one-byte member.
        assert_eq!(set.msgs[0].min_size, 1000 + 8 + 4 + 4 + 2 * 2);
        assert_eq!(set.msgs[1].min_size, 1);
        assert_eq!(set.msgs[1].fields[0].name, EMPTY_MEMBER);
    }

    #[test]
    fn cycles_and_deep_nesting_are_errors() {
        let err = parse("a/A", "B b\n===\nMSG: a/B\nA a\n").unwrap_err();
        assert!(err.to_string().contains("contains itself"), "{err}");
        let mut text = String::from("T0 t\n");
        for i in 0..100 {
            text.push_str(&format!("===\nMSG: a/T{i}\nT{} t\n", i + 1));
        }
        text.push_str("===\nMSG: a/T100\nfloat64 x\n");
        let err = parse("a/Root", &text).unwrap_err();
        assert!(err.to_string().contains("nest more than"), "{err}");
    }

    #[test]
    fn missing_dependency_is_an_error() {
        let err = parse("a/B", "geometry_msgs/Vector3 v\n").unwrap_err();
        assert!(err.to_string().contains("geometry_msgs/Vector3"), "{err}");
    }
}
