//! Target meshes: triangle meshes as CAD tools export them (OBJ, STL, PLY, glTF binary), read
//! from a [`Read`], welded and checked.
//!
//! ASCII STL goes through `stl_io`. Binary STL, OBJ, PLY and GLB are read by hand: each needs
//! only vertex positions and triangle indices, which is a few dozen lines per format, while the crates
//! that read them in full (tobj, ply-rs, gltf) would more than double the library's
//! dependencies for that. Every reader refuses what it cannot read with an error naming the
//! format, the line or element, and the problem.

use std::collections::{HashMap, HashSet};
use std::io::{Cursor, Read};

use serde_json::Value;

use crate::error::{Error, Result};

/// Which file format a target mesh is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    /// Wavefront OBJ (`v` and `f` records; polygons are split into triangle fans).
    Obj,
    /// STL, ASCII or binary.
    Stl,
    /// PLY, ASCII or binary (either byte order), with `x y z` vertex properties and a face
    /// list property.
    Ply,
    /// glTF 2.0 binary (`.glb`): every triangle primitive of the default scene, with its nodes'
    /// transforms, turned from glTF's y up to meshtwin's z up.
    Glb,
}

impl MeshFormat {
    /// The format a file name's extension names (`obj`, `stl`, `ply`, `glb`; any case).
    pub fn from_extension(name: &str) -> Option<Self> {
        let ext = name.rsplit('.').next()?.to_ascii_lowercase();
        match ext.as_str() {
            "obj" => Some(MeshFormat::Obj),
            "stl" => Some(MeshFormat::Stl),
            "ply" => Some(MeshFormat::Ply),
            "glb" => Some(MeshFormat::Glb),
            _ => None,
        }
    }

    fn name(self) -> &'static str {
        match self {
            MeshFormat::Obj => "OBJ",
            MeshFormat::Stl => "STL",
            MeshFormat::Ply => "PLY",
            MeshFormat::Glb => "glTF binary",
        }
    }
}

/// Vertices closer than this (metres, after scaling) are welded into one.
pub const WELD_TOLERANCE: f64 = 1e-7;

/// Triangles with an area below this many square metres are degenerate.
pub const MIN_TRIANGLE_AREA: f64 = 1e-14;

/// The most samples [`TargetMesh::height_field`] takes (ten million: about 240 MB of
/// positions, far past any designed surface at a millimetre's step over a room).
pub const MAX_HEIGHT_FIELD_VERTICES: usize = 10_000_000;

/// A welded, checked triangle mesh: the shape an inverse solve aims for.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetMesh {
    /// Vertex positions, metres.
    pub positions: Vec<[f64; 3]>,
    /// Triangles as indices into `positions`.
    pub triangles: Vec<[usize; 3]>,
    /// What reading the file left out or mended, one sentence each (primitives of a kind that
    /// holds no surface, triangles of no area or repeated), for the caller to show: the
    /// target is the rest.
    pub notes: Vec<String>,
}

impl TargetMesh {
    /// Reads a mesh in `format`, scales it by `scale` (e.g. 0.001 for millimetres), welds
    /// coincident vertices and checks it (see [`TargetMesh::new`]).
    pub fn read(mut reader: impl Read, format: MeshFormat, scale: f64) -> Result<Self> {
        let what = format!("target ({})", format.name());
        let mut bytes = Vec::new();
        reader
            .read_to_end(&mut bytes)
            .map_err(|e| Error::invalid(&what, format!("cannot read: {e}")))?;
        let mut notes = Vec::new();
        let (positions, triangles) = match format {
            MeshFormat::Obj => read_obj(&bytes)?,
            MeshFormat::Stl => read_stl(&bytes)?,
            MeshFormat::Ply => read_ply(&bytes, &mut notes)?,
            MeshFormat::Glb => read_glb(&bytes, &mut notes)?,
        };
        if !(scale.is_finite() && scale > 0.0) {
            return Err(Error::invalid(
                &what,
                format!("scale {scale} must be a positive finite number"),
            ));
        }
        let positions = positions
            .into_iter()
            .map(|p| [p[0] * scale, p[1] * scale, p[2] * scale])
            .collect();
        let mut mesh = Self::new(positions, triangles).map_err(|e| match e {
            Error::Invalid { what: w, message } => Error::invalid(format!("{what}: {w}"), message),
            other => other,
        })?;
        notes.append(&mut mesh.notes);
        mesh.notes = notes;
        Ok(mesh)
    }

    /// Welds vertices closer than [`WELD_TOLERANCE`] and checks the mesh: finite coordinates,
    /// indices in range, and manifold edges (no edge shared by more than two triangles).
    /// Degenerate triangles (two corners welded into one, or an area below
    /// [`MIN_TRIANGLE_AREA`]) and repeats of a triangle (the same three corners) hold no
    /// surface: they are dropped, and [`TargetMesh::notes`] says how many. At least one
    /// triangle must remain. Unused vertices are dropped.
    pub fn new(positions: Vec<[f64; 3]>, triangles: Vec<[usize; 3]>) -> Result<Self> {
        if triangles.is_empty() {
            return Err(Error::invalid("target", "the mesh has no triangles"));
        }
        for (i, p) in positions.iter().enumerate() {
            if let Some(c) = p.iter().find(|c| !c.is_finite()) {
                return Err(Error::invalid(
                    format!("target vertex {i}"),
                    format!("coordinate {c} is not finite"),
                ));
            }
            if let Some(c) = p.iter().find(|c| c.abs() > crate::scene::MAX_COORDINATE) {
                return Err(Error::invalid(
                    format!("target vertex {i}"),
                    format!(
                        "coordinate {} is beyond {} m (check the units)",
                        crate::module::num(*c),
                        crate::scene::MAX_COORDINATE
                    ),
                ));
            }
        }
        // Weld: identical positions (to the tolerance) become one vertex.
        let mut index: HashMap<[i64; 3], usize> = HashMap::new();
        let mut remap = vec![usize::MAX; positions.len()];
        let mut welded = Vec::new();
        let mut used = vec![false; positions.len()];
        for (t, tri) in triangles.iter().enumerate() {
            for &v in tri {
                if v >= positions.len() {
                    return Err(Error::invalid(
                        format!("target triangle {t}"),
                        format!(
                            "vertex index {v} is out of range (the mesh has {} vertices)",
                            positions.len()
                        ),
                    ));
                }
                used[v] = true;
            }
        }
        for (i, p) in positions.iter().enumerate() {
            if !used[i] {
                continue;
            }
            let key = p.map(|c| (c / WELD_TOLERANCE).round() as i64);
            remap[i] = *index.entry(key).or_insert_with(|| {
                welded.push(*p);
                welded.len() - 1
            });
        }
        let mut tris = Vec::with_capacity(triangles.len());
        let mut edge_use: HashMap<(usize, usize), Vec<usize>> = HashMap::new();
        let mut seen: HashSet<[usize; 3]> = HashSet::new();
        // The first triangle dropped of each kind, by its index in the file, and the counts.
        let (mut coincident, mut flat, mut repeated) =
            ((None, 0usize), (None, 0usize), (None, 0usize));
        let dropped = |kind: &mut (Option<usize>, usize), t: usize| {
            kind.0.get_or_insert(t);
            kind.1 += 1;
        };
        for (t, tri) in triangles.iter().enumerate() {
            let w = tri.map(|v| remap[v]);
            if w[0] == w[1] || w[1] == w[2] || w[0] == w[2] {
                dropped(&mut coincident, t);
                continue;
            }
            let area = 0.5
                * norm(cross(
                    sub(welded[w[1]], welded[w[0]]),
                    sub(welded[w[2]], welded[w[0]]),
                ));
            if area.is_nan() || area < MIN_TRIANGLE_AREA {
                dropped(&mut flat, t);
                continue;
            }
            let mut key = w;
            key.sort_unstable();
            if !seen.insert(key) {
                dropped(&mut repeated, t);
                continue;
            }
            for k in 0..3 {
                let (a, b) = (w[k], w[(k + 1) % 3]);
                edge_use.entry((a.min(b), a.max(b))).or_default().push(t);
            }
            tris.push(w);
        }
        let mut notes = Vec::new();
        for ((first, n), what) in [
            (coincident, "two of whose corners coincide".to_string()),
            (flat, format!("of an area below {MIN_TRIANGLE_AREA:e} m^2")),
            (
                repeated,
                "repeating an earlier triangle's corners".to_string(),
            ),
        ] {
            if let Some(t) = first {
                notes.push(format!(
                    "{n} triangle{} {what} dropped (the first: triangle {t})",
                    if n == 1 { "" } else { "s" }
                ));
            }
        }
        if tris.is_empty() {
            return Err(Error::invalid(
                "target",
                format!(
                    "the mesh has no triangles with a surface ({})",
                    notes.join("; ")
                ),
            ));
        }
        let mut bad: Vec<(&(usize, usize), &Vec<usize>)> =
            edge_use.iter().filter(|(_, ts)| ts.len() > 2).collect();
        if !bad.is_empty() {
            bad.sort();
            let ((a, b), ts) = bad[0];
            return Err(Error::invalid(
                "target",
                format!(
                    "is non-manifold: the edge between vertices {a} and {b} is shared by {} triangles ({ts:?}); {} such edges",
                    ts.len(),
                    bad.len()
                ),
            ));
        }
        Ok(TargetMesh {
            positions: welded,
            triangles: tris,
            notes,
        })
    }

