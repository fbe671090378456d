//! PLY reading: ascii, binary little and big endian; vertex x, y, z and the face index list,
//! every other element and property skipped by its declared type.
//!
//! Hand-written: no maintained PLY crate is in the tree, and the format is small. Counts in
//! the header are untrusted: nothing is allocated from them before the bytes to back them
//! are known to be there.

use super::polygon::{TriangulationStats, triangulate_polygon};
use super::text::token_text;
use super::{RawMesh, ReadError, polygon_warning};
use crate::mesh::TriMesh;
use glam::DVec3;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn bytes(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum PropertyKind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Clone, Debug)]
struct Property {
    name: String,
    kind: PropertyKind,
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: u64,
    properties: Vec<Property>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Encoding {
    Ascii,
    LittleEndian,
    BigEndian,
}

struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    /// Offset of the first body byte.
    body_start: usize,
    /// Number of header lines, so ascii body errors can name file lines.
    lines: usize,
}

fn bad_header(reason: impl Into<String>) -> ReadError {
    ReadError::BadPlyHeader {
        reason: reason.into(),
    }
}

fn parse_header(bytes: &[u8]) -> Result<Header, ReadError> {
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut pos = 0usize;
    let mut line_no = 0usize;
    loop {
        let rest = bytes.get(pos..).unwrap_or(&[]);
        let Some(len) = rest.iter().position(|&b| b == b'\n') else {
            return Err(ReadError::Truncated {
                format: "PLY",
                detail: "the header has no 'end_header' line".into(),
            });
        };
        let raw_line = &rest[..len];
        pos += len + 1;
        line_no += 1;
        let line =
            String::from_utf8_lossy(raw_line.strip_suffix(b"\r").unwrap_or(raw_line)).into_owned();
        let words: Vec<&str> = line.split_ascii_whitespace().collect();
        match words.as_slice() {
            [] => {}
            ["ply"] if line_no == 1 => {}
            _ if line_no == 1 => return Err(bad_header("the first line must be 'ply'")),
            ["format", name, _version] => {
                encoding = Some(match *name {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::LittleEndian,
                    "binary_big_endian" => Encoding::BigEndian,
                    other => return Err(bad_header(format!("unknown format '{other}'"))),
                });
            }
            ["comment", ..] | ["obj_info", ..] => {}
            ["element", name, count] => {
                let count = count.parse::<u64>().map_err(|_| {
                    bad_header(format!("element '{name}' has the invalid count '{count}'"))
                })?;
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    properties: Vec::new(),
                });
            }
            ["property", "list", count, item, name] => {
                let (Some(count), Some(item)) = (Scalar::parse(count), Scalar::parse(item)) else {
                    return Err(bad_header(format!(
                        "property list '{name}' has an unknown type"
                    )));
                };
                if count.is_float() {
                    return Err(bad_header(format!(
                        "property list '{name}' has a floating-point count type"
                    )));
                }
                let element = elements
                    .last_mut()
                    .ok_or_else(|| bad_header("a property comes before any element"))?;
                element.properties.push(Property {
                    name: name.to_string(),
                    kind: PropertyKind::List { count, item },
                });
            }
            ["property", kind, name] => {
                let kind = Scalar::parse(kind).ok_or_else(|| {
                    bad_header(format!("property '{name}' has the unknown type '{kind}'"))
                })?;
                let element = elements
                    .last_mut()
                    .ok_or_else(|| bad_header("a property comes before any element"))?;
                element.properties.push(Property {
                    name: name.to_string(),
                    kind: PropertyKind::Scalar(kind),
                });
            }
            ["end_header"] => break,
            _ => {
                return Err(bad_header(format!(
                    "line {line_no} is not a header line: '{}'",
                    token_text(raw_line)
                )));
            }
        }
    }
    let encoding = encoding.ok_or_else(|| bad_header("the 'format' line is missing"))?;
    Ok(Header {
        encoding,
        elements,
        body_start: pos,
        lines: line_no,
    })
}

/// Reads the scalar values of the body one at a time, in either encoding.
struct Body<'a> {
    bytes: &'a [u8],
    pos: usize,
    encoding: Encoding,
    /// Current file line (ascii only).
    line: usize,
}

