//! Bytes to text. Accepted: UTF-8 (with or without a byte-order mark) and UTF-16 LE/BE with a
//! byte-order mark (instrument software on Windows writes those). Anything else — UTF-16
//! without a mark, Latin-1, binary — is refused with the place of the first offending byte:
//! guessing an encoding would silently corrupt unit symbols such as µ.

use serde::Serialize;

use super::{DataError, DataErrorKind};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Encoding {
    Utf8,
    Utf8Bom,
    Utf16Le,
    Utf16Be,
}

/// Decode a file; the text has no byte-order mark.
pub fn decode(bytes: &[u8]) -> Result<(String, Encoding), DataError> {
    let err = |m: String| DataError::new(DataErrorKind::Encoding, m);
    if let Some(rest) = bytes.strip_prefix(&[0xEF, 0xBB, 0xBF]) {
        return utf8(rest).map(|t| (t, Encoding::Utf8Bom));
    }
    let utf16 = if bytes.starts_with(&[0xFF, 0xFE]) {
        Some((Encoding::Utf16Le, true))
    } else if bytes.starts_with(&[0xFE, 0xFF]) {
        Some((Encoding::Utf16Be, false))
    } else {
        None
    };
    if let Some((encoding, little)) = utf16 {
        let body = &bytes[2..];
        if body.len() % 2 == 1 {
            return Err(err(format!(
                "UTF-16 file with an odd number of bytes ({}): truncated",
                bytes.len()
            )));
        }
        let units = body.chunks_exact(2).map(|c| {
            if little {
                u16::from_le_bytes([c[0], c[1]])
            } else {
                u16::from_be_bytes([c[0], c[1]])
            }
        });
        let mut text = String::with_capacity(body.len() / 2);
        for ch in char::decode_utf16(units) {
            match ch {
                Ok(c) => text.push(c),
                Err(e) => {
                    let (line, col) = super::line_col(&text, text.len());
                    return Err(err(format!(
                        "invalid UTF-16: unpaired surrogate 0x{:04X}",
                        e.unpaired_surrogate()
                    ))
                    .at(line, Some(col)));
                }
            }
        }
        return Ok((text, encoding));
    }
    if let Some(pos) = bytes.iter().position(|&b| b == 0) {
        let prefix = String::from_utf8_lossy(&bytes[..pos]);
        let (line, col) = super::line_col(&prefix, prefix.len());
        return Err(err(
            "NUL byte: UTF-16 without a byte-order mark, or not a text file; \
             save it as UTF-8, or as UTF-16 with a byte-order mark"
                .into(),
        )
        .at(line, Some(col)));
    }
    utf8(bytes).map(|t| (t, Encoding::Utf8))
}

fn utf8(bytes: &[u8]) -> Result<String, DataError> {
    match std::str::from_utf8(bytes) {
        Ok(t) => Ok(t.to_string()),
        Err(e) => {
            let good = &bytes[..e.valid_up_to()];
            // valid_up_to is a char boundary of valid UTF-8.
            let prefix = std::str::from_utf8(good).unwrap_or_default();
            let (line, col) = super::line_col(prefix, prefix.len());
            Err(DataError::new(
                DataErrorKind::Encoding,
                format!(
                    "not UTF-8 (byte 0x{:02X}; Latin-1 or another 8-bit encoding?): \
                     save the file as UTF-8 or UTF-16 with a byte-order mark",
                    bytes[e.valid_up_to()]
                ),
            )
            .at(line, Some(col)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utf16_with_a_mark_decodes_and_without_one_is_refused() {
        let text = "time\tF_parallel\nµs\tmN\n";
        let mut le = vec![0xFF, 0xFE];
        let mut be = vec![0xFE, 0xFF];
        for u in text.encode_utf16() {
            le.extend(u.to_le_bytes());
            be.extend(u.to_be_bytes());
        }
        assert_eq!(decode(&le).unwrap(), (text.to_string(), Encoding::Utf16Le));
        assert_eq!(decode(&be).unwrap(), (text.to_string(), Encoding::Utf16Be));
        let e = decode(&le[2..]).unwrap_err();
        assert_eq!(
            (e.kind, e.line, e.column),
            (DataErrorKind::Encoding, Some(1), Some(2))
        );
    }

    #[test]
    fn latin1_is_refused_at_its_byte() {
        let e = decode(b"time,F\ns,\xB5N\n").unwrap_err();
        assert_eq!((e.line, e.column), (Some(2), Some(3)));
        assert!(e.message.contains("0xB5"), "{e}");
    }
}