    /// The height field `z = f(x, y)` over `x[0]..x[1]` by `y[0]..y[1]`, sampled at a step of
    /// at most `h` in each direction (both ends included) and cut into two triangles a cell:
    /// a designed surface given as a function rather than a file. Errors: a range that is not
    /// two finite numbers, the first below the second; a step that is not a positive number;
    /// more than [`MAX_HEIGHT_FIELD_VERTICES`] samples; a height that is not finite (named by
    /// its vertex, as [`TargetMesh::new`] names it).
    pub fn height_field(
        f: &dyn Fn(f64, f64) -> f64,
        x: [f64; 2],
        y: [f64; 2],
        h: f64,
    ) -> Result<Self> {
        for (name, r) in [("x", x), ("y", y)] {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] < r[1]) {
                return Err(Error::invalid(
                    "height field",
                    format!("{name} range {r:?} is not two finite numbers, the first the smaller"),
                ));
            }
        }
        if !(h.is_finite() && h > 0.0) {
            return Err(Error::invalid(
                "height field",
                format!("step {h} is not a positive number"),
            ));
        }
        let cells = |r: [f64; 2]| ((r[1] - r[0]) / h).ceil();
        let (cx, cy) = (cells(x), cells(y));
        if (cx + 1.0) * (cy + 1.0) > MAX_HEIGHT_FIELD_VERTICES as f64 {
            return Err(Error::invalid(
                "height field",
                format!(
                    "{} x {} samples at step {h} is more than {MAX_HEIGHT_FIELD_VERTICES}",
                    cx + 1.0,
                    cy + 1.0
                ),
            ));
        }
        let (nx, ny) = (cx as usize, cy as usize);
        let mut positions = Vec::with_capacity((nx + 1) * (ny + 1));
        for i in 0..=ny {
            for j in 0..=nx {
                let (px, py) = (
                    x[0] + (x[1] - x[0]) * j as f64 / nx as f64,
                    y[0] + (y[1] - y[0]) * i as f64 / ny as f64,
                );
                positions.push([px, py, f(px, py)]);
            }
        }
        let mut triangles = Vec::with_capacity(2 * nx * ny);
        for i in 0..ny {
            for j in 0..nx {
                let v = i * (nx + 1) + j;
                triangles.push([v, v + 1, v + nx + 2]);
                triangles.push([v, v + nx + 2, v + nx + 1]);
            }
        }
        Self::new(positions, triangles)
    }

    /// The corner-wise least and greatest coordinates of its vertices, metres.
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        bounds_of(&self.positions)
    }

    /// Total area, square metres.
    pub fn area(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|v| self.positions[v]);
                0.5 * norm(cross(sub(b, a), sub(c, a)))
            })
            .sum()
    }
}

/// The corner-wise least and greatest of `points` (zeros for none).
pub(crate) fn bounds_of(points: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    if points.is_empty() {
        return ([0.0; 3], [0.0; 3]);
    }
    points.iter().fold(
        ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
        |(lo, hi), p| {
            (
                [0, 1, 2].map(|k| lo[k].min(p[k])),
                [0, 1, 2].map(|k| hi[k].max(p[k])),
            )
        },
    )
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub(crate) fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

type Raw = (Vec<[f64; 3]>, Vec<[usize; 3]>);

/// Bytes of a binary STL's header (80) and triangle count (4).
const STL_HEADER: usize = 84;

/// Bytes of one binary STL triangle: normal and three corners (12 `f32`), attribute (2).
const STL_TRIANGLE: usize = 50;

/// Reads an STL file, binary or ASCII. A binary STL is exactly `84 + 50 * count` bytes for the
/// triangle count in its header; a file of that size is read as binary whatever its header
/// says (binary headers may start with "solid" too). Any other file starting with "solid"
/// (after a byte-order mark, if any) is read as ASCII; anything else is refused, naming the
/// count and the sizes.
fn read_stl(bytes: &[u8]) -> Result<Raw> {
    let what = "target (STL)";
    let binary = binary_stl_size_problem(bytes);
    let Some(problem) = binary else {
        return Ok(read_binary_stl(bytes));
    };
    // Only text has a byte-order mark: a binary header's first bytes are anyone's.
    let bytes = crate::text::strip_bom(bytes);
    // Keywords in any case: some exporters write `SOLID`, `FACET`, `VERTEX`.
    let ascii = bytes
        .get(..5)
        .is_some_and(|h| h.eq_ignore_ascii_case(b"solid"))
        && bytes.get(5).is_none_or(|b| b.is_ascii_whitespace());
    if !ascii {
        return Err(Error::invalid(what, problem));
    }
    // An ASCII STL is text. (stl_io reads a file that fails its ASCII probe as binary, as
    // many triangles as its header counts: never hand it one that is not text.)
    if let Err(e) = std::str::from_utf8(bytes) {
        return Err(Error::invalid(
            what,
            format!(
                "starts with \"solid\" but is not ASCII STL (not text: {e}), and not {problem}"
            ),
        ));
    }
    // stl_io's ASCII reader wants "solid " with a space (a bare "solid" line is as valid)
    // and lower-case keywords; numbers read the same in either case (`1E-3`), and the
    // solid's name is not kept.
    let text: std::borrow::Cow<[u8]> =
        if bytes.starts_with(b"solid ") && !bytes.iter().any(|b| b.is_ascii_uppercase()) {
            bytes.into()
        } else {
            [b"solid ".as_slice(), &bytes[5..]]
                .concat()
                .to_ascii_lowercase()
                .into()
        };
    // CAD tools write one solid per object, one after another (stl_io reads the first), and
    // facet normals that the reader does not use (some write `nan`, which stl_io refuses).
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    let solids = ascii_solids(&text);
    for (k, solid) in solids.iter().enumerate() {
        let mesh = stl_io::read_stl(&mut Cursor::new(solid)).map_err(|e| {
            let which = if solids.len() > 1 {
                format!(" (solid {} of {})", k + 1, solids.len())
            } else {
                String::new()
            };
            Error::invalid(
                what,
                format!(
                    "starts with \"solid\" but is not ASCII STL{which} ({e}), and not {problem}"
                ),
            )
        })?;
        let base = positions.len();
        positions.extend(
            mesh.vertices
                .iter()
                .map(|v| [v.0[0] as f64, v.0[1] as f64, v.0[2] as f64]),
        );
        triangles.extend(mesh.faces.iter().map(|f| f.vertices.map(|v| base + v)));
    }
    Ok((positions, triangles))
}

/// An ASCII STL's solids, each from its `solid` line to its `endsolid` line (what follows
/// the last `endsolid`, when not blank, is a solid of its own, for the reader to refuse),
/// each facet's normal written as zeros (the reader takes the corners only). `text` is lower
/// case and starts with `"solid "`.
fn ascii_solids(text: &[u8]) -> Vec<Vec<u8>> {
    let mut solids = Vec::new();
    let mut current: Vec<u8> = Vec::new();
    for line in text.split_inclusive(|&b| b == b'\n') {
        let body = line.trim_ascii_start();
        if body.starts_with(b"facet normal") {
            current.extend_from_slice(b"facet normal 0 0 0\n");
        } else if current.iter().all(u8::is_ascii_whitespace)
            && body.starts_with(b"solid")
            && body.get(5).is_none_or(|b| b.is_ascii_whitespace())
        {
            current.clear();
            current.extend_from_slice(b"solid ");
            current.extend_from_slice(body[5..].trim_ascii_start());
            if !current.ends_with(b"\n") {
                current.push(b'\n');
            }
        } else {
            current.extend_from_slice(line);
        }
        if body.starts_with(b"endsolid") {
            solids.push(std::mem::take(&mut current));
        }
    }
    if !current.iter().all(u8::is_ascii_whitespace) {
        solids.push(current);
    }
    solids
}

/// Why `bytes` is not a binary STL (its size against its header's triangle count), or `None`
/// when it is one.
fn binary_stl_size_problem(bytes: &[u8]) -> Option<String> {
    let size = bytes.len();
    if size < STL_HEADER {
        return Some(if size == 0 {
            "binary STL: the file is empty".to_string()
        } else {
            format!(
                "binary STL: the file has {} bytes, fewer than the {STL_HEADER} of its header and triangle count",
                grouped(size as u64)
            )
        });
    }
    let count = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
    let expected = STL_HEADER as u64 + STL_TRIANGLE as u64 * count;
    if expected == size as u64 {
        return None;
    }
    let body = size - STL_HEADER;
    let fits = if body.is_multiple_of(STL_TRIANGLE) {
        format!(
            " (the size of {} triangles)",
            grouped((body / STL_TRIANGLE) as u64)
        )
    } else {
        format!(
            " ({} triangles and {} bytes more)",
            grouped((body / STL_TRIANGLE) as u64),
            body % STL_TRIANGLE
        )
    };
    Some(format!(
        "binary STL: the header counts {count} triangles ({} bytes) but the file has {} bytes{fits}",
        grouped(expected),
        grouped(size as u64)
    ))
}

/// The triangles of a binary STL whose size matches its count (checked by
/// [`binary_stl_size_problem`]): three corners each, welded later.
fn read_binary_stl(bytes: &[u8]) -> Raw {
    let f = |b: &[u8], k: usize| {
        f32::from_le_bytes([b[4 * k], b[4 * k + 1], b[4 * k + 2], b[4 * k + 3]]) as f64
    };
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    for (t, tri) in bytes[STL_HEADER..].chunks_exact(STL_TRIANGLE).enumerate() {
        // Floats 0-2 are the normal (unused: the corners' order gives it), 3-11 the corners.
        for c in 0..3 {
            positions.push([f(tri, 3 + 3 * c), f(tri, 4 + 3 * c), f(tri, 5 + 3 * c)]);
        }
        triangles.push([3 * t, 3 * t + 1, 3 * t + 2]);
    }
    (positions, triangles)
}

/// `n` with its digits in groups of three from 10 000 up, as the project's documents write
/// numbers ("50 084").
fn grouped(n: u64) -> String {
    let digits = n.to_string();
    if n < 10_000 {
        return digits;
    }
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(' ');
        }
        out.push(c);
    }
    out
}

