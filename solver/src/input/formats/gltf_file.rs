//! glTF and GLB reading with the `gltf` crate: the first primitive of the first mesh, triangles only.
//!
//! The crate parses and validates the document and decodes embedded buffers. Accessor data is
//! decoded here rather than with the crate's `Reader`, whose item decoding asserts on short
//! slices and whose offset arithmetic is unchecked: with untrusted bytes every range is checked
//! before it is read. Node transforms are not applied: the mesh is read in its own frame.

use super::{RawMesh, ReadError, welded};
use crate::mesh::TriMesh;
use ::gltf::accessor::{DataType, Dimensions};
use ::gltf::mesh::{Mode, Semantic};
use glam::DVec3;

fn bad(reason: impl Into<String>) -> ReadError {
    ReadError::BadGltf {
        reason: reason.into(),
    }
}

pub(crate) fn read_gltf(bytes: &[u8]) -> Result<RawMesh, ReadError> {
    // The gltf crate subtracts the header size from the declared length unchecked, which
    // overflows (a panic with overflow checks on) when a GLB header declares less than itself.
    if let Some(declared) = bytes
        .strip_prefix(b"glTF")
        .and_then(|rest| rest.get(4..8))
        .map(|word| u32::from_le_bytes([word[0], word[1], word[2], word[3]]))
        && declared < 12
    {
        return Err(bad(format!(
            "the GLB header declares a total length of {declared} bytes, less than the 12-byte header itself"
        )));
    }
    let parse_error = |e: ::gltf::Error| match e {
        ::gltf::Error::Binary(_) if bytes.len() < 12 => ReadError::Truncated {
            format: "GLB",
            detail: "shorter than the 12-byte header".into(),
        },
        other => bad(other.to_string()),
    };
    // The crate's validation indexes the accessors with a primitive's POSITION index before it
    // checks the index (a panic, found by cargo fuzz), so that one index is checked first.
    let unchecked = ::gltf::Gltf::from_slice_without_validation(bytes).map_err(parse_error)?;
    let root = unchecked.document.as_json();
    let positions =
        ::gltf::json::validation::Checked::Valid(::gltf::json::mesh::Semantic::Positions);
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            if let Some(index) = primitive.attributes.get(&positions)
                && index.value() >= root.accessors.len()
            {
                return Err(bad(format!(
                    "mesh {m} primitive {p}: POSITION refers to accessor {}, but there are {}",
                    index.value(),
                    root.accessors.len()
                )));
            }
        }
    }
    let gltf = ::gltf::Gltf::from_slice(bytes).map_err(parse_error)?;
    let document = &gltf.document;
    // The service has no file system to resolve other files against; say so before decoding.
    for buffer in document.buffers() {
        if let ::gltf::buffer::Source::Uri(uri) = buffer.source()
            && !uri.starts_with("data:")
        {
            let shown: String = uri.chars().take(200).collect();
            return Err(ReadError::ExternalBuffer { uri: shown });
        }
    }
    let buffers = ::gltf::import_buffers(document, None, gltf.blob.clone())
        .map_err(|e| bad(e.to_string()))?;

    let mut meshes = document.meshes();
    let mesh = meshes.next().ok_or(ReadError::NoMesh)?;
    let mut primitives = mesh.primitives();
    let primitive = primitives.next().ok_or(ReadError::NoMesh)?;
    let others = primitives.count() + meshes.map(|m| m.primitives().count()).sum::<usize>();
    let mut warnings = Vec::new();
    if others > 0 {
        warnings.push(format!("only the first primitive of the first mesh was read; {others} other primitives were ignored"));
    }
    if primitive.mode() != Mode::Triangles {
        return Err(ReadError::UnsupportedPrimitiveMode {
            mode: format!("{:?}", primitive.mode()),
        });
    }
    let position_accessor = primitive
        .get(&Semantic::Positions)
        .ok_or_else(|| bad("the primitive has no POSITION attribute"))?;
    if position_accessor.data_type() != DataType::F32
        || position_accessor.dimensions() != Dimensions::Vec3
    {
        return Err(bad("POSITION must be a VEC3 of 32-bit floats"));
    }
    let mut positions = Vec::new();
    accessor_elements(&position_accessor, &buffers, 12, |e| {
        let f = |k: usize| {
            e.get(4 * k..4 * k + 4)
                .and_then(|w| w.try_into().ok())
                .map_or(0.0, f32::from_le_bytes)
        };
        positions.push(DVec3::new(f(0) as f64, f(1) as f64, f(2) as f64));
    })?;

    let Some(index_accessor) = primitive.indices() else {
        // Without indices every three positions form a triangle: a soup, welded like STL.
        if positions.len() % 3 != 0 {
            return Err(bad(format!(
                "{} positions without indices is not a whole number of triangles",
                positions.len()
            )));
        }
        let (positions, faces) = welded(&positions);
        return Ok(RawMesh {
            mesh: TriMesh::new(positions, faces),
            warnings,
        });
    };
    if index_accessor.dimensions() != Dimensions::Scalar {
        return Err(bad("indices must be scalars"));
    }
    let size = match index_accessor.data_type() {
        DataType::U8 => 1,
        DataType::U16 => 2,
        DataType::U32 => 4,
        other => {
            return Err(bad(format!(
                "indices must be unsigned integers, not {other:?}"
            )));
        }
    };
    let mut indices = Vec::new();
    accessor_elements(&index_accessor, &buffers, size, |e| {
        let mut word = [0u8; 4];
        word[..e.len().min(4)].copy_from_slice(&e[..e.len().min(4)]);
        indices.push(u32::from_le_bytes(word) as usize);
    })?;
    if indices.len() % 3 != 0 {
        return Err(bad(format!(
            "{} indices is not a whole number of triangles",
            indices.len()
        )));
    }
    let n = positions.len();
    let mut faces = Vec::with_capacity(indices.len() / 3);
    for (f, tri) in indices.chunks_exact(3).enumerate() {
        let face = [tri[0], tri[1], tri[2]];
        if let Some(&v) = face.iter().find(|&&v| v >= n) {
            return Err(ReadError::IndexOutOfRange {
                face: f,
                vertex: v as i64,
                vertices: n,
            });
        }
        faces.push(face);
    }
    Ok(RawMesh {
        mesh: TriMesh::new(positions, faces),
        warnings,
    })
}

