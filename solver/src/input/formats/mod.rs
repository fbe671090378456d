//! Mesh file input and output: format detection, readers for OBJ, STL, PLY and glTF/GLB, and the OBJ writer.
//!
//! Readers return a [`RawMesh`]: positions and triangles exactly as the file describes them
//! (polygons triangulated, STL soups welded), with no topological guarantees. Turning that
//! into a clean manifold is the job of [`crate::input::validate`]. Every reader works on untrusted
//! bytes and never panics: every failure is a [`ReadError`].

mod gltf_file;
mod obj;
mod ply;
mod polygon;
mod stl;
mod text;

use crate::mesh::TriMesh;
use glam::DVec3;

pub use obj::obj_bytes;

/// A mesh file format the service reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MeshFormat {
    Obj,
    /// STL, ascii or binary (told apart from the bytes when reading).
    Stl,
    /// PLY, ascii or binary of either byte order.
    Ply,
    /// glTF JSON with embedded (data URI) buffers.
    Gltf,
    /// Binary glTF.
    Glb,
}

/// A mesh as read from a file, before validation.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RawMesh {
    pub mesh: TriMesh,
    /// Things the reader changed or ignored that the user should know about.
    pub warnings: Vec<String>,
}

/// Why a mesh file could not be read. `code` gives the stable machine-readable name.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ReadError {
    #[error("the file is empty")]
    Empty,
    #[error(
        "cannot tell the mesh format: {reason}; upload an .obj, .stl, .ply, .gltf or .glb file"
    )]
    UnknownFormat { reason: String },
    #[error("the {format} file is truncated: {detail}")]
    Truncated {
        format: &'static str,
        detail: String,
    },
    #[error("line {line}: '{token}' is not a valid number")]
    BadNumber { line: usize, token: String },
    #[error("line {line}: {reason}")]
    Syntax { line: usize, reason: String },
    #[error("face {face} references vertex {vertex}, but the file has {vertices} vertices")]
    IndexOutOfRange {
        face: usize,
        vertex: i64,
        vertices: usize,
    },
    #[error("face {face} has {corners} corners; a face needs at least three")]
    TooFewCorners { face: usize, corners: usize },
    #[error("face {face} is a polygon that cannot be triangulated: {reason}")]
    BadPolygon { face: usize, reason: String },
    #[error("the PLY header is invalid: {reason}")]
    BadPlyHeader { reason: String },
    #[error("the glTF file is invalid: {reason}")]
    BadGltf { reason: String },
    #[error("the glTF file has no mesh with a primitive to read")]
    NoMesh,
    #[error(
        "the glTF primitive uses mode {mode}; only triangle lists (mode TRIANGLES) are supported"
    )]
    UnsupportedPrimitiveMode { mode: String },
    #[error(
        "the glTF file refers to the external buffer '{uri}'; upload a .glb file or a .gltf with the buffers embedded as data URIs"
    )]
    ExternalBuffer { uri: String },
    #[error("the file describes no faces")]
    NoFaces,
}

impl ReadError {
    /// Stable snake_case code for the API and the command line's JSON output.
    pub fn code(&self) -> &'static str {
        match self {
            ReadError::Empty => "empty_file",
            ReadError::UnknownFormat { .. } => "unknown_format",
            ReadError::Truncated { .. } => "truncated_file",
            ReadError::BadNumber { .. } => "bad_number",
            ReadError::Syntax { .. } => "syntax_error",
            ReadError::IndexOutOfRange { .. } => "index_out_of_range",
            ReadError::TooFewCorners { .. } => "face_too_few_corners",
            ReadError::BadPolygon { .. } => "bad_polygon",
            ReadError::BadPlyHeader { .. } => "bad_ply_header",
            ReadError::BadGltf { .. } => "bad_gltf",
            ReadError::NoMesh => "no_mesh",
            ReadError::UnsupportedPrimitiveMode { .. } => "unsupported_primitive_mode",
            ReadError::ExternalBuffer { .. } => "external_buffer",
            ReadError::NoFaces => "no_faces",
        }
    }
}

impl MeshFormat {
    /// The format named by the file extension if it is a known one, otherwise the format the
    /// content looks like.
    pub fn detect(file_name: Option<&str>, bytes: &[u8]) -> Result<MeshFormat, ReadError> {
        if let Some(format) = file_name.and_then(Self::from_file_name) {
            return Ok(format);
        }
        Self::sniff(bytes).ok_or_else(|| ReadError::UnknownFormat {
            reason: match file_name {
                Some(name) => format!(
                    "'{name}' has no known extension and its content matches no mesh format"
                ),
                None => "the content matches no mesh format".to_string(),
            },
        })
    }

