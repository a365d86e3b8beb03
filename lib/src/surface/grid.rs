//! One B-spline surface over a whole net when its faces form a regular rectangular grid.

use std::collections::{HashMap, VecDeque};

use crate::error::{Error, Result};
use crate::surface::bspline::{BSplineSurface, merge_knots};
use crate::surface::coons::CoonsPatch;
use crate::surface::spline::NaturalSpline;
use crate::surface::{Side, Surface};

/// A face's place in a grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GridCell {
    /// The face.
    pub face: usize,
    /// Quarter turns from the grid's frame to the face's: the face's side s (0 = v0v1, then
    /// round the loop) lies on the cell's side `(s + rotation) % 4`, where the cell's sides are
    /// 0 bottom, 1 right, 2 top, 3 left.
    pub rotation: usize,
}

/// The faces of a net laid out as a `width` x `height` grid of cells.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// Cells along the grid's U direction.
    pub width: usize,
    /// Cells along V.
    pub height: usize,
    /// Cell (i, j) is `cells[j * width + i]`.
    pub cells: Vec<GridCell>,
}

impl Grid {
    /// The face and its own patch parameters `(face, u, v)` at grid parameters `(U, V)` in
    /// `[0, width] x [0, height]` (clamped; a parameter that is not a number is taken as 0).
    /// `None` for a grid whose cells do not fill its `width` x `height` (an empty one).
    pub fn face_at(&self, big_u: f64, big_v: f64) -> Option<(usize, f64, f64)> {
        if self.width.checked_mul(self.height) != Some(self.cells.len()) || self.cells.is_empty() {
            return None;
        }
        let big_u = if big_u.is_nan() {
            0.0
        } else {
            big_u.clamp(0.0, self.width as f64)
        };
        let big_v = if big_v.is_nan() {
            0.0
        } else {
            big_v.clamp(0.0, self.height as f64)
        };
        let i = (big_u.floor() as usize).min(self.width - 1);
        let j = (big_v.floor() as usize).min(self.height - 1);
        let (x, y) = (big_u - i as f64, big_v - j as f64);
        let cell = self.cells[j * self.width + i];
        let (u, v) = match cell.rotation {
            0 => (x, y),
            1 => (y, 1.0 - x),
            2 => (1.0 - x, 1.0 - y),
            _ => (1.0 - y, x),
        };
        Some((cell.face, u, v))
    }
}

/// Cell offsets of the four sides: bottom, right, top, left.
const OFFSET: [(i64, i64); 4] = [(0, -1), (1, 0), (0, 1), (-1, 0)];

impl Surface {
    /// The grid the faces form, if they form one: one connected, consistently oriented
    /// rectangle of cells where every pair of neighbouring cells shares an edge. `None` for
    /// other nets (a cylinder, an L shape, a net with holes).
    pub fn grid(&self) -> Option<Grid> {
        if self.patches.is_empty() {
            return None;
        }
        let mut users: HashMap<usize, Vec<(usize, usize)>> = HashMap::new();
        for (f, sides) in self.sides.iter().enumerate() {
            for (s, side) in sides.iter().enumerate() {
                users.entry(side.edge).or_default().push((f, s));
            }
        }
        let mut place: Vec<Option<((i64, i64), usize)>> = vec![None; self.patches.len()];
        place[0] = Some(((0, 0), 0));
        let mut queue = VecDeque::from([0usize]);
        while let Some(f) = queue.pop_front() {
            let ((x, y), r) = place[f].expect("queued faces are placed");
            for s in 0..4 {
                let side = self.sides[f][s];
                let others: Vec<_> = users[&side.edge]
                    .iter()
                    .filter(|&&(g, _)| g != f)
                    .copied()
                    .collect();
                let (g, t) = match others.as_slice() {
                    [] => continue,
                    [one] => *one,
                    _ => return None,
                };
                // Consistent orientation: neighbours run their shared edge both ways.
                if self.sides[g][t].reversed == side.reversed {
                    return None;
                }
                let dir = (s + r) % 4;
                let at = (x + OFFSET[dir].0, y + OFFSET[dir].1);
                let rot = (dir + 2 + 4 - t) % 4;
                match place[g] {
                    Some(p) if p == (at, rot) => {}
                    Some(_) => return None,
                    None => {
                        place[g] = Some((at, rot));
                        queue.push_back(g);
                    }
                }
            }
        }
        let placed: Vec<((i64, i64), usize)> = place.into_iter().collect::<Option<_>>()?;
        let x0 = placed.iter().map(|p| p.0.0).min()?;
        let y0 = placed.iter().map(|p| p.0.1).min()?;
        let width = (placed.iter().map(|p| p.0.0).max()? - x0 + 1) as usize;
        let height = (placed.iter().map(|p| p.0.1).max()? - y0 + 1) as usize;
        if width * height != placed.len() {
            return None;
        }
        let mut cells = vec![None; width * height];
        for (face, &((x, y), rotation)) in placed.iter().enumerate() {
            let k = (y - y0) as usize * width + (x - x0) as usize;
            if cells[k].is_some() {
                return None;
            }
            cells[k] = Some(GridCell { face, rotation });
        }
        let grid = Grid {
            width,
            height,
            cells: cells.into_iter().collect::<Option<_>>()?,
        };
        // Neighbouring cells must share the edge between them.
        for j in 0..height {
            for i in 0..width {
                if i + 1 < width
                    && self.cell_side(&grid, i, j, 1).edge
                        != self.cell_side(&grid, i + 1, j, 3).edge
                {
                    return None;
                }
                if j + 1 < height
                    && self.cell_side(&grid, i, j, 2).edge
                        != self.cell_side(&grid, i, j + 1, 0).edge
                {
                    return None;
                }
            }
        }
        Some(grid)
    }