/// Calls `element` with the bytes of each element of a dense accessor, after checking that
/// all of them lie inside its buffer view and buffer.
fn accessor_elements(
    accessor: &::gltf::Accessor,
    buffers: &[::gltf::buffer::Data],
    element_bytes: usize,
    mut element: impl FnMut(&[u8]),
) -> Result<(), ReadError> {
    if accessor.sparse().is_some() {
        return Err(bad(format!(
            "accessor {} is sparse; sparse accessors are not supported",
            accessor.index()
        )));
    }
    let view = accessor
        .view()
        .ok_or_else(|| bad(format!("accessor {} has no buffer view", accessor.index())))?;
    let buffer = buffers
        .get(view.buffer().index())
        .ok_or_else(|| bad("a buffer view refers to a missing buffer"))?;
    let stride = view.stride().unwrap_or(element_bytes);
    if stride < element_bytes {
        return Err(bad(format!(
            "buffer view {} has a stride smaller than its elements",
            view.index()
        )));
    }
    let count = accessor.count();
    let out_of_range = || {
        bad(format!(
            "accessor {} reaches past the end of its buffer",
            accessor.index()
        ))
    };
    let view_bytes = view
        .offset()
        .checked_add(view.length())
        .and_then(|end| buffer.get(view.offset()..end))
        .ok_or_else(out_of_range)?;
    if count == 0 {
        return Ok(());
    }
    let needed = stride
        .checked_mul(count - 1)
        .and_then(|b| b.checked_add(element_bytes))
        .and_then(|b| b.checked_add(accessor.offset()))
        .ok_or_else(out_of_range)?;
    let data = view_bytes
        .get(accessor.offset()..)
        .filter(|_| needed <= view_bytes.len())
        .ok_or_else(out_of_range)?;
    for k in 0..count {
        let start = k * stride;
        element(
            data.get(start..start + element_bytes)
                .ok_or_else(out_of_range)?,
        );
    }
    Ok(())
}
