//! Tubes (stents) described by a centreline and a radius per point: named validation errors, and the tube mesh the pipeline flattens.
//!
//! A tube file is `{"centreline_mm": [[x, y, z], ...], "radius_mm": [r, ...]}` with optional
//! `ends` (how the rims develop) and `segments_around` (vertices per ring). The centreline is
//! a centripetal Catmull-Rom spline through the points (it neither overshoots into loops nor
//! forms cusps between close points), the radius follows the same spline as a fourth
//! coordinate, and the rings of the mesh follow rotation-minimising frames (double reflection,
//! Wang, Juettler, Zheng and Liu 2008), so the mesh does not twist around the centreline.
//! Alternate rings are turned by half a segment, which makes every triangle of a straight
//! tube congruent and the mesh exactly developable.
//!
//! Every check runs before any mesh is built, so a bad description is refused at submission
//! with the place and the figure that failed.

use crate::mesh::TriMesh;
use glam::DVec3;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// How the rims of a tube develop in the flat pattern.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TubeEnds {
    /// The first rim keeps its length (log scale u = 0 there) and the flat metric's rotation
    /// around the tube is removed with the one harmonic function that is 0 on the first rim
    /// and 1 on the second.
    #[default]
    KeepLength,
    /// Both rims develop to straight parallel lines: a rectangle for a straight tube.
    Straight,
}

impl TubeEnds {
    pub fn name(self) -> &'static str {
        match self {
            TubeEnds::KeepLength => "keep_length",
            TubeEnds::Straight => "straight",
        }
    }
}

/// A tube file as uploaded.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TubeSpec {
    pub centreline_mm: Vec<[f64; 3]>,
    /// One radius per centreline point.
    pub radius_mm: Vec<f64>,
    #[serde(default)]
    pub ends: Option<TubeEnds>,
    /// Mesh vertices per ring; by default four per lattice cell around the tube.
    #[serde(default)]
    pub segments_around: Option<usize>,
}

/// Fewest and most mesh vertices per ring accepted in a tube file.
pub const SEGMENTS_AROUND_MIN: usize = 8;
pub const SEGMENTS_AROUND_MAX: usize = 2048;
/// Mesh vertices per lattice cell around the tube when the file does not say: enough that
/// the chords of a ring stay far inside the lattice spacing.
const SEGMENTS_PER_CELL: f64 = 4.0;
const SEGMENTS_AROUND_DEFAULT_MIN: usize = 24;
/// The smallest bend radius admitted, in tube radii: below 2 the mean curvature on the inner
/// side of the bend is not positive, and inflation cannot reach it.
pub const BEND_RADII_MIN: f64 = 2.0;

/// Why a tube description cannot be built. `code` gives the stable machine-readable name.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TubeError {
    #[error("the tube file is not valid JSON of the expected shape: {message}")]
    Parse { message: String },
    #[error("the centreline has {points} points; a tube needs at least 2")]
    TooFewPoints { points: usize },
    #[error(
        "`radius_mm` has {radii} values for {points} centreline points; give one radius per point"
    )]
    RadiusCount { points: usize, radii: usize },
    #[error("centreline point {point} or its radius is not a finite number")]
    NonFinite { point: usize },
    #[error(
        "centreline points {point} and {next} coincide; remove the repeated point",
        next = .point + 1
    )]
    RepeatedPoint { point: usize },
    #[error(
        "the tube radius must be positive, but it is {radius_mm} mm at {arclength_mm:.4} mm along the centreline"
    )]
    RadiusNotPositive { arclength_mm: f64, radius_mm: f64 },
    #[error(
        "the radius changes by {slope:.3} mm per mm of centreline at {arclength_mm:.4} mm; |dr/ds| must stay below 1 or the wall folds over"
    )]
    RadiusSlope { arclength_mm: f64, slope: f64 },
    #[error(
        "the centreline bends with radius {bend_radius_mm:.4} mm at {arclength_mm:.4} mm (point {position:?}), less than {BEND_RADII_MIN} times the tube radius {radius_mm:.4} mm: the mean curvature inside the bend is not positive there, so inflation cannot deploy it; smooth the centreline or reduce the radius"
    )]
    BendTooSharp {
        arclength_mm: f64,
        position: [f64; 3],
        bend_radius_mm: f64,
        radius_mm: f64,
    },
    #[error(
        "the tube intersects itself: the walls at {arclength_a_mm:.4} mm and {arclength_b_mm:.4} mm along the centreline are {distance_mm:.4} mm apart, closer than their radii {radii_mm:.4} mm together"
    )]
    SelfIntersection {
        arclength_a_mm: f64,
        arclength_b_mm: f64,
        distance_mm: f64,
        radii_mm: f64,
    },
    #[error(
        "the tube's estimated scale ratio {estimate:.3} (radius range times the bend factor (R + r) / (R - r)) exceeds `scale_ratio_max` {limit}; the linkage cannot grade that much"
    )]
    ScaleRatio { estimate: f64, limit: f64 },
    #[error(
        "`segments_around` is {value}; it must be between {SEGMENTS_AROUND_MIN} and {SEGMENTS_AROUND_MAX}"
    )]
    SegmentsAround { value: usize },
    #[error(
        "the tube mesh would have {faces} faces, more than the limit of {limit}; lower `triangles_target` or `segments_around`"
    )]
    TooManyFaces { faces: usize, limit: usize },
}

