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

/// The lines of a file decoded as they are read: the encoding is told by the first bytes
/// (a byte-order mark, else UTF-8), each line is decoded on its own, and the first offending
/// byte stops the read with its line and column — the errors of [`decode`] (found in file
/// order, whatever their kind), without the text ever being held whole. Lines come as
/// `str::split('\n')` gives them.
pub struct DecodedLines<R: std::io::BufRead> {
    input: std::io::Chain<std::io::Cursor<Vec<u8>>, R>,
    encoding: Encoding,
    raw: Vec<u8>,
    units: Vec<u16>,
    line: usize,
    /// Bytes read, the byte-order mark included.
    read: u64,
    done: bool,
}

fn io_error(e: std::io::Error) -> DataError {
    DataError::new(DataErrorKind::Encoding, format!("reading the file: {e}"))
}

impl<R: std::io::BufRead> DecodedLines<R> {
    /// Look at the first bytes for a byte-order mark.
    pub fn new(mut input: R) -> Result<DecodedLines<R>, DataError> {
        use std::io::Read;
        let mut head = Vec::with_capacity(3);
        (&mut input)
            .take(3)
            .read_to_end(&mut head)
            .map_err(io_error)?;
        let (encoding, bom) = if head.starts_with(&[0xEF, 0xBB, 0xBF]) {
            (Encoding::Utf8Bom, 3)
        } else if head.starts_with(&[0xFF, 0xFE]) {
            (Encoding::Utf16Le, 2)
        } else if head.starts_with(&[0xFE, 0xFF]) {
            (Encoding::Utf16Be, 2)
        } else {
            (Encoding::Utf8, 0)
        };
        let rest = head[bom..].to_vec();
        Ok(DecodedLines {
            input: std::io::Cursor::new(rest).chain(input),
            encoding,
            raw: Vec::new(),
            units: Vec::new(),
            line: 0,
            read: bom as u64,
            done: false,
        })
    }

    pub fn encoding(&self) -> Encoding {
        self.encoding
    }

    /// The next line's bytes (UTF-8) into `self.raw`; false: the last line.
    fn utf8_line(&mut self) -> Result<bool, DataError> {
        use std::io::BufRead;
        self.raw.clear();
        let n = self
            .input
            .read_until(b'\n', &mut self.raw)
            .map_err(io_error)?;
        self.read += n as u64;
        if self.raw.last() == Some(&b'\n') {
            self.raw.pop();
            return Ok(true);
        }
        Ok(false)
    }

    /// The next line's code units (UTF-16) into `self.units`; false: the last line.
    fn utf16_line(&mut self) -> Result<bool, DataError> {
        use std::io::Read;
        self.units.clear();
        let little = self.encoding == Encoding::Utf16Le;
        let mut pair = [0u8; 2];
        loop {
            let mut got = 0;
            while got < 2 {
                let n = self.input.read(&mut pair[got..]).map_err(io_error)?;
                if n == 0 {
                    break;
                }
                got += n;
            }
            self.read += got as u64;
            match got {
                0 => return Ok(false),
                1 => {
                    return Err(DataError::new(
                        DataErrorKind::Encoding,
                        format!(
                            "UTF-16 file with an odd number of bytes ({}): truncated",
                            self.read
                        ),
                    ));
                }
                _ => {}
            }
            let u = if little {
                u16::from_le_bytes(pair)
            } else {
                u16::from_be_bytes(pair)
            };
            if u == 0x0A {
                return Ok(true);
            }
            self.units.push(u);
        }
    }
}

