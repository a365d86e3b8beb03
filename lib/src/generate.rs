//! Scene generators: planar grids framed by anchors (the paper's wall among them), cylinders,
//! and quad meshes read from OBJ.

use std::io::Read;

use crate::error::{Error, Result};
use crate::module::ModuleParams;
use crate::scene::{Prior, Scene, Sensors};

/// Which sides of a planar grid the rigid frame holds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Sides {
    /// The row of largest y.
    pub top: bool,
    /// The row of y = 0.
    pub bottom: bool,
    /// The column of x = 0.
    pub left: bool,
    /// The column of largest x.
    pub right: bool,
}

impl Sides {
    /// Top and both sides: the paper's wall frame.
    pub const WALL: Sides = Sides {
        top: true,
        bottom: false,
        left: true,
        right: true,
    };
    /// All four sides.
    pub const ALL: Sides = Sides {
        top: true,
        bottom: true,
        left: true,
        right: true,
    };
}

/// A planar grid of T-Modules in the x-y plane (outer side +z).
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// Vertex rows (along y).
    pub rows: usize,
    /// Vertex columns (along x).
    pub cols: usize,
    /// Vertex spacing, metres (the modules' starting length).
    pub spacing: f64,
    /// Sides held by the frame: their vertices are anchors.
    pub anchored: Sides,
    /// Leave out the edges that run along the frame between two anchors (the frame is rigid
    /// there, not made of modules).
    pub frame_edges_are_rigid: bool,
    /// Which bands are sensed.
    pub sensors: Sensors,
    /// Module parameters.
    pub module: ModuleParams,
}

impl Grid {
    /// A grid with the paper's module defaults, outer and inner sensors.
    pub fn new(rows: usize, cols: usize, spacing: f64, anchored: Sides) -> Self {
        Grid {
            rows,
            cols,
            spacing,
            anchored,
            frame_edges_are_rigid: false,
            sensors: Sensors::OuterInner,
            module: ModuleParams::default(),
        }
    }

    /// Index of the vertex in row `i`, column `j`.
    pub fn vertex(&self, i: usize, j: usize) -> usize {
        i * self.cols + j
    }

    /// Builds the scene. Edges are listed row by row: for each vertex in order, its edge to
    /// the right, then its edge upward. Faces are counter-clockwise seen from +z.
    pub fn build(&self) -> Result<Scene> {
        if self.rows < 2 || self.cols < 2 {
            return Err(Error::invalid(
                "grid",
                format!(
                    "needs at least 2 x 2 vertices, got {} x {}",
                    self.rows, self.cols
                ),
            ));
        }
        if !(self.spacing.is_finite() && self.spacing > 0.0) {
            return Err(Error::invalid("grid", "spacing must be a positive number"));
        }
        check_size("grid", self.rows, self.cols)?;
        let (r, c) = (self.rows, self.cols);
        let mut vertices = Vec::with_capacity(r * c);
        for i in 0..r {
            for j in 0..c {
                vertices.push([j as f64 * self.spacing, i as f64 * self.spacing, 0.0]);
            }
        }
        let on = |i: usize, j: usize| -> bool {
            (self.anchored.top && i == r - 1)
                || (self.anchored.bottom && i == 0)
                || (self.anchored.left && j == 0)
                || (self.anchored.right && j == c - 1)
        };
        let anchors: Vec<usize> = (0..r)
            .flat_map(|i| (0..c).map(move |j| (i, j)))
            .filter(|&(i, j)| on(i, j))
            .map(|(i, j)| self.vertex(i, j))
            .collect();
        // A frame edge runs along an anchored side: both ends on that same side.
        let along_frame = |(i0, j0): (usize, usize), (i1, j1): (usize, usize)| -> bool {
            (self.anchored.top && i0 == r - 1 && i1 == r - 1)
                || (self.anchored.bottom && i0 == 0 && i1 == 0)
                || (self.anchored.left && j0 == 0 && j1 == 0)
                || (self.anchored.right && j0 == c - 1 && j1 == c - 1)
        };
        let mut edges = Vec::new();
        for i in 0..r {
            for j in 0..c {
                let here = (i, j);
                for there in [(i, j + 1), (i + 1, j)] {
                    if there.0 >= r || there.1 >= c {
                        continue;
                    }
                    if self.frame_edges_are_rigid && along_frame(here, there) {
                        continue;
                    }
                    edges.push([self.vertex(i, j), self.vertex(there.0, there.1)]);
                }
            }
        }
        let mut faces = Vec::new();
        for i in 0..r - 1 {
            for j in 0..c - 1 {
                faces.push([
                    self.vertex(i, j),
                    self.vertex(i, j + 1),
                    self.vertex(i + 1, j + 1),
                    self.vertex(i + 1, j),
                ]);
            }
        }
        Scene::new(
            vertices,
            Some(&edges),
            &faces,
            anchors,
            self.sensors,
            self.module.clone(),
        )
    }
}

