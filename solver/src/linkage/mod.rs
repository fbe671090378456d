//! The triangular (Kagome) auxetic linkage: rigid triangles joined at hinges, in its deployed and rest states.

pub mod cones;
pub mod deployed;
pub mod design;
pub mod kagome;
pub mod lattice;
pub mod lift;
pub mod periodic;
pub mod quality;
pub mod quotient;
pub mod rest;
pub mod sizes;
pub mod snap;

use crate::params::Deployment;
use glam::{DVec2, DVec3};

/// A linkage with one vertex list shared by the deployed (3D) and rest (flat) states.
///
/// `Linkage::new` is the only way to make one outside this crate (`non_exhaustive`), and it
/// checks what every reader relies on: a rest position for each deployed vertex, finite
/// coordinates, at least one triangle, every index in range, three distinct corners per
/// triangle and at most two triangles per vertex (a free corner or a hinge). So the stages
/// that read a linkage (simulation, pattern, GLB) do not check it again; the fields are read,
/// never written. What the stages that produce it aim for and measure instead (rest triangles
/// counter-clockwise, openings cyclic) is a quality figure, not an invariant. Coordinates in
/// mm.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct Linkage {
    pub deployment: Deployment,
    pub vertices_deployed: Vec<DVec3>,
    pub vertices_rest: Vec<DVec2>,
    pub triangles: Vec<[usize; 3]>,
    pub openings: Vec<Vec<usize>>,
    pub anchors: Vec<usize>,
    pub seams: Vec<[usize; 2]>,
    /// The seams grouped into the cuts they join (`with_seam_paths`); empty when there are no
    /// seams or nobody grouped them.
    pub seam_paths: Vec<SeamPath>,
}

/// One cut of the sheet and the seam pairs that join across it.
#[derive(Clone, Debug, PartialEq)]
pub struct SeamPath {
    pub kind: SeamKind,
    /// The cones the cut runs between (indices into `report.json` `cones`), the one it starts
    /// from first: one on a disk, whose cuts end on the boundary; two on a closed surface, one
    /// per branch of its cut tree; none for a period.
    pub cones: Vec<usize>,
    /// Indices into `seams`, in joining order (from the cone outward).
    pub pairs: Vec<usize>,
    /// Rotation from a pair's first vertex's triangle to its second's, in degrees.
    pub rotation_deg: f64,
    /// A tube's rest period: the second vertex of every pair lies a whole number of periods
    /// (plus or minus) from the first at rest; None for a cone's seam, which the rest state
    /// leaves open.
    pub rest_period_mm: Option<DVec2>,
    /// Whether the pairs can be joined while the sheet is closed (a necessary condition for
    /// a cone's seam, see `report.json` `cone_lattice`).
    pub joinable_closed: bool,
}

/// What a seam closes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeamKind {
    /// The cut from a cone to the boundary.
    Cone,
    /// A tube's cut from rim to rim, across which the sheet repeats by its period.
    Period,
}

impl SeamKind {
    pub fn name(self) -> &'static str {
        match self {
            SeamKind::Cone => "cone",
            SeamKind::Period => "period",
        }
    }
}

/// Why the arrays given to `Linkage::new` are not a linkage.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LinkageError {
    #[error("the linkage has {rest} rest positions for {deployed} deployed vertices")]
    Mismatch { rest: usize, deployed: usize },
    #[error("the linkage has no triangles")]
    NoTriangles,
    #[error("{state} vertex {vertex} has a non-finite coordinate")]
    NonFinite { state: &'static str, vertex: usize },
    #[error("{what} {index} refers to vertex {vertex}, but the linkage has {n} vertices")]
    VertexOutOfRange {
        what: &'static str,
        index: usize,
        vertex: usize,
        n: usize,
    },
    #[error("triangle {triangle} repeats a vertex")]
    RepeatedVertex { triangle: usize },
    #[error("vertex {vertex} belongs to {triangles} triangles; a hinge joins exactly two")]
    Valence { vertex: usize, triangles: usize },
    #[error("seam pair {pair} is in {paths} seam paths; each is in exactly one")]
    SeamPath { pair: usize, paths: usize },
}

impl LinkageError {
    /// Stable snake_case code for the API and the command line's JSON output.
    pub fn code(&self) -> &'static str {
        "linkage_failed"
    }
}

