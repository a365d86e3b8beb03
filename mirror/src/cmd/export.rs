//! `meshtwin export`: the final form (member splines, Coons patches) as OBJ, STL, glTF binary
//! or IGES.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use meshtwin::export::{IgesOptions, write_glb, write_iges, write_obj, write_stl};
use meshtwin::surface::{
    BSplineCurve, NET_BUDGET, NaturalSpline, NetSurface, SceneNet, Surface, TriMesh,
};
use meshtwin::{Geometry, Scene};

use crate::cmd::atomic::{check_not_inputs, write_atomic};
use crate::cmd::io::read_scene;
use crate::cmd::out;

/// The export formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// Wavefront OBJ: member polylines and surface triangles with normals.
    Obj,
    /// Binary STL: surface triangles (needs a scene with faces).
    Stl,
    /// glTF 2.0 binary (.glb) for three.js, Blender and VR viewers.
    Glb,
    /// IGES 5.3 with exact NURBS: members (entity 126) and patches (entity 128).
    Iges,
}

impl Format {
    /// The format named by a file extension, if any.
    fn from_extension(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "obj" => Some(Format::Obj),
            "stl" => Some(Format::Stl),
            "glb" => Some(Format::Glb),
            "igs" | "iges" => Some(Format::Iges),
            _ => None,
        }
    }
}

/// Arguments of `meshtwin export`.
#[derive(Args, Debug, Clone)]
pub struct ExportArgs {
    /// The reconstructed geometry (`meshtwin/geometry@1`).
    #[arg(long, value_name = "G")]
    pub geometry: PathBuf,
    /// The scene (`meshtwin/scene@1`): its edges and faces give the surface. Without it only
    /// the members are exported.
    #[arg(long, value_name = "S")]
    pub scene: Option<PathBuf>,
    /// Output format; by default taken from the extension of --out (.obj, .stl, .glb, .igs).
    #[arg(long, value_enum)]
    pub format: Option<Format>,
    /// Output file, written atomically.
    #[arg(long, value_name = "P")]
    pub out: PathBuf,
    /// Tessellation density: samples per patch side, corners included (2 or more).
    #[arg(long, value_name = "N", default_value_t = 9)]
    pub density: usize,
}

/// What an export holds: the member curves and, with faces, the joined surface.
struct Model {
    members: Vec<Vec<[f64; 3]>>,
    surface: Option<Surface>,
}

impl Model {
    fn build(geometry: Geometry, scene: Option<&Scene>) -> Result<Model> {
        // A scene is checked against the geometry even without faces; its frame sides are
        // straight between their anchors.
        let net = scene.map(|s| SceneNet::new(s, &geometry)).transpose()?;
        let surface = match net {
            Some(net) if !net.faces.is_empty() => {
                Some(Surface::build(&net.net()).context("cannot build the surface")?)
            }
            _ => None,
        };
        Ok(Model {
            members: geometry.members,
            surface,
        })
    }

    fn mesh(&self, density: usize) -> Result<Option<TriMesh>> {
        self.surface
            .as_ref()
            .map(|s| {
                s.tessellate(density)
                    .context("cannot tessellate the surface")
            })
            .transpose()
    }

    fn member_bsplines(&self) -> Result<Vec<BSplineCurve>> {
        match &self.surface {
            Some(s) => Ok(s.member_bsplines()),
            None => self
                .members
                .iter()
                .enumerate()
                .map(|(i, m)| Ok(NaturalSpline::fit(m, &format!("member {i}"))?.to_bspline()))
                .collect(),
        }
    }
}

