//! Mutations of seed files for the decoders' tests: bytes flipped, inserted, deleted and
//! overwritten, cuts, tokens and lines of the text formats replaced, repeated and dropped, and
//! the nodes of JSON documents (and of a glTF binary's JSON chunk) changed to values decoders
//! get wrong, removed and repeated. Shared by `lib/tests/decoders.rs` and the bench's
//! scenario-file test (`bench/tests/scenario_mutations.rs`).

#![allow(dead_code)]

use std::sync::atomic::{AtomicU32, Ordering};

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

/// One edit of a seed file.
#[derive(Clone, Debug)]
pub enum Edit {
    /// XOR the byte at a position (modulo the length) with a non-zero mask.
    Flip(usize, u8),
    /// Insert bytes at a position.
    Insert(usize, Vec<u8>),
    /// Delete up to a count of bytes from a position.
    Delete(usize, usize),
    /// Overwrite bytes at a position.
    Overwrite(usize, Vec<u8>),
    /// Keep only a prefix of this fraction, in thousandths.
    Cut(u16),
    /// Replace a whitespace-separated token (its index modulo the count) with bytes.
    Token(usize, Vec<u8>),
    /// Repeat a line (modulo the count) after itself, or (`false`) delete it.
    Line(usize, bool),
    /// Change one node of a JSON document (or of a glTF binary's JSON chunk): its index in
    /// document order, modulo the count.
    Json(usize, JsonEdit),
}

/// A change to one JSON node.
#[derive(Clone, Debug)]
pub enum JsonEdit {
    /// Replace it with a value.
    Set(serde_json::Value),
    /// Multiply a number by a factor.
    Scale(f64),
    /// Remove it from its array or object.
    Remove,
    /// Repeat it in its array.
    Repeat,
    /// Keep the first half of an array.
    Halve,
}

/// Tokens that decoders mishandle: numbers out of range or not finite, signs, counts, the
/// formats' own delimiters and keywords, and binary counts and floats at their extremes.
const TOKENS: &[&[u8]] = &[
    b"nan",
    b"NaN",
    b"inf",
    b"-inf",
    b"1e999",
    b"-1e999",
    b"1e-320",
    b"-0",
    b"-1",
    b"0",
    b"1",
    b"2",
    b"3",
    b"4",
    b"5",
    b"255",
    b"256",
    b"4294967295",
    b"18446744073709551616",
    b"99999999999999999999",
    b"1e308",
    b"0.5",
    b"\"",
    b",",
    b"]",
    b"[",
    b"}",
    b"{",
    b"null",
    b"\n",
    b"\r\n",
    b" ",
    b"/",
    b"//",
    b"\\\n",
    b"\xEF\xBB\xBF",
    b"\xFF",
    b"\0",
    b"v",
    b"f",
    b"vt",
    b"vn",
    b"f 1 2 3\n",
    b"f -1 -2 -3\n",
    b"f 0 0 0\n",
    b"element",
    b"vertex",
    b"face",
    b"property",
    b"list",
    b"uchar",
    b"int",
    b"uint",
    b"float",
    b"double",
    b"char",
    b"end_header",
    b"facet",
    b"normal",
    b"endloop",
    b"solid",
    b"\xFF\xFF\xFF\xFF",
    b"\xFF\xFF\xFF\x7F",
    b"\x00\x00\x80\x7F",
    b"\x00\x00\xC0\x7F",
    b"\x00\x00\x00\x80",
    b"glTF",
    b"JSON",
    b"BIN\0",
];

/// JSON values that decoders mishandle: numbers at the edges of their types, and every kind.
fn json_value() -> impl Strategy<Value = serde_json::Value> {
    use serde_json::{Value, json};
    prop_oneof![
        prop::sample::select(vec![
            json!(0),
            json!(-0.0),
            json!(-1),
            json!(1),
            json!(2),
            json!(3),
            json!(4),
            json!(5),
            json!(0.5),
            json!(1e-310),
            json!(1e308),
            json!(-1e308),
            json!(u64::MAX),
            json!(i64::MIN),
            json!(4294967295u64),
            json!(5120),
            json!(5121),
            json!(5123),
            json!(5125),
            json!(5126),
            json!(34962),
            json!(34963),
            json!(null),
            json!(true),
            json!(""),
            json!("VEC3"),
            json!("SCALAR"),
            json!("outer"),
            json!("x"),
            json!([]),
            json!([0, 0, 0]),
            json!({}),
        ]),
        any::<i32>().prop_map(Value::from),
        any::<f64>()
            .prop_filter("finite", |x| x.is_finite())
            .prop_map(Value::from),
    ]
}

fn json_edit() -> impl Strategy<Value = JsonEdit> {
    prop_oneof![
        5 => json_value().prop_map(JsonEdit::Set),
        2 => prop::sample::select(vec![-1.0, 0.0, 1e-9, 0.5, 2.0, 10.0, 1e9])
            .prop_map(JsonEdit::Scale),
        2 => Just(JsonEdit::Remove),
        1 => Just(JsonEdit::Repeat),
        1 => Just(JsonEdit::Halve),
    ]
}

