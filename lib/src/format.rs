//! Shared helpers of the versioned JSON formats.

use crate::error::{Error, Result};

/// Reads a tagged JSON document: checks the `format` tag first (so a document of another
/// version is refused for its tag, not for its fields), then parses the whole document with
/// line and column in any error.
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
    if opens_with_tag(&bytes, expected) {
        // The tag is the first field, as every writer of these formats puts it: one pass.
        // (A second `format` field later would be a duplicate field, refused by the parse.)
        return serde_json::from_slice(&bytes).map_err(|source| Error::Json { what, source });
    }
    let tag: Tag = serde_json::from_slice(&bytes).map_err(|source| Error::Json { what, source })?;
    let found = tag.format.unwrap_or_default();
    if found != expected {
        return Err(Error::FormatTag {
            what,
            found,
            expected,
        });
    }
    serde_json::from_slice(&bytes).map_err(|source| Error::Json { what, source })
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
