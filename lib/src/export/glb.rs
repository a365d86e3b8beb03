//! glTF 2.0 binary (.glb) for three.js, Blender and VR viewers: one buffer, a `surface` mesh
//! (POSITION, NORMAL, indices) and a `members` mesh of LINES.
//!
//! The container and its JSON chunk are written by hand with serde_json: the JSON is a dozen
//! small objects, and the glTF crates either read only (`gltf`) or model the whole schema
//! (`gltf-json`), which would add a proc-macro crate for what `json!` says directly.

use std::io::Write;

use serde_json::{Value, json};

use crate::error::{Error, Result};
use crate::export::{check_members, check_mesh, io};
use crate::surface::TriMesh;

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;
const TRIANGLES: u32 = 4;
const LINES: u32 = 1;

/// The binary buffer being laid out, with its views and accessors.
#[derive(Default)]
struct Layout {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Layout {
    /// Appends a view (4-byte aligned) and returns its index.
    fn view(&mut self, bytes: &[u8], target: u32) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        self.views.push(json!({
            "buffer": 0,
            "byteOffset": self.bin.len(),
            "byteLength": bytes.len(),
            "target": target,
        }));
        self.bin.extend_from_slice(bytes);
        self.views.len() - 1
    }

    /// Appends a VEC3 float accessor (with min and max when `bounds`) and returns its index.
    fn vec3(&mut self, data: &[[f32; 3]], bounds: bool) -> usize {
        let bytes: Vec<u8> = data
            .iter()
            .flatten()
            .flat_map(|c| c.to_le_bytes())
            .collect();
        let view = self.view(&bytes, ARRAY_BUFFER);
        let mut a = json!({
            "bufferView": view,
            "componentType": FLOAT,
            "count": data.len(),
            "type": "VEC3",
        });
        if bounds {
            let mut min = [f32::INFINITY; 3];
            let mut max = [f32::NEG_INFINITY; 3];
            for p in data {
                for k in 0..3 {
                    min[k] = min[k].min(p[k]);
                    max[k] = max[k].max(p[k]);
                }
            }
            a["min"] = json!(min);
            a["max"] = json!(max);
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    /// Appends an index accessor and returns its index.
    fn indices(&mut self, data: &[u32]) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|c| c.to_le_bytes()).collect();
        let view = self.view(&bytes, ELEMENT_ARRAY_BUFFER);
        self.accessors.push(json!({
            "bufferView": view,
            "componentType": UNSIGNED_INT,
            "count": data.len(),
            "type": "SCALAR",
            "min": [data.iter().min().copied().unwrap_or(0)],
            "max": [data.iter().max().copied().unwrap_or(0)],
        }));
        self.accessors.len() - 1
    }
}

/// f32 unit vector (normalised again after rounding, as glTF requires unit normals).
fn unit_f32(n: [f64; 3]) -> [f32; 3] {
    let v = n.map(|c| c as f32);
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if l > 0.0 {
        v.map(|c| c / l)
    } else {
        [0.0, 0.0, 1.0]
    }
}

