//! STL reading, ascii and binary, welding the triangle soup into an indexed mesh.
//!
//! Hand-written rather than `stl_io`: stl_io tells ascii from binary by a `solid ` prefix
//! alone (many CAD tools start binary headers with "solid"), rejects the nameless `solid`
//! line the format allows, and reports ascii errors without line numbers.

use super::text::{numbered_lines, parse_f64, tokens, trim_start};
use super::{RawMesh, ReadError, welded};
use crate::mesh::TriMesh;
use glam::DVec3;

const HEADER_BYTES: usize = 80;
const RECORD_BYTES: usize = 50;

/// True if the length is exactly 84 + 50 n for the n stored after the 80-byte header.
pub(crate) fn is_binary_stl_size(bytes: &[u8]) -> bool {
    binary_face_count(bytes).is_some_and(|n| {
        (n as u64)
            .checked_mul(RECORD_BYTES as u64)
            .map(|b| b + HEADER_BYTES as u64 + 4)
            == Some(bytes.len() as u64)
    })
}

fn binary_face_count(bytes: &[u8]) -> Option<u32> {
    let count: [u8; 4] = bytes.get(HEADER_BYTES..HEADER_BYTES + 4)?.try_into().ok()?;
    Some(u32::from_le_bytes(count))
}

pub(crate) fn read_stl(bytes: &[u8]) -> Result<RawMesh, ReadError> {
    let ascii_like = trim_start(bytes).starts_with(b"solid");
    if is_binary_stl_size(bytes) {
        // A binary header may begin with "solid" too; the exact size rule is the stronger sign.
        if ascii_like
            && let Ok(raw) = read_ascii_stl(bytes)
            && !raw.mesh.faces.is_empty()
        {
            return Ok(raw);
        }
        return read_binary_stl(bytes);
    }
    if ascii_like {
        return read_ascii_stl(bytes);
    }
    match binary_face_count(bytes) {
        None => Err(ReadError::Truncated {
            format: "binary STL",
            detail: format!("{} bytes is shorter than the 84-byte header", bytes.len()),
        }),
        Some(n) => Err(ReadError::Truncated {
            format: "binary STL",
            detail: format!(
                "the header announces {n} triangles ({} bytes), but the file has {} bytes",
                HEADER_BYTES as u64 + 4 + RECORD_BYTES as u64 * n as u64,
                bytes.len()
            ),
        }),
    }
}

fn read_binary_stl(bytes: &[u8]) -> Result<RawMesh, ReadError> {
    let records = bytes.get(HEADER_BYTES + 4..).unwrap_or(&[]);
    let mut corners = Vec::with_capacity(3 * (records.len() / RECORD_BYTES));
    for record in records.chunks_exact(RECORD_BYTES) {
        // Bytes 0..12 hold the facet normal, which is recomputed from the corners anyway.
        for k in 0..3 {
            let mut xyz = [0.0; 3];
            for (j, c) in xyz.iter_mut().enumerate() {
                let at = 12 + 12 * k + 4 * j;
                let word: [u8; 4] = record
                    .get(at..at + 4)
                    .and_then(|w| w.try_into().ok())
                    .unwrap_or([0; 4]);
                *c = f32::from_le_bytes(word) as f64;
            }
            corners.push(DVec3::from_array(xyz));
        }
    }
    let (positions, faces) = welded(&corners);
    Ok(RawMesh {
        mesh: TriMesh::new(positions, faces),
        warnings: Vec::new(),
    })
}