impl<R: std::io::BufRead> super::table::Lines for DecodedLines<R> {
    fn next_line(&mut self, buf: &mut String) -> Result<bool, DataError> {
        buf.clear();
        if self.done {
            return Ok(false);
        }
        self.line += 1;
        let line = self.line;
        let err =
            |m: String, col: usize| DataError::new(DataErrorKind::Encoding, m).at(line, Some(col));
        let more = match self.encoding {
            Encoding::Utf16Le | Encoding::Utf16Be => {
                let more = self.utf16_line()?;
                for ch in char::decode_utf16(self.units.iter().copied()) {
                    match ch {
                        Ok(c) => buf.push(c),
                        Err(e) => {
                            return Err(err(
                                format!(
                                    "invalid UTF-16: unpaired surrogate 0x{:04X}",
                                    e.unpaired_surrogate()
                                ),
                                buf.chars().count() + 1,
                            ));
                        }
                    }
                }
                more
            }
            Encoding::Utf8 | Encoding::Utf8Bom => {
                let more = self.utf8_line()?;
                let bytes = &self.raw;
                if let Some(pos) = bytes.iter().position(|&b| b == 0) {
                    let prefix = String::from_utf8_lossy(&bytes[..pos]);
                    return Err(err(
                        "NUL byte: UTF-16 without a byte-order mark, or not a text file; \
                         save it as UTF-8, or as UTF-16 with a byte-order mark"
                            .into(),
                        prefix.chars().count() + 1,
                    ));
                }
                match std::str::from_utf8(bytes) {
                    Ok(t) => buf.push_str(t),
                    Err(e) => {
                        let good =
                            std::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or_default();
                        return Err(err(
                            format!(
                                "not UTF-8 (byte 0x{:02X}; Latin-1 or another 8-bit encoding?): \
                                 save the file as UTF-8 or UTF-16 with a byte-order mark",
                                bytes[e.valid_up_to()]
                            ),
                            good.chars().count() + 1,
                        ));
                    }
                }
                more
            }
        };
        self.done = !more;
        Ok(true)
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

    /// Every line through [`DecodedLines`], joined again.
    fn lines(bytes: &[u8]) -> Result<(String, Encoding), DataError> {
        use crate::experiment::table::Lines;
        let mut r = DecodedLines::new(std::io::BufReader::with_capacity(3, bytes))?;
        let (mut out, mut buf) = (Vec::new(), String::new());
        while r.next_line(&mut buf)? {
            out.push(buf.clone());
        }
        Ok((out.join("\n"), r.encoding()))
    }

    #[test]
    fn lines_decoded_as_they_come_are_the_whole_decoded_text() {
        let text = "time\tF_parallel\r\nµs\tmN\n\n1\t\u{10A}\u{1F600}\n";
        let mut le = vec![0xFF, 0xFE];
        let mut be = vec![0xFE, 0xFF];
        for u in text.encode_utf16() {
            le.extend(u.to_le_bytes());
            be.extend(u.to_be_bytes());
        }
        let mut bom = vec![0xEF, 0xBB, 0xBF];
        bom.extend(text.as_bytes());
        for bytes in [
            text.as_bytes(),
            &bom[..],
            &le[..],
            &be[..],
            &b""[..],
            &b"a"[..],
            &b"\n"[..],
        ] {
            assert_eq!(lines(bytes).unwrap(), decode(bytes).unwrap(), "{bytes:?}");
        }
        // The same errors, at the same places.
        for bad in [
            &le[2..],
            &le[..le.len() - 1],
            &b"time,F\ns,\xB5N\n"[..],
            &b"a\nb\0c"[..],
        ] {
            let (a, b) = (lines(bad).unwrap_err(), decode(bad).unwrap_err());
            assert_eq!(
                (a.kind, a.line, a.column),
                (b.kind, b.line, b.column),
                "{a} / {b}"
            );
            assert_eq!(a.message, b.message);
        }
    }

    #[test]
    fn latin1_is_refused_at_its_byte() {
        let e = decode(b"time,F\ns,\xB5N\n").unwrap_err();
        assert_eq!((e.line, e.column), (Some(2), Some(3)));
        assert!(e.message.contains("0xB5"), "{e}");
    }
}