impl TubeError {
    /// Stable snake_case code for the API and the command line's JSON output.
    pub fn code(&self) -> &'static str {
        match self {
            TubeError::Parse { .. } => "tube_invalid",
            TubeError::TooFewPoints { .. } => "tube_too_few_points",
            TubeError::RadiusCount { .. } => "tube_radius_count",
            TubeError::NonFinite { .. } => "tube_non_finite",
            TubeError::RepeatedPoint { .. } => "tube_repeated_point",
            TubeError::RadiusNotPositive { .. } => "tube_radius_not_positive",
            TubeError::RadiusSlope { .. } => "tube_radius_slope",
            TubeError::BendTooSharp { .. } => "tube_bend_too_sharp",
            TubeError::SelfIntersection { .. } => "tube_self_intersection",
            TubeError::ScaleRatio { .. } => "tube_scale_ratio",
            TubeError::SegmentsAround { .. } => "tube_segments_around",
            TubeError::TooManyFaces { .. } => "too_many_faces",
        }
    }
}

/// Reads a tube file.
pub fn tube_spec_from_bytes(bytes: &[u8]) -> Result<TubeSpec, TubeError> {
    serde_json::from_slice(bytes).map_err(|e| TubeError::Parse {
        message: e.to_string(),
    })
}

/// A point of a centreline at arclength s: position, unit tangent and tube radius.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurvePoint {
    pub position: DVec3,
    pub tangent: DVec3,
    pub radius: f64,
}

/// A centreline parametrised by arclength from 0 to `length`.
pub trait Centreline {
    fn length(&self) -> f64;
    fn at(&self, arclength: f64) -> CurvePoint;
}

/// The centripetal Catmull-Rom spline through the points of a tube file, with the radius as a
/// fourth coordinate, reparametrised by arclength through a dense table.
///
/// Hand-written: the spline crates on crates.io offer uniform Catmull-Rom only (which loops
/// and overshoots between unevenly spaced points), and none works on glam 0.34's vectors.
pub struct SplineCentreline {
    /// Control values (x, y, z, r) with one phantom point at each end.
    control: Vec<[f64; 4]>,
    /// Knot of every control value (centripetal: square roots of chord lengths).
    knots: Vec<f64>,
    /// Dense (arclength, parameter) table, increasing in both.
    table: Vec<(f64, f64)>,
}

/// Spline samples per span used for the arclength table and the checks.
const TABLE_SAMPLES_PER_SPAN: usize = 64;

impl SplineCentreline {
    /// The spline of validated points (at least two, finite, no two consecutive equal).
    fn new(points: &[DVec3], radii: &[f64]) -> Self {
        let m = points.len();
        let value = |p: DVec3, r: f64| [p.x, p.y, p.z, r];
        let mut control = Vec::with_capacity(m + 2);
        // Phantom ends extrapolate the parabola through the last three points (the line
        // through two), so the end spans bend like their neighbours instead of starting
        // along a chord and turning late.
        let phantom = |a: usize, b: usize, c: Option<usize>| match c {
            Some(c) => value(
                3.0 * points[a] - 3.0 * points[b] + points[c],
                3.0 * radii[a] - 3.0 * radii[b] + radii[c],
            ),
            None => value(2.0 * points[a] - points[b], 2.0 * radii[a] - radii[b]),
        };
        control.push(phantom(0, 1, (m > 2).then_some(2)));
        for (p, r) in points.iter().zip(radii) {
            control.push(value(*p, *r));
        }
        control.push(phantom(m - 1, m - 2, (m > 2).then(|| m - 3)));
        let mut knots = vec![0.0];
        for w in control.windows(2) {
            let d = DVec3::new(w[1][0] - w[0][0], w[1][1] - w[0][1], w[1][2] - w[0][2]);
            knots.push(knots.last().copied().unwrap_or(0.0) + d.length().sqrt());
        }
        let mut spline = Self {
            control,
            knots,
            table: Vec::new(),
        };
        let (t_start, t_end) = (spline.knots[1], spline.knots[m]);
        let samples = TABLE_SAMPLES_PER_SPAN * (m - 1);
        let mut s = 0.0;
        let mut previous = spline.evaluate(t_start);
        spline.table.push((0.0, t_start));
        for k in 1..=samples {
            let t = t_start + (t_end - t_start) * k as f64 / samples as f64;
            let p = spline.evaluate(t);
            s += (xyz(p) - xyz(previous)).length();
            spline.table.push((s, t));
            previous = p;
        }
        spline
    }