impl Body<'_> {
    fn remaining(&self) -> usize {
        self.bytes.len().saturating_sub(self.pos)
    }

    fn truncated(&self) -> ReadError {
        ReadError::Truncated {
            format: "PLY",
            detail: "the data ends before every element the header announces".into(),
        }
    }

    fn value(&mut self, kind: Scalar) -> Result<f64, ReadError> {
        match self.encoding {
            Encoding::Ascii => self.ascii_value(kind),
            Encoding::LittleEndian | Encoding::BigEndian => self.binary_value(kind),
        }
    }

    fn binary_value(&mut self, kind: Scalar) -> Result<f64, ReadError> {
        let n = kind.bytes();
        let slice = self
            .bytes
            .get(self.pos..self.pos + n)
            .ok_or_else(|| self.truncated())?;
        self.pos += n;
        let mut word = [0u8; 8];
        word[..n].copy_from_slice(slice);
        if self.encoding == Encoding::BigEndian {
            word[..n].reverse();
        }
        let [b0, b1, b2, b3, ..] = word;
        Ok(match kind {
            Scalar::I8 => b0 as i8 as f64,
            Scalar::U8 => b0 as f64,
            Scalar::I16 => i16::from_le_bytes([b0, b1]) as f64,
            Scalar::U16 => u16::from_le_bytes([b0, b1]) as f64,
            Scalar::I32 => i32::from_le_bytes([b0, b1, b2, b3]) as f64,
            Scalar::U32 => u32::from_le_bytes([b0, b1, b2, b3]) as f64,
            Scalar::F32 => f32::from_le_bytes([b0, b1, b2, b3]) as f64,
            Scalar::F64 => f64::from_le_bytes(word),
        })
    }

    fn ascii_value(&mut self, kind: Scalar) -> Result<f64, ReadError> {
        while let Some(&b) = self.bytes.get(self.pos) {
            if !b.is_ascii_whitespace() {
                break;
            }
            if b == b'\n' {
                self.line += 1;
            }
            self.pos += 1;
        }
        let start = self.pos;
        while self
            .bytes
            .get(self.pos)
            .is_some_and(|b| !b.is_ascii_whitespace())
        {
            self.pos += 1;
        }
        let token = self.bytes.get(start..self.pos).unwrap_or(&[]);
        if token.is_empty() {
            return Err(self.truncated());
        }
        if kind.is_float() {
            super::text::parse_f64(token, self.line)
        } else {
            super::text::parse_i64(token, self.line).map(|v| v as f64)
        }
    }

    /// Reads a list length, which must be a non-negative integer.
    fn list_len(&mut self, kind: Scalar) -> Result<usize, ReadError> {
        let n = self.value(kind)?;
        if n < 0.0 {
            return Err(ReadError::Syntax {
                line: self.line,
                reason: format!("negative list length {n}"),
            });
        }
        Ok(n as usize)
    }
}

pub(crate) fn read_ply(bytes: &[u8]) -> Result<RawMesh, ReadError> {
    let header = parse_header(bytes)?;
    let mut body = Body {
        bytes,
        pos: header.body_start,
        encoding: header.encoding,
        line: header.lines + 1,
    };
    let mut positions: Vec<DVec3> = Vec::new();
    let mut corners: Vec<f64> = Vec::new();
    let mut face_starts: Vec<usize> = Vec::new();
    let mut skipped = Vec::new();
    for element in &header.elements {
        if element.properties.is_empty() {
            // An element without properties occupies no bytes, whatever its count.
            continue;
        }
        // Each record needs at least this many bytes (binary) or tokens (ascii, one byte each),
        // so a count the file cannot back is rejected before anything is allocated for it.
        let record_min: u64 = element
            .properties
            .iter()
            .map(|p| match (header.encoding, p.kind) {
                (Encoding::Ascii, _) => 1,
                (_, PropertyKind::Scalar(s)) => s.bytes() as u64,
                (_, PropertyKind::List { count, .. }) => count.bytes() as u64,
            })
            .sum();
        if element.count.saturating_mul(record_min) > body.remaining() as u64 {
            return Err(ReadError::Truncated {
                format: "PLY",
                detail: format!(
                    "the header announces {} '{}' elements, which need at least {} bytes, but only {} follow",
                    element.count,
                    element.name,
                    element.count.saturating_mul(record_min),
                    body.remaining()
                ),
            });
        }
        // The check above bounds the count by the file size, so it fits in memory terms.
        let count = element.count as usize;
        match element.name.as_str() {
            "vertex" => {
                let axis = |name: &str| {
                    element
                        .properties
                        .iter()
                        .position(|p| p.name == name && matches!(p.kind, PropertyKind::Scalar(_)))
                };
                let (Some(ix), Some(iy), Some(iz)) = (axis("x"), axis("y"), axis("z")) else {
                    return Err(bad_header(
                        "the vertex element needs scalar properties x, y and z",
                    ));
                };
                positions.reserve(count);
                for _ in 0..count {
                    let mut p = DVec3::ZERO;
                    for (k, property) in element.properties.iter().enumerate() {
                        let value = read_property(&mut body, property.kind, |_| {})?;
                        if k == ix {
                            p.x = value;
                        } else if k == iy {
                            p.y = value;
                        } else if k == iz {
                            p.z = value;
                        }
                    }
                    positions.push(p);
                }
            }
            "face" => {
                let Some(list) = element.properties.iter().position(|p| {
                    matches!(p.kind, PropertyKind::List { .. })
                        && (p.name == "vertex_indices" || p.name == "vertex_index")
                }) else {
                    return Err(bad_header(
                        "the face element needs a list property 'vertex_indices'",
                    ));
                };
                face_starts.reserve(count);
                for _ in 0..count {
                    face_starts.push(corners.len());
                    for (k, property) in element.properties.iter().enumerate() {
                        if k == list {
                            read_property(&mut body, property.kind, |v| corners.push(v))?;
                        } else {
                            read_property(&mut body, property.kind, |_| {})?;
                        }
                    }
                }
            }
            other => {
                for _ in 0..count {
                    for property in &element.properties {
                        read_property(&mut body, property.kind, |_| {})?;
                    }
                }
                skipped.push(other.to_string());
            }
        }
    }

    let n = positions.len();
    let mut faces = Vec::with_capacity(face_starts.len());
    let mut stats = TriangulationStats::default();
    let mut polygon = Vec::new();
    for (f, &start) in face_starts.iter().enumerate() {
        let end = face_starts.get(f + 1).copied().unwrap_or(corners.len());
        polygon.clear();
        for &value in corners.get(start..end).unwrap_or(&[]) {
            if value.fract() != 0.0 || value < 0.0 || value >= n as f64 {
                return Err(ReadError::IndexOutOfRange {
                    face: f,
                    vertex: value as i64,
                    vertices: n,
                });
            }
            polygon.push(value as usize);
        }
        triangulate_polygon(&positions, &polygon, f, &mut stats, &mut faces)?;
    }
    let mut warnings: Vec<String> = polygon_warning(&stats).into_iter().collect();
    if !skipped.is_empty() {
        warnings.push(format!("PLY elements ignored: {}", skipped.join(", ")));
    }
    Ok(RawMesh {
        mesh: TriMesh::new(positions, faces),
        warnings,
    })
}

