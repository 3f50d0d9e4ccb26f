//! `cdr` messages with `ros2msg` schemas, decoded generally from the parsed schema.
//!
//! Written by hand: the CDR crates (`cdr`, `cdr-encoding`) decode into serde types known at
//! compile time, and none reads a schema at run time. Rules implemented (OMG CDR as ROS 2 writes
//! it): a 4-byte encapsulation header (`00 00` big endian, `00 01` little endian; `00 06`/`00 07`
//! plain XCDR2, whose 8-byte types align to 4), every primitive aligned to its size relative to the
//! end of that header, strings as a u32 length (including the NUL) then bytes, sequences
//! (`T[]`, `T[<=N]`) as a u32 count then elements, fixed arrays as bare elements, nested messages
//! inline.

use std::collections::BTreeMap;

use super::ros2msg::{self, Arr, MsgSet, Prim, Ty};
use super::{
    more_marker, parse_path, render_path, DecodeError, FieldExtractor, MessageDecoder, Num, Seg,
    MAX_LISTED_FIELDS,
};

/// Arrays longer than this are not expanded element by element in field listings.
const LIST_ARRAY_MAX: usize = 64;

pub(crate) fn factory(name: &str, schema: &[u8]) -> Result<Box<dyn MessageDecoder>, DecodeError> {
    let text = std::str::from_utf8(schema)
        .map_err(|e| DecodeError::Schema(format!("ros2msg schema is not UTF-8 ({e})")))?;
    let set = ros2msg::parse(name, text)?;
    Ok(Box::new(CdrDecoder {
        listed: listed_counts(&set),
        set,
    }))
}

struct CdrDecoder {
    set: MsgSet,
    /// Per message type, how many numeric paths [`CdrDecoder::list`] gives for it uncapped
    /// (saturating): lets a capped listing say how many it left out, and skip types with none.
    listed: Vec<u64>,
}

/// The uncapped listing size of each type the root reaches (the set is acyclic), memoised.
fn listed_counts(set: &MsgSet) -> Vec<u64> {
    fn count(set: &MsgSet, k: usize, memo: &mut [Option<u64>]) -> u64 {
        if let Some(v) = memo[k] {
            return v;
        }
        let mut total = 0u64;
        for f in &set.msgs[k].fields {
            let n = match (&f.ty, f.arr) {
                (Ty::Prim(_), Arr::Scalar) => 1,
                (Ty::Prim(_), Arr::Fixed(n)) if n <= LIST_ARRAY_MAX => n as u64,
                (Ty::Msg(m), Arr::Scalar) => count(set, *m, memo),
                (Ty::Msg(m), Arr::Fixed(n)) if n <= LIST_ARRAY_MAX => {
                    (n as u64).saturating_mul(count(set, *m, memo))
                }
                _ => 0,
            };
            total = total.saturating_add(n);
        }
        memo[k] = Some(total);
        total
    }
    let mut memo = vec![None; set.msgs.len()];
    count(set, 0, &mut memo);
    memo.into_iter().map(|v| v.unwrap_or(0)).collect()
}

#[derive(Debug, Clone)]
enum Action {
    Read(usize),
    Struct(Box<Node>),
}

#[derive(Debug, Clone, Default)]
struct Want {
    whole: Option<Action>,
    elems: BTreeMap<usize, Action>,
}

#[derive(Debug, Clone)]
struct Node {
    msg: usize,
    /// One entry per field up to the last wanted one.
    wants: Vec<Option<Want>>,
}

