//! Writers of the final form for CAD, 3D tools and VR viewers (OBJ, binary STL, glTF 2.0
//! binary, IGES 5.3) and the snapshot document (`meshtwin/snapshot@1`) that keeps
//! intermediate forms. Every writer writes to a caller-supplied [`std::io::Write`]; the data
//! are in metres.

mod glb;
mod iges;
mod obj;
mod snapshot;
mod stl;

pub use glb::write_glb;
pub use iges::{IgesOptions, LEVEL_MEMBERS, LEVEL_NET, LEVEL_PATCHES, write_iges};
pub use obj::write_obj;
pub use snapshot::{SNAPSHOT_FORMAT, Snapshot, validate_snapshot_name};
pub use stl::write_stl;

use crate::error::Error;

/// Wraps an I/O error of writing format `what`.
fn io(what: &'static str) -> impl FnOnce(std::io::Error) -> Error {
    move |source| Error::Io { what, source }
}

/// Checks that every member polyline has two or more finite points.
fn check_members(members: &[Vec<[f64; 3]>], what: &str) -> crate::Result<()> {
    for (i, m) in members.iter().enumerate() {
        if m.len() < 2 {
            return Err(Error::invalid(
                format!("{what}: member {i}"),
                format!("polyline has {} points, at least 2 needed", m.len()),
            ));
        }
        if let Some(k) = m.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(Error::invalid(
                format!("{what}: member {i} point {k}"),
                "coordinate is not finite",
            ));
        }
    }
    Ok(())
}

/// Checks that a mesh's indices are in range and its numbers finite.
fn check_mesh(mesh: &crate::surface::TriMesh, what: &str) -> crate::Result<()> {
    if mesh.normals.len() != mesh.positions.len() {
        return Err(Error::invalid(
            format!("{what}: mesh"),
            format!(
                "{} normals for {} positions",
                mesh.normals.len(),
                mesh.positions.len()
            ),
        ));
    }
    let n = mesh.positions.len();
    if let Some(t) = mesh
        .triangles
        .iter()
        .position(|t| t.iter().any(|&k| k as usize >= n))
    {
        return Err(Error::invalid(
            format!("{what}: mesh triangle {t}"),
            format!("index out of range (the mesh has {n} vertices)"),
        ));
    }
    if let Some(k) = mesh
        .positions
        .iter()
        .chain(&mesh.normals)
        .position(|p| !p.iter().all(|c| c.is_finite()))
    {
        return Err(Error::invalid(
            format!("{what}: mesh vertex {}", k % n.max(1)),
            "position or normal is not finite",
        ));
    }
    Ok(())
}

/// Checks that every coordinate fits single precision, as STL and glTF store them: past
/// `f32::MAX` (3.4e38 m) a coordinate would be written as an infinity. `kind` names the
/// points ("member 3 point", "mesh vertex") with the index of the first that does not fit.
fn check_single<'a>(
    points: impl IntoIterator<Item = &'a [f64; 3]>,
    what: &str,
    kind: impl Fn(usize) -> String,
) -> crate::Result<()> {
    let max = f64::from(f32::MAX);
    for (k, p) in points.into_iter().enumerate() {
        if let Some(c) = p.iter().find(|c| c.abs() > max) {
            return Err(Error::invalid(
                format!("{what}: {}", kind(k)),
                format!(
                    "coordinate {c:e} m does not fit the format's single precision (at most \
                     {max:e} in magnitude)"
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use crate::surface::tests::grid_net;
    use crate::surface::{Surface, TriMesh};

    /// A small curved 2 x 2 net's members and tessellation.
    pub(crate) fn sample() -> (Vec<Vec<[f64; 3]>>, TriMesh, Surface) {
        let g = grid_net(2, 2, 5);
        let s = Surface::build(&g.net()).unwrap();
        let m = s.tessellate(4).unwrap();
        (g.members.clone(), m, s)
    }
}
