//! `deployed.glb`: the deployed linkage coloured by its distance to the target, the target surface, the rest state beside them, and a `deploy` morph animation.
//!
//! Buffers hold millimetres as f32; a root node scales by 0.001 so viewers see metres, the
//! unit glTF prescribes.

use super::ExportError;
use crate::linkage::Linkage;
use crate::mesh::TriMesh;
use glam::{DVec2, DVec3};
use gltf_json as json;
use json::validation::Checked::Valid;
use json::validation::USize64;

/// At most this many keyframes (rest, intermediate frames, deployed) become morph targets;
/// longer simulations are subsampled evenly, because every target is a full copy of the positions.
pub const KEYFRAMES_MAX: usize = 32;

/// Length of the `deploy` animation.
pub const DEPLOY_DURATION_S: f32 = 4.0;

/// Application-specific vertex attribute of the deployed linkage (glTF prefixes it with `_`):
/// each vertex's distance to the target surface in millimetres, the value COLOR_0 shows.
pub const TARGET_DISTANCE_ATTRIBUTE: &str = "TARGET_DISTANCE_MM";

/// Application-specific vertex attribute of the deployed linkage, present when a simulation
/// ran: each vertex's distance between the simulated equilibrium and the optimised deployed
/// state, in millimetres.
pub const DEVIATION_ATTRIBUTE: &str = "DEVIATION_MM";

/// Colour ramp for the distance field: 0 is blue, `1` (the largest distance) red.
fn ramp_colour(t: f64) -> [f32; 4] {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        1.0
    };
    let stops = [
        [0.1, 0.2, 0.9],
        [0.1, 0.8, 0.3],
        [0.95, 0.85, 0.1],
        [0.9, 0.1, 0.1],
    ];
    let x = t * (stops.len() - 1) as f64;
    let i = (x.floor() as usize).min(stops.len() - 2);
    let f = x - i as f64;
    let c = |k: usize| (stops[i][k] * (1.0 - f) + stops[i + 1][k] * f) as f32;
    [c(0), c(1), c(2), 1.0]
}

/// Area-weighted vertex normals; vertices in no face (or only in degenerate ones) get +z.
fn vertex_normals(positions: &[DVec3], faces: &[[usize; 3]]) -> Vec<[f32; 3]> {
    let mut sum = vec![DVec3::ZERO; positions.len()];
    for &[a, b, c] in faces {
        let n = (positions[b] - positions[a]).cross(positions[c] - positions[a]);
        for v in [a, b, c] {
            sum[v] += n;
        }
    }
    sum.iter()
        .map(|n| n.try_normalize().unwrap_or(DVec3::Z).as_vec3().to_array())
        .collect()
}

fn f32_triples(points: &[DVec3]) -> Vec<[f32; 3]> {
    points.iter().map(|p| p.as_vec3().to_array()).collect()
}

/// The binary chunk under construction and the glTF document that describes it.
struct Builder {
    root: json::Root,
    bin: Vec<u8>,
}