impl CdrDecoder {
    /// Lists the numeric paths of `msg` under `prefix`, stopping at [`MAX_LISTED_FIELDS`].
    /// Types with no numeric path are not entered, so the work is bounded by the cap times the
    /// nesting depth, however the arrays multiply.
    fn list(&self, msg: usize, prefix: &str, out: &mut Vec<String>) {
        for f in &self.set.msgs[msg].fields {
            if out.len() >= MAX_LISTED_FIELDS {
                return;
            }
            let path = if prefix.is_empty() {
                f.name.clone()
            } else {
                format!("{prefix}.{}", f.name)
            };
            match (&f.ty, f.arr) {
                (Ty::Prim(_), Arr::Scalar) => out.push(path),
                (Ty::Prim(_), Arr::Fixed(n)) if n <= LIST_ARRAY_MAX => {
                    let room = MAX_LISTED_FIELDS - out.len();
                    out.extend((0..n).take(room).map(|i| format!("{path}[{i}]")))
                }
                (Ty::Msg(m), _) if self.listed[*m] == 0 => {}
                (Ty::Msg(m), Arr::Scalar) => self.list(*m, &path, out),
                (Ty::Msg(m), Arr::Fixed(n)) if n <= LIST_ARRAY_MAX => {
                    for i in 0..n {
                        if out.len() >= MAX_LISTED_FIELDS {
                            return;
                        }
                        self.list(*m, &format!("{path}[{i}]"), out);
                    }
                }
                _ => {}
            }
        }
    }

    /// At most [`MAX_LISTED_FIELDS`] paths, then a `… (N more)` entry if there are more.
    fn available(&self) -> Vec<String> {
        let mut v = Vec::new();
        self.list(0, "", &mut v);
        let total = self.listed.first().copied().unwrap_or(0);
        if total > v.len() as u64 {
            let more = total - v.len() as u64;
            v.push(more_marker(more));
        }
        v
    }

    fn insert(
        &self,
        node: &mut Node,
        segs: &[Seg],
        slot: usize,
        full: &str,
    ) -> Result<(), DecodeError> {
        let not_found = || DecodeError::FieldNotFound {
            field: full.to_string(),
            available: self.available(),
        };
        let not_numeric = |kind: String| DecodeError::NotNumeric {
            field: full.to_string(),
            kind,
            available: self.available(),
        };
        let Some(Seg::Name(name)) = segs.first() else {
            return Err(not_found());
        };
        let msg = &self.set.msgs[node.msg];
        let fi = msg
            .fields
            .iter()
            .position(|f| &f.name == name)
            .ok_or_else(not_found)?;
        let field = &msg.fields[fi];
        if node.wants.len() <= fi {
            node.wants.resize(fi + 1, None);
        }
        let want = node.wants[fi].get_or_insert_with(Want::default);
        let mut rest = &segs[1..];
        let mut index = None;
        if field.arr != Arr::Scalar {
            match rest.first() {
                Some(Seg::Index(i)) => {
                    if let Arr::Fixed(n) = field.arr {
                        if *i >= n {
                            return Err(not_found());
                        }
                    }
                    index = Some(*i);
                    rest = &rest[1..];
                }
                _ => {
                    return Err(not_numeric(format!(
                        "an array; pick an element, e.g. `{}[0]`",
                        render_path(&segs[..1])
                    )))
                }
            }
        }
        let slot_action = match &field.ty {
            Ty::Prim(_) => {
                if !rest.is_empty() {
                    return Err(not_found());
                }
                Action::Read(slot)
            }
            Ty::String | Ty::WString => return Err(not_numeric("a string".into())),
            Ty::Msg(m) => {
                if rest.is_empty() {
                    return Err(not_numeric(format!(
                        "a message of type `{}`",
                        self.set.msgs[*m].name
                    )));
                }
                let existing = match index {
                    None => want.whole.take(),
                    Some(i) => want.elems.remove(&i),
                };
                let mut child = match existing {
                    Some(Action::Struct(n)) => *n,
                    _ => Node {
                        msg: *m,
                        wants: Vec::new(),
                    },
                };
                self.insert(&mut child, rest, slot, full)?;
                Action::Struct(Box::new(child))
            }
        };
        match index {
            None => want.whole = Some(slot_action),
            Some(i) => {
                want.elems.insert(i, slot_action);
            }
        }
        Ok(())
    }
}