    /// The face side on side `g` (0 bottom, 1 right, 2 top, 3 left) of cell (i, j).
    fn cell_side(&self, grid: &Grid, i: usize, j: usize, g: usize) -> Side {
        let cell = grid.cells[j * grid.width + i];
        self.sides[cell.face][(g + 4 - cell.rotation) % 4]
    }

    /// The member spline on side `g` of cell (i, j), running in +U (bottom, top) or +V
    /// (left, right).
    fn cell_curve(&self, grid: &Grid, i: usize, j: usize, g: usize) -> NaturalSpline {
        let side = self.cell_side(grid, i, j, g);
        // Bottom and right run along the loop, top and left against it.
        let along_loop = g < 2;
        let forward = along_loop != side.reversed;
        let c = &self.curves[side.edge];
        if forward { c.clone() } else { c.reversed() }
    }

    /// The knot vectors the whole-net surface needs and the cells' patches in the grid's
    /// frame. A column's u knots are the union of the knots of all its horizontal members
    /// (a tensor product has one u knot vector for every v), so on a curved net, whose
    /// members' chord-length knots differ from row to row, each column carries every row's
    /// knots: the net has about `(width (height + 1) m) x (height (width + 1) m)` control
    /// points for `m` inner knots per member, quadratic in the number of faces.
    fn grid_layout(&self, grid: &Grid) -> Result<GridLayout> {
        let (w, h) = (grid.width, grid.height);
        if w.checked_mul(h) != Some(grid.cells.len()) || w == 0 || h == 0 {
            return Err(Error::invalid(
                "grid surface",
                "grid does not match its size",
            ));
        }
        if let Some((k, c)) = grid
            .cells
            .iter()
            .enumerate()
            .find(|(_, c)| c.face >= self.patches.len() || c.rotation > 3)
        {
            return Err(Error::invalid(
                format!("grid surface cell {k}"),
                format!(
                    "face {} with rotation {}: the surface has {} faces, and a cell turns by 0 \
                     to 3 quarter turns",
                    c.face,
                    c.rotation,
                    self.patches.len()
                ),
            ));
        }
        // Merged knots per column (from its horizontal curves) and per row (vertical curves).
        let mut column_knots = vec![Vec::new(); w];
        let mut row_knots = vec![Vec::new(); h];
        let mut patches = Vec::with_capacity(w * h);
        for (j, row) in row_knots.iter_mut().enumerate() {
            for (i, column) in column_knots.iter_mut().enumerate() {
                let patch = CoonsPatch {
                    bottom: self.cell_curve(grid, i, j, 0),
                    right: self.cell_curve(grid, i, j, 1),
                    top: self.cell_curve(grid, i, j, 2),
                    left: self.cell_curve(grid, i, j, 3),
                };
                for c in [&patch.bottom, &patch.top] {
                    *column = merge_knots(column, &knots(c));
                }
                for c in [&patch.left, &patch.right] {
                    *row = merge_knots(row, &knots(c));
                }
                patches.push(patch);
            }
        }
        // The patches as written (`Surface::patch_bsplines`, in their faces' own frames).
        let patch_control_points = self
            .patches
            .iter()
            .map(|p| {
                let u = merge_knots(&knots(&p.bottom), &knots(&p.top));
                let v = merge_knots(&knots(&p.left), &knots(&p.right));
                (u.len() - 4) * (v.len() - 4)
            })
            .sum();
        Ok(GridLayout {
            column_knots,
            row_knots,
            patches,
            patch_control_points,
        })
    }