/// Writes a .glb with the surface `mesh` (if any) and the `members` as line strips split into
/// LINES. Data are metres, z up as in meshtwin; the root node `meshtwin` turns z up into
/// glTF's y up (a -90 degree rotation about x), so viewers show the mesh standing upright.
pub fn write_glb(
    mut w: impl Write,
    members: &[Vec<[f64; 3]>],
    mesh: Option<&TriMesh>,
) -> Result<()> {
    check_members(members, "glTF")?;
    for (i, m) in members.iter().enumerate() {
        super::check_single(m, "glTF", |k| format!("member {i} point {k}"))?;
    }
    if let Some(m) = mesh {
        check_mesh(m, "glTF")?;
        super::check_single(&m.positions, "glTF", |k| format!("mesh vertex {k}"))?;
    }
    let mesh = mesh.filter(|m| !m.triangles.is_empty());
    if mesh.is_none() && members.is_empty() {
        return Err(Error::invalid(
            "glTF",
            "nothing to write: no members and no surface",
        ));
    }
    let mut layout = Layout::default();
    let mut meshes = Vec::new();
    let mut nodes = vec![json!({
        "name": "meshtwin",
        "rotation": [-std::f32::consts::FRAC_1_SQRT_2, 0.0, 0.0, std::f32::consts::FRAC_1_SQRT_2],
        "children": [],
    })];
    let mut materials = Vec::new();
    if let Some(m) = mesh {
        let positions: Vec<[f32; 3]> = m.positions.iter().map(|p| p.map(|c| c as f32)).collect();
        let normals: Vec<[f32; 3]> = m.normals.iter().map(|n| unit_f32(*n)).collect();
        let indices: Vec<u32> = m.triangles.iter().flatten().copied().collect();
        let position = layout.vec3(&positions, true);
        let normal = layout.vec3(&normals, false);
        let index = layout.indices(&indices);
        materials.push(json!({
            "name": "surface",
            "doubleSided": true,
            "pbrMetallicRoughness": {
                "baseColorFactor": [0.8, 0.78, 0.72, 1.0],
                "metallicFactor": 0.0,
                "roughnessFactor": 0.8,
            },
        }));
        meshes.push(json!({
            "name": "surface",
            "primitives": [{
                "attributes": {"POSITION": position, "NORMAL": normal},
                "indices": index,
                "material": materials.len() - 1,
                "mode": TRIANGLES,
            }],
        }));
    }
    if !members.is_empty() {
        let positions: Vec<[f32; 3]> = members
            .iter()
            .flatten()
            .map(|p| p.map(|c| c as f32))
            .collect();
        if positions.len() > u32::MAX as usize {
            return Err(Error::invalid(
                "glTF",
                "too many member points for 32-bit indices",
            ));
        }
        let mut indices = Vec::new();
        let mut start = 0u32;
        for m in members {
            for k in 0..m.len() as u32 - 1 {
                indices.extend_from_slice(&[start + k, start + k + 1]);
            }
            start += m.len() as u32;
        }
        let position = layout.vec3(&positions, true);
        let index = layout.indices(&indices);
        materials.push(json!({
            "name": "members",
            "pbrMetallicRoughness": {
                "baseColorFactor": [0.1, 0.25, 0.6, 1.0],
                "metallicFactor": 0.0,
                "roughnessFactor": 1.0,
            },
        }));
        meshes.push(json!({
            "name": "members",
            "primitives": [{
                "attributes": {"POSITION": position},
                "indices": index,
                "material": materials.len() - 1,
                "mode": LINES,
            }],
        }));
    }
    for (k, m) in meshes.iter().enumerate() {
        nodes.push(json!({"name": m["name"], "mesh": k}));
        nodes[0]["children"]
            .as_array_mut()
            .expect("children is an array")
            .push(json!(k + 1));
    }
    while !layout.bin.len().is_multiple_of(4) {
        layout.bin.push(0);
    }
    let doc = json!({
        "asset": {
            "version": "2.0",
            "generator": concat!("meshtwin ", env!("CARGO_PKG_VERSION")),
            "extras": {"units": "metres", "source_up_axis": "z"},
        },
        "scene": 0,
        "scenes": [{"name": "meshtwin", "nodes": [0]}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials,
        "accessors": layout.accessors,
        "bufferViews": layout.views,
        "buffers": [{"byteLength": layout.bin.len()}],
    });
    let mut json_chunk = serde_json::to_vec(&doc).map_err(|source| Error::Json {
        what: "glTF",
        source,
    })?;
    while !json_chunk.len().is_multiple_of(4) {
        json_chunk.push(b' ');
    }
    let total = 12 + 8 + json_chunk.len() + 8 + layout.bin.len();
    let total = u32::try_from(total)
        .map_err(|_| Error::invalid("glTF", format!("{total} bytes exceed the 4 GiB GLB limit")))?;
    let e = || io("glTF");
    w.write_all(b"glTF").map_err(e())?;
    w.write_all(&2u32.to_le_bytes()).map_err(e())?;
    w.write_all(&total.to_le_bytes()).map_err(e())?;
    w.write_all(&(json_chunk.len() as u32).to_le_bytes())
        .map_err(e())?;
    w.write_all(b"JSON").map_err(e())?;
    w.write_all(&json_chunk).map_err(e())?;
    w.write_all(&(layout.bin.len() as u32).to_le_bytes())
        .map_err(e())?;
    w.write_all(b"BIN\0").map_err(e())?;
    w.write_all(&layout.bin).map_err(e())?;
    w.flush().map_err(e())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::tests::sample;

    fn u32_at(b: &[u8], k: usize) -> usize {
        u32::from_le_bytes(b[k..k + 4].try_into().unwrap()) as usize
    }

    #[test]
    fn container_is_aligned_and_consistent() {
        let (members, mesh, _) = sample();
        let mut out = Vec::new();
        write_glb(&mut out, &members, Some(&mesh)).unwrap();
        assert_eq!(&out[0..4], b"glTF");
        assert_eq!(u32_at(&out, 8), out.len());
        let json_len = u32_at(&out, 12);
        assert_eq!(json_len % 4, 0);
        assert_eq!(&out[16..20], b"JSON");
        let doc: Value = serde_json::from_slice(&out[20..20 + json_len]).unwrap();
        let bin_at = 20 + json_len;
        let bin_len = u32_at(&out, bin_at);
        assert_eq!(&out[bin_at + 4..bin_at + 8], b"BIN\0");
        assert_eq!(bin_at + 8 + bin_len, out.len());
        assert_eq!(
            doc["buffers"][0]["byteLength"].as_u64().unwrap() as usize,
            bin_len
        );
        // The surface's indices accessor counts three per triangle; the members' two per segment.
        let surface = &doc["meshes"][0]["primitives"][0];
        let idx = surface["indices"].as_u64().unwrap() as usize;
        assert_eq!(doc["accessors"][idx]["count"], mesh.triangles.len() * 3);
        let lines = &doc["meshes"][1]["primitives"][0];
        assert_eq!(lines["mode"], LINES);
        let idx = lines["indices"].as_u64().unwrap() as usize;
        let segments: usize = members.iter().map(|m| m.len() - 1).sum();
        assert_eq!(doc["accessors"][idx]["count"], segments * 2);
        // Position bounds match the data.
        let pos = surface["attributes"]["POSITION"].as_u64().unwrap() as usize;
        let zmax = mesh
            .positions
            .iter()
            .map(|p| p[2] as f32)
            .fold(f32::MIN, f32::max);
        assert_eq!(
            doc["accessors"][pos]["max"][2].as_f64().unwrap() as f32,
            zmax
        );
        for v in doc["bufferViews"].as_array().unwrap() {
            assert_eq!(v["byteOffset"].as_u64().unwrap() % 4, 0);
        }
    }

    #[test]
    fn coordinates_past_single_precision_are_refused_naming_the_point() {
        let (mut members, mut mesh, _) = sample();
        members[1][2][0] = -4e38;
        let e = write_glb(Vec::new(), &members, Some(&mesh))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("glTF: member 1 point 2") && e.contains("-4e38"),
            "{e}"
        );
        members[1][2][0] = 0.0;
        mesh.positions[0][2] = f64::MAX;
        let e = write_glb(Vec::new(), &members, Some(&mesh))
            .unwrap_err()
            .to_string();
        assert!(e.contains("glTF: mesh vertex 0"), "{e}");
        // The largest single-precision number itself fits.
        mesh.positions[0][2] = f64::from(f32::MAX);
        assert!(write_glb(Vec::new(), &members, Some(&mesh)).is_ok());
    }

    #[test]
    fn members_alone_are_enough_but_nothing_is_an_error() {
        let (members, _, _) = sample();
        let mut out = Vec::new();
        write_glb(&mut out, &members, None).unwrap();
        assert!(out.len() > 100);
        assert!(write_glb(Vec::new(), &[], None).is_err());
    }
}
