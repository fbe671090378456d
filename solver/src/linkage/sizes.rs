//! The deployed size of every linkage triangle against the conformal scale at its lattice face: what the conformal map asks for, and how far the deployed state strays from it.

use crate::linkage::kagome::Kagome;
use crate::linkage::lattice::Lattice;
use crate::linkage::lift::{FlatLocator, interpolated};
use crate::mesh::TriMesh;
use glam::{DVec2, DVec3};

/// Mean side of every triangle.
pub fn mean_sides(positions: &[DVec3], triangles: &[[usize; 3]]) -> Vec<f64> {
    triangles
        .iter()
        .map(|t| {
            (0..3)
                .map(|k| (positions[t[k]] - positions[t[(k + 1) % 3]]).length())
                .sum::<f64>()
                / 3.0
        })
        .collect()
}

/// The side each linkage triangle has when the conformal map alone sizes it: half the flat
/// lattice spacing (a medial triangle's side) times the surface-over-flat scale e^-u at its
/// lattice face's centroid. At maximal expansion every opening of a regular Kagome lattice is
/// a regular hexagon of that side, so a deployed state that follows the conformal map has
/// these sides up to the discretisation error.
pub fn conformal_sides(
    target: &TriMesh,
    locator: &FlatLocator,
    face_corners: &[[DVec2; 3]],
    lattice_spacing: f64,
    log_scale: &[f64],
) -> Vec<f64> {
    face_corners
        .iter()
        .map(|c| {
            let centroid = (c[0] + c[1] + c[2]) / 3.0;
            let u = locator
                .locate_nearest(centroid)
                .map_or(0.0, |(loc, _)| interpolated(log_scale, target, &loc));
            0.5 * lattice_spacing * (-u).exp()
        })
        .collect()
}

/// The corners of every lattice face of a disk lattice.
pub fn lattice_face_corners(lattice: &Lattice) -> Vec<[DVec2; 3]> {
    lattice
        .faces
        .iter()
        .map(|f| f.map(|v| lattice.positions[v]))
        .collect()
}

/// How the deployed sizes compare with the conformal ones (`report.json`'s
/// `quality.size_ratio`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct SizeRatios {
    /// Smallest and largest deployed side over conformal side.
    pub min: f64,
    pub max: f64,
    /// max(max, 1 / min): how far the worst triangle strays, 1 when none does.
    pub worst: f64,
    /// The triangle that strays most and its deployed centroid in mm.
    pub worst_triangle: usize,
    pub worst_position_mm: [f64; 3],
    /// Largest over smallest deployed side, next to largest over smallest conformal side
    /// (the linkage can realise at most 2).
    pub deployed_side_range: f64,
    pub conformal_side_range: f64,
}

/// Deployed over conformal side of every triangle.
pub fn size_ratios_per_triangle(
    deployed: &[DVec3],
    triangles: &[[usize; 3]],
    conformal: &[f64],
) -> Vec<f64> {
    mean_sides(deployed, triangles)
        .iter()
        .zip(conformal)
        .map(|(d, c)| d / c)
        .collect()
}

/// The summary of the deployed-over-conformal ratios (ties: the lowest triangle index).
pub fn size_ratios(deployed: &[DVec3], triangles: &[[usize; 3]], conformal: &[f64]) -> SizeRatios {
    let sides = mean_sides(deployed, triangles);
    let range = |v: &[f64]| {
        let (lo, hi) = v.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &s| {
            (lo.min(s), hi.max(s))
        });
        hi / lo
    };
    let (mut min, mut max, mut worst, mut worst_triangle) = (f64::INFINITY, 0.0f64, 1.0f64, 0usize);
    for (f, (d, c)) in sides.iter().zip(conformal).enumerate() {
        let r = d / c;
        min = min.min(r);
        max = max.max(r);
        let stray = r.max(1.0 / r);
        if stray > worst {
            worst = stray;
            worst_triangle = f;
        }
    }
    let worst_position = triangles.get(worst_triangle).map_or(DVec3::ZERO, |t| {
        (deployed[t[0]] + deployed[t[1]] + deployed[t[2]]) / 3.0
    });
    SizeRatios {
        min,
        max,
        worst,
        worst_triangle,
        worst_position_mm: worst_position.to_array(),
        deployed_side_range: range(&sides),
        conformal_side_range: range(conformal),
    }
}

/// How many openings hold each corner of each triangle (0, 1 or 2: a corner is the midpoint
/// of a lattice edge and lies on the opening of each interior end of that edge).
pub fn corner_openings(kagome: &Kagome) -> Vec<[u8; 3]> {
    let mut count = vec![0u8; kagome.n_vertices()];
    for o in &kagome.openings {
        for &v in o {
            count[v] = count[v].saturating_add(1);
        }
    }
    kagome
        .triangles
        .iter()
        .map(|t| t.map(|v| count[v]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::regular_kagome;

    /// The fully open regular Kagome of side s has every triangle at side s, and scaling the
    /// deployed state by k scales every ratio by k; the worst triangle is found wherever it is.
    #[test]
    fn ratios_of_a_regular_kagome_are_one_and_scale_with_it() {
        let s = 2.5;
        let l = regular_kagome(4, s, 0.0, |p| p.extend(0.0));
        let conformal = vec![s; l.triangles.len()];
        let r = size_ratios(&l.vertices_deployed, &l.triangles, &conformal);
        assert!(
            (r.min - 1.0).abs() < 1e-12 && (r.max - 1.0).abs() < 1e-12,
            "{r:?}"
        );
        assert!((r.deployed_side_range - 1.0).abs() < 1e-12);
        let grown: Vec<DVec3> = l.vertices_deployed.iter().map(|p| *p * 1.1).collect();
        let r = size_ratios(&grown, &l.triangles, &conformal);
        assert!((r.worst - 1.1).abs() < 1e-12, "{r:?}");
        let mut halved = conformal.clone();
        halved[7] = 0.5 * s;
        let r = size_ratios(&l.vertices_deployed, &l.triangles, &halved);
        assert_eq!(r.worst_triangle, 7);
        assert!((r.max - 2.0).abs() < 1e-12 && (r.conformal_side_range - 2.0).abs() < 1e-12);
    }
}
