//! The triangular (Kagome) auxetic linkage: rigid triangles joined at hinges, in its deployed and rest states.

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

use crate::params::Deployment;
use glam::{DVec2, DVec3};

/// A linkage with one vertex list shared by the deployed (3D) and rest (flat) states.
///
/// Invariants (checked by the stages that produce it): every triangle is counter-clockwise
/// in the rest state; every vertex belongs to one triangle (a free corner) or two (a
/// hinge); openings are vertex cycles of interior lattice vertices; coordinates in mm.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Linkage {
    pub deployment: Deployment,
    pub vertices_deployed: Vec<DVec3>,
    pub vertices_rest: Vec<DVec2>,
    pub triangles: Vec<[usize; 3]>,
    pub openings: Vec<Vec<usize>>,
    pub anchors: Vec<usize>,
    pub seams: Vec<[usize; 2]>,
}

impl Linkage {
    pub fn n_vertices(&self) -> usize {
        self.vertices_deployed.len()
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
    out.push_str("\n}\n");
    out.into_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_follows_the_schema() {
        let linkage = Linkage {
            deployment: Deployment::Gravity,
            vertices_deployed: vec![
                DVec3::new(0.0, -0.0, 1.5),
                DVec3::new(1e-20, 2.0, 3.0),
                DVec3::X,
            ],
            vertices_rest: vec![DVec2::ZERO, DVec2::X, DVec2::Y],
            triangles: vec![[0, 1, 2]],
            openings: vec![vec![0, 1, 2]],
            anchors: vec![0, 2],
            seams: vec![],
        };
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