/// The paper's wall: 54 T-Modules in a 7 x 6 vertex grid 30 cm apart, framed on the top and
/// both sides, the frame's own sides rigid (not modules), outer and inner sensors.
///
/// The paper counts 54 T-Modules and 16 anchors; no rectangular grid framed on three sides
/// gives both, and this one (18 anchors) is the one with exactly 54 modules.
pub fn wall() -> Scene {
    let mut grid = Grid::new(7, 6, 0.30, Sides::WALL);
    grid.frame_edges_are_rigid = true;
    let mut scene = grid
        .build()
        .unwrap_or_else(|e| unreachable!("the wall's parameters are valid: {e}"));
    scene.name = Some("wall".into());
    scene.prior = Prior::None;
    scene
}

/// The most vertices a generated grid or cylinder may have: a million, a net of two million
/// T-Modules, two hundred times the largest the bench reconstructs (10 224 modules). A larger
/// request is refused before anything is allocated (a typo of a size would otherwise end the
/// process when memory runs out).
pub const MAX_GENERATED_VERTICES: usize = 1_000_000;

/// Refuses a `rows` x `cols` net of more than [`MAX_GENERATED_VERTICES`].
fn check_size(what: &str, rows: usize, cols: usize) -> Result<()> {
    match rows.checked_mul(cols) {
        Some(n) if n <= MAX_GENERATED_VERTICES => Ok(()),
        _ => Err(Error::invalid(
            what,
            format!(
                "{rows} x {cols} vertices is more than the {MAX_GENERATED_VERTICES} a generated net may have"
            ),
        )),
    }
}

/// A cylinder of `rings` vertex rings of `around` vertices each (periodic around), radius
/// `radius`, rings `height` apart along +z, anchored on the bottom ring; outer side facing
/// away from the axis.
pub fn cylinder(rings: usize, around: usize, radius: f64, height: f64) -> Result<Scene> {
    if rings < 2 || around < 3 {
        return Err(Error::invalid(
            "cylinder",
            format!("needs at least 2 rings of 3 vertices, got {rings} of {around}"),
        ));
    }
    if !(radius > 0.0 && height > 0.0 && radius.is_finite() && height.is_finite()) {
        return Err(Error::invalid(
            "cylinder",
            "radius and height must be positive",
        ));
    }
    check_size("cylinder", rings, around)?;
    let v = |i: usize, j: usize| i * around + (j % around);
    let mut vertices = Vec::with_capacity(rings * around);
    for i in 0..rings {
        for j in 0..around {
            let a = std::f64::consts::TAU * j as f64 / around as f64;
            vertices.push([radius * a.cos(), radius * a.sin(), i as f64 * height]);
        }
    }
    let mut faces = Vec::new();
    for i in 0..rings - 1 {
        for j in 0..around {
            // Counter-clockwise seen from outside: around the ring, then up.
            faces.push([v(i, j), v(i, j + 1), v(i + 1, j + 1), v(i + 1, j)]);
        }
    }
    let anchors = (0..around).map(|j| v(0, j)).collect();
    let mut scene = Scene::new(
        vertices,
        None,
        &faces,
        anchors,
        Sensors::OuterInner,
        ModuleParams::default(),
    )?;
    scene.name = Some("cylinder".into());
    Ok(scene)
}

/// Vertex positions and quad faces.
pub type QuadMesh = (Vec<[f64; 3]>, Vec<[usize; 4]>);