    /// The spline value at parameter t (Barry and Goldman's pyramid of linear interpolations).
    fn evaluate(&self, t: f64) -> [f64; 4] {
        let last_span = self.control.len() - 3;
        let span = (1..last_span)
            .find(|&i| t < self.knots[i + 1])
            .unwrap_or(last_span);
        let k = &self.knots[span - 1..span + 3];
        let p = &self.control[span - 1..span + 3];
        let lerp = |a: &[f64; 4], b: &[f64; 4], ta: f64, tb: f64| -> [f64; 4] {
            let w = (t - ta) / (tb - ta);
            std::array::from_fn(|c| a[c] + w * (b[c] - a[c]))
        };
        let a1 = lerp(&p[0], &p[1], k[0], k[1]);
        let a2 = lerp(&p[1], &p[2], k[1], k[2]);
        let a3 = lerp(&p[2], &p[3], k[2], k[3]);
        let b1 = lerp(&a1, &a2, k[0], k[2]);
        let b2 = lerp(&a2, &a3, k[1], k[3]);
        lerp(&b1, &b2, k[1], k[2])
    }

    /// The spline parameter at arclength s (linear in the dense table).
    fn parameter(&self, s: f64) -> f64 {
        let i = self
            .table
            .partition_point(|&(a, _)| a < s)
            .clamp(1, self.table.len() - 1);
        let ((s0, t0), (s1, t1)) = (self.table[i - 1], self.table[i]);
        if s1 > s0 {
            t0 + (t1 - t0) * ((s - s0) / (s1 - s0)).clamp(0.0, 1.0)
        } else {
            t0
        }
    }
}

fn xyz(v: [f64; 4]) -> DVec3 {
    DVec3::new(v[0], v[1], v[2])
}

impl Centreline for SplineCentreline {
    fn length(&self) -> f64 {
        self.table.last().map_or(0.0, |&(s, _)| s)
    }

    fn at(&self, arclength: f64) -> CurvePoint {
        let t = self.parameter(arclength);
        let v = self.evaluate(t);
        let span = self.knots[self.control.len() - 2] - self.knots[1];
        let dt = 1e-6 * span;
        let (lo, hi) = (
            (t - dt).max(self.knots[1]),
            (t + dt).min(self.knots[self.control.len() - 2]),
        );
        let tangent = (xyz(self.evaluate(hi)) - xyz(self.evaluate(lo))).normalize_or_zero();
        CurvePoint {
            position: xyz(v),
            tangent,
            radius: v[3],
        }
    }
}

/// A straight centreline from `start` along the unit `direction` with a radius varying
/// linearly from `radius_start` to `radius_end` (a cylinder or a frustum).
pub struct StraightCentreline {
    pub start: DVec3,
    pub direction: DVec3,
    pub length: f64,
    pub radius_start: f64,
    pub radius_end: f64,
}

impl Centreline for StraightCentreline {
    fn length(&self) -> f64 {
        self.length
    }

    fn at(&self, arclength: f64) -> CurvePoint {
        let w = arclength / self.length;
        CurvePoint {
            position: self.start + self.direction * arclength,
            tangent: self.direction,
            radius: self.radius_start + w * (self.radius_end - self.radius_start),
        }
    }
}

/// A circular arc of radius `bend_radius` in the xy plane around the origin, starting on the
/// x axis and turning counter-clockwise by `angle`, with a constant tube radius: a torus segment.
pub struct ArcCentreline {
    pub bend_radius: f64,
    pub angle: f64,
    pub radius: f64,
}

impl Centreline for ArcCentreline {
    fn length(&self) -> f64 {
        self.bend_radius * self.angle
    }

