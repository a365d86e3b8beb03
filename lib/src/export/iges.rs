//! IGES 5.3 with exact NURBS: members as entity 126 (rational B-spline curve, here
//! polynomial), patches as entity 128 (rational B-spline surface, polynomial), in fixed
//! 80-column Start, Global, Directory Entry, Parameter Data and Terminate records.
//!
//! Written by hand: no maintained Rust crate writes IGES (the notes list none, and the CAD
//! kernels that do are C++ under LGPL).

use std::io::Write;
use std::time::SystemTime;

use crate::error::{Error, Result};
use crate::export::io;
use crate::surface::{BSplineCurve, BSplineSurface};

/// What goes into the Global section besides the geometry.
#[derive(Clone, Debug)]
pub struct IgesOptions {
    /// File name recorded in the Global section (parameter 4).
    pub file_name: String,
    /// Author (parameter 21).
    pub author: String,
    /// Organisation (parameter 22).
    pub organization: String,
    /// Time of writing (parameters 18 and 25), in UTC.
    pub timestamp: SystemTime,
}

impl Default for IgesOptions {
    fn default() -> Self {
        IgesOptions {
            file_name: "meshtwin.igs".into(),
            author: String::new(),
            organization: String::new(),
            timestamp: SystemTime::UNIX_EPOCH,
        }
    }
}

/// Minimum model resolution recorded in the Global section, in metres (1 micrometre).
const RESOLUTION: f64 = 1e-6;