/// Reads the vertices and quad faces of a Wavefront OBJ file (`v` and `f` records; `f` may
/// use `v/vt/vn` forms and negative indices; other records are ignored). Every face must be a
/// quad. A UTF-8 byte-order mark before the first line is skipped; a record whose keyword
/// looks like a damaged `v` or `f` (a byte-order mark or another character outside printable
/// ASCII in it, `v0.5`, `V`) is refused rather than ignored, since skipping a vertex shifts
/// every later index onto the wrong one. Hand-written rather than with an OBJ crate so each
/// error names its line.
pub fn read_obj_quads(mut reader: impl Read) -> Result<QuadMesh> {
    let mut text = String::new();
    reader
        .read_to_string(&mut text)
        .map_err(|source| Error::Io {
            what: "OBJ",
            source,
        })?;
    let mut vertices = Vec::new();
    let mut faces = Vec::new();
    for (n, line) in crate::text::obj_records(crate::text::strip_bom_str(&text)) {
        let at = || format!("OBJ line {}", n + 1);
        let line = line.split('#').next().unwrap_or("").trim();
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => {
                let mut c = [0.0; 3];
                for slot in &mut c {
                    let w = words
                        .next()
                        .ok_or_else(|| Error::invalid(at(), "a vertex needs three coordinates"))?;
                    *slot = w
                        .parse::<f64>()
                        .ok()
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| {
                            Error::invalid(at(), format!("{w:?} is not a finite number"))
                        })?;
                }
                vertices.push(c);
            }
            Some("f") => {
                let idx: Vec<&str> = words.collect();
                if idx.len() != 4 {
                    return Err(Error::invalid(
                        at(),
                        format!("face has {} corners; meshtwin meshes are quads", idx.len()),
                    ));
                }
                let mut q = [0usize; 4];
                for (k, w) in idx.iter().enumerate() {
                    let first = w.split('/').next().unwrap_or("");
                    let i: i64 = first.parse().map_err(|_| {
                        Error::invalid(at(), format!("{w:?} is not a vertex index"))
                    })?;
                    let count = vertices.len() as i64;
                    let resolved = if i > 0 { i - 1 } else { count + i };
                    if i == 0 || resolved < 0 || resolved >= count {
                        return Err(Error::invalid(
                            at(),
                            format!("vertex index {i} is out of range ({count} vertices so far)"),
                        ));
                    }
                    q[k] = resolved as usize;
                }
                faces.push(q);
            }
            Some(keyword) => {
                if let Some(problem) = crate::text::obj_keyword_problem(keyword) {
                    return Err(Error::invalid(at(), problem));
                }
            }
            None => {}
        }
    }
    if faces.is_empty() {
        return Err(Error::invalid("OBJ", "has no faces"));
    }
    Ok((vertices, faces))
}

