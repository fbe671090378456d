//! Tiny mesh file encoders for tests: STL (ascii, binary), PLY (ascii, binary), glTF (GLB, data URI).

#![allow(dead_code)]

use solver::mesh::TriMesh;
use std::fmt::Write as _;

pub fn stl_ascii(mesh: &TriMesh) -> Vec<u8> {
    let mut out = String::from("solid test\n");
    for f in 0..mesh.n_faces() {
        let n = mesh.face_normal_scaled(f).normalize_or_zero();
        let _ = writeln!(
            out,
            "  facet normal {:e} {:e} {:e}\n    outer loop",
            n.x, n.y, n.z
        );
        for p in mesh.face_corners(f) {
            let _ = writeln!(
                out,
                "      vertex {:?} {:?} {:?}",
                p.x as f32, p.y as f32, p.z as f32
            );
        }
        out.push_str("    endloop\n  endfacet\n");
    }
    out.push_str("endsolid test\n");
    out.into_bytes()
}

pub fn stl_binary(mesh: &TriMesh) -> Vec<u8> {
    let mut out = b"binary STL written by the solver tests".to_vec();
    out.resize(80, 0);
    out.extend((mesh.n_faces() as u32).to_le_bytes());
    for f in 0..mesh.n_faces() {
        let n = mesh.face_normal_scaled(f).normalize_or_zero();
        for p in std::iter::once(n).chain(mesh.face_corners(f)) {
            for c in p.to_array() {
                out.extend((c as f32).to_le_bytes());
            }
        }
        out.extend([0, 0]);
    }
    out
}

/// An ascii PLY with an extra per-vertex colour and an extra per-face property, both to be skipped.
pub fn ply_ascii(mesh: &TriMesh) -> Vec<u8> {
    let mut out = format!(
        "ply\nformat ascii 1.0\ncomment test\nelement vertex {}\nproperty double x\nproperty double y\nproperty double z\n\
property uchar red\nelement face {}\nproperty list uchar int vertex_indices\nproperty float quality\nend_header\n",
        mesh.n_vertices(),
        mesh.n_faces()
    );
    for p in &mesh.positions {
        let _ = writeln!(out, "{:?} {:?} {:?} 200", p.x, p.y, p.z);
    }
    for f in &mesh.faces {
        let _ = writeln!(out, "3 {} {} {} 0.5", f[0], f[1], f[2]);
    }
    out.into_bytes()
}

/// A binary PLY (either byte order) with double or float coordinates, an extra vertex
/// property and an extra element, all to be skipped.
pub fn ply_binary(mesh: &TriMesh, big_endian: bool, double: bool) -> Vec<u8> {
    let coord = if double { "double" } else { "float" };
    let order = if big_endian {
        "binary_big_endian"
    } else {
        "binary_little_endian"
    };
    let mut out = format!(
        "ply\nformat {order} 1.0\nelement vertex {}\nproperty {coord} x\nproperty short extra\nproperty {coord} y\n\
property {coord} z\nelement face {}\nproperty list uchar uint vertex_indices\nelement material 1\nproperty list int float values\nend_header\n",
        mesh.n_vertices(),
        mesh.n_faces()
    )
    .into_bytes();
    let put = |out: &mut Vec<u8>, bytes: &[u8]| {
        if big_endian {
            out.extend(bytes.iter().rev());
        } else {
            out.extend(bytes);
        }
    };
    for p in &mesh.positions {
        for (k, c) in p.to_array().into_iter().enumerate() {
            if double {
                put(&mut out, &c.to_le_bytes());
            } else {
                put(&mut out, &(c as f32).to_le_bytes());
            }
            if k == 0 {
                put(&mut out, &(-7i16).to_le_bytes());
            }
        }
    }
    for f in &mesh.faces {
        out.push(3);
        for &v in f {
            put(&mut out, &(v as u32).to_le_bytes());
        }
    }
    put(&mut out, &2i32.to_le_bytes());
    put(&mut out, &1.5f32.to_le_bytes());
    put(&mut out, &2.5f32.to_le_bytes());
    out
}

/// The buffer (f32 positions, then u32 indices) and the JSON document for it.
fn gltf_parts(mesh: &TriMesh, uri: Option<String>) -> (Vec<u8>, serde_json::Value) {
    let buffer = gltf_buffer(mesh);
    let positions_bytes = 12 * mesh.n_vertices();
    let (lo, hi) = mesh.bounding_box();
    let mut buffer_json = serde_json::json!({ "byteLength": buffer.len() });
    if let Some(uri) = uri {
        buffer_json["uri"] = serde_json::Value::String(uri);
    }
    let json = serde_json::json!({
        "asset": { "version": "2.0" },
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "mesh": 0 }],
        "meshes": [{ "primitives": [{ "attributes": { "POSITION": 0 }, "indices": 1, "mode": 4 }] }],
        "buffers": [buffer_json],
        "bufferViews": [
            { "buffer": 0, "byteOffset": 0, "byteLength": positions_bytes, "target": 34962 },
            { "buffer": 0, "byteOffset": positions_bytes, "byteLength": 12 * mesh.n_faces(), "target": 34963 }
        ],
        "accessors": [
            { "bufferView": 0, "componentType": 5126, "count": mesh.n_vertices(), "type": "VEC3",
              "min": [lo.x as f32, lo.y as f32, lo.z as f32], "max": [hi.x as f32, hi.y as f32, hi.z as f32] },
            { "bufferView": 1, "componentType": 5125, "count": 3 * mesh.n_faces(), "type": "SCALAR" }
        ]
    });
    (buffer, json)
}

fn gltf_buffer(mesh: &TriMesh) -> Vec<u8> {
    let mut buffer = Vec::new();
    for p in &mesh.positions {
        for c in p.to_array() {
            buffer.extend((c as f32).to_le_bytes());
        }
    }
    for &v in mesh.faces.iter().flatten() {
        buffer.extend((v as u32).to_le_bytes());
    }
    buffer
}

pub fn glb(mesh: &TriMesh) -> Vec<u8> {
    let (mut bin, json) = gltf_parts(mesh, None);
    let mut json = serde_json::to_vec(&json).unwrap_or_default();
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let mut out = b"glTF".to_vec();
    out.extend(2u32.to_le_bytes());
    out.extend((total as u32).to_le_bytes());
    out.extend((json.len() as u32).to_le_bytes());
    out.extend(b"JSON");
    out.extend(&json);
    out.extend((bin.len() as u32).to_le_bytes());
    out.extend(b"BIN\0");
    out.extend(&bin);
    out
}

/// A .gltf with the buffer embedded as a base64 data URI.
pub fn gltf_embedded(mesh: &TriMesh) -> Vec<u8> {
    let uri = format!(
        "data:application/octet-stream;base64,{}",
        base64(&gltf_buffer(mesh))
    );
    serde_json::to_vec(&gltf_parts(mesh, Some(uri)).1).unwrap_or_default()
}

/// A .gltf whose buffer lives in another file.
pub fn gltf_external(mesh: &TriMesh) -> Vec<u8> {
    serde_json::to_vec(&gltf_parts(mesh, Some("mesh.bin".into())).1).unwrap_or_default()
}

fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}