/// A Hollerith string of printable ASCII (other characters become '_').
fn hollerith(s: &str) -> String {
    let clean: String = s
        .chars()
        .take(60)
        .map(|c| {
            if c.is_ascii_graphic() || c == ' ' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("{}H{}", clean.len(), clean)
}

/// A real in the shortest form that reads back as the same f64, with the decimal point IGES
/// requires (`3.0E-1`, `1.2345E0`).
fn real(x: f64) -> String {
    // -0 prints as 0.
    let x = if x == 0.0 { 0.0 } else { x };
    let s = format!("{x:E}");
    if s.contains('.') {
        s
    } else {
        s.replacen('E', ".0E", 1)
    }
}

/// IGES date `YYYYMMDD.HHNNSS` (UTC).
fn iges_date(t: SystemTime) -> String {
    let s = humantime::format_rfc3339_seconds(t).to_string(); // 2026-12-12T16:08:17Z
    let d: String = s.chars().filter(|c| c.is_ascii_digit()).collect();
    format!("{}.{}", &d[0..8], &d[8..14])
}

/// One entity: its type number, parameters (without the leading type), level and label.
struct Entity {
    kind: u32,
    params: Vec<String>,
    level: u32,
    label: &'static str,
    subscript: usize,
}

/// IGES levels (which CAD tools show as layers): members, patches, the whole-net surface.
pub const LEVEL_MEMBERS: u32 = 1;
/// Level of the per-face patches.
pub const LEVEL_PATCHES: u32 = 2;
/// Level of the single surface over a grid net.
pub const LEVEL_NET: u32 = 3;

/// Lines of a free-format section: tokens joined by ',' and ended by ';', never split across
/// lines, each line at most `width` columns.
fn pack(tokens: &[String], width: usize) -> Vec<String> {
    let mut lines = Vec::new();
    let mut line = String::new();
    for (k, t) in tokens.iter().enumerate() {
        let sep = if k + 1 == tokens.len() { ';' } else { ',' };
        let piece = format!("{t}{sep}");
        if !line.is_empty() && line.len() + piece.len() > width {
            lines.push(std::mem::take(&mut line));
        }
        line.push_str(&piece);
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

fn curve_params(c: &BSplineCurve) -> Vec<String> {
    let n = c.control.len();
    let mut p = vec![
        (n - 1).to_string(),
        c.degree.to_string(),
        "0".into(), // not known to be planar
        "0".into(), // open
        "1".into(), // polynomial (all weights 1)
        "0".into(), // non-periodic
    ];
    p.extend(c.knots.iter().map(|&k| real(k)));
    p.extend(std::iter::repeat_n(real(1.0), n));
    p.extend(c.control.iter().flatten().map(|&x| real(x)));
    p.push(real(c.knots[c.degree]));
    p.push(real(c.knots[n]));
    // Unit normal of a planar curve; ignored since PROP1 = 0.
    p.extend(["0.0", "0.0", "0.0"].map(String::from));
    p
}

fn surface_params(s: &BSplineSurface) -> Vec<String> {
    let mut p = vec![
        (s.count_u - 1).to_string(),
        (s.count_v - 1).to_string(),
        s.degree_u.to_string(),
        s.degree_v.to_string(),
        "0".into(), // open in u
        "0".into(), // open in v
        "1".into(), // polynomial
        "0".into(), // non-periodic in u
        "0".into(), // non-periodic in v
    ];
    p.extend(s.knots_u.iter().map(|&k| real(k)));
    p.extend(s.knots_v.iter().map(|&k| real(k)));
    p.extend(std::iter::repeat_n(real(1.0), s.count_u * s.count_v));
    // IGES orders control points with the first (u) index fastest, as BSplineSurface does.
    p.extend(s.control.iter().flatten().map(|&x| real(x)));
    p.push(real(s.knots_u[s.degree_u]));
    p.push(real(s.knots_u[s.count_u]));
    p.push(real(s.knots_v[s.degree_v]));
    p.push(real(s.knots_v[s.count_v]));
    p
}

/// Writes `curves` (entity 126, level 1, labelled `MEMBER`, subscript = edge index),
/// `surfaces` (entity 128, level 2, labelled `PATCH`, subscript = face index) and, when given,
/// `net`, one surface over the whole net (entity 128, level 3, labelled `NET`), as an IGES 5.3
/// file in metres (Global unit flag 6).
pub fn write_iges(
    mut w: impl Write,
    curves: &[BSplineCurve],
    surfaces: &[BSplineSurface],
    net: Option<&BSplineSurface>,
    options: &IgesOptions,
) -> Result<()> {
    if curves.is_empty() && surfaces.is_empty() {
        return Err(Error::invalid(
            "IGES",
            "nothing to write: no curves and no surfaces",
        ));
    }
    let mut entities = Vec::with_capacity(curves.len() + surfaces.len());
    let mut max_coord: f64 = 0.0;
    for (i, c) in curves.iter().enumerate() {
        c.validate(&format!("IGES: member {i}"))?;
        max_coord = c
            .control
            .iter()
            .flatten()
            .fold(max_coord, |m, x| m.max(x.abs()));
        entities.push(Entity {
            kind: 126,
            params: curve_params(c),
            level: LEVEL_MEMBERS,
            label: "MEMBER",
            subscript: i,
        });
    }
    for (f, s) in surfaces.iter().enumerate() {
        s.validate(&format!("IGES: patch {f}"))?;
        max_coord = s
            .control
            .iter()
            .flatten()
            .fold(max_coord, |m, x| m.max(x.abs()));
        entities.push(Entity {
            kind: 128,
            params: surface_params(s),
            level: LEVEL_PATCHES,
            label: "PATCH",
            subscript: f,
        });
    }
    if let Some(s) = net {
        s.validate("IGES: net surface")?;
        max_coord = s
            .control
            .iter()
            .flatten()
            .fold(max_coord, |m, x| m.max(x.abs()));
        entities.push(Entity {
            kind: 128,
            params: surface_params(s),
            level: LEVEL_NET,
            label: "NET",
            subscript: 0,
        });
    }

    let date = iges_date(options.timestamp);
    let system = concat!("meshtwin ", env!("CARGO_PKG_VERSION"));
    let global: Vec<String> = vec![
        "1H,".into(),
        "1H;".into(),
        hollerith("meshtwin"),
        hollerith(&options.file_name),
        hollerith(system),
        hollerith(system),
        "32".into(),
        "38".into(),
        "6".into(),
        "308".into(),
        "15".into(),
        hollerith("meshtwin"),
        real(1.0),
        "6".into(), // units: metres
        hollerith("M"),
        "1".into(),
        real(0.001),
        hollerith(&date),
        real(RESOLUTION),
        real(max_coord.max(1.0)),
        hollerith(&options.author),
        hollerith(&options.organization),
        "11".into(), // IGES 5.3
        "0".into(),
        hollerith(&date),
    ];

    let start = [
        "meshtwin: the final form of a sculpted T-Module mesh.".to_string(),
        format!(
            "{} member curves (entity 126, level 1), {} Coons patches as bicubic B-spline surfaces (entity 128, level 2){}; units metres.",
            curves.len(),
            surfaces.len(),
            if net.is_some() {
                ", the whole net as one (level 3)"
            } else {
                ""
            }
        ),
    ];
    let mut start_lines = Vec::new();
    for s in &start {
        let mut rest = s.as_str();
        while !rest.is_empty() {
            let cut = rest.len().min(72);
            start_lines.push(rest[..cut].to_string());
            rest = &rest[cut..];
        }
    }

    // Parameter data lines and directory entries.
    let mut p_lines: Vec<(String, usize)> = Vec::new();
    let mut d_lines: Vec<String> = Vec::new();
    for (k, e) in entities.iter().enumerate() {
        let de = 2 * k + 1;
        let mut tokens = vec![e.kind.to_string()];
        tokens.extend(e.params.iter().cloned());
        let first = p_lines.len() + 1;
        let lines = pack(&tokens, 64);
        let count = lines.len();
        p_lines.extend(lines.into_iter().map(|l| (l, de)));
        let field = |x: &dyn std::fmt::Display| format!("{x:>8}");
        let line1: String = [
            field(&e.kind),
            field(&first),
            field(&0),
            field(&0),
            field(&e.level),
            field(&0),
            field(&0),
            field(&0),
            "00000000".to_string(),
        ]
        .concat();
        let line2: String = [
            field(&e.kind),
            field(&0),
            field(&0),
            field(&count),
            field(&0),
            field(&""),
            field(&""),
            field(&e.label),
            field(&e.subscript),
        ]
        .concat();
        d_lines.push(line1);
        d_lines.push(line2);
    }

    let e = || io("IGES");
    for (k, l) in start_lines.iter().enumerate() {
        writeln!(w, "{l:<72}S{:>7}", k + 1).map_err(e())?;
    }
    let g_lines = pack(&global, 72);
    for (k, l) in g_lines.iter().enumerate() {
        writeln!(w, "{l:<72}G{:>7}", k + 1).map_err(e())?;
    }
    for (k, l) in d_lines.iter().enumerate() {
        writeln!(w, "{l:<72}D{:>7}", k + 1).map_err(e())?;
    }
    for (k, (l, de)) in p_lines.iter().enumerate() {
        writeln!(w, "{l:<64} {de:>7}P{:>7}", k + 1).map_err(e())?;
    }
    let t = format!(
        "S{:>7}G{:>7}D{:>7}P{:>7}",
        start_lines.len(),
        g_lines.len(),
        d_lines.len(),
        p_lines.len()
    );
    writeln!(w, "{t:<72}T{:>7}", 1).map_err(e())?;
    w.flush().map_err(e())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::tests::sample;

    fn options() -> IgesOptions {
        IgesOptions {
            timestamp: SystemTime::UNIX_EPOCH + std::time::Duration::from_secs(1_797_091_697),
            ..IgesOptions::default()
        }
    }

    fn file() -> (String, usize, usize) {
        let (_, _, surface) = sample();
        let curves = surface.member_bsplines();
        let patches = surface.patch_bsplines().unwrap();
        let mut out = Vec::new();
        write_iges(&mut out, &curves, &patches, None, &options()).unwrap();
        (String::from_utf8(out).unwrap(), curves.len(), patches.len())
    }

    #[test]
    fn records_are_80_columns_with_section_sequence_numbers() {
        let (text, curves, patches) = file();
        let mut counts = std::collections::BTreeMap::new();
        for line in text.lines() {
            assert_eq!(line.len(), 80, "{line:?}");
            let section = line.as_bytes()[72] as char;
            let seq: usize = line[73..].trim().parse().unwrap();
            let c = counts.entry(section).or_insert(0);
            *c += 1;
            assert_eq!(seq, *c, "sequence of {line:?}");
        }
        assert_eq!(counts[&'D'], 2 * (curves + patches));
        assert_eq!(counts[&'T'], 1);
        let t = text.lines().last().unwrap();
        assert!(t.starts_with(&format!(
            "S{:>7}G{:>7}D{:>7}",
            counts[&'S'], counts[&'G'], counts[&'D']
        )));
    }

    #[test]
    fn global_section_says_metres_and_iges_5_3() {
        let (text, _, _) = file();
        let g: String = text
            .lines()
            .filter(|l| l.as_bytes()[72] == b'G')
            .map(|l| &l[..72])
            .collect::<String>();
        let fields: Vec<&str> = g.trim_end().trim_end_matches(';').split(',').collect();
        // "1H," and "1H;" split into empty pieces at the delimiter itself: skip those two.
        assert_eq!(&fields[0..3], &["1H", "", "1H;"]);
        let rest = &fields[3..];
        assert_eq!(rest[10], "1.0E0"); // model space scale
        assert_eq!(rest[11], "6"); // unit flag: metres
        assert_eq!(rest[12], "1HM");
        assert_eq!(rest[15], "15H20261212.160817");
        assert_eq!(rest[20], "11"); // IGES 5.3
    }

    #[test]
    fn parameter_data_points_back_to_directory_entries() {
        let (text, curves, _) = file();
        let d: Vec<&str> = text.lines().filter(|l| l.as_bytes()[72] == b'D').collect();
        let p: Vec<&str> = text.lines().filter(|l| l.as_bytes()[72] == b'P').collect();
        for k in 0..d.len() / 2 {
            let kind: u32 = d[2 * k][0..8].trim().parse().unwrap();
            assert_eq!(kind, if k < curves { 126 } else { 128 });
            let first: usize = d[2 * k][8..16].trim().parse().unwrap();
            let count: usize = d[2 * k + 1][24..32].trim().parse().unwrap();
            let entity: String = p[first - 1..first - 1 + count]
                .iter()
                .map(|l| {
                    assert_eq!(l[65..72].trim().parse::<usize>().unwrap(), 2 * k + 1);
                    &l[..64]
                })
                .collect::<Vec<_>>()
                .join("");
            let entity = entity.replace(' ', "");
            assert!(entity.starts_with(&format!("{kind},")), "{entity}");
            assert!(entity.ends_with(';'));
            assert_eq!(entity.matches(';').count(), 1);
        }
    }

    #[test]
    fn reals_round_trip() {
        for x in [0.1, -1.0 / 3.0, 1e-300, 12345.678, 0.0, -0.0] {
            let s = real(x);
            assert!(s.contains('.') && s.contains('E'), "{s}");
            assert_eq!(s.parse::<f64>().unwrap(), x);
        }
    }

    /// Parameter Data lines per entity label (`MEMBER`, `PATCH`, `NET`) of an IGES file.
    fn lines_per_label(text: &str) -> std::collections::BTreeMap<String, usize> {
        let d: Vec<&str> = text.lines().filter(|l| l.as_bytes()[72] == b'D').collect();
        let mut out = std::collections::BTreeMap::new();
        for l in text.lines().filter(|l| l.as_bytes()[72] == b'P') {
            let de: usize = l[65..72].trim().parse().unwrap();
            let label = d[de][56..64].trim().to_string();
            *out.entry(label).or_insert(0) += 1;
        }
        out
    }

    #[test]
    fn the_net_entity_grows_linearly_with_the_faces() {
        use crate::surface::tests::square_net as net;
        let mut lines = Vec::new();
        for n in [6, 12] {
            for flat in [false, true] {
                let s = net(n, flat);
                let patches = s.patch_bsplines().unwrap();
                let whole = s.net_bspline().unwrap();
                let mut out = Vec::new();
                let curves = s.member_bsplines();
                write_iges(&mut out, &curves, &patches, whole.surface(), &options()).unwrap();
                let per = lines_per_label(&String::from_utf8(out).unwrap());
                let (patch, whole) = (per["PATCH"], per.get("NET").copied().unwrap_or(0));
                // The curved nets' exact surface is over budget and left out; the flat ones'
                // is written, at most twice the patches.
                assert_eq!(whole == 0, !flat, "{n} x {n}, flat {flat}: {per:?}");
                assert!(whole <= 2 * patch, "{n} x {n}, flat {flat}: {per:?}");
                lines.push(per.values().sum::<usize>());
            }
        }
        // Four times the faces, about four times the lines (members, patches, net).
        for k in 0..2 {
            let ratio = lines[k + 2] as f64 / lines[k] as f64;
            assert!((3.5..4.5).contains(&ratio), "{lines:?}");
        }
    }
}
