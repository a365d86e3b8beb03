//! Shared helpers of the text readers: the OBJ readers (scenes and targets), ASCII STL and
//! PLY targets, and the JSON documents.

/// U+FEFF encoded in UTF-8: the byte-order mark some editors (Notepad) and exporters put
/// before a text file's first character. It is not whitespace, so a reader that does not
/// skip it sees it as part of the first word.
pub(crate) const BOM: &[u8] = b"\xEF\xBB\xBF";

/// `bytes` without a leading UTF-8 byte-order mark.
pub(crate) fn strip_bom(bytes: &[u8]) -> &[u8] {
    bytes.strip_prefix(BOM).unwrap_or(bytes)
}

/// `text` without a leading byte-order mark.
pub(crate) fn strip_bom_str(text: &str) -> &str {
    text.strip_prefix('\u{feff}').unwrap_or(text)
}

/// The records of an OBJ text, each with the index (0-based) of the line it starts on: its
/// lines, where a line that ends with a backslash goes on in the next (OBJ's line
/// continuation, which some exporters use for long faces). A record on one line is borrowed.
pub(crate) fn obj_records(text: &str) -> Vec<(usize, std::borrow::Cow<'_, str>)> {
    let mut records = Vec::new();
    let mut open: Option<(usize, String)> = None;
    for (n, line) in text.lines().enumerate() {
        let (body, continues) = match line.trim_end().strip_suffix('\\') {
            Some(body) => (body, true),
            None => (line, false),
        };
        match (open.take(), continues) {
            (Some((first, mut joined)), true) => {
                joined.push(' ');
                joined.push_str(body);
                open = Some((first, joined));
            }
            (Some((first, mut joined)), false) => {
                joined.push(' ');
                joined.push_str(body);
                records.push((first, joined.into()));
            }
            (None, true) => open = Some((n, body.to_string())),
            (None, false) => records.push((n, body.into())),
        }
    }
    // A continuation on the last line continues into nothing: the record ends there.
    if let Some((first, joined)) = open {
        records.push((first, joined.into()));
    }
    records
}

/// Why an OBJ record whose keyword `keyword` the reader does not use must not be ignored, or
/// `None` when it may be (OBJ's rule for records a reader does not know, as `vt`, `vn`, `o`,
/// `g`, `usemtl`, or a tool's own).
///
/// Ignoring a corrupted `v` record drops a vertex and silently shifts every later face index
/// onto the wrong vertex, and ignoring a corrupted `f` drops a face, so keywords that are no
/// OBJ keyword but look like a damaged `v` or `f` are refused: one holding a character
/// outside printable ASCII (a byte-order mark in the middle of a file, where two files were
/// joined, or any other stray character: no OBJ keyword has one), `v` or `f` run into a
/// number (`v0.5`: a lost space), and the upper-case `V` and `F` (OBJ keywords are lower
/// case). Any other unknown keyword, such as `vx`, is ignored.
pub(crate) fn obj_keyword_problem(keyword: &str) -> Option<String> {
    if let Some(c) = keyword.chars().find(|c| !c.is_ascii_graphic()) {
        let what = if c == '\u{feff}' {
            " (a byte-order mark, which belongs only before a file's first line: were two files joined?)"
        } else {
            ""
        };
        return Some(format!(
            "the record's keyword {keyword:?} holds the character U+{:04X}{what}; OBJ keywords \
             are printable ASCII, and a damaged vertex or face must not be skipped",
            c as u32
        ));
    }
    let mut chars = keyword.chars();
    let first = chars.next()?;
    if matches!(first, 'v' | 'f')
        && chars
            .next()
            .is_some_and(|c| c.is_ascii_digit() || matches!(c, '-' | '+' | '.'))
    {
        return Some(format!(
            "{keyword:?} is not an OBJ keyword: a {} with no space after {first:?}?",
            if first == 'v' { "vertex" } else { "face" }
        ));
    }
    if keyword == "V" || keyword == "F" {
        return Some(format!(
            "{keyword:?} is not an OBJ keyword (they are lower case: {:?})",
            keyword.to_ascii_lowercase()
        ));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_backslash_continues_an_obj_record_on_the_next_line() {
        let text = "v 0 0 0\nf 1 2 \\\n  3 4\n# c\nf 5 \\\n6 \\\n7\nv 1 1 1 \\";
        let records: Vec<(usize, String)> = obj_records(text)
            .into_iter()
            .map(|(n, r)| (n, r.split_whitespace().collect::<Vec<_>>().join(" ")))
            .collect();
        assert_eq!(
            records,
            vec![
                (0, "v 0 0 0".to_string()),
                (1, "f 1 2 3 4".to_string()),
                (3, "# c".to_string()),
                (4, "f 5 6 7".to_string()),
                (7, "v 1 1 1".to_string()),
            ]
        );
    }

    #[test]
    fn a_leading_bom_is_stripped_and_nothing_else() {
        assert_eq!(strip_bom(b"\xEF\xBB\xBFv 1"), b"v 1");
        assert_eq!(strip_bom(b"v 1\xEF\xBB\xBF"), b"v 1\xEF\xBB\xBF");
        assert_eq!(strip_bom(b"\xEF\xBB"), b"\xEF\xBB");
        assert_eq!(strip_bom_str("\u{feff}{}"), "{}");
        assert_eq!(strip_bom_str("{}"), "{}");
    }

    #[test]
    fn obj_keywords_that_look_like_damaged_records_are_refused() {
        for ok in [
            "vt", "vn", "vp", "o", "g", "s", "usemtl", "mtllib", "l", "vx", "foo",
        ] {
            assert_eq!(obj_keyword_problem(ok), None, "{ok}");
        }
        for (bad, needle) in [
            ("\u{feff}v", "U+FEFF (a byte-order mark"),
            ("v\u{200b}", "U+200B"),
            ("v0.5", "a vertex with no space after 'v'"),
            ("f1", "a face with no space"),
            ("v-1", "a vertex"),
            ("V", "lower case"),
            ("F", "lower case"),
        ] {
            let p = obj_keyword_problem(bad).unwrap_or_default();
            assert!(p.contains(needle), "{bad:?}: {p}");
        }
    }
}
