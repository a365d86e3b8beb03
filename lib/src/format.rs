//! Shared helpers of the versioned JSON formats.

use crate::error::{Error, Result};

/// Reads a tagged JSON document: skips a UTF-8 byte-order mark before it, checks the `format`
/// tag first (so a document of another version is refused for its tag, not for its fields),
/// then parses the whole document with line and column in any error.
pub(crate) fn read_tagged<T: serde::de::DeserializeOwned>(
    mut reader: impl std::io::Read,
    what: &'static str,
    expected: &'static str,
) -> Result<T> {
    #[derive(serde::Deserialize)]
    struct Tag {
        format: Option<String>,
    }
    let mut bytes = Vec::new();
    reader
        .read_to_end(&mut bytes)
        .map_err(|source| Error::Io { what, source })?;
    // JSON has no byte-order mark, but editors (Notepad) write one; lines and columns in
    // errors count from after it, as an editor that hides it shows them.
    let bytes = crate::text::strip_bom(&bytes);
    if opens_with_tag(bytes, expected) {
        // The tag is the first field, as every writer of these formats puts it: one pass.
        // (A second `format` field later would be a duplicate field, refused by the parse.)
        return serde_json::from_slice(bytes).map_err(|source| json_error(what, bytes, source));
    }
    let tag: Tag =
        serde_json::from_slice(bytes).map_err(|source| json_error(what, bytes, source))?;
    let found = tag.format.unwrap_or_default();
    if found != expected {
        return Err(Error::FormatTag {
            what,
            found,
            expected,
        });
    }
    serde_json::from_slice(bytes).map_err(|source| json_error(what, bytes, source))
}

/// The parser's error for document `what`, said plainly where serde's is misleading: a
/// fixed-length array given too many values (a point with four coordinates) is reported by
/// serde_json as "trailing characters", as if the document had ended; it is told apart from
/// real trailing data by the document before that place not being whole.
fn json_error(what: &'static str, bytes: &[u8], source: serde_json::Error) -> Error {
    if source.is_syntax() && source.to_string().starts_with("trailing characters") {
        let (line, column) = (source.line(), source.column());
        if let Some(offset) = byte_offset(bytes, line, column)
            && serde_json::from_slice::<serde::de::IgnoredAny>(&bytes[..offset]).is_err()
        {
            return Error::invalid(
                what,
                format!(
                    "an array holds more values than it may at line {line} column {column} (an \
                     array of fixed length, as a point's three coordinates)"
                ),
            );
        }
    }
    if source.is_syntax()
        && let Some(offset) = byte_offset(bytes, source.line(), source.column())
    {
        let (line, column) = (source.line(), source.column());
        // Python's `json.dump` writes these for a float that is not finite; JSON has none.
        let rest = &bytes[offset.saturating_sub(1)..];
        if let Some(word) = ["-Infinity", "Infinity", "NaN"]
            .into_iter()
            .find(|w| rest.starts_with(w.as_bytes()) || bytes[offset..].starts_with(w.as_bytes()))
        {
            return Error::invalid(
                what,
                format!(
                    "{word} at line {line} column {column} is no JSON number: every number \
                     must be finite"
                ),
            );
        }
        if let Some(number) = overflowing_number(bytes, offset) {
            return Error::invalid(
                what,
                format!(
                    "the number {number} at line {line} column {column} is beyond what a \
                     double holds (about 1.8e308)"
                ),
            );
        }
    }
    Error::Json { what, source }
}

/// The number literal around byte `offset` (where serde_json stopped) when it is one too
/// large for a double: serde_json reports such a literal as "expected value" or "number out
/// of range", neither of which names it.
fn overflowing_number(bytes: &[u8], offset: usize) -> Option<String> {
    let is_num = |b: u8| b.is_ascii_digit() || matches!(b, b'e' | b'E' | b'+' | b'-' | b'.');
    // The run of number characters that holds the offset or ends just before it.
    let at = if bytes.get(offset).copied().is_some_and(is_num) {
        offset
    } else {
        offset.checked_sub(1).filter(|&o| is_num(bytes[o]))?
    };
    let start = bytes[..at]
        .iter()
        .rposition(|&b| !is_num(b))
        .map_or(0, |p| p + 1);
    let end = bytes[at..]
        .iter()
        .position(|&b| !is_num(b))
        .map_or(bytes.len(), |p| at + p);
    let text = std::str::from_utf8(&bytes[start..end]).ok()?;
    let value: f64 = text.parse().ok()?;
    value.is_infinite().then(|| text.to_string())
}