/// Runs `meshtwin export`.
pub fn run(args: &ExportArgs) -> Result<()> {
    let format = match args.format.or_else(|| Format::from_extension(&args.out)) {
        Some(f) => f,
        None => bail!(
            "no --format given and {} has no known extension (.obj, .stl, .glb, .igs)",
            args.out.display()
        ),
    };
    let mut inputs = vec![args.geometry.as_path()];
    inputs.extend(args.scene.as_deref());
    check_not_inputs(&[&args.out], &inputs)?;
    let file = File::open(&args.geometry)
        .with_context(|| format!("cannot open geometry {}", args.geometry.display()))?;
    let geometry = Geometry::read(BufReader::new(file))
        .with_context(|| format!("cannot read geometry {}", args.geometry.display()))?;
    let scene = args.scene.as_deref().map(read_scene).transpose()?;
    let model = Model::build(geometry, scene.as_ref())?;
    let file_name = args
        .out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut triangles = 0;
    let mut net_note = "";
    match format {
        Format::Obj | Format::Glb | Format::Stl => {
            let mesh = model.mesh(args.density)?;
            triangles = mesh.as_ref().map_or(0, |m| m.triangles.len());
            if format == Format::Stl && mesh.is_none() {
                bail!("STL holds only a surface: give a --scene with faces");
            }
            write_atomic(&args.out, |w| {
                match format {
                    Format::Obj => write_obj(w, &model.members, mesh.as_ref())?,
                    Format::Glb => write_glb(w, &model.members, mesh.as_ref())?,
                    _ => write_stl(w, mesh.as_ref().expect("checked above"))?,
                }
                Ok(())
            })?;
        }
        Format::Iges => {
            let curves = model.member_bsplines()?;
            let patches = match &model.surface {
                Some(s) => s.patch_bsplines()?,
                None => Vec::new(),
            };
            // A net whose faces form a rectangular grid also gets one surface over it all,
            // unless its exact form would be far larger than the patches (a curved net).
            let net = match &model.surface {
                Some(s) => s.net_bspline()?,
                None => NetSurface::NotAGrid,
            };
            if let NetSurface::TooLarge { grid, size } = &net {
                let note = format!(
                    "the whole-net surface (level 3, NET) is left out: over this {} x {} grid, \
                     whose members' knots differ from row to row, it would need {} control \
                     points, more than {} times the patches' {}; the patches (level 2) hold \
                     the same surface",
                    grid.width,
                    grid.height,
                    size.control_points(),
                    NET_BUDGET,
                    size.patch_control_points
                );
                eprintln!("warning: {note}");
            }
            net_note = match &net {
                NetSurface::Built { .. } => ", the whole-net surface",
                NetSurface::TooLarge { .. } => ", no whole-net surface (too large)",
                NetSurface::NotAGrid => "",
            };
            let net = net.surface();
            let options = IgesOptions {
                file_name,
                timestamp: SystemTime::now(),
                ..IgesOptions::default()
            };
            write_atomic(&args.out, |w| {
                Ok(write_iges(w, &curves, &patches, net, &options)?)
            })?;
        }
    }
    let faces = model.surface.as_ref().map_or(0, |s| s.patches.len());
    tracing::info!(
        out = %args.out.display(),
        ?format,
        members = model.members.len(),
        faces,
        triangles,
        "exported"
    );
    out!(
        "wrote {} ({format:?}): {} members, {faces} patches, {triangles} triangles{net_note}",
        args.out.display(),
        model.members.len()
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// A 2 x 1 net: vertices 0 1 2 / 3 4 5, slightly bent, members of 3 points.
    fn write_inputs(dir: &Path, with_edges: bool) -> (PathBuf, PathBuf) {
        let vertices: Vec<[f64; 3]> = (0..6)
            .map(|k| {
                let (i, j) = ((k % 3) as f64, (k / 3) as f64);
                [0.3 * i, 0.3 * j, 0.05 * i * i]
            })
            .collect();
        let faces = vec![[0, 1, 4, 3], [1, 2, 5, 4]];
        let edges = meshtwin::Topology::new(6, None, &faces)
            .unwrap()
            .edge_vertices();
        let members: Vec<Vec<[f64; 3]>> = edges
            .iter()
            .map(|&[a, b]| {
                let (p, q) = (vertices[a], vertices[b]);
                let mid = [
                    (p[0] + q[0]) / 2.0,
                    (p[1] + q[1]) / 2.0,
                    (p[2] + q[2]) / 2.0 + 0.01,
                ];
                vec![p, mid, q]
            })
            .collect();
        let geometry = Geometry {
            format: meshtwin::geometry::GEOMETRY_FORMAT.into(),
            vertices: vertices.clone(),
            members,
            ..Geometry::default()
        };
        let g = dir.join("geometry.json");
        geometry.write(File::create(&g).unwrap()).unwrap();
        let mut scene = json!({"format": "meshtwin/scene@1", "vertices": vertices, "faces": faces});
        if with_edges {
            scene["edges"] = json!(edges);
        }
        let s = dir.join("scene.json");
        std::fs::write(&s, scene.to_string()).unwrap();
        (g, s)
    }

    fn args(g: &Path, s: Option<&Path>, out: PathBuf, format: Option<Format>) -> ExportArgs {
        ExportArgs {
            geometry: g.to_path_buf(),
            scene: s.map(Path::to_path_buf),
            format,
            out,
            density: 5,
        }
    }

    #[test]
    fn every_format_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let (g, s) = write_inputs(dir.path(), false);
        for (name, magic) in [
            ("net.obj", &b"# meshtwin"[..]),
            ("net.stl", &[0u8; 80][..]),
            ("net.glb", &b"glTF"[..]),
            ("net.igs", &b"meshtwin: "[..]),
        ] {
            let out = dir.path().join(name);
            run(&args(&g, Some(&s), out.clone(), None)).unwrap();
            let bytes = std::fs::read(&out).unwrap();
            assert!(bytes.starts_with(magic), "{name}");
        }
        // STL: 2 patches of 4 x 4 cells, 2 triangles each.
        let stl = std::fs::read(dir.path().join("net.stl")).unwrap();
        assert_eq!(u32::from_le_bytes(stl[80..84].try_into().unwrap()), 64);
        let iges = std::fs::read_to_string(dir.path().join("net.igs")).unwrap();
        let entities = |kind: &str| {
            iges.lines()
                .filter(|l| l.as_bytes()[72] == b'D' && l[..8].trim() == kind)
                .count()
                / 2
        };
        // 7 members, 2 patches and one surface over the 2 x 1 grid.
        assert_eq!((entities("126"), entities("128")), (7, 3));
    }

    #[test]
    fn explicit_edges_and_members_only() {
        let dir = tempfile::tempdir().unwrap();
        let (g, s) = write_inputs(dir.path(), true);
        let out = dir.path().join("a.obj");
        run(&args(&g, Some(&s), out.clone(), Some(Format::Obj))).unwrap();
        let text = std::fs::read_to_string(&out).unwrap();
        assert_eq!(text.lines().filter(|l| l.starts_with("f ")).count(), 64);
        // Geometry alone: members only, as OBJ lines and IGES curves; STL has nothing to hold.
        let out = dir.path().join("m.obj");
        run(&args(&g, None, out.clone(), None)).unwrap();
        let text = std::fs::read_to_string(&out).unwrap();
        assert_eq!(text.lines().filter(|l| l.starts_with("f ")).count(), 0);
        assert_eq!(text.lines().filter(|l| l.starts_with("l ")).count(), 7);
        run(&args(&g, None, dir.path().join("m.igs"), None)).unwrap();
        let e = run(&args(&g, None, dir.path().join("m.stl"), None)).unwrap_err();
        assert!(e.to_string().contains("STL"), "{e}");
        assert!(!dir.path().join("m.stl").exists());
    }

    #[test]
    fn bad_inputs_are_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let (g, _) = write_inputs(dir.path(), false);
        let out = dir.path().join("x.obj");
        let scene = dir.path().join("bad.json");
        let v6 = json!([
            [0, 0, 0],
            [0.3, 0, 0],
            [0.6, 0, 0],
            [0, 0.3, 0],
            [0.3, 0.3, 0],
            [0.6, 0.3, 0]
        ]);
        let cases = [
            (
                json!({"format": "meshtwin/scene@2", "faces": []}),
                "format tag",
            ),
            (
                json!({"format": "meshtwin/scene@1", "vertices": v6}),
                "neither",
            ),
            (
                json!({"format": "meshtwin/scene@1", "vertices": v6, "faces": [[0, 1, 4]]}),
                "expected an array of length 4",
            ),
            (
                json!({"format": "meshtwin/scene@1", "vertices": [[0,0,0]], "faces": [[0, 1, 4, 3]]}),
                "face 0: vertex index 1 is out of range",
            ),
            (
                json!({"format": "meshtwin/scene@1", "vertices": v6,
                       "edges": [[0, 1], [1, 2], [2, 5], [5, 4], [4, 3]]}),
                "has 6 vertices and 7 members; the scene has 6 vertices and 5 edges",
            ),
        ];
        for (doc, expected) in cases {
            std::fs::write(&scene, doc.to_string()).unwrap();
            let e = run(&args(&g, Some(&scene), out.clone(), None)).unwrap_err();
            assert!(
                format!("{e:#}").contains(expected),
                "{e:#} lacks {expected:?}"
            );
        }
        // A face whose side has no edge names the face.
        std::fs::write(
            &scene,
            json!({"format": "meshtwin/scene@1", "vertices": v6,
                   "edges": [[0,1],[1,4],[4,3],[3,0],[1,2],[2,5],[5,4]],
                   "faces": [[0, 1, 4, 3], [1, 2, 5, 3]]})
            .to_string(),
        )
        .unwrap();
        let e = run(&args(&g, Some(&scene), out.clone(), None)).unwrap_err();
        assert!(format!("{e:#}").contains("face 1"), "{e:#}");
        // A scene with the same counts whose edges run the other way: the geometry is not
        // one of its shapes, and its members' ends say so.
        let faces = vec![[0, 1, 4, 3], [1, 2, 5, 4]];
        let reversed: Vec<[usize; 2]> = meshtwin::Topology::new(6, None, &faces)
            .unwrap()
            .edge_vertices()
            .iter()
            .map(|&[a, b]| [b, a])
            .collect();
        std::fs::write(
            &scene,
            json!({"format": "meshtwin/scene@1", "vertices": v6, "edges": reversed,
                   "faces": faces})
            .to_string(),
        )
        .unwrap();
        let e = run(&args(&g, Some(&scene), out.clone(), None)).unwrap_err();
        assert!(
            format!("{e:#}").contains("geometry member 0")
                && format!("{e:#}").contains("another scene"),
            "{e:#}"
        );
        let e = run(&args(&g, None, dir.path().join("x.ply"), None)).unwrap_err();
        assert!(e.to_string().contains("extension"), "{e}");
        assert!(!out.exists());
    }
}