fn bytes() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        prop::sample::select(TOKENS).prop_map(<[u8]>::to_vec),
        prop::collection::vec(any::<u8>(), 1..9),
    ]
}

/// Byte-level edits, for any file.
fn byte_edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        3 => (any::<usize>(), 1u8..).prop_map(|(at, m)| Edit::Flip(at, m)),
        3 => (any::<usize>(), bytes()).prop_map(|(at, b)| Edit::Insert(at, b)),
        2 => (any::<usize>(), 1usize..64).prop_map(|(at, n)| Edit::Delete(at, n)),
        3 => (any::<usize>(), bytes()).prop_map(|(at, b)| Edit::Overwrite(at, b)),
        1 => (0u16..1000).prop_map(Edit::Cut),
    ]
}

/// Edits of a file of text records (OBJ, ASCII STL and PLY, and a binary PLY's header):
/// mostly tokens and lines, some bytes.
fn text_edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        4 => (any::<usize>(), bytes()).prop_map(|(at, b)| Edit::Token(at, b)),
        2 => (any::<usize>(), any::<bool>()).prop_map(|(at, keep)| Edit::Line(at, keep)),
        2 => byte_edit(),
    ]
}

/// Edits of a JSON document or a glTF binary: mostly its JSON nodes, some bytes.
fn json_doc_edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        6 => (any::<usize>(), json_edit()).prop_map(|(at, e)| Edit::Json(at, e)),
        1 => byte_edit(),
    ]
}

/// The `k`-th node of `v` in document order (modulo the count), with its parent, and applies
/// `edit` to it. Returns whether a node was changed.
fn edit_json(v: &mut serde_json::Value, k: usize, edit: &JsonEdit) -> bool {
    use serde_json::Value;
    fn count(v: &Value) -> usize {
        1 + match v {
            Value::Array(a) => a.iter().map(count).sum(),
            Value::Object(o) => o.values().map(count).sum(),
            _ => 0,
        }
    }
    // Walks to node `k` (0 is `v` itself), applying the edit there: removal and repetition
    // act on the parent's container.
    fn walk(v: &mut Value, mut k: usize, edit: &JsonEdit) -> bool {
        match v {
            Value::Array(a) => {
                for i in 0..a.len() {
                    let n = count(&a[i]);
                    if k == 0 {
                        match edit {
                            JsonEdit::Remove => {
                                a.remove(i);
                                return true;
                            }
                            JsonEdit::Repeat => {
                                let x = a[i].clone();
                                a.insert(i, x);
                                return true;
                            }
                            _ => return apply(&mut a[i], edit),
                        }
                    }
                    if k < n {
                        return walk(&mut a[i], k - 1, edit);
                    }
                    k -= n;
                }
                false
            }
            Value::Object(o) => {
                let keys: Vec<String> = o.keys().cloned().collect();
                for key in keys {
                    let n = count(&o[&key]);
                    if k == 0 {
                        if let JsonEdit::Remove = edit {
                            o.remove(&key);
                            return true;
                        }
                        return apply(o.get_mut(&key).expect("a key of the object"), edit);
                    }
                    if k < n {
                        return walk(o.get_mut(&key).expect("a key of the object"), k - 1, edit);
                    }
                    k -= n;
                }
                false
            }
            _ => false,
        }
    }
    fn apply(v: &mut Value, edit: &JsonEdit) -> bool {
        match edit {
            JsonEdit::Set(x) => *v = x.clone(),
            JsonEdit::Scale(f) => match v.as_f64() {
                Some(x) => *v = Value::from(x * f),
                None => return false,
            },
            JsonEdit::Halve => match v {
                Value::Array(a) => a.truncate(a.len() / 2),
                _ => return false,
            },
            JsonEdit::Remove | JsonEdit::Repeat => return false,
        }
        true
    }
    let n = count(v);
    if n <= 1 {
        return apply(v, edit);
    }
    // Node 0 is the document itself; its children are 1..n.
    walk(v, k % (n - 1), edit)
}

/// A glTF binary's JSON chunk edited by `f`, the container's lengths and padding made right
/// again (so the edit reaches the reader past its header checks).
fn edit_glb(b: &mut Vec<u8>, f: impl FnOnce(&mut serde_json::Value) -> bool) {
    let word = |b: &[u8], at: usize| {
        b.get(at..at + 4)
            .map(|w| u32::from_le_bytes(w.try_into().expect("four bytes")) as usize)
    };
    let Some(json_len) = word(b, 12) else { return };
    if b.get(16..20) != Some(b"JSON") || b.len() < 20 + json_len {
        return;
    }
    let Ok(mut doc) = serde_json::from_slice::<serde_json::Value>(&b[20..20 + json_len]) else {
        return;
    };
    if !f(&mut doc) {
        return;
    }
    let mut json = serde_json::to_vec(&doc).expect("a value writes");
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    let rest = b[20 + json_len..].to_vec();
    let mut out = b[..12].to_vec();
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json);
    out.extend_from_slice(&rest);
    let total = out.len() as u32;
    out[8..12].copy_from_slice(&total.to_le_bytes());
    *b = out;
}