/// Reads an OBJ file's `v` and `f` records (polygons as triangle fans; `#` starts a comment;
/// other records are ignored). A byte-order mark before the first line is skipped, and a
/// record whose keyword looks like a damaged `v` or `f` is refused (`crate::text`).
fn read_obj(bytes: &[u8]) -> Result<Raw> {
    let text = std::str::from_utf8(crate::text::strip_bom(bytes))
        .map_err(|e| Error::invalid("target (OBJ)", format!("not UTF-8 text: {e}")))?;
    let mut positions: Vec<[f64; 3]> = Vec::new();
    let mut triangles = Vec::new();
    for (n, line) in crate::text::obj_records(text) {
        let what = || format!("target (OBJ) line {}", n + 1);
        let line = line.split('#').next().unwrap_or("");
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => {
                let mut p = [0.0f64; 3];
                for c in &mut p {
                    let w = words
                        .next()
                        .ok_or_else(|| Error::invalid(what(), "a vertex needs x, y and z"))?;
                    *c = w
                        .parse()
                        .map_err(|_| Error::invalid(what(), format!("{w:?} is not a number")))?;
                    // Named here, where the line is known (the mesh's own check names only
                    // the vertex).
                    if !c.is_finite() {
                        return Err(Error::invalid(what(), format!("{w:?} is not finite")));
                    }
                }
                positions.push(p);
            }
            Some("f") => {
                let mut face = Vec::new();
                for w in words {
                    let first = w.split('/').next().unwrap_or("");
                    let i: i64 = first.parse().map_err(|_| {
                        Error::invalid(what(), format!("{w:?} is not a vertex index"))
                    })?;
                    let count = positions.len() as i64;
                    let idx = if i > 0 { i - 1 } else { count + i };
                    if i == 0 || idx < 0 || idx >= count {
                        return Err(Error::invalid(
                            what(),
                            format!("vertex index {i} is out of range ({count} vertices so far)"),
                        ));
                    }
                    face.push(idx as usize);
                }
                if face.len() < 3 {
                    return Err(Error::invalid(what(), "a face needs at least 3 vertices"));
                }
                for k in 1..face.len() - 1 {
                    triangles.push([face[0], face[k], face[k + 1]]);
                }
            }
            Some(keyword) => {
                if let Some(problem) = crate::text::obj_keyword_problem(keyword) {
                    return Err(Error::invalid(what(), problem));
                }
            }
            None => {}
        }
    }
    Ok((positions, triangles))
}

/// A PLY scalar type.
#[derive(Clone, Copy, Debug)]
enum PlyType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl PlyType {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => PlyType::I8,
            "uchar" | "uint8" => PlyType::U8,
            "short" | "int16" => PlyType::I16,
            "ushort" | "uint16" => PlyType::U16,
            "int" | "int32" => PlyType::I32,
            "uint" | "uint32" => PlyType::U32,
            "float" | "float32" => PlyType::F32,
            "double" | "float64" => PlyType::F64,
            _ => return None,
        })
    }

    /// The least and greatest value of an integer type (`None` for the float types).
    fn integer_range(self) -> Option<(f64, f64)> {
        Some(match self {
            PlyType::I8 => (i8::MIN as f64, i8::MAX as f64),
            PlyType::U8 => (0.0, u8::MAX as f64),
            PlyType::I16 => (i16::MIN as f64, i16::MAX as f64),
            PlyType::U16 => (0.0, u16::MAX as f64),
            PlyType::I32 => (i32::MIN as f64, i32::MAX as f64),
            PlyType::U32 => (0.0, u32::MAX as f64),
            PlyType::F32 | PlyType::F64 => return None,
        })
    }

    /// The type's name as a header writes it.
    fn name(self) -> &'static str {
        match self {
            PlyType::I8 => "char",
            PlyType::U8 => "uchar",
            PlyType::I16 => "short",
            PlyType::U16 => "ushort",
            PlyType::I32 => "int",
            PlyType::U32 => "uint",
            PlyType::F32 => "float",
            PlyType::F64 => "double",
        }
    }

    fn size(self) -> usize {
        match self {
            PlyType::I8 | PlyType::U8 => 1,
            PlyType::I16 | PlyType::U16 => 2,
            PlyType::I32 | PlyType::U32 | PlyType::F32 => 4,
            PlyType::F64 => 8,
        }
    }

    fn decode(self, b: &[u8], little: bool) -> f64 {
        macro_rules! num {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                (if little {
                    <$t>::from_le_bytes(a)
                } else {
                    <$t>::from_be_bytes(a)
                }) as f64
            }};
        }
        match self {
            PlyType::I8 => b[0] as i8 as f64,
            PlyType::U8 => b[0] as f64,
            PlyType::I16 => num!(i16, 2),
            PlyType::U16 => num!(u16, 2),
            PlyType::I32 => num!(i32, 4),
            PlyType::U32 => num!(u32, 4),
            PlyType::F32 => num!(f32, 4),
            PlyType::F64 => num!(f64, 8),
        }
    }
}

/// A PLY property: a scalar, or a list (count type, item type).
#[derive(Clone, Debug)]
struct PlyProperty {
    name: String,
    scalar: PlyType,
    list: Option<PlyType>,
}

struct PlyElement {
    name: String,
    count: usize,
    properties: Vec<PlyProperty>,
}