/// The byte offset of serde_json's 1-based `line` and `column` (a column counts bytes), or
/// `None` past the end.
fn byte_offset(bytes: &[u8], line: usize, column: usize) -> Option<usize> {
    let mut start = 0;
    for _ in 1..line {
        start += bytes.get(start..)?.iter().position(|&b| b == b'\n')? + 1;
    }
    let offset = start + column.checked_sub(1)?;
    (offset <= bytes.len()).then_some(offset)
}

/// Whether `bytes` open with `{"format": "<expected>"` (JSON whitespace allowed between the
/// tokens): the tag is then known without a pass over the whole document.
fn opens_with_tag(bytes: &[u8], expected: &str) -> bool {
    fn skip_ws(b: &[u8]) -> &[u8] {
        let n = b
            .iter()
            .position(|c| !matches!(c, b' ' | b'\t' | b'\n' | b'\r'))
            .unwrap_or(b.len());
        &b[n..]
    }
    fn token<'a>(b: &'a [u8], t: &[u8]) -> Option<&'a [u8]> {
        skip_ws(b).strip_prefix(t)
    }
    let quoted = |b: &[u8]| -> bool {
        // The expected tag has no character that JSON would escape.
        expected
            .bytes()
            .all(|c| c != b'"' && c != b'\\' && c >= 0x20)
            && b.strip_prefix(expected.as_bytes())
                .is_some_and(|rest| rest.first() == Some(&b'"'))
    };
    token(bytes, b"{")
        .and_then(|b| token(b, b"\"format\""))
        .and_then(|b| token(b, b":"))
        .and_then(|b| token(b, b"\""))
        .is_some_and(quoted)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[allow(dead_code)]
    struct Points {
        format: String,
        points: Vec<[f64; 3]>,
    }

    fn read_points(text: &str) -> Result<Points> {
        read_tagged(text.as_bytes(), "points", "test/points@1")
    }

    /// A point with four coordinates is said to be an over-long array, where it is, not
    /// "trailing characters"; real trailing data and a short array keep serde's own words.
    #[test]
    fn an_over_long_array_is_named_as_such() {
        let ok = read_points(r#"{"format": "test/points@1", "points": [[1, 2, 3]]}"#);
        assert_eq!(ok.unwrap().points, vec![[1.0, 2.0, 3.0]]);
        let e =
            read_points("{\"format\": \"test/points@1\",\n\"points\": [[1, 2, 3], [4, 5, 6, 7]]}")
                .unwrap_err()
                .to_string();
        assert!(
            e.contains("an array holds more values than it may at line 2 column 33"),
            "{e}"
        );
        // Untagged documents take the second path through the reader.
        let e = read_points(r#"{"points": [[1, 2, 3, 4]], "format": "test/points@1"}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("more values than it may"), "{e}");
        let e = read_points(r#"{"format": "test/points@1", "points": []} x"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("trailing characters"), "{e}");
        let e = read_points(r#"{"format": "test/points@1", "points": [[1, 2]]}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("invalid length 2"), "{e}");
    }

    /// A number beyond a double's range is named, where it is, not "expected value"; a big
    /// but finite one still reads.
    #[test]
    fn a_number_too_large_for_a_double_is_named() {
        for (text, number) in [
            (
                r#"{"format": "test/points@1", "points": [[1, 1e400, 3]]}"#,
                "1e400",
            ),
            (
                r#"{"format": "test/points@1", "points": [[1, 2, -2.5E+999]]}"#,
                "-2.5E+999",
            ),
            (
                r#"{"points": [[1e309, 2, 3]], "format": "test/points@1"}"#,
                "1e309",
            ),
        ] {
            let e = read_points(text).unwrap_err().to_string();
            assert!(
                e.contains(&format!("the number {number} at line 1 column"))
                    && e.contains("beyond what a double holds"),
                "{text}: {e}"
            );
        }
        let ok = read_points(r#"{"format": "test/points@1", "points": [[1e300, 2, 3]]}"#);
        assert_eq!(ok.unwrap().points[0][0], 1e300);
        for (text, word) in [
            (
                r#"{"format": "test/points@1", "points": [[1, Infinity, 3]]}"#,
                "Infinity",
            ),
            (
                r#"{"format": "test/points@1", "points": [[1, 2, -Infinity]]}"#,
                "-Infinity",
            ),
            (
                r#"{"format": "test/points@1", "points": [[NaN, 2, 3]]}"#,
                "NaN",
            ),
        ] {
            let e = read_points(text).unwrap_err().to_string();
            assert!(
                e.contains(&format!("{word} at line 1 column")) && e.contains("no JSON number"),
                "{text}: {e}"
            );
        }
        // Other syntax errors keep serde's words.
        let e = read_points(r#"{"format": "test/points@1", "points": [[1, x, 3]]}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("expected value"), "{e}");
    }

    /// A document saved with a byte-order mark (Notepad writes one) is read; before, it was
    /// refused as "expected value at line 1 column 1". Columns count from after the mark.
    #[test]
    fn a_byte_order_mark_before_a_document_is_skipped() {
        for text in [
            "\u{feff}{\"format\": \"test/points@1\", \"points\": [[1, 2, 3]]}",
            "\u{feff}{\"points\": [[1, 2, 3]], \"format\": \"test/points@1\"}",
        ] {
            assert_eq!(read_points(text).unwrap().points, vec![[1.0, 2.0, 3.0]]);
        }
        let e = read_points("\u{feff}{\"format\": \"test/points@1\", \"points\": [[1, 2, 3, 4]]}")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 1 column 50"), "{e}");
        // Only one, and only at the start.
        assert!(
            read_points("\u{feff}\u{feff}{\"format\": \"test/points@1\", \"points\": []}").is_err()
        );
        assert!(read_points("{\"format\": \"test/points@1\", \"points\": []}\u{feff}").is_err());
    }

    #[test]
    fn byte_offsets_follow_lines_and_columns() {
        let text = b"ab\ncde\nf";
        assert_eq!(byte_offset(text, 1, 1), Some(0));
        assert_eq!(byte_offset(text, 2, 2), Some(4));
        assert_eq!(byte_offset(text, 3, 1), Some(7));
        assert_eq!(byte_offset(text, 4, 1), None);
        assert_eq!(byte_offset(text, 1, 0), None);
    }

    #[test]
    fn the_tag_is_seen_at_the_start_only_when_it_is_there_whole() {
        let t = "meshtwin/frame@1";
        assert!(opens_with_tag(
            br#"{"format":"meshtwin/frame@1","edges":[]}"#,
            t
        ));
        assert!(opens_with_tag(
            b" {\n \"format\" :\t\"meshtwin/frame@1\" }",
            t
        ));
        assert!(!opens_with_tag(br#"{"format":"meshtwin/frame@10"}"#, t));
        assert!(!opens_with_tag(br#"{"format":"meshtwin/frame@"}"#, t));
        assert!(!opens_with_tag(
            br#"{"edges":[],"format":"meshtwin/frame@1"}"#,
            t
        ));
        assert!(!opens_with_tag(br#"{"format":"meshtwin/frame@1"#, t));
        assert!(!opens_with_tag(b"", t));
    }

    #[test]
    fn a_document_is_refused_for_its_tag_wherever_the_tag_is() {
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        struct Doc {
            format: String,
            x: f64,
        }
        let ok: Doc = read_tagged(&br#"{"format":"a@1","x":1}"#[..], "doc", "a@1").unwrap();
        assert_eq!(ok.x, 1.0);
        let ok: Doc = read_tagged(&br#"{"x":2,"format":"a@1"}"#[..], "doc", "a@1").unwrap();
        assert_eq!(ok.x, 2.0);
        for text in [
            &br#"{"x":"no","format":"a@2"}"#[..],
            br#"{"format":"a@2","x":1}"#,
        ] {
            let e = read_tagged::<Doc>(text, "doc", "a@1").unwrap_err();
            assert!(matches!(e, Error::FormatTag { .. }), "{e}");
        }
        let e = read_tagged::<Doc>(
            &br#"{"format":"a@1","format":"a@1","x":1}"#[..],
            "doc",
            "a@1",
        )
        .unwrap_err();
        assert!(e.to_string().contains("duplicate field"), "{e}");
    }
}
