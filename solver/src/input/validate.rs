//! Mesh validation: turns a raw mesh from a file into a clean, consistently oriented manifold disk, tube or closed genus-0 surface, or says exactly what is wrong.
//!
//! Inconsistent orientation is repaired, not rejected: if the surface is orientable, faces are
//! turned (breadth-first over the face adjacency, the majority orientation winning) with a
//! warning, because exporters commonly flip a few faces and the fix is unambiguous. Which side
//! is outward is decided later, from the mean curvature. A non-orientable surface is rejected.

use crate::input::formats::{MeshFormat, RawMesh, ReadError, read_mesh};
use crate::input::tube::TubeError;
use crate::mesh::TriMesh;
use crate::mesh::topology::{
    Topology, TopologyError, consistently_oriented, face_components, topology,
};

/// A face is degenerate if its area is below this fraction of the squared bounding-box
/// diagonal: far below any triangle a fabricated linkage could resolve, far above rounding.
const ZERO_AREA_RELATIVE: f64 = 1e-14;

/// Largest coordinate magnitude accepted, in input units. Squared lengths and areas of
/// coordinates near 1e154 overflow to infinity, and even the largest unit length the
/// parameters allow (a kilometre) keeps coordinates up to this bound far from that.
pub const COORDINATE_ABS_MAX: f64 = 1e12;

/// Limits on what the service accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ValidationLimits {
    pub faces_max: usize,
}

impl Default for ValidationLimits {
    fn default() -> Self {
        Self {
            faces_max: 1_000_000,
        }
    }
}

/// The topological type of a connected orientable surface.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SurfaceKind {
    /// One boundary loop, no handles: flattened by Boundary First Flattening.
    Disk,
    /// Two boundary loops, no handles (a tube or ring): flattened to a periodic strip.
    Annulus,
    /// Closed, no handles.
    Sphere,
    /// Anything else.
    Other { genus: usize, boundary_loops: usize },
}

impl SurfaceKind {
    /// The kind of a surface with the given genus and number of boundary loops.
    pub fn of(genus: usize, boundary_loops: usize) -> SurfaceKind {
        match (genus, boundary_loops) {
            (0, 1) => SurfaceKind::Disk,
            (0, 2) => SurfaceKind::Annulus,
            (0, 0) => SurfaceKind::Sphere,
            _ => SurfaceKind::Other {
                genus,
                boundary_loops,
            },
        }
    }

    pub fn genus(self) -> usize {
        match self {
            SurfaceKind::Disk | SurfaceKind::Annulus | SurfaceKind::Sphere => 0,
            SurfaceKind::Other { genus, .. } => genus,
        }
    }

    pub fn boundary_loops(self) -> usize {
        match self {
            SurfaceKind::Disk => 1,
            SurfaceKind::Annulus => 2,
            SurfaceKind::Sphere => 0,
            SurfaceKind::Other { boundary_loops, .. } => boundary_loops,
        }
    }

    /// A plain description for messages, such as "a torus with 1 boundary loop".
    pub fn description(self) -> String {
        match self {
            SurfaceKind::Disk => "a disk (one boundary loop)".into(),
            SurfaceKind::Annulus => "an annulus or tube (two boundary loops)".into(),
            SurfaceKind::Sphere => "a closed surface of genus 0 (a sphere, no boundary)".into(),
            SurfaceKind::Other {
                genus: 0,
                boundary_loops,
            } => {
                format!(
                    "a sphere with {boundary_loops} holes (genus 0, {boundary_loops} boundary loops)"
                )
            }
            SurfaceKind::Other {
                genus,
                boundary_loops: 0,
            } => format!("a closed surface of genus {genus}"),
            SurfaceKind::Other {
                genus,
                boundary_loops,
            } => {
                format!(
                    "a surface of genus {genus} with {boundary_loops} boundary loop{}",
                    if boundary_loops == 1 { "" } else { "s" }
                )
            }
        }
    }
}