    /// The size of [`Surface::grid_bspline`]'s surface against the patches', found from the
    /// knot vectors alone (without building either).
    pub fn grid_bspline_size(&self, grid: &Grid) -> Result<NetSize> {
        Ok(self.grid_layout(grid)?.size())
    }

    /// The whole-net surface when the faces form a grid and its exact form stays within
    /// [`NET_BUDGET`] times the patches' control points; otherwise why it is left out.
    pub fn net_bspline(&self) -> Result<NetSurface> {
        let Some(grid) = self.grid() else {
            return Ok(NetSurface::NotAGrid);
        };
        let layout = self.grid_layout(&grid)?;
        let size = layout.size();
        if !size.fits() {
            return Ok(NetSurface::TooLarge { grid, size });
        }
        let surface = layout.build()?;
        Ok(NetSurface::Built { grid, surface })
    }

    /// One bicubic B-spline surface over the whole grid, on `[0, width] x [0, height]`: cell
    /// (i, j) is `[i, i + 1] x [j, j + 1]`, equal there to the cell's Coons patch. Columns of
    /// cells share one u knot vector (and rows one v knot vector), merged from all their
    /// member curves; knots of multiplicity 3 at the cell boundaries make the joins C0, as the
    /// patches are.
    ///
    /// Exact, but on a curved net its size grows with the square of the number of faces
    /// (see [`NetSize`]); [`Surface::net_bspline`] builds it only within a budget.
    pub fn grid_bspline(&self, grid: &Grid) -> Result<BSplineSurface> {
        self.grid_layout(grid)?.build()
    }
}

/// How many times the per-face patches' control points (all faces together) the whole-net
/// surface may hold before [`Surface::net_bspline`] leaves it out. A flat or evenly curved
/// net, whose members' knots agree from row to row, needs about as many as the patches; the
/// sample net of the export tests (4 x 3 cells, curved) needs 3.1 times; an 11 x 11 cell
/// dome 18 times, a 29 x 29 cell dome 105 times (`docs/export.md`).
pub const NET_BUDGET: usize = 4;

/// The size of a grid's exact whole-net surface against its patches'.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NetSize {
    /// Control points along the net's u direction.
    pub count_u: usize,
    /// Control points along v.
    pub count_v: usize,
    /// Control points of all the per-face patches together.
    pub patch_control_points: usize,
}

impl NetSize {
    /// Control points of the whole-net surface.
    pub fn control_points(&self) -> usize {
        self.count_u * self.count_v
    }

    /// The most control points the whole-net surface may have: [`NET_BUDGET`] times the
    /// patches'.
    pub fn budget(&self) -> usize {
        NET_BUDGET * self.patch_control_points
    }

    /// Whether the whole-net surface stays within its budget.
    pub fn fits(&self) -> bool {
        self.control_points() <= self.budget()
    }
}

/// The one surface over a whole net, or why there is none.
#[derive(Clone, Debug)]
pub enum NetSurface {
    /// The faces form a grid and its exact surface fits the budget.
    Built {
        /// The faces' layout.
        grid: Grid,
        /// The surface on `[0, width] x [0, height]`.
        surface: BSplineSurface,
    },
    /// The faces do not form one rectangular grid (an L shape, a cylinder, a hole).
    NotAGrid,
    /// The faces form a grid but its exact surface would exceed [`NetSize::budget`].
    TooLarge {
        /// The faces' layout.
        grid: Grid,
        /// What the surface would have needed.
        size: NetSize,
    },
}