impl Builder {
    fn view(
        &mut self,
        bytes: &[u8],
        target: Option<json::buffer::Target>,
    ) -> json::Index<json::buffer::View> {
        // Every component here is 4 bytes wide, so 4-byte alignment satisfies the spec.
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        self.root.push(json::buffer::View {
            buffer: json::Index::new(0),
            byte_length: USize64::from(bytes.len()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            name: None,
            target: target.map(Valid),
            extensions: None,
            extras: Default::default(),
        })
    }

    fn accessor(
        &mut self,
        bytes: &[u8],
        count: usize,
        component: json::accessor::ComponentType,
        type_: json::accessor::Type,
        target: Option<json::buffer::Target>,
        min_max: Option<(Vec<f32>, Vec<f32>)>,
    ) -> json::Index<json::Accessor> {
        let view = self.view(bytes, target);
        let (min, max) = match min_max {
            Some((lo, hi)) => (Some(json::Value::from(lo)), Some(json::Value::from(hi))),
            None => (None, None),
        };
        self.root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64::from(count),
            component_type: Valid(json::accessor::GenericComponentType(component)),
            extensions: None,
            extras: Default::default(),
            type_: Valid(type_),
            min,
            max,
            name: None,
            normalized: false,
            sparse: None,
        })
    }

    /// A VEC3 f32 vertex attribute; `with_bounds` adds the min/max that POSITION accessors need.
    fn vec3(&mut self, data: &[[f32; 3]], with_bounds: bool) -> json::Index<json::Accessor> {
        let bounds = with_bounds.then(|| {
            let mut lo = [f32::INFINITY; 3];
            let mut hi = [f32::NEG_INFINITY; 3];
            for p in data {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
            (lo.to_vec(), hi.to_vec())
        });
        let bytes: Vec<u8> = data
            .iter()
            .flatten()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        self.accessor(
            &bytes,
            data.len(),
            json::accessor::ComponentType::F32,
            json::accessor::Type::Vec3,
            Some(json::buffer::Target::ArrayBuffer),
            bounds,
        )
    }

    fn indices(&mut self, faces: &[[usize; 3]]) -> json::Index<json::Accessor> {
        let bytes: Vec<u8> = faces
            .iter()
            .flatten()
            .flat_map(|&v| (v as u32).to_le_bytes())
            .collect();
        self.accessor(
            &bytes,
            3 * faces.len(),
            json::accessor::ComponentType::U32,
            json::accessor::Type::Scalar,
            Some(json::buffer::Target::ElementArrayBuffer),
            None,
        )
    }

    fn material(&mut self, name: &str, colour: [f32; 4]) -> json::Index<json::Material> {
        let mut material = json::Material {
            name: Some(name.into()),
            double_sided: true,
            ..Default::default()
        };
        material.pbr_metallic_roughness.base_color_factor =
            json::material::PbrBaseColorFactor(colour);
        material.pbr_metallic_roughness.metallic_factor = json::material::StrengthFactor(0.0);
        material.pbr_metallic_roughness.roughness_factor = json::material::StrengthFactor(0.8);
        if colour[3] < 1.0 {
            material.alpha_mode = Valid(json::material::AlphaMode::Blend);
        }
        self.root.push(material)
    }

    #[allow(clippy::too_many_arguments)]
    fn mesh(
        &mut self,
        name: &str,
        positions: &[DVec3],
        faces: &[[usize; 3]],
        colours: Option<&[[f32; 4]]>,
        scalars: &[(&str, Vec<f32>)],
        material: json::Index<json::Material>,
        morph_positions: &[Vec<[f32; 3]>],
    ) -> json::Index<json::Node> {
        let mut attributes = std::collections::BTreeMap::new();
        attributes.insert(
            Valid(json::mesh::Semantic::Positions),
            self.vec3(&f32_triples(positions), true),
        );
        attributes.insert(
            Valid(json::mesh::Semantic::Normals),
            self.vec3(&vertex_normals(positions, faces), false),
        );
        if let Some(colours) = colours {
            let bytes: Vec<u8> = colours
                .iter()
                .flatten()
                .flat_map(|x| x.to_le_bytes())
                .collect();
            let accessor = self.accessor(
                &bytes,
                colours.len(),
                json::accessor::ComponentType::F32,
                json::accessor::Type::Vec4,
                Some(json::buffer::Target::ArrayBuffer),
                None,
            );
            attributes.insert(Valid(json::mesh::Semantic::Colors(0)), accessor);
        }
        for (semantic, values) in scalars {
            let bytes: Vec<u8> = values.iter().flat_map(|x| x.to_le_bytes()).collect();
            let accessor = self.accessor(
                &bytes,
                values.len(),
                json::accessor::ComponentType::F32,
                json::accessor::Type::Scalar,
                Some(json::buffer::Target::ArrayBuffer),
                None,
            );
            attributes.insert(
                Valid(json::mesh::Semantic::Extras(semantic.to_string())),
                accessor,
            );
        }
        let indices = self.indices(faces);
        let targets: Vec<json::mesh::MorphTarget> = morph_positions
            .iter()
            .map(|d| json::mesh::MorphTarget {
                positions: Some(self.vec3(d, true)),
                normals: None,
                tangents: None,
            })
            .collect();
        let weights = (!targets.is_empty()).then(|| vec![0.0; targets.len()]);
        let mesh = self.root.push(json::Mesh {
            extensions: None,
            extras: Default::default(),
            name: Some(name.into()),
            primitives: vec![json::mesh::Primitive {
                attributes,
                extensions: None,
                extras: Default::default(),
                indices: Some(indices),
                material: Some(material),
                mode: Valid(json::mesh::Mode::Triangles),
                targets: (!targets.is_empty()).then_some(targets),
            }],
            weights,
        });
        self.root.push(json::Node {
            mesh: Some(mesh),
            name: Some(name.into()),
            ..Default::default()
        })
    }
}

fn check_finite(points: &[DVec3], what: &'static str) -> Result<(), ExportError> {
    if points.iter().all(|p| p.is_finite()) {
        Ok(())
    } else {
        Err(ExportError::NonFinite { what })
    }
}