/// Reads `solid` / `facet normal` / `outer loop` / 3 `vertex` / `endloop` / `endfacet` /
/// `endsolid`, strict about the vertex count per facet and lenient about blank lines,
/// capitalisation and a missing `endsolid` at the very end.
fn read_ascii_stl(bytes: &[u8]) -> Result<RawMesh, ReadError> {
    let mut corners = Vec::new();
    let mut in_facet = false;
    let mut facet_corners = 0usize;
    let mut facet_line = 0usize;
    let mut solids = 0usize;
    for (line_no, line) in numbered_lines(bytes) {
        let mut it = tokens(line);
        let Some(keyword) = it.next() else { continue };
        let keyword = keyword.to_ascii_lowercase();
        let syntax = |reason: &str| ReadError::Syntax {
            line: line_no,
            reason: reason.to_string(),
        };
        match keyword.as_slice() {
            b"solid" => solids += 1,
            b"facet" => {
                if in_facet {
                    return Err(syntax("'facet' inside a facet; expected 'endfacet' first"));
                }
                in_facet = true;
                facet_corners = 0;
                facet_line = line_no;
            }
            b"vertex" => {
                if !in_facet {
                    return Err(syntax("'vertex' outside a facet"));
                }
                let mut xyz = [0.0; 3];
                for c in &mut xyz {
                    let token = it
                        .next()
                        .ok_or_else(|| syntax("'vertex' needs three coordinates"))?;
                    *c = parse_f64(token, line_no)?;
                }
                facet_corners += 1;
                if facet_corners > 3 {
                    return Err(syntax("a facet has more than three vertices"));
                }
                corners.push(DVec3::from_array(xyz));
            }
            b"endfacet" => {
                if !in_facet || facet_corners != 3 {
                    return Err(ReadError::Syntax {
                        line: facet_line.max(1),
                        reason: format!(
                            "a facet needs exactly three vertices, this one has {facet_corners}"
                        ),
                    });
                }
                in_facet = false;
            }
            b"outer" | b"endloop" | b"endsolid" => {}
            _ => {
                return Err(syntax(&format!(
                    "unexpected keyword '{}' in an ascii STL",
                    super::text::token_text(&keyword)
                )));
            }
        }
    }
    if in_facet {
        return Err(ReadError::Truncated {
            format: "ascii STL",
            detail: format!("the facet starting at line {facet_line} never ends"),
        });
    }
    if solids == 0 {
        return Err(ReadError::Syntax {
            line: 1,
            reason: "an ascii STL starts with 'solid'".into(),
        });
    }
    let (positions, faces) = welded(&corners);
    Ok(RawMesh {
        mesh: TriMesh::new(positions, faces),
        warnings: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_FACETS: &[u8] = b"solid\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\n\
facet normal 0 0 1\nouter loop\nvertex 1 0 0\nvertex 1 1 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid\n";

    #[test]
    fn ascii_soup_is_welded_in_first_appearance_order() {
        let raw = read_stl(TWO_FACETS).unwrap();
        assert_eq!(raw.mesh.positions.len(), 4);
        assert_eq!(raw.mesh.faces, vec![[0, 1, 2], [1, 3, 2]]);
    }

    #[test]
    fn binary_with_solid_header_is_read_as_binary() {
        let mut bytes = b"solid but binary".to_vec();
        bytes.resize(80, b' ');
        bytes.extend(1u32.to_le_bytes());
        for v in [
            0.0f32, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ] {
            bytes.extend(v.to_le_bytes());
        }
        bytes.extend([0, 0]);
        let raw = read_stl(&bytes).unwrap();
        assert_eq!(raw.mesh.faces, vec![[0, 1, 2]]);
        assert_eq!(raw.mesh.positions[2], DVec3::Y);
    }

    #[test]
    fn wrong_sizes_and_short_facets_are_reported() {
        let mut bytes = vec![0u8; 80];
        bytes.extend(1000u32.to_le_bytes());
        assert!(matches!(read_stl(&bytes), Err(ReadError::Truncated { .. })));
        assert!(matches!(
            read_stl(&[1, 2, 3]),
            Err(ReadError::Truncated { .. })
        ));
        let short = b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nendloop\nendfacet\nendsolid x\n";
        assert!(matches!(
            read_stl(short),
            Err(ReadError::Syntax { line: 2, .. })
        ));
    }
}
