//! Binary STL of the surface's triangles, through the `stl_io` crate.

use std::io::Write;

use crate::error::{Error, Result};
use crate::export::{check_mesh, io};
use crate::surface::TriMesh;
use crate::surface::vec3::{cross, norm, sub};

/// Writes `mesh` as binary STL (f32, metres, z up). Facet normals are the triangles' own
/// (right-hand rule on the vertex order), as STL readers expect. An empty mesh is an error:
/// STL holds triangles only.
pub fn write_stl(mut w: impl Write, mesh: &TriMesh) -> Result<()> {
    check_mesh(mesh, "STL")?;
    super::check_single(&mesh.positions, "STL", |k| format!("mesh vertex {k}"))?;
    if mesh.triangles.is_empty() {
        return Err(Error::invalid(
            "STL",
            "no triangles: STL holds only a surface, and this net has no faces",
        ));
    }
    let f32s = |p: [f64; 3]| p.map(|c| c as f32);
    let triangles: Vec<stl_io::Triangle> = mesh
        .triangles
        .iter()
        .map(|t| {
            let p = t.map(|k| mesh.positions[k as usize]);
            let n = cross(sub(p[1], p[0]), sub(p[2], p[0]));
            let l = norm(n);
            let n = if l > 0.0 { n.map(|c| c / l) } else { [0.0; 3] };
            stl_io::Triangle {
                normal: stl_io::Normal::new(f32s(n)),
                vertices: p.map(|q| stl_io::Vertex::new(f32s(q))),
            }
        })
        .collect();
    stl_io::write_stl(&mut w, triangles.iter()).map_err(io("STL"))?;
    w.flush().map_err(io("STL"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::tests::sample;

    #[test]
    fn size_and_round_trip() {
        let (_, mesh, _) = sample();
        let mut out = Vec::new();
        write_stl(&mut out, &mesh).unwrap();
        assert_eq!(out.len(), 84 + 50 * mesh.triangles.len());
        let read = stl_io::read_stl(&mut std::io::Cursor::new(&out)).unwrap();
        assert_eq!(read.faces.len(), mesh.triangles.len());
        let p = mesh.positions[mesh.triangles[3][1] as usize];
        let q = read.vertices[read.faces[3].vertices[1]];
        for k in 0..3 {
            assert_eq!(q[k], p[k] as f32);
        }
    }

    /// A vertex past single precision would be written as an infinity: refused, naming it,
    /// with nothing written.
    #[test]
    fn a_coordinate_past_single_precision_is_refused() {
        let (_, mut mesh, _) = sample();
        mesh.positions[5][1] = 1e39;
        let mut out = Vec::new();
        let e = write_stl(&mut out, &mesh).unwrap_err().to_string();
        assert!(
            e.contains("STL: mesh vertex 5") && e.contains("1e39"),
            "{e}"
        );
        assert!(out.is_empty());
    }

    #[test]
    fn empty_mesh_is_refused() {
        assert!(write_stl(Vec::new(), &TriMesh::default()).is_err());
    }
}