impl NetSurface {
    /// The surface, when built.
    pub fn surface(&self) -> Option<&BSplineSurface> {
        match self {
            NetSurface::Built { surface, .. } => Some(surface),
            _ => None,
        }
    }
}

/// The clamped knot vector of a member spline's exact B-spline form.
fn knots(c: &NaturalSpline) -> Vec<f64> {
    let b = c.breaks();
    let mut k = vec![0.0; 4];
    k.extend_from_slice(&b[1..b.len() - 1]);
    k.extend_from_slice(&[1.0; 4]);
    k
}

/// A grid's merged knot vectors and its cells' patches, cell (i, j) at `j * width + i`.
struct GridLayout {
    column_knots: Vec<Vec<f64>>,
    row_knots: Vec<Vec<f64>>,
    patches: Vec<CoonsPatch>,
    patch_control_points: usize,
}

impl GridLayout {
    fn size(&self) -> NetSize {
        let count = |k: &[Vec<f64>]| k.iter().map(|k| k.len() - 4).sum::<usize>() + 1 - k.len();
        NetSize {
            count_u: count(&self.column_knots),
            count_v: count(&self.row_knots),
            patch_control_points: self.patch_control_points,
        }
    }

    fn build(&self) -> Result<BSplineSurface> {
        let (w, h) = (self.column_knots.len(), self.row_knots.len());
        let (column_knots, row_knots) = (&self.column_knots, &self.row_knots);
        let cell_patches = &self.patches;
        let counts_u: Vec<usize> = column_knots.iter().map(|k| k.len() - 4).collect();
        let counts_v: Vec<usize> = row_knots.iter().map(|k| k.len() - 4).collect();
        let count_u = counts_u.iter().sum::<usize>() - (w - 1);
        let count_v = counts_v.iter().sum::<usize>() - (h - 1);
        let mut sum = vec![[0.0; 3]; count_u * count_v];
        let mut hits = vec![0u32; count_u * count_v];
        let mut v_offset = 0;
        for j in 0..h {
            let mut u_offset = 0;
            for i in 0..w {
                let b = cell_patches[j * w + i].to_bspline_on(&column_knots[i], &row_knots[j])?;
                debug_assert_eq!((b.count_u, b.count_v), (counts_u[i], counts_v[j]));
                for bj in 0..b.count_v {
                    for bi in 0..b.count_u {
                        let k = (v_offset + bj) * count_u + u_offset + bi;
                        let p = b.control[bj * b.count_u + bi];
                        for c in 0..3 {
                            sum[k][c] += p[c];
                        }
                        hits[k] += 1;
                    }
                }
                u_offset += counts_u[i] - 1;
            }
            v_offset += counts_v[j] - 1;
        }
        // Control points on cell boundaries come from two (or four) cells that agree to
        // rounding: take their mean.
        let control = sum
            .iter()
            .zip(&hits)
            .map(|(p, &n)| p.map(|c| c / n as f64))
            .collect();
        let joined = |per_cell: &[Vec<f64>]| -> Vec<f64> {
            let n = per_cell.len();
            let mut knots = vec![0.0; 4];
            for (i, k) in per_cell.iter().enumerate() {
                knots.extend(k[4..k.len() - 4].iter().map(|t| t + i as f64));
                let end = (i + 1) as f64;
                knots.extend(std::iter::repeat_n(end, if i + 1 == n { 4 } else { 3 }));
            }
            knots
        };
        let surface = BSplineSurface {
            degree_u: 3,
            degree_v: 3,
            knots_u: joined(column_knots),
            knots_v: joined(row_knots),
            count_u,
            count_v,
            control,
        };
        surface.validate("grid surface")?;
        Ok(surface)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surface::Net;
    use crate::surface::tests::{grid_net, square_net as net};
    use crate::surface::vec3::dist;

    #[test]
    fn finds_the_grid_of_rotated_faces_and_matches_every_patch() {
        let mut g = grid_net(3, 2, 6);
        // Start the loops at different corners: same faces, different local frames.
        for (k, f) in g.faces.iter_mut().enumerate() {
            f.rotate_left(k % 4);
        }
        let s = Surface::build(&g.net()).unwrap();
        let grid = s.grid().expect("a 3 x 2 grid");
        assert_eq!((grid.width * grid.height, grid.cells.len()), (6, 6));
        assert!(
            grid.cells
                .iter()
                .any(|c| c.rotation != grid.cells[0].rotation)
        );
        let b = s.grid_bspline(&grid).unwrap();
        let mut worst: f64 = 0.0;
        let n = 37;
        for a in 0..=n {
            for c in 0..=n {
                let big_u = a as f64 / n as f64 * grid.width as f64;
                let big_v = c as f64 / n as f64 * grid.height as f64;
                let (f, u, v) = grid
                    .face_at(big_u, big_v)
                    .expect("a grid built by the surface");
                worst = worst.max(dist(b.eval(big_u, big_v), s.patches[f].eval(u, v)));
            }
        }
        assert!(
            worst < 1e-12,
            "grid surface differs from the patches by {worst}"
        );
    }

    #[test]
    fn other_nets_are_not_grids() {
        // An L shape: a 2 x 2 grid without one face.
        let g = grid_net(2, 2, 4);
        let faces = &g.faces[..3];
        let s = Surface::build(&Net { faces, ..g.net() }).unwrap();
        assert!(s.grid().is_none());
        // A flipped face breaks the consistent orientation.
        let mut faces = g.faces.clone();
        faces[1].reverse();
        let s = Surface::build(&Net {
            faces: &faces,
            ..g.net()
        })
        .unwrap();
        assert!(s.grid().is_none());
        // The full 2 x 2 grid is one.
        let s = Surface::build(&g.net()).unwrap();
        let grid = s.grid().unwrap();
        assert_eq!((grid.width, grid.height), (2, 2));
    }

    #[test]
    fn the_net_size_is_the_built_surfaces_and_the_patches() {
        for flat in [false, true] {
            let s = net(3, flat);
            let grid = s.grid().unwrap();
            let size = s.grid_bspline_size(&grid).unwrap();
            let b = s.grid_bspline(&grid).unwrap();
            assert_eq!((size.count_u, size.count_v), (b.count_u, b.count_v));
            let patches: usize = s
                .patch_bsplines()
                .unwrap()
                .iter()
                .map(|p| p.count_u * p.count_v)
                .sum();
            assert_eq!(size.patch_control_points, patches);
        }
    }

    #[test]
    fn the_whole_net_surface_stays_linear_in_the_faces() {
        let size = |s: &Surface| s.grid_bspline_size(&s.grid().unwrap()).unwrap();
        let (curved6, curved12) = (size(&net(6, false)), size(&net(12, false)));
        // Exact, a curved net's surface grows with the square of the faces (each column
        // carries every row's knots) while the patches grow with the faces.
        let ratio = |a: usize, b: usize| b as f64 / a as f64;
        let patches = ratio(curved6.patch_control_points, curved12.patch_control_points);
        assert!((3.9..4.1).contains(&patches), "{patches}");
        let exact = ratio(curved6.control_points(), curved12.control_points());
        assert!(exact > 12.0, "{exact}");
        assert!(!curved12.fits());
        // So it is left out where it would pass the budget ...
        for n in [6, 12] {
            match net(n, false).net_bspline().unwrap() {
                NetSurface::TooLarge { size, grid } => {
                    assert_eq!((grid.width, grid.height), (n, n));
                    assert!(size.control_points() > NET_BUDGET * size.patch_control_points);
                }
                other => panic!("{n} x {n} curved: {other:?}"),
            }
        }
        // ... and kept where the rows' knots agree (up to rounding, as reversed members'
        // 1 - t): about the patches' size, linear.
        let mut built = Vec::new();
        for n in [6, 12] {
            let s = net(n, true);
            let NetSurface::Built { grid, surface } = s.net_bspline().unwrap() else {
                panic!("{n} x {n} flat: no net surface");
            };
            let size = s.grid_bspline_size(&grid).unwrap();
            assert!(
                size.control_points() <= 2 * size.patch_control_points,
                "{size:?}"
            );
            assert_eq!(surface, s.grid_bspline(&grid).unwrap());
            built.push(surface.count_u * surface.count_v);
        }
        let flat = ratio(built[0], built[1]);
        assert!((3.5..4.5).contains(&flat), "{flat}");
    }
}