impl MessageDecoder for CdrDecoder {
    fn numeric_fields(&self, sample: Option<&[u8]>) -> Result<Vec<String>, DecodeError> {
        if let Some(data) = sample {
            let mut cur = Cursor::new(data)?;
            skip_msg(&self.set, 0, &mut cur)?;
        }
        Ok(self.available())
    }

    fn compile(&self, paths: &[String]) -> Result<Box<dyn FieldExtractor>, DecodeError> {
        let mut root = Node {
            msg: 0,
            wants: Vec::new(),
        };
        for (slot, path) in paths.iter().enumerate() {
            let segs = parse_path(path).map_err(|_| DecodeError::FieldNotFound {
                field: path.clone(),
                available: self.available(),
            })?;
            self.insert(&mut root, &segs, slot, path)?;
        }
        Ok(Box::new(CdrExtractor {
            set: self.set.clone(),
            root,
        }))
    }
}

struct CdrExtractor {
    set: MsgSet,
    root: Node,
}

impl FieldExtractor for CdrExtractor {
    fn extract(&mut self, data: &[u8], out: &mut [Num]) -> Result<(), DecodeError> {
        let mut cur = Cursor::new(data)?;
        walk(&self.set, &self.root, &mut cur, out, false)
    }
}

/// A position in a CDR payload.
struct Cursor<'a> {
    buf: &'a [u8],
    pos: usize,
    le: bool,
    max_align: usize,
}

impl<'a> Cursor<'a> {
    fn new(data: &'a [u8]) -> Result<Self, DecodeError> {
        if data.len() < 4 {
            return Err(DecodeError::Data(format!(
                "a CDR message needs a 4-byte encapsulation header, this one has {} bytes",
                data.len()
            )));
        }
        let (le, max_align) = match (data[0], data[1]) {
            (0, 0) => (false, 8),
            (0, 1) => (true, 8),
            (0, 6) => (false, 4),
            (0, 7) => (true, 4),
            (a, b) => {
                return Err(DecodeError::Data(format!(
                    "CDR encapsulation {a:02x} {b:02x} is not supported (plain CDR or XCDR2 only, not parameter lists)"
                )))
            }
        };
        Ok(Cursor {
            buf: &data[4..],
            pos: 0,
            le,
            max_align,
        })
    }

    fn align(&mut self, n: usize) {
        let n = n.min(self.max_align);
        self.pos = self.pos.div_ceil(n) * n;
    }

    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], DecodeError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.buf.len())
            .ok_or_else(|| {
                DecodeError::Data(format!(
                    "{what} needs bytes {}..{} but the message body has {} bytes",
                    self.pos,
                    self.pos.saturating_add(n),
                    self.buf.len()
                ))
            })?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn u32(&mut self, what: &str) -> Result<u32, DecodeError> {
        self.align(4);
        let b = self.take(4, what)?;
        let a = [b[0], b[1], b[2], b[3]];
        Ok(if self.le {
            u32::from_le_bytes(a)
        } else {
            u32::from_be_bytes(a)
        })
    }

    fn prim(&mut self, p: Prim) -> Result<Num, DecodeError> {
        let size = p.size();
        self.align(size);
        let b = self.take(size, "a number")?;
        let le = self.le;
        macro_rules! rd {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(b);
                if le {
                    <$t>::from_le_bytes(a)
                } else {
                    <$t>::from_be_bytes(a)
                }
            }};
        }
        Ok(match p {
            Prim::Bool => Num::I64(i64::from(b[0] != 0)),
            Prim::I8 => Num::I64(i64::from(b[0] as i8)),
            Prim::U8 => Num::U64(u64::from(b[0])),
            Prim::I16 => Num::I64(i64::from(rd!(i16, 2))),
            Prim::U16 => Num::U64(u64::from(rd!(u16, 2))),
            Prim::I32 => Num::I64(i64::from(rd!(i32, 4))),
            Prim::U32 => Num::U64(u64::from(rd!(u32, 4))),
            Prim::I64 => Num::I64(rd!(i64, 8)),
            Prim::U64 => Num::U64(rd!(u64, 8)),
            Prim::F32 => Num::F64(f64::from(rd!(f32, 4))),
            Prim::F64 => Num::F64(rd!(f64, 8)),
        })
    }

    fn skip_prims(&mut self, p: Prim, n: usize) -> Result<(), DecodeError> {
        if n == 0 {
            return Ok(());
        }
        self.align(p.size());
        let bytes = n
            .checked_mul(p.size())
            .ok_or_else(|| DecodeError::Data("array length overflows".into()))?;
        self.take(bytes, "an array")?;
        Ok(())
    }
}