/// Reads one property; a scalar's value, or each list item, is passed to `item` (a scalar
/// is returned as well so callers can pick coordinates).
fn read_property(
    body: &mut Body,
    kind: PropertyKind,
    mut item: impl FnMut(f64),
) -> Result<f64, ReadError> {
    match kind {
        PropertyKind::Scalar(s) => body.value(s),
        PropertyKind::List {
            count,
            item: item_kind,
        } => {
            let n = body.list_len(count)?;
            // Every item consumes input, so a bogus length fails once the data runs out.
            for _ in 0..n {
                item(body.value(item_kind)?);
            }
            Ok(n as f64)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ascii_with_extra_properties_and_elements() {
        let text = b"ply\nformat ascii 1.0\ncomment hi\nelement vertex 4\nproperty float x\nproperty uchar red\n\
property float y\nproperty float z\nelement face 1\nproperty uchar flags\nproperty list uchar int vertex_indices\n\
element edge 1\nproperty int a\nproperty int b\nend_header\n0 9 0 0\n1 9 0 0\n1 9 1 0\n0 9 1 0\n7 4 0 1 2 3\n0 1\n";
        let raw = read_ply(text).unwrap();
        assert_eq!(raw.mesh.positions[2], DVec3::new(1.0, 1.0, 0.0));
        assert_eq!(raw.mesh.faces, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(raw.warnings.len(), 2);
    }

    #[test]
    fn huge_counts_are_rejected_before_allocating() {
        let text = b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nproperty float x\n\
property float y\nproperty float z\nend_header\n\x00\x00";
        assert!(matches!(read_ply(text), Err(ReadError::Truncated { .. })));
        let text = b"ply\nformat ascii 1.0\nelement vertex 1000000000000\nproperty float x\nproperty float y\n\
property float z\nelement nothing 1000000000000000\nend_header\n0 0 0\n";
        assert!(matches!(read_ply(text), Err(ReadError::Truncated { .. })));
    }

    #[test]
    fn bad_headers_and_indices_are_reported() {
        assert!(matches!(
            read_ply(b"ply\nformat ascii 1.0\nproperty float x\nend_header\n"),
            Err(ReadError::BadPlyHeader { .. })
        ));
        assert!(matches!(
            read_ply(b"ply\nformat ascii 1.0\nelement vertex 1\n"),
            Err(ReadError::Truncated { .. })
        ));
        let text = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n";
        assert_eq!(
            read_ply(text),
            Err(ReadError::IndexOutOfRange {
                face: 0,
                vertex: 3,
                vertices: 3
            })
        );
        let text = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
end_header\n0 0 0\n1 zz 0\n0 1 0\n";
        assert_eq!(
            read_ply(text),
            Err(ReadError::BadNumber {
                line: 9,
                token: "zz".into()
            })
        );
    }
}