    fn at(&self, arclength: f64) -> CurvePoint {
        let a = arclength / self.bend_radius;
        CurvePoint {
            position: DVec3::new(a.cos(), a.sin(), 0.0) * self.bend_radius,
            tangent: DVec3::new(-a.sin(), a.cos(), 0.0),
            radius: self.radius,
        }
    }
}

/// Figures of a checked centreline, for the report and for sizing the mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CentrelineFigures {
    pub length_mm: f64,
    pub radius_min_mm: f64,
    pub radius_max_mm: f64,
    /// Smallest bend radius of the centreline (infinite when straight).
    pub bend_radius_min_mm: f64,
    /// Smallest bend radius over the local tube radius.
    pub bend_radii_min: f64,
    /// Largest |dr/ds|.
    pub radius_slope_max: f64,
    /// max r (1 + r / R) over min r (1 - r / R): what the flattening's scale ratio will be
    /// to first order.
    pub scale_ratio_estimate: f64,
    /// Tube surface area (2 pi r integrated along the centreline), in mm^2.
    pub area_mm2: f64,
}

/// Samples per millimetre of the checks, relative to the smallest radius: four per radius.
const CHECK_SAMPLES_PER_RADIUS: f64 = 4.0;
const CHECK_SAMPLES_MAX: usize = 20_000;

/// Checks the geometry of a centreline (radius positive, |dr/ds| < 1, bends wider than
/// twice the radius, no self-intersection) and measures it.
pub fn centreline_figures(curve: &dyn Centreline) -> Result<CentrelineFigures, TubeError> {
    let length = curve.length();
    // A first pass at a coarse step finds the smallest radius, which sets the real step.
    let coarse: Vec<CurvePoint> = (0..=64)
        .map(|k| curve.at(length * k as f64 / 64.0))
        .collect();
    let r_coarse = coarse
        .iter()
        .map(|p| p.radius)
        .fold(f64::INFINITY, f64::min);
    let samples = if r_coarse > 0.0 {
        ((CHECK_SAMPLES_PER_RADIUS * length / r_coarse).ceil() as usize)
            .clamp(64, CHECK_SAMPLES_MAX)
    } else {
        64
    };
    let ds = length / samples as f64;
    let points: Vec<(f64, CurvePoint)> = (0..=samples)
        .map(|k| {
            let s = ds * k as f64;
            (s, curve.at(s))
        })
        .collect();
    if let Some((s, p)) = points
        .iter()
        .find(|(_, p)| p.radius.is_nan() || p.radius <= 0.0)
    {
        return Err(TubeError::RadiusNotPositive {
            arclength_mm: *s,
            radius_mm: p.radius,
        });
    }
    let mut slope_max: f64 = 0.0;
    let mut bend_min = f64::INFINITY;
    let mut bend_radii_min = f64::INFINITY;
    let (mut big, mut small) = (0.0f64, f64::INFINITY);
    let mut area = 0.0;
    for k in 0..=samples {
        let (s, p) = points[k];
        let (a, b) = (points[k.saturating_sub(1)], points[(k + 1).min(samples)]);
        let span = b.0 - a.0;
        let slope = (b.1.radius - a.1.radius) / span;
        if slope.is_nan() || slope.abs() >= 1.0 {
            return Err(TubeError::RadiusSlope {
                arclength_mm: s,
                slope,
            });
        }
        slope_max = slope_max.max(slope.abs());
        // Curvature: turning of the unit tangent per unit length.
        let kappa = (b.1.tangent - a.1.tangent).length() / span;
        let bend = if kappa > 0.0 {
            1.0 / kappa
        } else {
            f64::INFINITY
        };
        if bend <= BEND_RADII_MIN * p.radius {
            return Err(TubeError::BendTooSharp {
                arclength_mm: s,
                position: p.position.to_array(),
                bend_radius_mm: bend,
                radius_mm: p.radius,
            });
        }
        bend_min = bend_min.min(bend);
        bend_radii_min = bend_radii_min.min(bend / p.radius);
        let q = (p.radius * kappa).min(1.0);
        big = big.max(p.radius * (1.0 + q));
        small = small.min(p.radius * (1.0 - q));
        if k > 0 {
            area += PI * (p.radius + points[k - 1].1.radius) * ds;
        }
    }
    // Two stretches of the tube far apart along the centreline must not come closer than
    // their radii together; neighbours along the curve are exempt (they touch by continuity).
    for i in 0..=samples {
        let (si, pi) = points[i];
        for &(sj, pj) in &points[i + 1..] {
            let radii = pi.radius + pj.radius;
            if sj - si <= 0.5 * PI * radii {
                continue;
            }
            let distance = (pi.position - pj.position).length();
            if distance <= radii {
                return Err(TubeError::SelfIntersection {
                    arclength_a_mm: si,
                    arclength_b_mm: sj,
                    distance_mm: distance,
                    radii_mm: radii,
                });
            }
        }
    }
    let (r_min, r_max) = points
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), (_, p)| {
            (lo.min(p.radius), hi.max(p.radius))
        });
    Ok(CentrelineFigures {
        length_mm: length,
        radius_min_mm: r_min,
        radius_max_mm: r_max,
        bend_radius_min_mm: bend_min,
        bend_radii_min,
        radius_slope_max: slope_max,
        scale_ratio_estimate: big / small,
        area_mm2: area,
    })
}