/// A scene from an OBJ quad mesh, with edges derived from the faces and the given anchors;
/// `scale` is metres per OBJ unit (1 for a file in metres, 0.001 for millimetres), refused
/// unless a positive number.
pub fn obj_scene(
    reader: impl Read,
    scale: f64,
    anchors: Vec<usize>,
    sensors: Sensors,
    module: ModuleParams,
) -> Result<Scene> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(Error::invalid(
            "OBJ scale",
            format!("{scale}: metres per OBJ unit must be a positive number"),
        ));
    }
    let (mut vertices, faces) = read_obj_quads(reader)?;
    vertices.iter_mut().flatten().for_each(|c| *c *= scale);
    Scene::new(vertices, None, &faces, anchors, sensors, module)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wall_has_54_modules_framed_on_three_sides() {
        let w = wall();
        assert_eq!(w.edge_count(), 54);
        assert_eq!(w.anchors.len(), 18);
        assert_eq!(w.topology().faces().len(), 30);
        // Every interior vertex has four modules.
        let interior = (0..w.vertices.len())
            .filter(|&v| w.topology().vertex_edges(v).len() == 4)
            .count();
        assert_eq!(interior, 20);
        // The bottom row is free.
        assert!(!w.is_anchor(2));
        assert!(w.is_anchor(w.vertices.len() - 1));
    }

    #[test]
    fn oversized_nets_are_refused_before_allocating() {
        for (rows, cols) in [(100_000, 100_000), (usize::MAX, 3), (1001, 1000)] {
            let err = Grid::new(rows, cols, 0.3, Sides::default())
                .build()
                .unwrap_err();
            assert!(err.to_string().contains("more than the"), "{err}");
        }
        let err = cylinder(1_000_000, 3, 0.5, 0.3).unwrap_err();
        assert!(err.to_string().contains("more than the"), "{err}");
        assert!(Grid::new(3, 3, 0.3, Sides::default()).build().is_ok());
    }

    #[test]
    fn cylinder_is_closed_around() {
        let s = cylinder(3, 8, 0.5, 0.3).unwrap();
        // 3 rings of 8 around + 2 x 8 verticals.
        assert_eq!(s.edge_count(), 3 * 8 + 2 * 8);
        // Every vertex of the middle ring has four modules.
        for v in 8..16 {
            assert_eq!(s.topology().vertex_edges(v).len(), 4);
        }
        // Normals point away from the axis.
        let n = s.topology().vertex_normal(8, &s.vertices).unwrap();
        assert!(n[0] > 0.9, "{n:?}");
    }

    #[test]
    fn obj_quads_are_read_and_errors_name_the_line() {
        let obj =
            "# a quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1 -1//1\n";
        let (v, f) = read_obj_quads(obj.as_bytes()).unwrap();
        assert_eq!(v.len(), 4);
        assert_eq!(f, vec![[0, 1, 2, 3]]);
        for (text, needle) in [
            ("v 0 0\n", "line 1"),
            (
                "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n",
                "line 4: face has 3 corners",
            ),
            (
                "v 0 0 0\nf 1 2 3 4\n",
                "line 2: vertex index 2 is out of range",
            ),
            ("v 0 nan 0\n", "line 1"),
            ("", "no faces"),
        ] {
            let e = read_obj_quads(text.as_bytes()).unwrap_err().to_string();
            assert!(e.contains(needle), "{text:?}: {e}");
        }
    }

    /// A file saved with a byte-order mark reads as the same file without one. Before, the
    /// first line's `\u{feff}v` was an unknown record: vertex 1 was dropped, `f 1 2 3 4` named
    /// vertices 2 to 5, and an unused fifth vertex became a corner.
    #[test]
    fn a_byte_order_mark_before_the_first_line_is_skipped() {
        let obj = "v 0 0 0\nv 0.3 0 0\nv 0.3 0.3 0\nv 0 0.3 0\nv 9 9 9\nf 1 2 3 4\n";
        let plain = read_obj_quads(obj.as_bytes()).unwrap();
        let marked = read_obj_quads(format!("\u{feff}{obj}").as_bytes()).unwrap();
        assert_eq!(marked, plain);
        assert_eq!(marked.0[0], [0.0, 0.0, 0.0]);
        assert_eq!(marked.1, vec![[0, 1, 2, 3]]);
        // The scene built from it names the unused vertex, as the unmarked file's does.
        let scene = |text: &str| {
            obj_scene(
                text.as_bytes(),
                1.0,
                vec![0, 1],
                Sensors::Outer,
                ModuleParams::default(),
            )
        };
        let e = scene(&format!("\u{feff}{obj}")).unwrap_err().to_string();
        assert!(e.contains("vertex 4 is isolated"), "{e}");
    }

    #[test]
    fn records_that_look_like_a_damaged_vertex_or_face_are_refused_naming_the_line() {
        let quad = "v 0 0 0\nv 0.3 0 0\nv 0.3 0.3 0\nv 0 0.3 0\n";
        for (text, needle) in [
            // Two files joined: the second one's mark is in the middle.
            (
                format!("{quad}f 1 2 3 4\n\u{feff}{quad}f 5 6 7 8\n"),
                "OBJ line 6: the record's keyword \"\\u{feff}v\" holds the character U+FEFF (a byte-order mark",
            ),
            (
                format!("v0 0 0\n{quad}"),
                "OBJ line 1: \"v0\" is not an OBJ keyword: a vertex",
            ),
            (
                format!("{quad}f1 2 3 4\n"),
                "OBJ line 5: \"f1\" is not an OBJ keyword: a face",
            ),
            (
                format!("{quad}F 1 2 3 4\n"),
                "OBJ line 5: \"F\" is not an OBJ keyword",
            ),
        ] {
            let e = read_obj_quads(text.as_bytes()).unwrap_err().to_string();
            assert!(e.contains(needle), "{text:?}: {e}");
        }
        // Unknown records that look like nothing else are ignored, as OBJ says.
        let (v, f) =
            read_obj_quads(format!("vx 1 2 3\nfoo bar\n{quad}f 1 2 3 4\n").as_bytes()).unwrap();
        assert_eq!((v.len(), f.len()), (4, 1));
    }
}