impl Linkage {
    /// The linkage of these arrays, once they satisfy the invariants above.
    pub fn new(
        deployment: Deployment,
        vertices_deployed: Vec<DVec3>,
        vertices_rest: Vec<DVec2>,
        triangles: Vec<[usize; 3]>,
        openings: Vec<Vec<usize>>,
        anchors: Vec<usize>,
        seams: Vec<[usize; 2]>,
    ) -> Result<Linkage, LinkageError> {
        let n = vertices_deployed.len();
        if vertices_rest.len() != n {
            return Err(LinkageError::Mismatch {
                rest: vertices_rest.len(),
                deployed: n,
            });
        }
        if triangles.is_empty() {
            return Err(LinkageError::NoTriangles);
        }
        let non_finite = |state, vertex| LinkageError::NonFinite { state, vertex };
        if let Some(v) = vertices_deployed.iter().position(|p| !p.is_finite()) {
            return Err(non_finite("deployed", v));
        }
        if let Some(v) = vertices_rest.iter().position(|p| !p.is_finite()) {
            return Err(non_finite("rest", v));
        }
        let lists: [(&'static str, Vec<&[usize]>); 4] = [
            ("triangle", triangles.iter().map(|t| &t[..]).collect()),
            ("opening", openings.iter().map(|o| &o[..]).collect()),
            ("anchor", anchors.iter().map(std::slice::from_ref).collect()),
            ("seam", seams.iter().map(|s| &s[..]).collect()),
        ];
        for (what, items) in lists {
            for (index, item) in items.iter().enumerate() {
                if let Some(&vertex) = item.iter().find(|&&v| v >= n) {
                    return Err(LinkageError::VertexOutOfRange {
                        what,
                        index,
                        vertex,
                        n,
                    });
                }
            }
        }
        let mut valence = vec![0usize; n];
        for (t, tri) in triangles.iter().enumerate() {
            if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
                return Err(LinkageError::RepeatedVertex { triangle: t });
            }
            for &v in tri {
                valence[v] += 1;
            }
        }
        if let Some(v) = valence.iter().position(|&k| k > 2) {
            return Err(LinkageError::Valence {
                vertex: v,
                triangles: valence[v],
            });
        }
        Ok(Linkage {
            deployment,
            vertices_deployed,
            vertices_rest,
            triangles,
            openings,
            anchors,
            seams,
            seam_paths: Vec::new(),
        })
    }

    /// The same linkage with its seams grouped into `paths`: every seam pair in exactly one.
    pub fn with_seam_paths(mut self, paths: Vec<SeamPath>) -> Result<Linkage, LinkageError> {
        let mut uses = vec![0usize; self.seams.len()];
        for path in &paths {
            for &k in &path.pairs {
                match uses.get_mut(k) {
                    Some(u) => *u += 1,
                    None => {
                        return Err(LinkageError::SeamPath { pair: k, paths: 0 });
                    }
                }
            }
        }
        if let Some(pair) = uses.iter().position(|&u| u != 1) {
            return Err(LinkageError::SeamPath {
                pair,
                paths: uses[pair],
            });
        }
        self.seam_paths = paths;
        Ok(self)
    }

    pub fn n_vertices(&self) -> usize {
        self.vertices_deployed.len()
    }

    /// The same linkage with other positions in both states, checked again.
    pub fn with_positions(
        &self,
        vertices_deployed: Vec<DVec3>,
        vertices_rest: Vec<DVec2>,
    ) -> Result<Linkage, LinkageError> {
        Linkage::new(
            self.deployment,
            vertices_deployed,
            vertices_rest,
            self.triangles.clone(),
            self.openings.clone(),
            self.anchors.clone(),
            self.seams.clone(),
        )
        .and_then(|l| l.with_seam_paths(self.seam_paths.clone()))
    }
}

/// A JSON number with round-trip precision; Rust's shortest representation is deterministic.
/// Non-finite values (which valid linkages never hold) become `null`, and -0 becomes 0.
fn json_number(out: &mut String, v: f64) {
    use std::fmt::Write;
    if !v.is_finite() {
        out.push_str("null");
    } else if v == 0.0 {
        out.push('0');
    } else {
        let _ = write!(out, "{v}");
    }
}

fn json_index_list(out: &mut String, items: &[usize]) {
    use std::fmt::Write;
    out.push('[');
    for (i, v) in items.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        let _ = write!(out, "{v}");
    }
    out.push(']');
}

