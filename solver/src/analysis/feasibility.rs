//! The scale verdict: whether the conformal scale factors of a flattening fit the linkage's expansion range.

use crate::mesh::TriMesh;
use glam::DVec3;

/// Where an extreme of the log conformal scale sits on the surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScaleExtreme {
    pub vertex: usize,
    pub position: DVec3,
    pub log_scale: f64,
}

/// The linkage can realise a conformal scale range of at most `ratio_max` in length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScaleVerdict {
    /// exp(max u - min u): how much more the most expanded part of the sheet must grow than the least.
    pub ratio: f64,
    pub ratio_max: f64,
    pub feasible: bool,
    pub u_min_at: ScaleExtreme,
    pub u_max_at: ScaleExtreme,
}

/// Compares exp(max u - min u) over the vertices `counted` says (all when it is empty) with
/// `ratio_max`. Ties go to the lowest vertex index, and an empty or non-finite scale field is
/// reported as infeasible with an infinite ratio.
pub fn scale_verdict(
    mesh: &TriMesh,
    log_scale: &[f64],
    counted: &[bool],
    ratio_max: f64,
) -> ScaleVerdict {
    let is_counted = |v: usize| counted.get(v).copied().unwrap_or(true);
    let extreme = |better: fn(f64, f64) -> bool| {
        let mut best: Option<(usize, f64)> = None;
        for (v, &u) in log_scale.iter().enumerate() {
            if is_counted(v) && best.is_none_or(|(_, b)| better(u, b)) {
                best = Some((v, u));
            }
        }
        let (vertex, log_scale) = best.unwrap_or((0, f64::NAN));
        ScaleExtreme {
            vertex,
            position: mesh.positions.get(vertex).copied().unwrap_or(DVec3::ZERO),
            log_scale,
        }
    };
    let u_min_at = extreme(|u, b| u < b);
    let u_max_at = extreme(|u, b| u > b);
    let spread = u_max_at.log_scale - u_min_at.log_scale;
    let ratio = if spread.is_finite() && log_scale.iter().all(|u| u.is_finite()) {
        spread.exp()
    } else {
        f64::INFINITY
    };
    ScaleVerdict {
        ratio,
        ratio_max,
        feasible: ratio <= ratio_max,
        u_min_at,
        u_max_at,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::flatten::boundary_first_flattening;
    use crate::corpus;
    use crate::mesh::operators::tests::test_obj;
    use crate::mesh::topology::topology;
    use crate::progress::Monitor;

    fn verdict(mesh: &TriMesh, ratio_max: f64) -> ScaleVerdict {
        let flat =
            boundary_first_flattening(mesh, &topology(mesh).unwrap(), &Monitor::silent()).unwrap();
        scale_verdict(mesh, &flat.log_scale, &[], ratio_max)
    }

    #[test]
    fn hemisphere_needs_a_twofold_scale_range() {
        // Any conformal map of a hemisphere to a disk is stereographic up to a Moebius map, with
        // a scale ratio of exactly 2 between the rim and the pole.
        let mesh = test_obj("hemisphere.obj");
        let v = verdict(&mesh, 1.8);
        eprintln!("hemisphere.obj: {v:?}");
        assert!((v.ratio - 2.0).abs() < 0.05, "{v:?}");
        assert!(!v.feasible);
        // The pole (the top, where the interior shrinks most) holds the minimum, the rim the maximum.
        // The vertex centroid of a hemisphere lies on its axis, towards the pole.
        let axis = (mesh.positions.iter().sum::<DVec3>() / mesh.n_vertices() as f64).normalize();
        assert!(
            v.u_min_at.position.normalize().dot(axis) > 0.99,
            "the minimum is at the pole: {v:?}"
        );
        assert!(v.u_max_at.log_scale.abs() < 1e-12, "the rim keeps u = 0");
    }

    #[test]
    fn sphere_cap_ratio_matches_the_analytic_one() {
        let half_angle: f64 = 0.8;
        let v = verdict(&corpus::sphere_cap(1.0, half_angle, 16), 1.8);
        let exact = 2.0 / (1.0 + half_angle.cos());
        assert!((v.ratio - exact).abs() < 0.01 * exact, "{v:?} vs {exact}");
        assert!(v.feasible);
        assert!(
            v.u_min_at.position.z > 0.999,
            "the minimum is at the pole: {v:?}"
        );
    }

    #[test]
    fn non_finite_scales_are_infeasible() {
        let mesh = corpus::flat_disk(1.0, 1);
        let mut u = vec![0.0; mesh.n_vertices()];
        u[0] = f64::NAN;
        assert!(!scale_verdict(&mesh, &u, &[], 1.8).feasible);
        assert!(!scale_verdict(&mesh, &[], &[], 1.8).feasible);
    }
}