    /// The format a file extension names, case-insensitively.
    pub fn from_file_name(file_name: &str) -> Option<MeshFormat> {
        let (_, ext) = file_name.rsplit_once('.')?;
        match ext.to_ascii_lowercase().as_str() {
            "obj" => Some(MeshFormat::Obj),
            "stl" => Some(MeshFormat::Stl),
            "ply" => Some(MeshFormat::Ply),
            "gltf" => Some(MeshFormat::Gltf),
            "glb" => Some(MeshFormat::Glb),
            _ => None,
        }
    }

    /// The format the bytes look like, from magic numbers and first keywords.
    pub fn sniff(bytes: &[u8]) -> Option<MeshFormat> {
        if bytes.starts_with(b"glTF") {
            return Some(MeshFormat::Glb);
        }
        if bytes.starts_with(b"ply\n") || bytes.starts_with(b"ply\r\n") {
            return Some(MeshFormat::Ply);
        }
        if stl::is_binary_stl_size(bytes) && !bytes.starts_with(b"solid") {
            return Some(MeshFormat::Stl);
        }
        let trimmed = text::trim_start(bytes);
        if trimmed.starts_with(b"{") {
            return Some(MeshFormat::Gltf);
        }
        if trimmed.starts_with(b"solid") && contains(bytes, b"facet") {
            return Some(MeshFormat::Stl);
        }
        if stl::is_binary_stl_size(bytes) {
            return Some(MeshFormat::Stl);
        }
        if obj::looks_like_obj(bytes) {
            return Some(MeshFormat::Obj);
        }
        None
    }

    /// Lower-case name for messages.
    pub fn name(self) -> &'static str {
        match self {
            MeshFormat::Obj => "OBJ",
            MeshFormat::Stl => "STL",
            MeshFormat::Ply => "PLY",
            MeshFormat::Gltf => "glTF",
            MeshFormat::Glb => "GLB",
        }
    }
}

fn contains(haystack: &[u8], needle: &[u8]) -> bool {
    haystack.windows(needle.len()).any(|w| w == needle)
}

/// Reads a mesh in the given format. Never panics; every problem is a `ReadError`.
pub fn read_mesh(bytes: &[u8], format: MeshFormat) -> Result<RawMesh, ReadError> {
    if bytes.is_empty() {
        return Err(ReadError::Empty);
    }
    let raw = match format {
        MeshFormat::Obj => obj::read_obj(bytes)?,
        MeshFormat::Stl => stl::read_stl(bytes)?,
        MeshFormat::Ply => ply::read_ply(bytes)?,
        MeshFormat::Gltf | MeshFormat::Glb => gltf_file::read_gltf(bytes)?,
    };
    if raw.mesh.faces.is_empty() {
        return Err(ReadError::NoFaces);
    }
    Ok(raw)
}

/// Merges vertices with bit-identical coordinates (after mapping -0.0 to 0.0), numbering
/// them in order of first appearance so the result does not depend on hash order.
/// Used for triangle soups (STL, non-indexed glTF), where shared corners are repeated.
pub(crate) fn welded(corners: &[DVec3]) -> (Vec<DVec3>, Vec<[usize; 3]>) {
    let mut index_of: std::collections::HashMap<[u64; 3], usize> = std::collections::HashMap::new();
    let mut positions = Vec::new();
    let mut faces = Vec::with_capacity(corners.len() / 3);
    for tri in corners.chunks_exact(3) {
        let mut face = [0usize; 3];
        for (slot, p) in face.iter_mut().zip(tri) {
            // Adding 0.0 turns -0.0 into 0.0, so the two zeros weld.
            let key = [
                (p.x + 0.0).to_bits(),
                (p.y + 0.0).to_bits(),
                (p.z + 0.0).to_bits(),
            ];
            *slot = *index_of.entry(key).or_insert_with(|| {
                positions.push(*p);
                positions.len() - 1
            });
        }
        faces.push(face);
    }
    (positions, faces)
}

/// The warning a reader adds when it triangulated polygons.
pub(crate) fn polygon_warning(stats: &polygon::TriangulationStats) -> Option<String> {
    (stats.polygons > 0).then(|| {
        format!(
            "{} polygon faces with more than three corners were triangulated ({} by fan, {} by ear clipping)",
            stats.polygons, stats.fans, stats.ear_clipped
        )
    })
}
