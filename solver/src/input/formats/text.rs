//! Line and token scanning shared by the ascii readers (OBJ, ascii STL, ascii PLY).

use super::ReadError;

/// The bytes after leading ascii whitespace and a UTF-8 byte order mark.
pub(crate) fn trim_start(bytes: &[u8]) -> &[u8] {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let start = bytes
        .iter()
        .position(|b| !b.is_ascii_whitespace())
        .unwrap_or(bytes.len());
    &bytes[start..]
}

/// Lines with their 1-based numbers; a trailing carriage return is removed.
pub(crate) fn numbered_lines(bytes: &[u8]) -> impl Iterator<Item = (usize, &[u8])> {
    bytes
        .split(|&b| b == b'\n')
        .enumerate()
        .map(|(i, line)| (i + 1, line.strip_suffix(b"\r").unwrap_or(line)))
}

/// Whitespace-separated tokens of one line.
pub(crate) fn tokens(line: &[u8]) -> impl Iterator<Item = &[u8]> {
    line.split(|b| b.is_ascii_whitespace())
        .filter(|t| !t.is_empty())
}

/// A token as text for error messages (lossy for invalid UTF-8, cut to a readable length).
pub(crate) fn token_text(token: &[u8]) -> String {
    let text = String::from_utf8_lossy(token);
    if text.chars().count() > 40 {
        format!("{}...", text.chars().take(40).collect::<String>())
    } else {
        text.into_owned()
    }
}

pub(crate) fn parse_f64(token: &[u8], line: usize) -> Result<f64, ReadError> {
    std::str::from_utf8(token)
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .ok_or_else(|| ReadError::BadNumber {
            line,
            token: token_text(token),
        })
}

pub(crate) fn parse_i64(token: &[u8], line: usize) -> Result<i64, ReadError> {
    std::str::from_utf8(token)
        .ok()
        .and_then(|s| s.parse::<i64>().ok())
        .ok_or_else(|| ReadError::BadNumber {
            line,
            token: token_text(token),
        })
}