/// `seed` with `edits` applied in order.
pub fn mutated(seed: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for e in edits {
        let at = |i: usize, len: usize| if len == 0 { 0 } else { i % (len + 1) };
        match e {
            Edit::Flip(i, m) if !b.is_empty() => {
                let k = i % b.len();
                b[k] ^= m;
            }
            Edit::Flip(..) => {}
            Edit::Insert(i, x) => {
                let k = at(*i, b.len());
                b.splice(k..k, x.iter().copied());
            }
            Edit::Delete(i, n) => {
                let k = at(*i, b.len());
                let end = (k + n).min(b.len());
                b.drain(k..end);
            }
            Edit::Overwrite(i, x) => {
                let k = at(*i, b.len());
                for (j, &c) in x.iter().enumerate() {
                    match b.get_mut(k + j) {
                        Some(slot) => *slot = c,
                        None => b.push(c),
                    }
                }
            }
            Edit::Cut(f) => b.truncate(b.len() * usize::from(*f) / 1000),
            Edit::Token(i, x) => {
                let tokens = token_spans(&b);
                if !tokens.is_empty() {
                    let (s, t) = tokens[i % tokens.len()];
                    b.splice(s..t, x.iter().copied());
                }
            }
            Edit::Line(i, repeat) => {
                let lines = line_spans(&b);
                if !lines.is_empty() {
                    let (s, t) = lines[i % lines.len()];
                    if *repeat {
                        let line = b[s..t].to_vec();
                        b.splice(t..t, line);
                    } else {
                        b.drain(s..t);
                    }
                }
            }
            Edit::Json(k, edit) => {
                if b.starts_with(b"glTF") {
                    edit_glb(&mut b, |doc| edit_json(doc, *k, edit));
                } else if let Ok(mut doc) = serde_json::from_slice::<serde_json::Value>(&b)
                    && edit_json(&mut doc, *k, edit)
                {
                    b = serde_json::to_vec(&doc).expect("a value writes");
                }
            }
        }
    }
    b
}

/// Byte ranges of the whitespace-separated tokens.
fn token_spans(b: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut start = None;
    for (i, c) in b.iter().enumerate() {
        match (c.is_ascii_whitespace(), start) {
            (false, None) => start = Some(i),
            (true, Some(s)) => {
                spans.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        spans.push((s, b.len()));
    }
    spans
}

/// Byte ranges of the lines, each with its newline.
fn line_spans(b: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut s = 0;
    for (i, &c) in b.iter().enumerate() {
        if c == b'\n' {
            spans.push((s, i + 1));
            s = i + 1;
        }
    }
    if s < b.len() {
        spans.push((s, b.len()));
    }
    spans
}

/// What kind of seed a file is, which picks its edits.
#[derive(Clone, Copy, Debug)]
pub enum Kind {
    /// Text records (OBJ, ASCII STL and PLY, a binary PLY's header): tokens and lines.
    Text,
    /// A JSON document or a glTF binary: its JSON nodes.
    Json,
    /// Bytes only.
    Binary,
}

pub fn edits(kind: Kind) -> BoxedStrategy<Vec<Edit>> {
    match kind {
        Kind::Text => prop::collection::vec(text_edit(), 1..4).boxed(),
        Kind::Json => prop::collection::vec(json_doc_edit(), 1..4).boxed(),
        Kind::Binary => prop::collection::vec(byte_edit(), 1..4).boxed(),
    }
}

/// Runs `check` on `cases` inputs from `inputs` (a failing one shrunk to its smallest edits
/// and printed) and returns how many were accepted all the way to the check's last step.
pub fn fuzz<S: Strategy>(cases: u32, inputs: S, check: impl Fn(&S::Value) -> bool) -> u32 {
    let accepted = AtomicU32::new(0);
    let config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    TestRunner::new(config)
        .run(&inputs, |input| {
            if check(&input) {
                accepted.fetch_add(1, Ordering::Relaxed);
            }
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
    accepted.into_inner()
}

/// Mutations of `seed`.
pub fn of(seed: &'static [u8], kind: Kind) -> impl Strategy<Value = Vec<u8>> {
    edits(kind).prop_map(move |e| mutated(seed, &e))
}

/// Asserts that at least `percent` of the `cases` reached the checks past the decoder, so the
/// run says something of what is accepted, not only of what is refused.
pub fn reached(what: &str, accepted: u32, cases: u32, percent: u32) {
    eprintln!("{what}: {accepted} of {cases} mutations accepted");
    assert!(
        accepted * 100 >= cases * percent,
        "{what}: only {accepted} of {cases} mutations accepted, fewer than {percent} %"
    );
}