fn read_ply(bytes: &[u8], notes: &mut Vec<String>) -> Result<Raw> {
    let what = "target (PLY)";
    // A byte-order mark before the header's first line (the header is text in every PLY).
    let bytes = crate::text::strip_bom(bytes);
    let end =
        find(bytes, b"end_header").ok_or_else(|| Error::invalid(what, "no end_header line"))?;
    let header = std::str::from_utf8(&bytes[..end])
        .map_err(|_| Error::invalid(what, "the header is not text"))?;
    let mut body = end + "end_header".len();
    while body < bytes.len() && bytes[body] != b'\n' {
        body += 1;
    }
    body += 1;
    let mut lines = header.lines();
    if lines.next().map(str::trim) != Some("ply") {
        return Err(Error::invalid(what, "does not start with \"ply\""));
    }
    let mut format = None;
    let mut elements: Vec<PlyElement> = Vec::new();
    for (n, line) in lines.enumerate() {
        let w: Vec<&str> = line.split_whitespace().collect();
        let bad = |m: &str| Error::invalid(format!("{what} header line {}", n + 2), m.to_string());
        match w.first().copied() {
            Some("format") => format = w.get(1).map(|s| s.to_string()),
            Some("element") => {
                let count = w
                    .get(2)
                    .and_then(|c| c.parse().ok())
                    .ok_or_else(|| bad("an element needs a name and a count"))?;
                elements.push(PlyElement {
                    name: w.get(1).unwrap_or(&"").to_string(),
                    count,
                    properties: Vec::new(),
                });
            }
            Some("property") => {
                let el = elements
                    .last_mut()
                    .ok_or_else(|| bad("a property before any element"))?;
                let prop = if w.get(1) == Some(&"list") {
                    let (Some(c), Some(t), Some(name)) = (
                        w.get(2).and_then(|s| PlyType::parse(s)),
                        w.get(3).and_then(|s| PlyType::parse(s)),
                        w.get(4),
                    ) else {
                        return Err(bad(
                            "a list property needs a count type, an item type and a name",
                        ));
                    };
                    PlyProperty {
                        name: name.to_string(),
                        scalar: t,
                        list: Some(c),
                    }
                } else {
                    let (Some(t), Some(name)) =
                        (w.get(1).and_then(|s| PlyType::parse(s)), w.get(2))
                    else {
                        return Err(bad("a property needs a known type and a name"));
                    };
                    PlyProperty {
                        name: name.to_string(),
                        scalar: t,
                        list: None,
                    }
                };
                el.properties.push(prop);
            }
            _ => {}
        }
    }
    let little = match format.as_deref() {
        Some("ascii") => None,
        Some("binary_little_endian") => Some(true),
        Some("binary_big_endian") => Some(false),
        other => {
            return Err(Error::invalid(
                what,
                format!(
                    "unknown format {other:?} (ascii, binary_little_endian or binary_big_endian)"
                ),
            ));
        }
    };
    // Values of each element's properties, one Vec<f64> per property (lists flattened with
    // their counts kept per item).
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    let mut ascii_tokens = if little.is_none() {
        Some(
            std::str::from_utf8(&bytes[body.min(bytes.len())..])
                .map_err(|_| Error::invalid(what, "the ASCII body is not text"))?
                .split_whitespace(),
        )
    } else {
        None
    };
    let mut at = body;
    let mut next = |t: PlyType, el: &str, i: usize| -> Result<f64> {
        let short = || Error::invalid(format!("{what} {el} {i}"), "the file ends early");
        match (&mut ascii_tokens, little) {
            (Some(tokens), _) => {
                let s = tokens.next().ok_or_else(short)?;
                let v = s.parse::<f64>().map_err(|_| {
                    Error::invalid(format!("{what} {el} {i}"), format!("{s:?} is not a number"))
                })?;
                // Text holds any number; the header's type says which are meant.
                if let Some((lo, hi)) = t.integer_range()
                    && !(v.fract() == 0.0 && (lo..=hi).contains(&v))
                {
                    return Err(Error::invalid(
                        format!("{what} {el} {i}"),
                        format!("{s:?} is not a value of its type, {}", t.name()),
                    ));
                }
                Ok(v)
            }
            (None, Some(le)) => {
                let n = t.size();
                if at + n > bytes.len() {
                    return Err(short());
                }
                let v = t.decode(&bytes[at..], le);
                at += n;
                Ok(v)
            }
            (None, None) => unreachable!("ASCII has tokens"),
        }
    };
    for el in &elements {
        if el.properties.is_empty() {
            // Items of no properties take no bytes: nothing to read, however many.
            if el.count > 0 && (el.name == "vertex" || el.name == "face") {
                return Err(Error::invalid(
                    what,
                    format!("element {} has no properties", el.name),
                ));
            }
            continue;
        }
        let xyz: Vec<Option<usize>> = ["x", "y", "z"]
            .iter()
            .map(|n| {
                el.properties
                    .iter()
                    .position(|p| p.name == *n && p.list.is_none())
            })
            .collect();
        for i in 0..el.count {
            let mut p = [0.0; 3];
            for (k, prop) in el.properties.iter().enumerate() {
                match prop.list {
                    None => {
                        let v = next(prop.scalar, &el.name, i)?;
                        if let Some(c) = xyz.iter().position(|x| *x == Some(k)) {
                            p[c] = v;
                        }
                    }
                    Some(count_type) => {
                        let count = next(count_type, &el.name, i)?;
                        if !(0.0..=1e6).contains(&count) {
                            return Err(Error::invalid(
                                format!("{what} {} {i}", el.name),
                                format!("list length {count} is not plausible"),
                            ));
                        }
                        let mut items = Vec::with_capacity(count as usize);
                        for _ in 0..count as usize {
                            items.push(next(prop.scalar, &el.name, i)?);
                        }
                        if el.name == "face"
                            && (prop.name == "vertex_indices" || prop.name == "vertex_index")
                        {
                            if items.len() < 3 {
                                return Err(Error::invalid(
                                    format!("{what} face {i}"),
                                    "a face needs at least 3 vertices",
                                ));
                            }
                            if let Some(v) = items.iter().find(|v| v.is_nan() || **v < 0.0) {
                                return Err(Error::invalid(
                                    format!("{what} face {i}"),
                                    format!("vertex index {v} is negative"),
                                ));
                            }
                            for k in 1..items.len() - 1 {
                                triangles.push([
                                    items[0] as usize,
                                    items[k] as usize,
                                    items[k + 1] as usize,
                                ]);
                            }
                        }
                    }
                }
            }
            if el.name == "vertex" {
                if xyz.iter().any(|x| x.is_none()) {
                    return Err(Error::invalid(what, "the vertex element lacks x, y or z"));
                }
                positions.push(p);
            }
        }
    }
    // Data beyond what the header declares is a header that undercounts (a writer that
    // appended items without updating it): said, not read.
    let beyond = match &mut ascii_tokens {
        Some(tokens) => tokens.count(),
        None => bytes.len().saturating_sub(at),
    };
    if beyond > 0 {
        notes.push(format!(
            "{beyond} {} after the elements the header declares were left unread (does its \
             header count every vertex and face?)",
            match (little, beyond) {
                (None, 1) => "value",
                (None, _) => "values",
                (Some(_), 1) => "byte",
                (Some(_), _) => "bytes",
            }
        ));
    }
    Ok((positions, triangles))
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// Reads a glTF binary: every triangle primitive (triangles, strips and fans) of the default
/// scene with its nodes' transforms; primitives of points and lines are left out, each kind
/// named in `notes`. Refused, naming what is wrong: a required extension (this reader
/// supports none, so Draco or meshopt compression is refused by name), a buffer outside the
/// file's own binary chunk, and sparse accessors.
fn read_glb(bytes: &[u8], notes: &mut Vec<String>) -> Result<Raw> {
    let what = "target (glTF binary)";
    let u32_at = |o: usize| -> Option<u32> {
        bytes
            .get(o..o + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    if bytes.get(0..4) != Some(b"glTF") {
        return Err(Error::invalid(what, "no glTF magic: not a .glb file"));
    }
    if u32_at(4) != Some(2) {
        return Err(Error::invalid(
            what,
            format!("version {:?}, only 2 is read", u32_at(4)),
        ));
    }
    let mut json = None;
    let mut bin: &[u8] = &[];
    let mut o = 12;
    while o + 8 <= bytes.len() {
        let len = u32_at(o).unwrap_or(0) as usize;
        let kind = u32_at(o + 4).unwrap_or(0);
        let chunk = bytes
            .get(o + 8..o + 8 + len)
            .ok_or_else(|| Error::invalid(what, format!("chunk at byte {o} runs past the end")))?;
        match kind {
            0x4E4F534A => json = Some(chunk),
            0x004E4942 => bin = chunk,
            _ => {}
        }
        o += 8 + len;
    }
    let json = json.ok_or_else(|| Error::invalid(what, "no JSON chunk"))?;
    let doc: Value = serde_json::from_slice(json)
        .map_err(|e| Error::invalid(what, format!("JSON chunk: {e}")))?;
    let arr = |v: &Value, key: &str| -> Vec<Value> {
        v.get(key)
            .and_then(Value::as_array)
            .cloned()
            .unwrap_or_default()
    };
    let required: Vec<&str> = doc
        .get("extensionsRequired")
        .and_then(Value::as_array)
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    if !required.is_empty() {
        return Err(Error::invalid(
            what,
            format!(
                "requires the extension{} {}, which this reader does not support: export the \
                 mesh without it (without Draco or meshopt compression, with plain accessors)",
                if required.len() == 1 { "" } else { "s" },
                required.join(", ")
            ),
        ));
    }
    for (b, buffer) in arr(&doc, "buffers").iter().enumerate() {
        if let Some(uri) = buffer.get("uri").and_then(Value::as_str) {
            let shown: String = uri.chars().take(40).collect();
            return Err(Error::invalid(
                what,
                format!(
                    "buffer {b} is {} ({shown:?}{}): only the .glb's own binary chunk is read; \
                     export a single .glb with its data embedded",
                    if uri.starts_with("data:") {
                        "a data URI"
                    } else {
                        "an external file"
                    },
                    if uri.chars().count() > 40 { "..." } else { "" }
                ),
            ));
        }
    }
    let accessors = arr(&doc, "accessors");
    let views = arr(&doc, "bufferViews");
    let meshes = arr(&doc, "meshes");
    let nodes = arr(&doc, "nodes");
    // Reads accessor `a` as rows of `width` numbers.
    let read_accessor = |a: usize, width: usize| -> Result<Vec<f64>> {
        let bad = |m: String| Error::invalid(format!("{what} accessor {a}"), m);
        let acc = accessors
            .get(a)
            .ok_or_else(|| bad("does not exist".into()))?;
        if acc.get("sparse").is_some() {
            return Err(bad(
                "is sparse, which this reader does not apply: export without sparse accessors"
                    .into(),
            ));
        }
        let count = acc.get("count").and_then(Value::as_u64).unwrap_or(0) as usize;
        let ctype = acc
            .get("componentType")
            .and_then(Value::as_u64)
            .unwrap_or(0);
        let (size, decode): (usize, fn(&[u8]) -> f64) = match ctype {
            5126 => (4, |b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64),
            5125 => (4, |b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64),
            5123 => (2, |b| u16::from_le_bytes([b[0], b[1]]) as f64),
            5121 => (1, |b| b[0] as f64),
            _ => return Err(bad(format!("component type {ctype} is not read"))),
        };
        let view_index = acc
            .get("bufferView")
            .and_then(Value::as_u64)
            .ok_or_else(|| bad("has no bufferView (sparse accessors are not read)".into()))?
            as usize;
        let view = views
            .get(view_index)
            .ok_or_else(|| bad(format!("buffer view {view_index} does not exist")))?;
        if view.get("buffer").and_then(Value::as_u64).unwrap_or(0) != 0 {
            return Err(bad("refers to an external buffer".into()));
        }
        let start = (view.get("byteOffset").and_then(Value::as_u64).unwrap_or(0) as usize)
            .checked_add(acc.get("byteOffset").and_then(Value::as_u64).unwrap_or(0) as usize)
            .ok_or_else(|| bad("its byte offset is out of range".into()))?;
        let stride = view
            .get("byteStride")
            .and_then(Value::as_u64)
            .map(|s| s as usize)
            .unwrap_or(size * width);
        // The accessor's last byte must lie inside the binary chunk (checked before anything
        // is allocated: the counts are the file's word).
        let end = count.checked_sub(1).map_or(Some(0), |last| {
            last.checked_mul(stride)
                .and_then(|o| o.checked_add(start))
                .and_then(|o| o.checked_add(width * size))
        });
        match end {
            Some(end) if end <= bin.len() => {}
            _ => {
                return Err(bad(format!(
                    "{count} items of {width} x {size} bytes from byte {start} (stride {stride}) read past the binary chunk of {} bytes",
                    bin.len()
                )));
            }
        }
        let mut out = Vec::with_capacity(count * width);
        for i in 0..count {
            for c in 0..width {
                let at = start + i * stride + c * size;
                let b = bin
                    .get(at..at + size)
                    .ok_or_else(|| bad("reads past the binary chunk".into()))?;
                out.push(decode(b));
            }
        }
        Ok(out)
    };
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    // Primitives left out, by mode: how many, and the first (mesh, primitive).
    let mut skipped: std::collections::BTreeMap<u64, (usize, (usize, usize))> = Default::default();
    let mut add_mesh = |m: usize, matrix: &[f64; 16]| -> Result<()> {
        let mesh = meshes
            .get(m)
            .ok_or_else(|| Error::invalid(what, format!("mesh {m} does not exist")))?;
        for (k, prim) in arr(mesh, "primitives").iter().enumerate() {
            let mode = prim.get("mode").and_then(Value::as_u64).unwrap_or(4);
            if !(4..=6).contains(&mode) {
                skipped.entry(mode).or_insert((0, (m, k))).0 += 1;
                continue;
            }
            let pos = prim
                .get("attributes")
                .and_then(|a| a.get("POSITION"))
                .and_then(Value::as_u64)
                .ok_or_else(|| {
                    Error::invalid(format!("{what} mesh {m} primitive {k}"), "has no POSITION")
                })? as usize;
            let p = read_accessor(pos, 3)?;
            let base = positions.len();
            let n = p.len() / 3;
            for i in 0..n {
                let q = [p[3 * i], p[3 * i + 1], p[3 * i + 2]];
                // glTF is y up; meshtwin z up.
                let [x, y, z] = transform(matrix, q);
                positions.push([x, -z, y]);
            }
            let idx: Vec<usize> = match prim.get("indices").and_then(Value::as_u64) {
                Some(a) => read_accessor(a as usize, 1)?
                    .into_iter()
                    .map(|v| v as usize)
                    .collect(),
                None => (0..n).collect(),
            };
            if let Some(v) = idx.iter().find(|&&v| v >= n) {
                return Err(Error::invalid(
                    format!("{what} mesh {m} primitive {k}"),
                    format!("index {v} is out of range ({n} vertices)"),
                ));
            }
            let corners = idx.len().saturating_sub(2);
            match mode {
                4 => triangles.extend(
                    idx.chunks_exact(3)
                        .map(|t| [base + t[0], base + t[1], base + t[2]]),
                ),
                // A strip: each triangle from the next index and the two before it, every
                // second one turned back so that all keep the strip's winding.
                5 => triangles.extend((0..corners).map(|i| {
                    let t = if i % 2 == 0 {
                        [idx[i], idx[i + 1], idx[i + 2]]
                    } else {
                        [idx[i + 1], idx[i], idx[i + 2]]
                    };
                    t.map(|v| base + v)
                })),
                // A fan: each triangle from the first index and two that follow each other.
                _ => triangles.extend(
                    (0..corners).map(|i| [idx[0], idx[i + 1], idx[i + 2]].map(|v| base + v)),
                ),
            }
        }
        Ok(())
    };
    // Walk the default scene's node trees, composing transforms; without nodes, every mesh
    // untransformed.
    let roots: Vec<usize> = {
        let scenes = arr(&doc, "scenes");
        let s = doc.get("scene").and_then(Value::as_u64).unwrap_or(0) as usize;
        scenes
            .get(s)
            .map(|sc| {
                arr(sc, "nodes")
                    .iter()
                    .filter_map(Value::as_u64)
                    .map(|n| n as usize)
                    .collect()
            })
            .unwrap_or_default()
    };
    if roots.is_empty() {
        for m in 0..meshes.len() {
            add_mesh(m, &IDENTITY)?;
        }
    } else {
        let mut stack: Vec<(usize, [f64; 16], usize)> =
            roots.iter().map(|&n| (n, IDENTITY, 0)).collect();
        // glTF's node trees are disjoint: a node reached twice (a shared child, a root listed
        // twice) is refused rather than walked again, which would let a small file ask for an
        // exponential walk.
        let mut seen = vec![false; nodes.len()];
        while let Some((n, parent, depth)) = stack.pop() {
            if let Some(s) = seen.get_mut(n) {
                if *s {
                    return Err(Error::invalid(
                        what,
                        format!("node {n} is reached twice (glTF node trees do not share nodes)"),
                    ));
                }
                *s = true;
            }
            if depth > 64 {
                return Err(Error::invalid(
                    what,
                    "node hierarchy is deeper than 64 (a cycle?)",
                ));
            }
            let node = nodes
                .get(n)
                .ok_or_else(|| Error::invalid(what, format!("node {n} does not exist")))?;
            let m = mul(&parent, &node_matrix(node));
            if let Some(mesh) = node.get("mesh").and_then(Value::as_u64) {
                add_mesh(mesh as usize, &m)?;
            }
            for c in arr(node, "children").iter().filter_map(Value::as_u64) {
                stack.push((c as usize, m, depth + 1));
            }
        }
    }
    for (mode, (count, (m, k))) in skipped {
        let kind = match mode {
            0 => "points",
            1 => "lines",
            2 => "line loops",
            3 => "line strips",
            _ => "an unknown mode",
        };
        notes.push(format!(
            "{count} primitive{} of {kind} (mode {mode}) left out: they hold no surface (the \
             first: mesh {m} primitive {k})",
            if count == 1 { "" } else { "s" }
        ));
    }
    Ok((positions, triangles))
}

const IDENTITY: [f64; 16] = [
    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
];

/// A node's local transform, column-major (glTF's `matrix`, or T * R * S).
fn node_matrix(node: &Value) -> [f64; 16] {
    let nums = |key: &str| -> Option<Vec<f64>> {
        node.get(key)?
            .as_array()?
            .iter()
            .map(Value::as_f64)
            .collect()
    };
    if let Some(m) = nums("matrix").filter(|m| m.len() == 16) {
        let mut out = [0.0; 16];
        out.copy_from_slice(&m);
        return out;
    }
    let t = nums("translation")
        .filter(|v| v.len() == 3)
        .unwrap_or(vec![0.0; 3]);
    let r = nums("rotation")
        .filter(|v| v.len() == 4)
        .unwrap_or(vec![0.0, 0.0, 0.0, 1.0]);
    let s = nums("scale")
        .filter(|v| v.len() == 3)
        .unwrap_or(vec![1.0; 3]);
    let (x, y, z, w) = (r[0], r[1], r[2], r[3]);
    let rot = [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y + z * w),
        2.0 * (x * z - y * w),
        2.0 * (x * y - z * w),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z + x * w),
        2.0 * (x * z + y * w),
        2.0 * (y * z - x * w),
        1.0 - 2.0 * (x * x + y * y),
    ];
    let mut m = IDENTITY;
    for col in 0..3 {
        for row in 0..3 {
            m[4 * col + row] = rot[3 * col + row] * s[col];
        }
    }
    m[12] = t[0];
    m[13] = t[1];
    m[14] = t[2];
    m
}

fn mul(a: &[f64; 16], b: &[f64; 16]) -> [f64; 16] {
    let mut out = [0.0; 16];
    for col in 0..4 {
        for row in 0..4 {
            out[4 * col + row] = (0..4).map(|k| a[4 * k + row] * b[4 * col + k]).sum();
        }
    }
    out
}

fn transform(m: &[f64; 16], p: [f64; 3]) -> [f64; 3] {
    let mut out = [0.0; 3];
    for row in 0..3 {
        out[row] = m[row] * p[0] + m[4 + row] * p[1] + m[8 + row] * p[2] + m[12 + row];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const SQUARE_OBJ: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";

    #[test]
    fn reads_obj_and_ply_alike() {
        let obj = TargetMesh::read(SQUARE_OBJ.as_bytes(), MeshFormat::Obj, 1.0).unwrap();
        assert_eq!(obj.triangles.len(), 2);
        assert!((obj.area() - 1.0).abs() < 1e-12);
        let ply = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
        let ply = TargetMesh::read(ply.as_bytes(), MeshFormat::Ply, 1000.0).unwrap();
        assert!((ply.area() - 1e6).abs() < 1e-3);
        // Binary little-endian PLY of the same square.
        let mut bin = b"ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty double x\nproperty double y\nproperty double z\nelement face 2\nproperty list uchar uint vertex_indices\nend_header\n".to_vec();
        for p in [
            [0.0f64, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ] {
            for c in p {
                bin.extend_from_slice(&c.to_le_bytes());
            }
        }
        for t in [[0u32, 1, 2], [0, 2, 3]] {
            bin.push(3);
            for v in t {
                bin.extend_from_slice(&v.to_le_bytes());
            }
        }
        let b = TargetMesh::read(bin.as_slice(), MeshFormat::Ply, 1.0).unwrap();
        assert_eq!(b.positions, obj.positions);
        assert_eq!(b.triangles.len(), 2);
    }

    #[test]
    fn bad_meshes_are_named() {
        let cases: &[(&str, &str)] = &[
            ("v 0 0 0\n", "no triangles"),
            (
                "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n",
                "no triangles with a surface",
            ),
            ("v 0 0 0\nv 1 0 0\nv 0 0 0\nf 1 2 3\n", "coincide"),
            (
                "v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
                "line 1: \"nan\" is not finite",
            ),
            ("v 0 0 0\nv 1 0 0\nf 1 2 3\n", "line 3"),
            ("v 0 0 x\n", "line 1"),
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 -1 0\nv 0 0 1\nf 1 2 3\nf 2 1 4\nf 1 2 5\n",
                "non-manifold",
            ),
        ];
        for (text, needle) in cases {
            let err = TargetMesh::read(text.as_bytes(), MeshFormat::Obj, 1.0)
                .unwrap_err()
                .to_string();
            assert!(err.contains(needle), "{text:?}: {err}");
        }
        let err = TargetMesh::read(&b"garbage"[..], MeshFormat::Glb, 1.0)
            .unwrap_err()
            .to_string();
        assert!(err.contains("magic"), "{err}");
        let err = TargetMesh::read(&b"ply\nformat ascii 1.0\n"[..], MeshFormat::Ply, 1.0)
            .unwrap_err()
            .to_string();
        assert!(err.contains("end_header"), "{err}");
        assert!(TargetMesh::read(&b"solid x\nfacet"[..], MeshFormat::Stl, 1.0).is_err());
    }

    /// A GLB of `json` and a binary chunk of `bin` bytes.
    fn glb(json: &str, bin: &[u8]) -> Vec<u8> {
        let mut j = json.as_bytes().to_vec();
        while !j.len().is_multiple_of(4) {
            j.push(b' ');
        }
        let mut b = bin.to_vec();
        while !b.len().is_multiple_of(4) {
            b.push(0);
        }
        let total = 12 + 8 + j.len() + 8 + b.len();
        let mut out = b"glTF".to_vec();
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&(total as u32).to_le_bytes());
        out.extend_from_slice(&(j.len() as u32).to_le_bytes());
        out.extend_from_slice(b"JSON");
        out.extend_from_slice(&j);
        out.extend_from_slice(&(b.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&b);
        out
    }

    /// A GLB of `vertices` (f32 positions, y up) and one primitive of `mode` over `indices`
    /// (u16), with `extra` JSON members added to the document and to the positions' accessor.
    fn glb_primitive(
        vertices: &[[f32; 3]],
        indices: &[u16],
        mode: u32,
        document_extra: &str,
        accessor_extra: &str,
    ) -> Vec<u8> {
        let mut bin = Vec::new();
        for c in vertices.iter().flatten() {
            bin.extend_from_slice(&c.to_le_bytes());
        }
        let positions = bin.len();
        for i in indices {
            bin.extend_from_slice(&i.to_le_bytes());
        }
        let doc = format!(
            r#"{{"asset":{{"version":"2.0"}}{document_extra},"buffers":[{{"byteLength":{}}}],
            "bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":{positions}}},
                           {{"buffer":0,"byteOffset":{positions},"byteLength":{}}}],
            "accessors":[{{"bufferView":0,"componentType":5126,"count":{},"type":"VEC3"{accessor_extra}}},
                         {{"bufferView":1,"componentType":5123,"count":{},"type":"SCALAR"}}],
            "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1,"mode":{mode}}}]}}]}}"#,
            bin.len(),
            2 * indices.len(),
            vertices.len(),
            indices.len()
        );
        glb(&doc, &bin)
    }

    #[test]
    fn strips_and_fans_are_triangles_and_lines_are_not() {
        // Four corners of a unit square in glTF's x-z plane (y up).
        let square = [
            [0.0f32, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 0.0, -1.0],
            [1.0, 0.0, -1.0],
        ];
        let area = |m: &TargetMesh| m.area();
        // A strip of two triangles over the square, and a fan of two over it (0 1 3 2).
        for (mode, indices) in [(5, vec![0u16, 1, 2, 3]), (6, vec![0u16, 1, 3, 2])] {
            let m = TargetMesh::read(
                glb_primitive(&square, &indices, mode, "", "").as_slice(),
                MeshFormat::Glb,
                1.0,
            )
            .unwrap();
            assert_eq!(m.triangles.len(), 2, "mode {mode}");
            assert!((area(&m) - 1.0).abs() < 1e-12, "mode {mode}: {}", area(&m));
            // Every triangle keeps the winding of the first: their normals agree.
            let normal = |t: &[usize; 3]| {
                let [a, b, c] = t.map(|v| m.positions[v]);
                cross(sub(b, a), sub(c, a))
            };
            let n0 = normal(&m.triangles[0]);
            assert!(
                m.triangles.iter().all(|t| dot(normal(t), n0) > 0.0),
                "mode {mode}"
            );
            assert!(m.notes.is_empty());
        }
        // Lines hold no surface: a file of lines alone has no triangles.
        let err = TargetMesh::read(
            glb_primitive(&square, &[0, 1, 1, 3], 1, "", "").as_slice(),
            MeshFormat::Glb,
            1.0,
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("no triangles"), "{err}");
    }

    #[test]
    fn what_the_reader_does_not_support_is_named() {
        let tri = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]];
        let cases = [
            (
                r#","extensionsRequired":["KHR_draco_mesh_compression"],"extensionsUsed":["KHR_draco_mesh_compression"]"#,
                "",
                "KHR_draco_mesh_compression",
            ),
            ("", r#","sparse":{"count":1}"#, "is sparse"),
        ];
        for (document, accessor, needle) in cases {
            let err = TargetMesh::read(
                glb_primitive(&tri, &[0, 1, 2], 4, document, accessor).as_slice(),
                MeshFormat::Glb,
                1.0,
            )
            .unwrap_err()
            .to_string();
            assert!(err.contains(needle), "{err}");
        }
        // A buffer in another file, or in a data URI.
        for (uri, needle) in [
            ("mesh.bin", "an external file"),
            ("data:application/octet-stream;base64,AAAA", "a data URI"),
        ] {
            let json = format!(
                r#"{{"asset":{{"version":"2.0"}},"buffers":[{{"byteLength":36,"uri":"{uri}"}}],
                "bufferViews":[{{"buffer":0,"byteLength":36}}],
                "accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3"}}],
                "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}}}}]}}]}}"#
            );
            let err = TargetMesh::read(glb(&json, &[]).as_slice(), MeshFormat::Glb, 1.0)
                .unwrap_err()
                .to_string();
            assert!(err.contains(needle) && err.contains("buffer 0"), "{err}");
        }
    }

    #[test]
    fn every_solid_of_an_ascii_stl_is_read_whatever_its_normals() {
        let facet = |z: f64, normal: &str| {
            format!(
                "facet normal {normal}\nouter loop\nvertex 0 0 {z}\nvertex 1 0 {z}\nvertex 0 1 {z}\nendloop\nendfacet\n"
            )
        };
        let text = format!(
            "solid first\n{}{}endsolid first\nsolid\n{}endsolid\n\n",
            facet(0.0, "0 0 1"),
            facet(1.0, "-nan -nan -nan"),
            facet(2.0, "nan 0 0")
        );
        let m = TargetMesh::read(text.as_bytes(), MeshFormat::Stl, 1.0).unwrap();
        assert_eq!(m.triangles.len(), 3);
        let (lo, hi) = m.bounds();
        assert_eq!((lo[2], hi[2]), (0.0, 2.0));
        // Text after the last solid that is no solid is refused, naming which.
        let junk = format!("{text}this is not a solid\n");
        let err = TargetMesh::read(junk.as_bytes(), MeshFormat::Stl, 1.0)
            .unwrap_err()
            .to_string();
        assert!(err.contains("solid 3 of 3"), "{err}");
    }

    #[test]
    fn ply_values_are_held_to_their_types_and_undeclared_data_is_said() {
        let header = |faces: usize| {
            format!(
                "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n\
                 property float z\nelement face {faces}\nproperty list uchar int vertex_indices\n\
                 end_header\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n"
            )
        };
        let ok = format!("{}3 0 1 2\n", header(1));
        let m = TargetMesh::read(ok.as_bytes(), MeshFormat::Ply, 1.0).unwrap();
        assert!(m.notes.is_empty(), "{:?}", m.notes);
        for (body, needle) in [
            ("259 0 1 2\n", "uchar"),
            ("3 0 1.5 2\n", "int"),
            ("3 0 1 -2\n", "negative"),
        ] {
            let err = TargetMesh::read(
                format!("{}{body}", header(1)).as_bytes(),
                MeshFormat::Ply,
                1.0,
            )
            .unwrap_err()
            .to_string();
            assert!(err.contains(needle), "{body:?}: {err}");
        }
        // A second face the header does not count: read without it, and said.
        let more = format!("{}3 0 1 2\n3 1 3 2\n", header(1));
        let m = TargetMesh::read(more.as_bytes(), MeshFormat::Ply, 1.0).unwrap();
        assert_eq!(m.triangles.len(), 1);
        assert!(
            m.notes
                .iter()
                .any(|n| n.starts_with("4 values after the elements")),
            "{:?}",
            m.notes
        );
    }

    #[test]
    fn triangles_with_no_surface_are_dropped_and_said() {
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nv 2 0 0\n\
                    f 1 2 3\nf 2 4 3\nf 3 2 1\nf 1 2 5\nf 1 1 2\n";
        let m = TargetMesh::read(text.as_bytes(), MeshFormat::Obj, 1.0).unwrap();
        assert_eq!(m.triangles.len(), 2);
        let notes = m.notes.join("\n");
        assert!(notes.contains("1 triangle repeating"), "{notes}");
        assert!(notes.contains("1 triangle of an area below"), "{notes}");
        assert!(
            notes.contains("1 triangle two of whose corners coincide"),
            "{notes}"
        );
    }

    #[test]
    fn crafted_counts_and_node_graphs_are_refused_quickly() {
        // One triangle: three positions (f32) and three u16 indices.
        let mut bin = Vec::new();
        for c in [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] {
            bin.extend_from_slice(&c.to_le_bytes());
        }
        for i in [0u16, 1, 2] {
            bin.extend_from_slice(&i.to_le_bytes());
        }
        let doc = |count: &str, offset: &str, nodes: &str| {
            format!(
                r#"{{"asset":{{"version":"2.0"}},"buffers":[{{"byteLength":44}}],
                "bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":36}},{{"buffer":0,"byteOffset":36,"byteLength":6}}],
                "accessors":[{{"bufferView":0,"componentType":5126,"count":{count},"type":"VEC3","byteOffset":{offset}}},
                             {{"bufferView":1,"componentType":5123,"count":3,"type":"SCALAR"}}],
                "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}]}}],
                "nodes":{nodes},"scenes":[{{"nodes":[0]}}],"scene":0}}"#
            )
        };
        let one = r#"[{"mesh":0}]"#;
        let ok = TargetMesh::read(
            glb(&doc("3", "0", one), &bin).as_slice(),
            MeshFormat::Glb,
            1.0,
        );
        assert_eq!(ok.unwrap().triangles.len(), 1);
        for (count, offset) in [
            ("2305843009213693952", "0"),
            ("18446744073709551615", "0"),
            ("3", "18446744073709551615"),
        ] {
            let err = TargetMesh::read(
                glb(&doc(count, offset, one), &bin).as_slice(),
                MeshFormat::Glb,
                1.0,
            )
            .unwrap_err()
            .to_string();
            assert!(err.contains("accessor 0"), "{count} / {offset}: {err}");
        }
        // Forty nodes each listing the next four times: 4^40 paths if walked as a tree.
        let mut nodes: Vec<String> = (0..40)
            .map(|i| format!(r#"{{"children":[{0},{0},{0},{0}]}}"#, i + 1))
            .collect();
        nodes.push(r#"{"mesh":0}"#.into());
        let dag = format!("[{}]", nodes.join(","));
        let err = TargetMesh::read(
            glb(&doc("3", "0", &dag), &bin).as_slice(),
            MeshFormat::Glb,
            1.0,
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("reached twice"), "{err}");
        // A PLY element of no properties and a count near 2^64 takes no bytes to skip.
        let ply = "ply\nformat ascii 1.0\nelement junk 18446744073709551615\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
        let m = TargetMesh::read(ply.as_bytes(), MeshFormat::Ply, 1.0).unwrap();
        assert_eq!(m.triangles.len(), 1);
    }

    /// A binary STL of `triangles` (each three corners) whose header counts `count`.
    fn binary_stl(header: &[u8], count: u32, triangles: &[[[f32; 3]; 3]]) -> Vec<u8> {
        let mut b = vec![b' '; 80];
        b[..header.len()].copy_from_slice(header);
        b.extend_from_slice(&count.to_le_bytes());
        for t in triangles {
            b.extend_from_slice(&[0u8; 12]);
            for c in t.iter().flatten() {
                b.extend_from_slice(&c.to_le_bytes());
            }
            b.extend_from_slice(&[0u8; 2]);
        }
        b
    }

    /// The unit square as two triangles, and a third beside it.
    const STL_TRIANGLES: [[[f32; 3]; 3]; 3] = [
        [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]],
        [[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
        [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 1.0, 0.0]],
    ];

    fn stl_error(bytes: &[u8]) -> String {
        TargetMesh::read(bytes, MeshFormat::Stl, 1.0)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn binary_stl_is_read_whole_or_refused_naming_count_and_size() {
        // Valid, including a header that starts with "solid" as some exporters write.
        for header in [&b"meshtwin"[..], b"solid exported by a CAD tool"] {
            let m = TargetMesh::read(
                binary_stl(header, 3, &STL_TRIANGLES).as_slice(),
                MeshFormat::Stl,
                1.0,
            )
            .unwrap();
            assert_eq!(m.triangles.len(), 3, "{header:?}");
            assert!((m.area() - 1.5).abs() < 1e-12);
        }
        // The count too small: the last triangle would be dropped (also where the header
        // starts with "solid", which once went to stl_io's binary fallback).
        for header in [&b"x"[..], b"solid x"] {
            let err = stl_error(&binary_stl(header, 2, &STL_TRIANGLES));
            assert!(
                err.contains("the header counts 2 triangles (184 bytes) but the file has 234 bytes (the size of 3 triangles)"),
                "{err}"
            );
        }
        // The count too large, and with a "solid" header (not ASCII either).
        let err = stl_error(&binary_stl(b"solid x", 1000, &STL_TRIANGLES));
        assert!(
            err.contains(
                "the header counts 1000 triangles (50 084 bytes) but the file has 234 bytes"
            ),
            "{err}"
        );
        assert!(err.contains("not ASCII STL"), "{err}");
        // Truncated in the middle of a triangle.
        let mut cut = binary_stl(b"x", 3, &STL_TRIANGLES);
        cut.truncate(cut.len() - 7);
        let err = stl_error(&cut);
        assert!(
            err.contains("the header counts 3 triangles (234 bytes) but the file has 227 bytes (2 triangles and 43 bytes more)"),
            "{err}"
        );
        // Empty, shorter than a header, random bytes.
        assert!(stl_error(b"").contains("binary STL: the file is empty"));
        let err = stl_error(&[7u8; 40]);
        assert!(err.contains("has 40 bytes, fewer than the 84"), "{err}");
        let mut state = 12345u32;
        let garbage: Vec<u8> = (0..1000)
            .map(|_| {
                state = state.wrapping_mul(1_103_515_245).wrapping_add(12345);
                (state >> 16) as u8
            })
            .collect();
        let err = stl_error(&garbage);
        assert!(
            err.starts_with("target (STL): binary STL: the header counts")
                && err.contains("but the file has 1000 bytes"),
            "{err}"
        );
    }

    #[test]
    fn ascii_stl_is_still_read() {
        let facet = |t: &[[f32; 3]; 3]| {
            let mut s = "facet normal 0 0 1\nouter loop\n".to_string();
            for c in t {
                s += &format!("vertex {} {} {}\n", c[0], c[1], c[2]);
            }
            s + "endloop\nendfacet\n"
        };
        let body: String = STL_TRIANGLES.iter().map(facet).collect();
        for head in [
            "solid square\n",
            "solid\n",
            "\u{feff}solid square\n",
            "\u{feff}solid\n",
        ] {
            let text = format!("{head}{body}endsolid square\n");
            let m = TargetMesh::read(text.as_bytes(), MeshFormat::Stl, 1.0).unwrap();
            assert_eq!(m.triangles.len(), 3, "{head:?}");
        }
        // Upper-case keywords, as some exporters write them, read as the same mesh.
        let lower = format!("solid square\n{body}endsolid square\n");
        let upper = lower.to_ascii_uppercase();
        let a = TargetMesh::read(lower.as_bytes(), MeshFormat::Stl, 1.0).unwrap();
        let b = TargetMesh::read(upper.as_bytes(), MeshFormat::Stl, 1.0).unwrap();
        assert_eq!(a.positions, b.positions);
        assert_eq!(a.triangles, b.triangles);
    }

    /// A text file saved with a byte-order mark reads as the same file without one; before,
    /// the OBJ reader took the first line's `\u{feff}v` for an unknown record and dropped
    /// vertex 1, so that every face index named the next vertex.
    #[test]
    fn a_leading_byte_order_mark_is_skipped_in_every_text_format() {
        // A flat square and a fifth vertex no face uses, up at (9, 9, 9): dropping the first
        // vertex makes it a corner.
        let obj = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 9 9 9\nf 1 2 3 4\n";
        let plain = TargetMesh::read(obj.as_bytes(), MeshFormat::Obj, 1.0).unwrap();
        let marked = format!("\u{feff}{obj}");
        let m = TargetMesh::read(marked.as_bytes(), MeshFormat::Obj, 1.0).unwrap();
        assert_eq!(m, plain);
        assert!(m.positions.iter().all(|p| p[2] == 0.0), "{m:?}");
        let ply = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
        let p =
            TargetMesh::read(format!("\u{feff}{ply}").as_bytes(), MeshFormat::Ply, 1.0).unwrap();
        assert_eq!(
            p,
            TargetMesh::read(ply.as_bytes(), MeshFormat::Ply, 1.0).unwrap()
        );
        // A binary STL's header is not text: one starting with the mark's three bytes is still
        // read whole as binary, not shifted by three.
        let mut header = crate::text::BOM.to_vec();
        header.extend_from_slice(b"solid exported");
        let b = TargetMesh::read(
            binary_stl(&header, 3, &STL_TRIANGLES).as_slice(),
            MeshFormat::Stl,
            1.0,
        )
        .unwrap();
        assert_eq!(b.triangles.len(), 3);
    }

    /// The tester's file: a flat 1.5 m x 1.8 m rectangle saved with a mark, and an apex
    /// vertex no face uses; it read as a surface peaking 0.5 m up.
    #[test]
    fn a_marked_target_keeps_its_first_vertex() {
        let obj = "\u{feff}v 0 0 0\nv 1.5 0 0\nv 1.5 1.8 0\nv 0 1.8 0\nv 0.75 0.9 0.5\nf 1 2 3 4\n";
        let m = TargetMesh::read(obj.as_bytes(), MeshFormat::Obj, 1.0).unwrap();
        assert!(m.positions.iter().all(|p| p[2] == 0.0), "{m:?}");
        assert!((m.area() - 1.5 * 1.8).abs() < 1e-12);
    }

    #[test]
    fn obj_records_that_look_like_a_damaged_vertex_or_face_are_refused() {
        // A mark in the middle (two files joined), a lost space, an upper-case keyword.
        for (text, needle) in [
            (
                "v 0 0 0\nv 1 0 0\n\u{feff}v 1 1 0\nf 1 2 3\n",
                "target (OBJ) line 3: the record's keyword \"\\u{feff}v\" holds the character U+FEFF",
            ),
            (
                "v 0 0 0\nv0.5 1 0\n",
                "line 2: \"v0.5\" is not an OBJ keyword",
            ),
            ("V 0 0 0\n", "line 1: \"V\" is not an OBJ keyword"),
        ] {
            let err = TargetMesh::read(text.as_bytes(), MeshFormat::Obj, 1.0)
                .unwrap_err()
                .to_string();
            assert!(err.contains(needle), "{text:?}: {err}");
        }
        // Records a reader need not know are still ignored, and comments too.
        let obj = "o square\nvt 0 0\nvx 1 2 3\n# caf\u{e9}\nv 0 0 0 # first\nv 1 0 0\nv 0 1 0\nf 1 2 3 # one\n";
        let m = TargetMesh::read(obj.as_bytes(), MeshFormat::Obj, 1.0).unwrap();
        assert_eq!(m.triangles.len(), 1);
    }
}