fn skip_elem(set: &MsgSet, ty: &Ty, cur: &mut Cursor<'_>) -> Result<(), DecodeError> {
    match ty {
        Ty::Prim(p) => cur.skip_prims(*p, 1),
        Ty::String => {
            let n = cur.u32("a string length")? as usize;
            cur.take(n, "a string")?;
            Ok(())
        }
        Ty::WString => {
            let n = cur.u32("a wstring length")? as usize;
            let bytes = n
                .checked_mul(4)
                .ok_or_else(|| DecodeError::Data("wstring length overflows".into()))?;
            cur.take(bytes, "a wstring")?;
            Ok(())
        }
        Ty::Msg(m) => skip_msg(set, *m, cur),
    }
}

/// The element count of field `f` at the cursor (reading a sequence's count). Checked against a
/// sequence's schema bound (`T[<=N]`) and against the bytes left: `n` elements take at least
/// `n` times the element type's minimum size (for sequences at least one byte each), so a
/// corrupt count fails here rather than looping or allocating.
fn count(set: &MsgSet, f: &ros2msg::Field, cur: &mut Cursor<'_>) -> Result<usize, DecodeError> {
    let elem = set.elem_min_size(&f.ty);
    let left = |cur: &Cursor<'_>| cur.buf.len().saturating_sub(cur.pos);
    Ok(match f.arr {
        Arr::Scalar => 1,
        Arr::Fixed(n) => {
            let need = n.saturating_mul(elem);
            if need > left(cur) {
                return Err(DecodeError::Data(format!(
                    "field `{}` is a fixed array of {n} elements, at least {need} bytes, but only {} bytes remain",
                    f.name,
                    left(cur)
                )));
            }
            n
        }
        Arr::Seq(bound) => {
            let n = cur.u32("a sequence length")? as usize;
            if let Some(max) = bound {
                if n > max {
                    return Err(DecodeError::Data(format!(
                        "sequence `{}` holds {n} elements, over its schema bound `<={max}`",
                        f.name
                    )));
                }
            }
            if n > 0 && n.saturating_mul(elem.max(1)) > left(cur) {
                return Err(DecodeError::Data(format!(
                    "sequence `{}` claims {n} elements but only {} bytes remain",
                    f.name,
                    left(cur)
                )));
            }
            n
        }
    })
}

fn skip_field(set: &MsgSet, f: &ros2msg::Field, cur: &mut Cursor<'_>) -> Result<(), DecodeError> {
    let n = count(set, f, cur)?;
    match &f.ty {
        Ty::Prim(p) => cur.skip_prims(*p, n),
        // Elements of a type that always encodes to nothing: nothing to skip, in O(1).
        Ty::Msg(m) if set.msgs[*m].min_size == 0 => Ok(()),
        ty => {
            for _ in 0..n {
                skip_elem(set, ty, cur)?;
            }
            Ok(())
        }
    }
}

fn skip_msg(set: &MsgSet, m: usize, cur: &mut Cursor<'_>) -> Result<(), DecodeError> {
    for f in &set.msgs[m].fields {
        skip_field(set, f, cur)?;
    }
    Ok(())
}