/// The spline centreline of a tube file after the checks of its points.
pub fn spline_centreline(spec: &TubeSpec) -> Result<SplineCentreline, TubeError> {
    let m = spec.centreline_mm.len();
    if m < 2 {
        return Err(TubeError::TooFewPoints { points: m });
    }
    if spec.radius_mm.len() != m {
        return Err(TubeError::RadiusCount {
            points: m,
            radii: spec.radius_mm.len(),
        });
    }
    let points: Vec<DVec3> = spec
        .centreline_mm
        .iter()
        .map(|p| DVec3::from_array(*p))
        .collect();
    if let Some(point) = (0..m).find(|&i| !(points[i].is_finite() && spec.radius_mm[i].is_finite()))
    {
        return Err(TubeError::NonFinite { point });
    }
    if let Some((point, _)) = spec
        .radius_mm
        .iter()
        .enumerate()
        .find(|(_, r)| r.is_nan() || **r <= 0.0)
    {
        let arclength_mm = points[..=point]
            .windows(2)
            .map(|w| (w[1] - w[0]).length())
            .sum();
        return Err(TubeError::RadiusNotPositive {
            arclength_mm,
            radius_mm: spec.radius_mm[point],
        });
    }
    let extent = points
        .windows(2)
        .map(|w| (w[1] - w[0]).length())
        .sum::<f64>();
    if let Some(point) = (0..m - 1).find(|&i| (points[i + 1] - points[i]).length() <= 1e-9 * extent)
    {
        return Err(TubeError::RepeatedPoint { point });
    }
    Ok(SplineCentreline::new(&points, &spec.radius_mm))
}

/// How finely to mesh a tube.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TubeResolution {
    pub segments_around: usize,
    /// Number of ring-to-ring bands along the centreline.
    pub bands: usize,
}

/// The resolution for a lattice of about `triangles_target` triangles: `segments_around`
/// mesh vertices per ring (by default four per lattice cell around the widest ring) and
/// rings spaced so that the mesh triangles are near equilateral.
pub fn tube_resolution(
    figures: &CentrelineFigures,
    triangles_target: usize,
    segments_around: Option<usize>,
) -> Result<TubeResolution, TubeError> {
    let n = match segments_around {
        Some(value) if !(SEGMENTS_AROUND_MIN..=SEGMENTS_AROUND_MAX).contains(&value) => {
            return Err(TubeError::SegmentsAround { value });
        }
        Some(value) => value,
        None => {
            // Lattice spacing h from the area: triangles_target * (sqrt 3 / 4) (h / 2)^2 ... the
            // lattice has one triangle per lattice face, of area (sqrt 3 / 4) h^2.
            let h =
                (4.0 * figures.area_mm2 / (3f64.sqrt() * triangles_target.max(1) as f64)).sqrt();
            let cells_around = 2.0 * PI * figures.radius_max_mm / h;
            ((SEGMENTS_PER_CELL * cells_around).ceil() as usize)
                .clamp(SEGMENTS_AROUND_DEFAULT_MIN, SEGMENTS_AROUND_MAX)
        }
    };
    let radius_mean = figures.area_mm2 / (2.0 * PI * figures.length_mm);
    let ring_spacing = 0.5 * 3f64.sqrt() * 2.0 * PI * radius_mean / n as f64;
    let bands = ((figures.length_mm / ring_spacing).round() as usize).max(1);
    Ok(TubeResolution {
        segments_around: n,
        bands,
    })
}