/// `deployed.glb` of a linkage: the deployed linkage with COLOR_0 from `distances_mm` (one
/// per linkage vertex, its distance to `target`), the target surface, the rest state beside
/// them on the support plane (the plane z = lowest deployed z), and an animation `deploy`
/// from the rest state through `frames` (intermediate positions of a deployment simulation,
/// each one position per linkage vertex, the last one its equilibrium; may be empty) to the
/// deployed state. The deployed linkage also carries the distances and, with frames, the
/// equilibrium's deviation as scalar attributes (`_TARGET_DISTANCE_MM`, `_DEVIATION_MM`).
pub fn deployed_glb_bytes(
    linkage: &Linkage,
    target: &TriMesh,
    distances_mm: &[f64],
    frames: &[Vec<DVec3>],
) -> Result<Vec<u8>, ExportError> {
    let n = linkage.n_vertices();
    let deployed = &linkage.vertices_deployed;
    // `Linkage::new` has checked the linkage itself; what is checked here is what comes with it.
    if distances_mm.len() != n {
        return Err(ExportError::LengthMismatch {
            what: "distances_mm",
            got: distances_mm.len(),
            expected: n,
        });
    }
    if let Some(frame) = frames.iter().find(|f| f.len() != n) {
        return Err(ExportError::LengthMismatch {
            what: "a simulation frame",
            got: frame.len(),
            expected: n,
        });
    }
    if let Some(f) = target
        .faces
        .iter()
        .position(|face| face.iter().any(|&v| v >= target.n_vertices()))
    {
        return Err(ExportError::MalformedLinkage {
            reason: format!(
                "target surface face {f} refers to a vertex beyond its {} vertices",
                target.n_vertices()
            ),
        });
    }
    check_finite(&target.positions, "the target surface")?;
    for frame in frames {
        check_finite(frame, "a simulation frame")?;
    }
    if distances_mm.iter().any(|d| !d.is_finite()) {
        return Err(ExportError::NonFinite {
            what: "distances_mm",
        });
    }

    // The rest state on the support plane, centred under the deployed state for the
    // animation and shifted sideways for the static copy.
    let (lo, hi) = deployed.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), &p| (lo.min(p), hi.max(p)),
    );
    let (rest_lo, rest_hi) = linkage.vertices_rest.iter().fold(
        (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
        |(lo, hi), &p| (lo.min(p), hi.max(p)),
    );
    let centre = 0.5 * (lo + hi);
    let rest_centre = 0.5 * (rest_lo + rest_hi);
    let rest_under: Vec<DVec3> = linkage
        .vertices_rest
        .iter()
        .map(|&p| {
            DVec3::new(
                p.x - rest_centre.x + centre.x,
                p.y - rest_centre.y + centre.y,
                lo.z,
            )
        })
        .collect();
    let gap = 0.1 * (hi - lo).length().max((rest_hi - rest_lo).length());
    let beside = DVec3::new(
        0.5 * (hi.x - lo.x) + 0.5 * (rest_hi.x - rest_lo.x) + gap,
        0.0,
        0.0,
    );
    let rest_beside: Vec<DVec3> = rest_under.iter().map(|&p| p + beside).collect();

    // Keyframes rest, frames (subsampled), deployed; all but the last are morph targets
    // relative to the deployed base, so the static mesh shows the deployed state.
    let inner_max = KEYFRAMES_MAX - 2;
    let picked: Vec<&Vec<DVec3>> = if frames.len() <= inner_max {
        frames.iter().collect()
    } else {
        (0..inner_max)
            .filter_map(|i| frames.get((i * (frames.len() - 1)) / (inner_max - 1).max(1)))
            .collect()
    };
    let keyframes: Vec<&[DVec3]> = std::iter::once(rest_under.as_slice())
        .chain(picked.iter().map(|f| f.as_slice()))
        .collect();
    let morph: Vec<Vec<[f32; 3]>> = keyframes
        .iter()
        .map(|frame| {
            frame
                .iter()
                .zip(deployed)
                .map(|(p, d)| (p.as_vec3() - d.as_vec3()).to_array())
                .collect()
        })
        .collect();

    let distance_max = distances_mm.iter().fold(0.0f64, |m, &d| m.max(d.abs()));
    let colours: Vec<[f32; 4]> = distances_mm
        .iter()
        .map(|d| ramp_colour(d.abs() / distance_max.max(1e-12)))
        .collect();

    let mut b = Builder {
        root: json::Root::default(),
        bin: Vec::new(),
    };
    b.root.asset = json::Asset {
        generator: Some("auxetic solver".into()),
        ..Default::default()
    };
    let linkage_material = b.material("linkage", [1.0, 1.0, 1.0, 1.0]);
    let target_material = b.material("target_surface", [0.6, 0.6, 0.65, 0.35]);
    let rest_material = b.material("rest_state", [0.85, 0.75, 0.55, 1.0]);
    // The fields behind the colours, for viewers that colour by value and show a legend:
    // distance to the target and, after a simulation, the distance of the equilibrium (the
    // last frame) from the optimised deployed state.
    let mut scalars = vec![(
        TARGET_DISTANCE_ATTRIBUTE,
        distances_mm
            .iter()
            .map(|&d| d.abs() as f32)
            .collect::<Vec<f32>>(),
    )];
    if let Some(equilibrium) = frames.last() {
        scalars.push((
            DEVIATION_ATTRIBUTE,
            equilibrium
                .iter()
                .zip(deployed)
                .map(|(p, d)| p.distance(*d) as f32)
                .collect(),
        ));
    }
    let deployed_node = b.mesh(
        "linkage_deployed",
        deployed,
        &linkage.triangles,
        Some(&colours),
        &scalars,
        linkage_material,
        &morph,
    );
    let target_node = b.mesh(
        "target_surface",
        &target.positions,
        &target.faces,
        None,
        &[],
        target_material,
        &[],
    );
    let rest_node = b.mesh(
        "linkage_rest",
        &rest_beside,
        &linkage.triangles,
        None,
        &[],
        rest_material,
        &[],
    );

    // Animation: keyframe j shows target j alone; the last keyframe (deployed) has all weights 0.
    let n_targets = morph.len();
    let n_keys = n_targets + 1;
    let times: Vec<f32> = (0..n_keys)
        .map(|j| DEPLOY_DURATION_S * j as f32 / (n_keys - 1) as f32)
        .collect();
    let weights: Vec<f32> = (0..n_keys)
        .flat_map(|j| (0..n_targets).map(move |t| if t == j { 1.0 } else { 0.0 }))
        .collect();
    let time_bytes: Vec<u8> = times.iter().flat_map(|t| t.to_le_bytes()).collect();
    let weight_bytes: Vec<u8> = weights.iter().flat_map(|w| w.to_le_bytes()).collect();
    let input = b.accessor(
        &time_bytes,
        n_keys,
        json::accessor::ComponentType::F32,
        json::accessor::Type::Scalar,
        None,
        Some((vec![0.0], vec![DEPLOY_DURATION_S])),
    );
    let output = b.accessor(
        &weight_bytes,
        weights.len(),
        json::accessor::ComponentType::F32,
        json::accessor::Type::Scalar,
        None,
        None,
    );
    b.root.push(json::Animation {
        extensions: None,
        extras: Default::default(),
        channels: vec![json::animation::Channel {
            sampler: json::Index::new(0),
            target: json::animation::Target {
                extensions: None,
                extras: Default::default(),
                node: deployed_node,
                path: Valid(json::animation::Property::MorphTargetWeights),
            },
            extensions: None,
            extras: Default::default(),
        }],
        name: Some("deploy".into()),
        samplers: vec![json::animation::Sampler {
            extensions: None,
            extras: Default::default(),
            input,
            interpolation: Valid(json::animation::Interpolation::Linear),
            output,
        }],
    });

    let root_node = b.root.push(json::Node {
        children: Some(vec![deployed_node, target_node, rest_node]),
        name: Some("design_mm".into()),
        scale: Some([0.001; 3]),
        ..Default::default()
    });
    let scene = b.root.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        name: Some("design".into()),
        nodes: vec![root_node],
    });
    b.root.scene = Some(scene);
    while !b.bin.len().is_multiple_of(4) {
        b.bin.push(0);
    }
    b.root.push(json::Buffer {
        byte_length: USize64::from(b.bin.len()),
        name: None,
        uri: None,
        extensions: None,
        extras: Default::default(),
    });

    let json_bytes = b.root.to_vec().map_err(|e| ExportError::Glb {
        reason: e.to_string(),
    })?;
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            length: 0,
        },
        json: std::borrow::Cow::Owned(json_bytes),
        bin: Some(std::borrow::Cow::Owned(b.bin)),
    };
    glb.to_vec().map_err(|e| ExportError::Glb {
        reason: e.to_string(),
    })
}