/// A mesh that passed validation: one connected, consistently oriented manifold disk or tube with
/// no unreferenced vertices, no degenerate faces and finite coordinates.
#[derive(Clone, Debug)]
pub struct ValidMesh {
    pub mesh: TriMesh,
    pub topology: Topology,
    pub kind: SurfaceKind,
    pub warnings: Vec<String>,
}

/// Why a mesh is not accepted. Vertex and face numbers count from 0 in file order (for OBJ,
/// vertex k is the (k+1)-th `v` line). `code` gives the stable machine-readable name.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ValidationError {
    #[error("the mesh has no vertices")]
    NoVertices,
    #[error("the mesh has no faces")]
    NoFaces,
    #[error(
        "the mesh has {faces} faces, more than the limit of {limit}; simplify (decimate) it first"
    )]
    TooManyFaces { faces: usize, limit: usize },
    #[error("face {face} references vertex {vertex}, but there are only {vertices} vertices")]
    IndexOutOfRange {
        face: usize,
        vertex: usize,
        vertices: usize,
    },
    #[error("vertex {vertex} has a coordinate that is not a finite number ({x}, {y}, {z})")]
    NonFiniteCoordinate {
        vertex: usize,
        x: f64,
        y: f64,
        z: f64,
    },
    #[error(
        "vertex {vertex} has a coordinate too large to compute with ({x:e}, {y:e}, {z:e}); lengths and areas of coordinates beyond {limit:e} overflow: rescale the mesh"
    )]
    CoordinateOverflow {
        vertex: usize,
        x: f64,
        y: f64,
        z: f64,
        limit: f64,
    },
    #[error("face {face} uses vertex {vertex} more than once; remove the degenerate face")]
    RepeatedVertexInFace { face: usize, vertex: usize },
    #[error(
        "face {face} has zero area ({area:e}, bounding-box diagonal {diagonal:e}); remove degenerate faces or merge their vertices"
    )]
    ZeroAreaFace {
        face: usize,
        area: f64,
        diagonal: f64,
    },
    #[error("faces {first} and {second} have the same three vertices; remove the duplicate")]
    DuplicateFace { first: usize, second: usize },
    #[error(
        "edge between vertices {a} and {b} is shared by {faces} faces; a surface edge may belong to at most two"
    )]
    NonManifoldEdge { a: usize, b: usize, faces: usize },
    #[error(
        "vertex {vertex} is non-manifold: {fans} separate fans of faces meet only at this vertex; split the vertex or remove faces"
    )]
    NonManifoldVertex { vertex: usize, fans: usize },
    #[error(
        "the faces cannot be oriented consistently (the surface is non-orientable, like a Moebius strip), first conflict at face {face}"
    )]
    NonOrientable { face: usize },
    #[error(
        "faces {face_a} and {face_b} are oriented inconsistently across the edge between vertices {a} and {b}"
    )]
    InconsistentOrientation {
        a: usize,
        b: usize,
        face_a: usize,
        face_b: usize,
    },
    #[error(
        "the mesh has {components} separate connected pieces; upload a single connected surface"
    )]
    SeveralComponents { components: usize },
    #[error(
        "the surface is {}; only disks (one boundary loop, no handles), tubes (two boundary loops, no handles) and closed surfaces without handles are supported yet{}",
        .kind.description(),
        hint(.kind)
    )]
    UnsupportedTopology { kind: SurfaceKind },
}

fn hint(kind: &SurfaceKind) -> &'static str {
    match kind {
        SurfaceKind::Other {
            boundary_loops: 0, ..
        } => "; a closed surface with handles needs more than cones: cut it open into a disk",
        _ => "; cut the surface open into a disk",
    }
}