/// The tube mesh around `curve`: `bands + 1` rings of `segments_around` vertices at equal
/// arclength steps, odd rings turned by half a segment, faces counter-clockwise seen from
/// outside. Ring k holds vertices `k * segments_around ..`, so the first rim (ring 0) is the
/// boundary loop through vertex 0.
pub fn tube_mesh(curve: &dyn Centreline, resolution: TubeResolution) -> TriMesh {
    let n = resolution.segments_around.max(3);
    let bands = resolution.bands.max(1);
    let length = curve.length();
    let samples: Vec<CurvePoint> = (0..=bands)
        .map(|k| curve.at(length * k as f64 / bands as f64))
        .collect();
    let frames = rotation_minimising_frames(&samples);
    let mut positions = Vec::with_capacity((bands + 1) * n);
    for (k, (p, normal)) in samples.iter().zip(&frames).enumerate() {
        let binormal = p.tangent.cross(*normal);
        let offset = if k % 2 == 1 { PI / n as f64 } else { 0.0 };
        for j in 0..n {
            let theta = 2.0 * PI * j as f64 / n as f64 + offset;
            positions
                .push(p.position + p.radius * (theta.cos() * *normal + theta.sin() * binormal));
        }
    }
    let id = |k: usize, j: usize| k * n + j % n;
    let mut faces = Vec::with_capacity(2 * n * bands);
    for k in 0..bands {
        for j in 0..n {
            if k % 2 == 0 {
                // Ring k + 1 sits half a segment ahead: its vertex j lies between j and j + 1.
                faces.push([id(k, j), id(k, j + 1), id(k + 1, j)]);
                faces.push([id(k + 1, j), id(k, j + 1), id(k + 1, j + 1)]);
            } else {
                // Ring k sits half a segment ahead: ring k + 1's vertex j + 1 lies between.
                faces.push([id(k, j), id(k, j + 1), id(k + 1, j + 1)]);
                faces.push([id(k + 1, j), id(k, j), id(k + 1, j + 1)]);
            }
        }
    }
    TriMesh::new(positions, faces)
}

/// A unit normal per sample, transported along the curve without twist by the double
/// reflection method; the first is the unit vector perpendicular to the first tangent that
/// lies in the plane of the tangent and the coordinate axis it is most perpendicular to.
pub fn rotation_minimising_frames(samples: &[CurvePoint]) -> Vec<DVec3> {
    let Some(first) = samples.first() else {
        return Vec::new();
    };
    let t0 = first.tangent;
    let axis = [DVec3::X, DVec3::Y, DVec3::Z]
        .into_iter()
        .fold((DVec3::X, f64::INFINITY), |(best, d), a| {
            let c = t0.dot(a).abs();
            if c < d { (a, c) } else { (best, d) }
        })
        .0;
    let mut r = (axis - t0 * t0.dot(axis)).normalize();
    let mut frames = Vec::with_capacity(samples.len());
    frames.push(r);
    for w in samples.windows(2) {
        let (a, b) = (w[0], w[1]);
        let v1 = b.position - a.position;
        let c1 = v1.length_squared();
        let (r_l, t_l) = if c1 > 0.0 {
            (
                r - (2.0 / c1) * v1.dot(r) * v1,
                a.tangent - (2.0 / c1) * v1.dot(a.tangent) * v1,
            )
        } else {
            (r, a.tangent)
        };
        let v2 = b.tangent - t_l;
        let c2 = v2.length_squared();
        let next = if c2 > 1e-30 {
            r_l - (2.0 / c2) * v2.dot(r_l) * v2
        } else {
            r_l
        };
        // Re-orthogonalise against rounding so the rings stay perpendicular to the curve.
        r = (next - b.tangent * b.tangent.dot(next)).normalize();
        frames.push(r);
    }
    frames
}

/// A checked tube ready for the pipeline: the mesh and what the checks measured.
#[derive(Clone, Debug)]
pub struct TubeSurface {
    pub mesh: TriMesh,
    pub figures: CentrelineFigures,
    pub resolution: TubeResolution,
    pub ends: Option<TubeEnds>,
}

/// Every check of a tube file and then its mesh: the points, the curve's geometry, the
/// scale-ratio estimate against `scale_ratio_max`, the resolution and the face limit.
pub fn tube_surface(
    spec: &TubeSpec,
    scale_ratio_max: f64,
    triangles_target: usize,
    faces_max: usize,
) -> Result<TubeSurface, TubeError> {
    let curve = spline_centreline(spec)?;
    let figures = centreline_figures(&curve)?;
    if figures.scale_ratio_estimate.is_nan() || figures.scale_ratio_estimate > scale_ratio_max {
        return Err(TubeError::ScaleRatio {
            estimate: figures.scale_ratio_estimate,
            limit: scale_ratio_max,
        });
    }
    let resolution = tube_resolution(&figures, triangles_target, spec.segments_around)?;
    let faces = 2 * resolution.segments_around * resolution.bands;
    if faces > faces_max {
        return Err(TubeError::TooManyFaces {
            faces,
            limit: faces_max,
        });
    }
    Ok(TubeSurface {
        mesh: tube_mesh(&curve, resolution),
        figures,
        resolution,
        ends: spec.ends,
    })
}