fn act(
    set: &MsgSet,
    ty: &Ty,
    action: &Action,
    cur: &mut Cursor<'_>,
    out: &mut [Num],
    need_end: bool,
) -> Result<(), DecodeError> {
    match (action, ty) {
        (Action::Read(slot), Ty::Prim(p)) => {
            let v = cur.prim(*p)?;
            if let Some(o) = out.get_mut(*slot) {
                *o = v;
            }
            Ok(())
        }
        (Action::Struct(node), Ty::Msg(_)) => walk(set, node, cur, out, need_end),
        _ => Err(DecodeError::Data(
            "internal: plan does not fit schema".into(),
        )),
    }
}

/// Reads the wanted fields of one message; `need_end` says whether the position after the
/// message matters (it does not for the root, so the walk stops after the last wanted field).
fn walk(
    set: &MsgSet,
    node: &Node,
    cur: &mut Cursor<'_>,
    out: &mut [Num],
    need_end: bool,
) -> Result<(), DecodeError> {
    let fields = &set.msgs[node.msg].fields;
    let last = node.wants.len().saturating_sub(1);
    for (fi, want) in node.wants.iter().enumerate() {
        let f = &fields[fi];
        let field_need_end = need_end || fi < last;
        match want {
            None => skip_field(set, f, cur)?,
            Some(w) => match f.arr {
                Arr::Scalar => {
                    if let Some(a) = &w.whole {
                        act(set, &f.ty, a, cur, out, field_need_end)?;
                    }
                }
                _ => {
                    let n = count(set, f, cur)?;
                    let max_wanted = w.elems.keys().next_back().copied().unwrap_or(0);
                    if max_wanted >= n {
                        return Err(DecodeError::Data(format!(
                            "field `{}` has {n} elements, element {max_wanted} was asked for",
                            f.name
                        )));
                    }
                    let mut i = 0;
                    while i < n {
                        if let Some(a) = w.elems.get(&i) {
                            act(set, &f.ty, a, cur, out, field_need_end || i < max_wanted)?;
                        } else if let Ty::Prim(p) = f.ty {
                            // Skip the run of unwanted primitives up to the next wanted element.
                            let next = w.elems.range(i..).next().map_or(n, |(k, _)| *k);
                            if next == n && !field_need_end {
                                return Ok(());
                            }
                            cur.skip_prims(p, next - i)?;
                            i = next;
                            continue;
                        } else {
                            if i > max_wanted && !field_need_end {
                                return Ok(());
                            }
                            skip_elem(set, &f.ty, cur)?;
                        }
                        i += 1;
                    }
                }
            },
        }
    }
    if need_end {
        for f in &fields[node.wants.len()..] {
            skip_field(set, f, cur)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn le_f64(v: f64) -> [u8; 8] {
        v.to_le_bytes()
    }

    #[test]
    fn float64_le_and_be() {
        let dec = factory("std_msgs/msg/Float64", b"float64 data\n").unwrap();
        let mut ex = dec.compile(&["data".to_string()]).unwrap();
        let mut out = [Num::F64(0.0)];
        let mut msg = vec![0, 1, 0, 0];
        msg.extend_from_slice(&le_f64(1.5));
        ex.extract(&msg, &mut out).unwrap();
        assert_eq!(out[0], Num::F64(1.5));
        let mut be = vec![0, 0, 0, 0];
        be.extend_from_slice(&2.25f64.to_be_bytes());
        ex.extract(&be, &mut out).unwrap();
        assert_eq!(out[0], Num::F64(2.25));
    }

    #[test]
    fn alignment_after_string_and_sequence() {
        // int8 a; string s; uint32[] q; float64 d; int16[2] pair
        let dec = factory(
            "t/T",
            b"int8 a\nstring s\nuint32[] q\nfloat64 d\nint16[2] pair\n",
        )
        .unwrap();
        let paths: Vec<String> = ["d", "pair[1]", "a", "q[1]"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let mut ex = dec.compile(&paths).unwrap();
        let mut m = vec![0u8, 1, 0, 0];
        m.push(0xfe_u8); // a = -2 at 0
        m.extend_from_slice(&[0, 0, 0]); // pad to 4
        m.extend_from_slice(&3u32.to_le_bytes()); // len incl NUL at 4
        m.extend_from_slice(b"hi\0"); // 8..11
        m.push(0); // pad to 12
        m.extend_from_slice(&2u32.to_le_bytes()); // count at 12
        m.extend_from_slice(&7u32.to_le_bytes()); // 16
        m.extend_from_slice(&9u32.to_le_bytes()); // 20
        m.extend_from_slice(&le_f64(3.5)); // 24 aligned to 8
        m.extend_from_slice(&5i16.to_le_bytes());
        m.extend_from_slice(&(-6i16).to_le_bytes());
        let mut out = [Num::F64(0.0); 4];
        ex.extract(&m, &mut out).unwrap();
        assert_eq!(
            out,
            [Num::F64(3.5), Num::I64(-6), Num::I64(-2), Num::U64(9)]
        );
        // Truncated: a clear error, no panic.
        let err = ex.extract(&m[..26], &mut out).unwrap_err();
        assert!(
            err.to_string()
                .contains("sequence `q` claims 2 elements but only 6 bytes remain"),
            "{err}"
        );
        let err = ex.extract(&m[..30], &mut out).unwrap_err();
        assert!(err.to_string().contains("needs bytes"), "{err}");
    }

    #[test]
    fn sequences_of_nested_messages_big_endian() {
        let schema = "Item[] items\nint32 tail\n\
=====\nMSG: t/Item\nstring name\nfloat64 v\n";
        let dec = factory("t/msg/T", schema.as_bytes()).unwrap();
        let paths: Vec<String> = ["items[1].v", "tail"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let mut ex = dec.compile(&paths).unwrap();
        let mut m = vec![0u8, 0, 0, 0];
        m.extend_from_slice(&2u32.to_be_bytes()); // 0: count
        m.extend_from_slice(&2u32.to_be_bytes()); // 4: "a\0"
        m.extend_from_slice(b"a\0");
        m.extend_from_slice(&[0, 0, 0, 0, 0, 0]); // pad 10 -> 16
        m.extend_from_slice(&1.0f64.to_be_bytes()); // 16
        m.extend_from_slice(&3u32.to_be_bytes()); // 24: "bc\0"
        m.extend_from_slice(b"bc\0");
        m.push(0); // pad 31 -> 32
        m.extend_from_slice(&2.5f64.to_be_bytes()); // 32
        m.extend_from_slice(&(-7i32).to_be_bytes()); // 40
        let mut out = [Num::F64(0.0); 2];
        ex.extract(&m, &mut out).unwrap();
        assert_eq!(out, [Num::F64(2.5), Num::I64(-7)]);
        // Asking for an element the sequence does not have is a data error, not a panic.
        let mut ex = dec.compile(&["items[5].v".to_string()]).unwrap();
        assert!(ex.extract(&m, &mut out).is_err());
        // A corrupt count cannot make the decoder allocate or loop for long.
        let mut bad = m.clone();
        bad[4..8].copy_from_slice(&u32::MAX.to_be_bytes());
        assert!(dec
            .compile(&paths)
            .unwrap()
            .extract(&bad, &mut out)
            .is_err());
    }

    #[test]
    fn errors_name_fields() {
        let dec = factory("t/T", b"string s\nfloat64[3] v\n").unwrap();
        match dec.compile(&["s".to_string()]) {
            Err(DecodeError::NotNumeric { kind, .. }) => assert_eq!(kind, "a string"),
            _ => panic!("expected NotNumeric"),
        }
        match dec.compile(&["w".to_string()]) {
            Err(DecodeError::FieldNotFound { available, .. }) => {
                assert_eq!(available, vec!["v[0]", "v[1]", "v[2]"])
            }
            _ => panic!("expected FieldNotFound"),
        }
        assert!(dec.compile(&["v[3]".to_string()]).is_err());
    }
}
