//! Wavefront OBJ reading (positions and faces) and writing.
//!
//! Hand-written rather than `tobj`: tobj gives each `o`/`g` group its own vertex numbering
//! (which splits one connected surface into pieces along group borders), reports parse errors
//! without line numbers, and triangulates polygons without saying so; users need all three.

use super::polygon::{TriangulationStats, triangulate_polygon};
use super::text::{numbered_lines, parse_f64, parse_i64, token_text, tokens};
use super::{RawMesh, ReadError, polygon_warning};
use crate::mesh::TriMesh;
use glam::DVec3;
use std::fmt::Write as _;

/// Keywords that only occur in OBJ files, for content sniffing.
const KEYWORDS: &[&[u8]] = &[
    b"v", b"vt", b"vn", b"vp", b"f", b"o", b"g", b"s", b"usemtl", b"mtllib", b"l", b"p",
];

/// True if the first non-comment line starts with an OBJ keyword.
pub(crate) fn looks_like_obj(bytes: &[u8]) -> bool {
    numbered_lines(bytes)
        .filter_map(|(_, line)| tokens(line).next())
        .find(|t| !t.starts_with(b"#"))
        .is_some_and(|t| KEYWORDS.contains(&t))
}

/// One face as written: its corners' vertex references and the line it came from.
struct FaceRecord {
    line: usize,
    /// Offset of the first corner in the shared corner list.
    start: usize,
    /// Vertices defined before this face, for negative (relative) indices.
    vertices_before: usize,
}

pub(crate) fn read_obj(bytes: &[u8]) -> Result<RawMesh, ReadError> {
    let mut positions = Vec::new();
    let mut corners: Vec<i64> = Vec::new();
    let mut records: Vec<FaceRecord> = Vec::new();
    let mut ignored_elements = 0usize;
    for (line_no, line) in numbered_lines(bytes) {
        let mut it = tokens(line);
        let Some(keyword) = it.next() else { continue };
        match keyword {
            b"v" => {
                let mut xyz = [0.0; 3];
                for c in &mut xyz {
                    let token = it.next().ok_or_else(|| ReadError::Syntax {
                        line: line_no,
                        reason: "a vertex line 'v' needs three coordinates".into(),
                    })?;
                    *c = parse_f64(token, line_no)?;
                }
                positions.push(DVec3::from_array(xyz));
            }
            b"f" => {
                let start = corners.len();
                for token in it {
                    // A corner is `v`, `v/vt`, `v//vn` or `v/vt/vn`; only `v` matters here.
                    let vertex = token.split(|&b| b == b'/').next().unwrap_or(token);
                    let index = parse_i64(vertex, line_no)?;
                    if index == 0 {
                        return Err(ReadError::Syntax {
                            line: line_no,
                            reason: format!(
                                "vertex index 0 in '{}'; OBJ indices start at 1",
                                token_text(token)
                            ),
                        });
                    }
                    corners.push(index);
                }
                records.push(FaceRecord {
                    line: line_no,
                    start,
                    vertices_before: positions.len(),
                });
            }
            b"l" | b"p" => ignored_elements += 1,
            // Texture coordinates, normals, groups, materials and comments carry no geometry we use.
            _ => {}
        }
    }

    let n = positions.len();
    let mut faces = Vec::with_capacity(records.len());
    let mut stats = TriangulationStats::default();
    let mut polygon: Vec<usize> = Vec::new();
    for (f, record) in records.iter().enumerate() {
        let end = records.get(f + 1).map_or(corners.len(), |r| r.start);
        polygon.clear();
        for &index in corners.get(record.start..end).unwrap_or(&[]) {
            // Positive indices count from 1; negative ones back from the last vertex so far.
            let resolved = if index > 0 {
                index - 1
            } else {
                record.vertices_before as i64 + index
            };
            if resolved < 0 || resolved >= n as i64 {
                return Err(ReadError::IndexOutOfRange {
                    face: f,
                    vertex: index,
                    vertices: n,
                });
            }
            polygon.push(resolved as usize);
        }
        triangulate_polygon(&positions, &polygon, f, &mut stats, &mut faces).map_err(
            |e| match e {
                ReadError::TooFewCorners { corners, .. } => ReadError::Syntax {
                    line: record.line,
                    reason: format!("a face needs at least three corners, this one has {corners}"),
                },
                ReadError::BadPolygon { reason, .. } => ReadError::Syntax {
                    line: record.line,
                    reason: format!("the polygon cannot be triangulated: {reason}"),
                },
                other => other,
            },
        )?;
    }
    let mut warnings: Vec<String> = polygon_warning(&stats).into_iter().collect();
    if ignored_elements > 0 {
        warnings.push(format!(
            "{ignored_elements} line and point elements ('l', 'p') were ignored"
        ));
    }
    Ok(RawMesh {
        mesh: TriMesh::new(positions, faces),
        warnings,
    })
}

/// An OBJ file of the given triangles: a header comment, one `v` line per position with
/// shortest round-trip formatting (so reading it back gives the same numbers), one `f` line
/// per face with 1-based indices. Deterministic: the same input gives the same bytes.
pub fn obj_bytes(positions: &[DVec3], faces: &[[usize; 3]]) -> Vec<u8> {
    let mut out = String::with_capacity(40 * positions.len() + 20 * faces.len() + 80);
    // Writing to a String cannot fail, so the results of `writeln!` are ignored.
    let _ = writeln!(
        out,
        "# auxetic: {} vertices, {} faces",
        positions.len(),
        faces.len()
    );
    for p in positions {
        let _ = writeln!(out, "v {:?} {:?} {:?}", p.x, p.y, p.z);
    }
    for &[a, b, c] in faces {
        let _ = writeln!(out, "f {} {} {}", a + 1, b + 1, c + 1);
    }
    out.into_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_slashes_negative_indices_and_polygons() {
        let text = b"# c\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 -2/1 -1/1\n";
        let raw = read_obj(text).unwrap();
        assert_eq!(raw.mesh.positions.len(), 4);
        assert_eq!(raw.mesh.faces, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(raw.warnings.len(), 1);
    }

    #[test]
    fn reports_line_numbers_and_indices() {
        assert_eq!(
            read_obj(b"v 0 0 0\nv 1 x 0\n"),
            Err(ReadError::BadNumber {
                line: 2,
                token: "x".into()
            })
        );
        assert_eq!(
            read_obj(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"),
            Err(ReadError::IndexOutOfRange {
                face: 0,
                vertex: 9,
                vertices: 3
            })
        );
        assert!(matches!(
            read_obj(b"v 0 0 0\nf 1 1\n"),
            Err(ReadError::Syntax { line: 2, .. })
        ));
        assert!(matches!(
            read_obj(b"v 0 0\n"),
            Err(ReadError::Syntax { line: 1, .. })
        ));
    }

    #[test]
    fn writer_output_reads_back_exactly() {
        let positions = vec![
            DVec3::new(0.1, -2.5e-7, 3.0),
            DVec3::new(1.0 / 3.0, 0.0, -0.0),
            DVec3::Y,
        ];
        let faces = vec![[0, 1, 2]];
        let bytes = obj_bytes(&positions, &faces);
        assert!(bytes.starts_with(b"# "));
        let raw = read_obj(&bytes).unwrap();
        assert_eq!(raw.mesh.positions, positions);
        assert_eq!(raw.mesh.faces, faces);
        assert_eq!(obj_bytes(&positions, &faces), bytes);
    }
}