fn json_rows<T>(out: &mut String, key: &str, rows: &[T], mut row: impl FnMut(&mut String, &T)) {
    out.push_str(&format!(",\n  \"{key}\": ["));
    for (i, r) in rows.iter().enumerate() {
        out.push_str(if i > 0 { ",\n    " } else { "\n    " });
        row(out, r);
    }
    out.push_str(if rows.is_empty() { "]" } else { "\n  ]" });
}

/// `linkage.json` (design brief section 3): one vertex or index tuple per line, numbers in
/// shortest round-trip form, so equal linkages give byte-identical files.
pub fn linkage_json_bytes(linkage: &Linkage) -> Vec<u8> {
    let mut out = String::with_capacity(64 * linkage.n_vertices() + 256);
    out.push_str(
        "{\n  \"format\": \"auxetic-linkage\",\n  \"version\": 1,\n  \"units\": \"mm\",\n",
    );
    out.push_str(&format!(
        "  \"deployment\": \"{}\"",
        linkage.deployment.name()
    ));
    json_rows(
        &mut out,
        "vertices_deployed",
        &linkage.vertices_deployed,
        |o, p| {
            o.push('[');
            json_number(o, p.x);
            o.push(',');
            json_number(o, p.y);
            o.push(',');
            json_number(o, p.z);
            o.push(']');
        },
    );
    json_rows(&mut out, "vertices_rest", &linkage.vertices_rest, |o, p| {
        o.push('[');
        json_number(o, p.x);
        o.push(',');
        json_number(o, p.y);
        o.push(']');
    });
    json_rows(&mut out, "triangles", &linkage.triangles, |o, t| {
        json_index_list(o, t)
    });
    json_rows(&mut out, "openings", &linkage.openings, |o, c| {
        json_index_list(o, c)
    });
    out.push_str(",\n  \"anchors\": ");
    json_index_list(&mut out, &linkage.anchors);
    json_rows(&mut out, "seams", &linkage.seams, |o, s| {
        json_index_list(o, s)
    });
    if !linkage.seam_paths.is_empty() {
        json_rows(&mut out, "seam_paths", &linkage.seam_paths, |o, p| {
            o.push_str(&format!("{{\"kind\":\"{}\",\"cones\":", p.kind.name()));
            json_index_list(o, &p.cones);
            o.push_str(",\"pairs\":");
            json_index_list(o, &p.pairs);
            o.push_str(",\"rotation_deg\":");
            json_number(o, p.rotation_deg);
            o.push_str(",\"rest_period_mm\":");
            match p.rest_period_mm {
                Some(t) => {
                    o.push('[');
                    json_number(o, t.x);
                    o.push(',');
                    json_number(o, t.y);
                    o.push(']');
                }
                None => o.push_str("null"),
            }
            o.push_str(&format!(",\"joinable_closed\":{}}}", p.joinable_closed));
        });
    }
    out.push_str("\n}\n");
    out.into_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_follows_the_schema() {
        let linkage = Linkage::new(
            Deployment::Gravity,
            vec![
                DVec3::new(0.0, -0.0, 1.5),
                DVec3::new(1e-20, 2.0, 3.0),
                DVec3::X,
            ],
            vec![DVec2::ZERO, DVec2::X, DVec2::Y],
            vec![[0, 1, 2]],
            vec![vec![0, 1, 2]],
            vec![0, 2],
            vec![],
        )
        .unwrap();
        let bytes = linkage_json_bytes(&linkage);
        let v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
        assert_eq!(v["format"], "auxetic-linkage");
        assert_eq!(v["version"], 1);
        assert_eq!(v["units"], "mm");
        assert_eq!(v["deployment"], "gravity");
        assert_eq!(v["vertices_deployed"][1][0].as_f64(), Some(1e-20));
        assert_eq!(v["vertices_deployed"][0][1].as_f64(), Some(0.0));
        assert_eq!(v["vertices_rest"][2][1].as_f64(), Some(1.0));
        assert_eq!(v["triangles"][0][2], 2);
        assert_eq!(v["anchors"].as_array().map(Vec::len), Some(2));
        assert_eq!(v["seams"].as_array().map(Vec::len), Some(0));
        let keys: Vec<&String> = v.as_object().unwrap().keys().collect();
        assert_eq!(keys.len(), 10);
    }
}