/// A straight cylinder of `radius` and `length` along +z from the origin, `n` vertices per ring.
pub fn cylinder(radius: f64, length: f64, n: usize) -> TriMesh {
    frustum(radius, radius, length, n)
}

/// A frustum along +z from radius `r1` at z = 0 to `r2` at z = `length`, `n` vertices per ring.
pub fn frustum(r1: f64, r2: f64, length: f64, n: usize) -> TriMesh {
    let curve = StraightCentreline {
        start: DVec3::ZERO,
        direction: DVec3::Z,
        length,
        radius_start: r1,
        radius_end: r2,
    };
    let spacing = 0.5 * 3f64.sqrt() * PI * (r1 + r2) / n as f64;
    let bands = ((length / spacing).round() as usize).max(1);
    tube_mesh(
        &curve,
        TubeResolution {
            segments_around: n,
            bands,
        },
    )
}

/// A torus segment: a tube of radius `r` around an arc of radius `bend_radius` turning by
/// `angle`, `n` vertices per ring.
pub fn torus_segment(bend_radius: f64, r: f64, angle: f64, n: usize) -> TriMesh {
    let curve = ArcCentreline {
        bend_radius,
        angle,
        radius: r,
    };
    let spacing = 0.5 * 3f64.sqrt() * 2.0 * PI * r / n as f64;
    let bands = ((curve.length() / spacing).round() as usize).max(1);
    tube_mesh(
        &curve,
        TubeResolution {
            segments_around: n,
            bands,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::topology::topology;

    fn spec(points: &[[f64; 3]], radii: &[f64]) -> TubeSpec {
        TubeSpec {
            centreline_mm: points.to_vec(),
            radius_mm: radii.to_vec(),
            ends: None,
            segments_around: None,
        }
    }

    #[test]
    fn a_cylinder_is_an_annulus_with_two_rims_of_n_vertices_on_the_circle() {
        let (r, n) = (1.5, 20);
        let mesh = cylinder(r, 6.0, n);
        let topo = topology(&mesh).unwrap();
        assert_eq!(topo.boundary_loops.len(), 2);
        assert_eq!(topo.euler_characteristic(), 0);
        assert!(topo.boundary_loops.iter().all(|l| l.len() == n));
        assert!(topo.boundary_loops[0].contains(&0));
        for p in &mesh.positions {
            assert!((p.truncate().length() - r).abs() < 1e-12);
        }
        // Outward orientation: every face normal points away from the axis.
        for f in 0..mesh.n_faces() {
            let c = mesh.face_corners(f).iter().sum::<DVec3>() / 3.0;
            let radial = DVec3::new(c.x, c.y, 0.0);
            assert!(mesh.face_normal_scaled(f).dot(radial) > 0.0);
        }
    }

    #[test]
    fn the_spline_through_a_line_is_the_line_and_through_an_arc_stays_on_the_circle() {
        let line = spline_centreline(&spec(
            &[[0.0, 0.0, 0.0], [0.0, 0.0, 4.0], [0.0, 0.0, 10.0]],
            &[1.0, 1.0, 1.0],
        ))
        .unwrap();
        assert!((line.length() - 10.0).abs() < 1e-9);
        for k in 0..=10 {
            let p = line.at(k as f64);
            assert!(p.position.truncate().length() < 1e-12);
            assert!((p.position.z - k as f64).abs() < 1e-4, "{p:?}");
            assert!((p.radius - 1.0).abs() < 1e-12);
        }
        let bend = 10.0;
        let points: Vec<[f64; 3]> = (0..=12)
            .map(|k| {
                let a = k as f64 * PI / 18.0;
                [bend * a.cos(), bend * a.sin(), 0.0]
            })
            .collect();
        let arc = spline_centreline(&spec(&points, &[1.0; 13])).unwrap();
        let figures = centreline_figures(&arc).unwrap();
        assert!((figures.length_mm - bend * 2.0 * PI / 3.0).abs() < 1e-3 * bend);
        for k in 0..=20 {
            let p = arc.at(figures.length_mm * k as f64 / 20.0);
            // The reflected phantom points leave the end spans a little off the circle.
            assert!((p.position.length() - bend).abs() < 5e-3 * bend, "{p:?}");
        }
        assert!(
            (figures.bend_radius_min_mm - bend).abs() < 0.03 * bend,
            "{figures:?}"
        );
    }

    #[test]
    fn every_bad_description_is_a_named_error() {
        let straight = [[0.0, 0.0, 0.0], [0.0, 0.0, 10.0]];
        let cases: Vec<(TubeSpec, &str)> = vec![
            (spec(&straight[..1], &[1.0]), "tube_too_few_points"),
            (spec(&straight, &[1.0]), "tube_radius_count"),
            (spec(&straight, &[1.0, f64::NAN]), "tube_non_finite"),
            (
                spec(&[[0.0; 3], [0.0; 3], [0.0, 0.0, 1.0]], &[1.0; 3]),
                "tube_repeated_point",
            ),
            (spec(&straight, &[1.0, -0.5]), "tube_radius_not_positive"),
            // 1 mm to 2.5 mm over 1 mm of length: the wall would fold.
            (
                spec(&[[0.0; 3], [0.0, 0.0, 1.0]], &[1.0, 2.5]),
                "tube_radius_slope",
            ),
            // A right-angle kink: the spline turns within about a radius.
            (
                spec(&[[0.0; 3], [0.0, 0.0, 10.0], [10.0, 0.0, 10.0]], &[1.5; 3]),
                "tube_bend_too_sharp",
            ),
            // A wide loop that comes back through its own start.
            (
                spec(
                    &[
                        [0.0, 0.0, 0.0],
                        [20.0, 0.0, 0.0],
                        [20.0, 20.0, 0.0],
                        [0.0, 20.0, 0.0],
                        [0.0, 1.0, 0.0],
                        [20.0, 1.0, 0.5],
                    ],
                    &[1.0; 6],
                ),
                "tube_self_intersection",
            ),
            // 1.5 mm to 3 mm: a ratio of 2 is beyond the default limit 1.8.
            (spec(&straight, &[1.0, 2.0]), "tube_scale_ratio"),
        ];
        for (s, code) in cases {
            let err = tube_surface(&s, 1.8, 2000, 1_000_000).unwrap_err();
            assert_eq!(err.code(), code, "{err}");
        }
        let mut s = spec(&straight, &[1.0, 1.0]);
        s.segments_around = Some(3);
        assert_eq!(
            tube_surface(&s, 1.8, 2000, 1_000_000).unwrap_err().code(),
            "tube_segments_around"
        );
        assert_eq!(
            tube_surface(&spec(&straight, &[1.0, 1.0]), 1.8, 2000, 100)
                .unwrap_err()
                .code(),
            "too_many_faces"
        );
        for bad in [
            &b"{"[..],
            br#"{"centreline_mm": [[0,0,0],[0,0,1]], "radius_mm": [1,1], "colour": 1}"#,
        ] {
            assert_eq!(
                tube_spec_from_bytes(bad).unwrap_err().code(),
                "tube_invalid"
            );
        }
    }

    #[test]
    fn a_coronary_stent_description_gives_a_fine_annulus() {
        // 3 mm diameter, 18 mm long, gently curved and slightly tapered.
        let s = TubeSpec {
            centreline_mm: vec![
                [0.0, 0.0, 0.0],
                [0.5, 0.0, 6.0],
                [1.5, 0.0, 12.0],
                [3.0, 0.0, 17.5],
            ],
            radius_mm: vec![1.5, 1.45, 1.4, 1.35],
            ends: Some(TubeEnds::Straight),
            segments_around: None,
        };
        let tube = tube_surface(&s, 1.8, 2000, 1_000_000).unwrap();
        let topo = topology(&tube.mesh).unwrap();
        assert_eq!(topo.boundary_loops.len(), 2);
        assert_eq!(topo.euler_characteristic(), 0);
        assert!(
            tube.figures.scale_ratio_estimate < 1.3,
            "{:?}",
            tube.figures
        );
        assert!(tube.resolution.segments_around >= 24);
        // Near-equilateral mesh triangles: the ring step is close to the chord's height.
        let spec_json = br#"{"centreline_mm": [[0,0,0],[0,0,12]], "radius_mm": [1.25, 1.25], "ends": "straight", "segments_around": 32}"#;
        let parsed = tube_spec_from_bytes(spec_json).unwrap();
        assert_eq!(parsed.ends, Some(TubeEnds::Straight));
        let t = tube_surface(&parsed, 1.8, 2000, 1_000_000).unwrap();
        assert_eq!(t.resolution.segments_around, 32);
        assert_eq!(t.mesh.n_vertices(), 32 * (t.resolution.bands + 1));
    }
}