impl ValidationError {
    /// Stable snake_case code for the API and the command line's JSON output.
    pub fn code(&self) -> &'static str {
        match self {
            ValidationError::NoVertices => "no_vertices",
            ValidationError::NoFaces => "no_faces",
            ValidationError::TooManyFaces { .. } => "too_many_faces",
            ValidationError::IndexOutOfRange { .. } => "index_out_of_range",
            ValidationError::NonFiniteCoordinate { .. } => "non_finite_coordinate",
            ValidationError::CoordinateOverflow { .. } => "coordinate_overflow",
            ValidationError::RepeatedVertexInFace { .. } => "degenerate_face",
            ValidationError::ZeroAreaFace { .. } => "zero_area_face",
            ValidationError::DuplicateFace { .. } => "duplicate_face",
            ValidationError::NonManifoldEdge { .. } => "non_manifold_edge",
            ValidationError::NonManifoldVertex { .. } => "non_manifold_vertex",
            ValidationError::NonOrientable { .. } => "non_orientable",
            ValidationError::InconsistentOrientation { .. } => "inconsistent_orientation",
            ValidationError::SeveralComponents { .. } => "several_components",
            ValidationError::UnsupportedTopology { .. } => "unsupported_topology",
        }
    }
}

/// Why input bytes did not give a valid mesh: they could not be read, what they describe
/// is not acceptable, or a tube description fails its checks.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum InputError {
    #[error(transparent)]
    Read(#[from] ReadError),
    #[error(transparent)]
    Invalid(#[from] ValidationError),
    #[error(transparent)]
    Tube(#[from] TubeError),
}

impl InputError {
    pub fn code(&self) -> &'static str {
        match self {
            InputError::Read(e) => e.code(),
            InputError::Invalid(e) => e.code(),
            InputError::Tube(e) => e.code(),
        }
    }
}

/// The one entry point from uploaded bytes to a valid mesh: detect the format (from the file
/// name's extension, else the content), read, validate.
pub fn valid_mesh_from_bytes(
    bytes: &[u8],
    file_name: Option<&str>,
    limits: &ValidationLimits,
) -> Result<ValidMesh, InputError> {
    let format = MeshFormat::detect(file_name, bytes)?;
    let raw = read_mesh(bytes, format)?;
    Ok(validated_mesh(raw, limits)?)
}

/// Checks a raw mesh and returns it cleaned (unreferenced vertices dropped, orientation made
/// consistent) or the first problem found. Checks run cheapest first.
pub fn validated_mesh(
    raw: RawMesh,
    limits: &ValidationLimits,
) -> Result<ValidMesh, ValidationError> {
    let RawMesh { mesh, mut warnings } = raw;
    let n = mesh.positions.len();
    if n == 0 {
        return Err(ValidationError::NoVertices);
    }
    if mesh.faces.is_empty() {
        return Err(ValidationError::NoFaces);
    }
    if mesh.faces.len() > limits.faces_max {
        return Err(ValidationError::TooManyFaces {
            faces: mesh.faces.len(),
            limit: limits.faces_max,
        });
    }
    for (face, corners) in mesh.faces.iter().enumerate() {
        if let Some(&vertex) = corners.iter().find(|&&v| v >= n) {
            return Err(ValidationError::IndexOutOfRange {
                face,
                vertex,
                vertices: n,
            });
        }
        let [a, b, c] = *corners;
        if a == b || a == c {
            return Err(ValidationError::RepeatedVertexInFace { face, vertex: a });
        }
        if b == c {
            return Err(ValidationError::RepeatedVertexInFace { face, vertex: b });
        }
    }

    // Drop unreferenced vertices, keeping the others in file order.
    let mut new_index = vec![usize::MAX; n];
    for &v in mesh.faces.iter().flatten() {
        new_index[v] = 0;
    }
    let mut original: Vec<usize> = Vec::with_capacity(n);
    for (v, slot) in new_index.iter_mut().enumerate() {
        if *slot == 0 {
            *slot = original.len();
            original.push(v);
        }
    }
    let dropped = n - original.len();
    if dropped > 0 {
        warnings.push(format!(
            "{dropped} vertices not used by any face were dropped"
        ));
    }
    let positions: Vec<_> = original.iter().map(|&v| mesh.positions[v]).collect();
    let faces: Vec<[usize; 3]> = mesh.faces.iter().map(|f| f.map(|v| new_index[v])).collect();
    if let Some((k, p)) = positions.iter().enumerate().find(|(_, p)| !p.is_finite()) {
        return Err(ValidationError::NonFiniteCoordinate {
            vertex: original[k],
            x: p.x,
            y: p.y,
            z: p.z,
        });
    }
    if let Some((k, p)) = positions
        .iter()
        .enumerate()
        .find(|(_, p)| p.abs().max_element() > COORDINATE_ABS_MAX)
    {
        return Err(ValidationError::CoordinateOverflow {
            vertex: original[k],
            x: p.x,
            y: p.y,
            z: p.z,
            limit: COORDINATE_ABS_MAX,
        });
    }
    let mut mesh = TriMesh::new(positions, faces);

    let diagonal = mesh.bbox_diagonal();
    let area_min = ZERO_AREA_RELATIVE * diagonal * diagonal;
    for face in 0..mesh.n_faces() {
        let area = mesh.face_area(face);
        // Written so that a NaN area (overflowing coordinates) is rejected too.
        if area.is_nan() || area <= area_min {
            return Err(ValidationError::ZeroAreaFace {
                face,
                area,
                diagonal,
            });
        }
    }

    let mut sorted: Vec<([usize; 3], usize)> = mesh
        .faces
        .iter()
        .enumerate()
        .map(|(f, face)| {
            let mut key = *face;
            key.sort_unstable();
            (key, f)
        })
        .collect();
    sorted.sort_unstable();
    if let Some(pair) = sorted.windows(2).find(|w| w[0].0 == w[1].0) {
        return Err(ValidationError::DuplicateFace {
            first: pair[0].1,
            second: pair[1].1,
        });
    }

    let back = |e: TopologyError| topology_error(e, &original);
    let oriented = consistently_oriented(&mesh).map_err(back)?;
    if oriented.flipped > 0 {
        warnings.push(format!(
            "{} of {} faces were oriented inconsistently with their neighbours and were turned around",
            oriented.flipped,
            mesh.n_faces()
        ));
        mesh.faces = oriented.faces;
    }

    let (components, _) = face_components(&mesh);
    if components > 1 {
        return Err(ValidationError::SeveralComponents { components });
    }
    let topology = topology(&mesh).map_err(back)?;
    let boundary_loops = topology.boundary_loops.len();
    // For a connected orientable surface, V - E + F = 2 - 2 genus - boundary loops.
    let genus = ((2 - topology.euler_characteristic() - boundary_loops as i64) / 2).max(0) as usize;
    let kind = SurfaceKind::of(genus, boundary_loops);
    if !matches!(
        kind,
        SurfaceKind::Disk | SurfaceKind::Annulus | SurfaceKind::Sphere
    ) {
        return Err(ValidationError::UnsupportedTopology { kind });
    }
    Ok(ValidMesh {
        mesh,
        topology,
        kind,
        warnings,
    })
}

/// A topology error with vertex numbers mapped back to the input's numbering.
fn topology_error(e: TopologyError, original: &[usize]) -> ValidationError {
    let v = |i: usize| original.get(i).copied().unwrap_or(i);
    match e {
        TopologyError::NonManifoldEdge { a, b, faces } => ValidationError::NonManifoldEdge {
            a: v(a),
            b: v(b),
            faces,
        },
        TopologyError::NonManifoldVertex { vertex, fans } => ValidationError::NonManifoldVertex {
            vertex: v(vertex),
            fans,
        },
        TopologyError::InconsistentOrientation {
            a,
            b,
            face_a,
            face_b,
        } => ValidationError::InconsistentOrientation {
            a: v(a),
            b: v(b),
            face_a,
            face_b,
        },
        TopologyError::NonOrientable { face } => ValidationError::NonOrientable { face },
    }
}
