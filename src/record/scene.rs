//! The manipulator's backbone as a Foxglove-native 3-D message, `foxglove.SceneUpdate`, in
//! Foxglove's JSON encoding, for the MCAP recording: Foxglove's 3D panel draws it (channel
//! schema name `foxglove.SceneUpdate`, schema encoding `jsonschema` with
//! [`SCENE_UPDATE_SCHEMA`], message encoding `json`).
//!
//! The forward kinematics are the browser dashboard's (`web/js/backbone.js`, `chain`), point
//! for point: k chained constant-curvature arcs. Section j, with curvature (kx, ky) and
//! strain eps, is an arc of length lb_j (1 - eps) in the plane of direction atan2(ky, kx) of
//! its base frame, bending towards -(kx, ky) by the angle |kappa| lb_j (1 - eps); its tip
//! frame is the next section's base frame. The base frame is the world's, z out of the base;
//! planar designs (q = [kappa, eps] per section) bend in the x-z plane. A q with a value that
//! is not a finite number draws nothing (no NaN ever reaches the JSON, where serde_json would
//! write it as `null`, which Foxglove rejects).
//!
//! This runs on the recorder's writer thread: it allocates (the points) and must never be
//! called from the real-time control thread. The JSON is written straight from borrowed
//! structs ([`write_scene_update`]), with no [`serde_json::Value`] in between.

use serde::{Serialize, Serializer};
#[cfg(test)]
use serde_json::Value;

use crate::config::Config;
use crate::model::Q;
use crate::model::dense::{add, cross, scale};

/// The JSON Schema of `foxglove.SceneUpdate`, verbatim from Foxglove's `@foxglove/schemas`
/// npm package, version 2.1.0 (`SceneUpdate` of its `jsonschema` export, written out with
/// `JSON.stringify(s, null, 2)`), generated from <https://github.com/foxglove/foxglove-sdk>;
/// MIT licensed (the package's `license` field; <https://www.npmjs.com/package/@foxglove/schemas>).
pub const SCENE_UPDATE_SCHEMA: &str = include_str!("foxglove_scene_update.schema.json");

/// The frame every entity is drawn in: the manipulator's base, z out of it.
pub const FRAME_ID: &str = "tendon_base";
/// The entity's id (replaced by each message).
pub const ENTITY_ID: &str = "backbone";
/// Segments per section of the drawn arcs (the dashboard's `SAMPLES`).
pub const SEGMENTS_PER_SECTION: usize = 40;
/// Line thickness of the commanded backbone [m].
const THICKNESS: f64 = 0.002;
/// Line thickness of the measured backbone [m].
const MEASURED_THICKNESS: f64 = 0.0015;
/// Diameter of the sphere at each section's tip [m].
const TIP_DIAMETER: f64 = 0.005;

/// The dashboard's section colours (`web/js/sections.js` `SECTION_COLOURS`), base first, as
/// RGB in [0, 1].
const SECTION_COLOURS: [[f64; 3]; 4] = [
    [0x2f as f64 / 255.0, 0x7d as f64 / 255.0, 0xd1 as f64 / 255.0],
    [0x1f as f64 / 255.0, 0x8a as f64 / 255.0, 0x4c as f64 / 255.0],
    [0xb4 as f64 / 255.0, 0x53 as f64 / 255.0, 0x09 as f64 / 255.0],
    [0x7c as f64 / 255.0, 0x3a as f64 / 255.0, 0xed as f64 / 255.0],
];
/// The dashboard's colour of the measured backbone (#c62828).
const MEASURED_COLOUR: [f64; 3] = [0xc6 as f64 / 255.0, 0x28 as f64 / 255.0, 0x28 as f64 / 255.0];

type V3 = [f64; 3];
/// A rotation by its columns (the frame's axes in the world), as backbone.js.
type R3 = [V3; 3];

const IDENTITY: R3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// R v.
fn apply(r: &R3, v: V3) -> V3 {
    add(add(scale(r[0], v[0]), scale(r[1], v[1])), scale(r[2], v[2]))
}

/// a . b, summed in this order (the model's `dense::dot` starts from 0.0, which would
/// turn a -0.0 into 0.0 in the scene's JSON).
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// v rotated about the unit axis a by th (Rodrigues).
fn rotate(v: V3, a: V3, th: f64) -> V3 {
    let (s, c) = th.sin_cos();
    add(add(scale(v, c), scale(cross(a, v), s)), scale(a, dot(a, v) * (1.0 - c)))
}

/// One section's arc from the base frame (p, r): `segments + 1` frames, base to tip.
/// `k` = [kx, ky] [1/m], `s` its drawn length [m] (backbone.js `arcFrames`).
fn arc_frames(p: V3, r: R3, k: [f64; 2], s: f64, segments: usize) -> Vec<(V3, R3)> {
    let n = k[0].hypot(k[1]);
    (0..=segments)
        .map(|i| {
            let si = s * i as f64 / segments as f64;
            if n < 1e-9 {
                return (add(p, scale(r[2], si)), r);
            }
            // In the base frame: towards b = -(kx, ky)/|k|, rotating about a = z x b.
            let b = [-k[0] / n, -k[1] / n, 0.0];
            let a = [-b[1], b[0], 0.0];
            let th = n * si;
            let local = add(scale(b, (1.0 - th.cos()) / n), [0.0, 0.0, th.sin() / n]);
            let aw = apply(&r, a);
            (add(p, apply(&r, local)), [rotate(r[0], aw, th), rotate(r[1], aw, th), rotate(r[2], aw, th)])
        })
        .collect()
}

/// Each section's points, base to tip (`segments + 1` each, the first of section j + 1 the
/// tip of section j), or None when q does not fit the design (its k and rows per section)
/// or some value (q, a bending length, a point) is not a finite number.
fn section_points(cfg: &Config, q: &Q, segments: usize) -> Option<Vec<Vec<V3>>> {
    let segments = segments.max(1);
    let sections = cfg.manipulator.section_configs();
    let sec_m = if cfg.is_spatial() { 3 } else { 2 };
    if q.m != sections.len() * sec_m {
        return None;
    }
    let (mut p, mut r) = ([0.0; 3], IDENTITY);
    let mut out = Vec::with_capacity(sections.len());
    for (j, sec) in sections.iter().enumerate() {
        let qj = q.section(j, sec_m);
        let (k, e, lb) = (qj.kappa(), qj.eps(), sec.bending_length);
        if ![k[0], k[1], e, lb].iter().all(|v| v.is_finite()) {
            return None;
        }
        let frames = arc_frames(p, r, k, lb * (1.0 - e), segments);
        (p, r) = frames[frames.len() - 1];
        let pts: Vec<V3> = frames.into_iter().map(|(p, _)| p).collect();
        if !pts.iter().flatten().all(|v| v.is_finite()) {
            return None;
        }
        out.push(pts);
    }
    Some(out)
}

/// Points along the backbone of `q` (all sections, base first) in the base frame \[m\]: the
/// base (0, 0, 0) first, then `per_section` segments of each section (at least 1), so
/// `1 + k per_section` points, the last the distal tip. Empty when q does not fit the design
/// or holds a value that is not a finite number.
pub fn backbone_points(cfg: &Config, q: &Q, per_section: usize) -> Vec<[f64; 3]> {
    let Some(secs) = section_points(cfg, q, per_section) else {
        return Vec::new();
    };
    let mut out = vec![[0.0; 3]];
    for s in secs {
        out.extend_from_slice(&s[1..]);
    }
    out
}

/// `{"x", "y", "z"}`.
#[derive(Serialize)]
struct Vec3 {
    x: f64,
    y: f64,
    z: f64,
}

impl From<V3> for Vec3 {
    fn from(p: V3) -> Vec3 {
        Vec3 { x: p[0], y: p[1], z: p[2] }
    }
}

/// `{"x", "y", "z", "w"}`.
#[derive(Serialize)]
struct Quaternion {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Serialize)]
struct Pose {
    position: Vec3,
    orientation: Quaternion,
}

fn pose_at(p: V3) -> Pose {
    Pose { position: p.into(), orientation: Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 } }
}

/// `{"r", "g", "b", "a"}`.
#[derive(Serialize)]
struct Colour {
    r: f64,
    g: f64,
    b: f64,
    a: f64,
}

fn colour(c: [f64; 3], a: f64) -> Colour {
    Colour { r: c[0], g: c[1], b: c[2], a }
}

/// Points as an array of [`Vec3`], from the slice as it is.
struct Points<'a>(&'a [V3]);

impl Serialize for Points<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.0.iter().map(|&p| Vec3::from(p)))
    }
}

/// A `foxglove.LinePrimitive` LINE_STRIP (type 0).
#[derive(Serialize)]
struct Line<'a> {
    #[serde(rename = "type")]
    kind: u8,
    pose: Pose,
    thickness: f64,
    scale_invariant: bool,
    points: Points<'a>,
    color: Colour,
    colors: [u8; 0],
    indices: [u8; 0],
}

/// A `foxglove.LinePrimitive` LINE_STRIP (type 0) through `pts`.
fn line_strip(pts: &[V3], thickness: f64, c: Colour) -> Line<'_> {
    Line {
        kind: 0,
        pose: pose_at([0.0; 3]),
        thickness,
        scale_invariant: false,
        points: Points(pts),
        color: c,
        colors: [],
        indices: [],
    }
}

/// A `foxglove.SpherePrimitive`.
#[derive(Serialize)]
struct Sphere {
    pose: Pose,
    size: Vec3,
    color: Colour,
}

/// A `foxglove.SpherePrimitive` of diameter `d` at `p`.
fn sphere(p: V3, d: f64, c: Colour) -> Sphere {
    Sphere { pose: pose_at(p), size: [d, d, d].into(), color: c }
}

/// `{"sec", "nsec"}`.
#[derive(Serialize)]
struct Time {
    sec: u64,
    nsec: u64,
}

/// A `foxglove.SceneEntity`.
#[derive(Serialize)]
struct Entity<'a> {
    timestamp: Time,
    frame_id: &'static str,
    id: &'static str,
    lifetime: Time,
    frame_locked: bool,
    metadata: [u8; 0],
    arrows: [u8; 0],
    cubes: [u8; 0],
    spheres: Vec<Sphere>,
    cylinders: [u8; 0],
    lines: Vec<Line<'a>>,
    triangles: [u8; 0],
    texts: [u8; 0],
    models: [u8; 0],
}

/// A `foxglove.SceneUpdate` of one entity.
#[derive(Serialize)]
struct SceneUpdate<'a> {
    deletions: [u8; 0],
    entities: [Entity<'a>; 1],
}

/// A `foxglove.SceneUpdate` (JSON encoding) of one entity, id [`ENTITY_ID`] in frame
/// [`FRAME_ID`], at `t_ns` [ns since the epoch], replacing the previous one, appended to
/// `out`: a LINE_STRIP per section of q in the section's dashboard colour, a sphere at each
/// section's tip, and, when `measured` is given, the measured backbone as one thinner red
/// line. A q (or measured q) that does not fit the design or holds a non-finite value draws
/// no line and no sphere.
pub fn write_scene_update(
    out: &mut Vec<u8>,
    cfg: &Config,
    q: &Q,
    measured: Option<&Q>,
    t_ns: u64,
) -> serde_json::Result<()> {
    let secs = section_points(cfg, q, SEGMENTS_PER_SECTION).unwrap_or_default();
    let measured = measured.map(|m| backbone_points(cfg, m, SEGMENTS_PER_SECTION)).unwrap_or_default();
    let mut lines = Vec::with_capacity(secs.len() + 1);
    let mut spheres = Vec::with_capacity(secs.len());
    for (j, pts) in secs.iter().enumerate() {
        let c = SECTION_COLOURS[j % SECTION_COLOURS.len()];
        lines.push(line_strip(pts, THICKNESS, colour(c, 1.0)));
        spheres.push(sphere(pts[pts.len() - 1], TIP_DIAMETER, colour(c, 1.0)));
    }
    if !measured.is_empty() {
        lines.push(line_strip(&measured, MEASURED_THICKNESS, colour(MEASURED_COLOUR, 0.9)));
    }
    let msg = SceneUpdate {
        deletions: [],
        entities: [Entity {
            timestamp: Time { sec: t_ns / 1_000_000_000, nsec: t_ns % 1_000_000_000 },
            frame_id: FRAME_ID,
            id: ENTITY_ID,
            lifetime: Time { sec: 0, nsec: 0 },
            frame_locked: false,
            metadata: [],
            arrows: [],
            cubes: [],
            spheres,
            cylinders: [],
            lines,
            triangles: [],
            texts: [],
            models: [],
        }],
    };
    serde_json::to_writer(out, &msg)
}

/// The scene as a [`serde_json::Value`]: [`write_scene_update`]'s bytes, parsed.
#[cfg(test)]
pub fn scene_update(cfg: &Config, q: &Q, measured: Option<&Q>, t_ns: u64) -> Value {
    let mut out = Vec::new();
    write_scene_update(&mut out, cfg, q, measured, t_ns).unwrap();
    serde_json::from_slice(&out).unwrap()
}

/// The builder of the scene before [`write_scene_update`], through [`serde_json::Value`]s:
/// the reference its bytes are checked against.
#[cfg(test)]
pub(crate) mod reference {
    use super::*;
    use serde_json::json;

    pub(crate) fn vec3(p: V3) -> Value {
        json!({ "x": p[0], "y": p[1], "z": p[2] })
    }

    fn colour(c: [f64; 3], a: f64) -> Value {
        json!({ "r": c[0], "g": c[1], "b": c[2], "a": a })
    }

    fn identity_pose() -> Value {
        json!({ "position": vec3([0.0; 3]), "orientation": { "x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0 } })
    }

    fn pose_at(p: V3) -> Value {
        json!({ "position": vec3(p), "orientation": { "x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0 } })
    }

    /// A `foxglove.LinePrimitive` LINE_STRIP (type 0) through `pts`.
    fn line_strip(pts: &[V3], thickness: f64, c: Value) -> Value {
        json!({
            "type": 0,
            "pose": identity_pose(),
            "thickness": thickness,
            "scale_invariant": false,
            "points": pts.iter().map(|&p| vec3(p)).collect::<Vec<_>>(),
            "color": c,
            "colors": [],
            "indices": [],
        })
    }

    /// A `foxglove.SpherePrimitive` of diameter `d` at `p`.
    fn sphere(p: V3, d: f64, c: Value) -> Value {
        json!({ "pose": pose_at(p), "size": vec3([d, d, d]), "color": c })
    }

    /// A `foxglove.SceneUpdate` (JSON encoding) of one entity, id [`ENTITY_ID`] in frame
    /// [`FRAME_ID`], at `t_ns` [ns since the epoch], replacing the previous one: a LINE_STRIP per
    /// section of q in the section's dashboard colour, a sphere at each section's tip, and, when
    /// `measured` is given, the measured backbone as one thinner red line. A q (or measured q)
    /// that does not fit the design or holds a non-finite value draws no line and no sphere.
    pub fn scene_update(cfg: &Config, q: &Q, measured: Option<&Q>, t_ns: u64) -> Value {
        let mut lines = Vec::new();
        let mut spheres = Vec::new();
        if let Some(secs) = section_points(cfg, q, SEGMENTS_PER_SECTION) {
            for (j, pts) in secs.iter().enumerate() {
                let c = SECTION_COLOURS[j % SECTION_COLOURS.len()];
                lines.push(line_strip(pts, THICKNESS, colour(c, 1.0)));
                spheres.push(sphere(pts[pts.len() - 1], TIP_DIAMETER, colour(c, 1.0)));
            }
        }
        if let Some(m) = measured {
            let pts = backbone_points(cfg, m, SEGMENTS_PER_SECTION);
            if !pts.is_empty() {
                lines.push(line_strip(&pts, MEASURED_THICKNESS, colour(MEASURED_COLOUR, 0.9)));
            }
        }
        let stamp = json!({ "sec": t_ns / 1_000_000_000, "nsec": t_ns % 1_000_000_000 });
        json!({
            "deletions": [],
            "entities": [{
                "timestamp": stamp,
                "frame_id": FRAME_ID,
                "id": ENTITY_ID,
                "lifetime": { "sec": 0, "nsec": 0 },
                "frame_locked": false,
                "metadata": [],
                "arrows": [],
                "cubes": [],
                "spheres": spheres,
                "cylinders": [],
                "lines": lines,
                "triangles": [],
                "texts": [],
                "models": [],
            }],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ManipulatorConfig, Position, SectionConfig, TendonConfig};
    use serde_json::json;
    use std::f64::consts::PI;

    /// A design of sections with bending lengths `lbs` (base first), spatial or planar.
    fn design(lbs: &[f64], spatial: bool) -> Config {
        let mut cfg = Config::default_config();
        let pos = |x: f64, y: f64| if spatial { Position::Spatial([x, y]) } else { Position::Planar(x) };
        let tendons = (0..3)
            .map(|i| {
                let a = 2.0 * PI * i as f64 / 3.0;
                TendonConfig::new(format!("t{i}"), pos(0.001 * a.cos(), 0.001 * a.sin()), 1e4, 1.0, i as u8 + 1)
            })
            .collect();
        let sections = lbs.iter().map(|&lb| SectionConfig::new(1e-4, 1e3, lb, lb)).collect();
        cfg.manipulator = ManipulatorConfig::coupled(sections, tendons);
        cfg
    }

    /// q of spatial sections ([kx, ky, eps] each).
    fn q_spatial(secs: &[[f64; 3]]) -> Q {
        let v: Vec<f64> = secs.iter().flatten().copied().collect();
        Q { k: secs.len(), ..Q::from_slice(&v) }
    }

    fn close(a: V3, b: V3) {
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() < 1e-12, "{a:?} != {b:?}");
        }
    }

    #[test]
    fn straight_section_is_along_z_shortened_by_the_strain() {
        // kappa = 0, eps = 0.1, lb = 0.05: a straight line up z of length 0.05 (1 - 0.1) = 0.045.
        let cfg = design(&[0.05], true);
        let pts = backbone_points(&cfg, &q_spatial(&[[0.0, 0.0, 0.1]]), 4);
        assert_eq!(pts.len(), 5);
        for (i, p) in pts.iter().enumerate() {
            close(*p, [0.0, 0.0, 0.045 * i as f64 / 4.0]);
        }
    }

    #[test]
    fn quarter_circle_bends_towards_minus_kappa() {
        // kappa = [pi/(2 lb), 0], eps = 0: a quarter circle of radius r = 2 lb/pi bending towards
        // -x (backbone.js: towards -(kx, ky)): the tip at (-r, 0, r), the middle (th = pi/4) at
        // (-r (1 - cos pi/4), 0, r sin pi/4).
        let lb = 0.05;
        let r = 2.0 * lb / PI;
        let cfg = design(&[lb], true);
        let pts = backbone_points(&cfg, &q_spatial(&[[PI / (2.0 * lb), 0.0, 0.0]]), 2);
        assert_eq!(pts.len(), 3);
        close(pts[0], [0.0; 3]);
        close(pts[1], [-r * (1.0 - (PI / 4.0).cos()), 0.0, r * (PI / 4.0).sin()]);
        close(pts[2], [-r, 0.0, r]);
        // Bending about y: kappa = [0, pi/(2 lb)] goes towards -y, tip (0, -r, r).
        let pts = backbone_points(&cfg, &q_spatial(&[[0.0, PI / (2.0 * lb), 0.0]]), 2);
        close(pts[2], [0.0, -r, r]);
        // With strain, the arc length lb (1 - eps) at the same curvature: eps = 0.5 is an eighth
        // of a circle, the tip at (-r (1 - cos pi/4), 0, r sin pi/4).
        let pts = backbone_points(&cfg, &q_spatial(&[[PI / (2.0 * lb), 0.0, 0.5]]), 1);
        close(pts[1], [-r * (1.0 - (PI / 4.0).cos()), 0.0, r * (PI / 4.0).sin()]);
    }

    #[test]
    fn distal_section_starts_at_the_proximal_tip_in_its_rotated_frame() {
        // Proximal: quarter circle towards -x, lb1 = 0.06, r1 = 2 lb1/pi: tip p1 = (-r1, 0, r1),
        // its frame rotated by pi/2 about -y: x' = (0, 0, 1), y' = (0, 1, 0), z' = (-1, 0, 0).
        let (lb1, lb2) = (0.06, 0.04);
        let (r1, r2) = (2.0 * lb1 / PI, 2.0 * lb2 / PI);
        let cfg = design(&[lb1, lb2], true);
        // Distal: quarter circle towards its own -x: local tip (-r2, 0, r2), in the world
        // p1 - r2 x' + r2 z' = (-r1 - r2, 0, r1 - r2).
        let q = q_spatial(&[[PI / (2.0 * lb1), 0.0, 0.0], [PI / (2.0 * lb2), 0.0, 0.0]]);
        let pts = backbone_points(&cfg, &q, 3);
        assert_eq!(pts.len(), 7);
        close(pts[3], [-r1, 0.0, r1]);
        close(pts[6], [-r1 - r2, 0.0, r1 - r2]);
        // Distal straight: along z' = -x from p1, length lb2.
        let q = q_spatial(&[[PI / (2.0 * lb1), 0.0, 0.0], [0.0, 0.0, 0.0]]);
        close(backbone_points(&cfg, &q, 3)[6], [-r1 - lb2, 0.0, r1]);
        // Distal towards its own -y (= world -y): local tip (0, -r2, r2), in the world
        // p1 - r2 y' + r2 z' = (-r1 - r2, -r2, r1).
        let q = q_spatial(&[[PI / (2.0 * lb1), 0.0, 0.0], [0.0, PI / (2.0 * lb2), 0.0]]);
        close(backbone_points(&cfg, &q, 3)[6], [-r1 - r2, -r2, r1]);
        // The scene: a line per section, the distal's first point the proximal's last, a
        // sphere at each tip.
        let s = scene_update(&cfg, &q, None, 0);
        let e = &s["entities"][0];
        let lines = e["lines"].as_array().unwrap();
        assert_eq!(lines.len(), 2);
        let (l0, l1) = (lines[0]["points"].as_array().unwrap(), lines[1]["points"].as_array().unwrap());
        assert_eq!(l0.len(), SEGMENTS_PER_SECTION + 1);
        assert_eq!(l0.last(), l1.first());
        assert_ne!(lines[0]["color"], lines[1]["color"]);
        let tip = &e["spheres"][1]["pose"]["position"];
        close(
            [tip["x"].as_f64().unwrap(), tip["y"].as_f64().unwrap(), tip["z"].as_f64().unwrap()],
            [-r1 - r2, -r2, r1],
        );
    }

    #[test]
    fn same_points_as_the_dashboard() {
        // Printed by node from web/js/backbone.js `chain` (its SAMPLES = 40) for
        // q = [{kappa: [10, -5], eps: 0.01}, {kappa: [20, 3], eps: 0.02}], lengths [0.06, 0.04]:
        // frames[j][20].p and frames[j][40].p of each section j.
        let cfg = design(&[0.06, 0.04], true);
        let q = q_spatial(&[[10.0, -5.0, 0.01], [20.0, 3.0, 0.02]]);
        let pts = backbone_points(&cfg, &q, 40);
        close(pts[20], [-0.00437007350802328, 0.00218503675401164, 0.029157207917129984]);
        close(pts[40], [-0.01700285547045495, 0.008501427735227475, 0.055128937287095565]);
        close(pts[60], [-0.030722624646467855, 0.012896796444013049, 0.06822874479643169]);
        close(pts[80], [-0.04870528064336428, 0.014876761413143732, 0.07543014126720071]);
    }

    #[test]
    fn planar_design_bends_in_the_x_z_plane() {
        // Planar q = [kappa, eps] per section; kappa = pi/(2 lb) is the quarter circle to (-r, 0, r),
        // kappa < 0 the mirror image (r, 0, r).
        let lb = 0.05;
        let r = 2.0 * lb / PI;
        let cfg = design(&[lb], false);
        let pts = backbone_points(&cfg, &Q::planar(PI / (2.0 * lb), 0.0), 8);
        close(pts[8], [-r, 0.0, r]);
        assert!(pts.iter().all(|p| p[1] == 0.0));
        close(backbone_points(&cfg, &Q::planar(-PI / (2.0 * lb), 0.0), 8)[8], [r, 0.0, r]);
        // Two planar quarter circles of one length: a half circle ending at (-2r, 0, 0).
        let cfg = design(&[lb, lb], false);
        let q = Q { k: 2, ..Q::from_slice(&[PI / (2.0 * lb), 0.0, PI / (2.0 * lb), 0.0]) };
        close(*backbone_points(&cfg, &q, 8).last().unwrap(), [-2.0 * r, 0.0, 0.0]);
        // A spatial q on a planar design does not fit: nothing.
        assert!(backbone_points(&cfg, &q_spatial(&[[1.0, 0.0, 0.0]; 2]), 8).is_empty());
    }

    #[test]
    fn random_q_in_range_gives_finite_points() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for spatial in [true, false] {
            for k in 1..=3 {
                let lbs: Vec<f64> = (0..k).map(|_| rng.random_range(0.001..0.2)).collect();
                let cfg = design(&lbs, spatial);
                let sec_m = if spatial { 3 } else { 2 };
                for _ in 0..200 {
                    let v: Vec<f64> = (0..k * sec_m)
                        .map(|i| {
                            if i % sec_m == sec_m - 1 {
                                rng.random_range(-0.1..0.5)
                            } else {
                                rng.random_range(-200.0..200.0)
                            }
                        })
                        .collect();
                    let q = Q { k, ..Q::from_slice(&v) };
                    let pts = backbone_points(&cfg, &q, 16);
                    assert_eq!(pts.len(), 1 + 16 * k);
                    assert!(pts.iter().flatten().all(|x| x.is_finite()));
                    let s = serde_json::to_string(&scene_update(&cfg, &q, Some(&q), 1)).unwrap();
                    assert!(!s.contains("null"));
                }
            }
        }
    }

    #[test]
    fn scene_bytes_parse_to_what_the_value_builder_gave() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let odd = [0.0, -0.0, -3.0, 1e-12, f64::NAN, f64::INFINITY];
        for spatial in [true, false] {
            for k in 1..=crate::model::S_MAX {
                let lbs: Vec<f64> = (0..k).map(|_| rng.random_range(0.001..0.2)).collect();
                let cfg = design(&lbs, spatial);
                let sec_m = if spatial { 3 } else { 2 };
                for case in 0..(20 + odd.len()) {
                    let v: Vec<f64> = (0..k * sec_m)
                        .map(|i| match odd.get(case) {
                            Some(&x) if i == 0 => x,
                            Some(_) => 0.0,
                            None if i % sec_m == sec_m - 1 => rng.random_range(-0.1..0.5),
                            None => rng.random_range(-200.0..200.0),
                        })
                        .collect();
                    let q = Q { k, ..Q::from_slice(&v) };
                    let other = Q { k, ..Q::from_slice(&v.iter().map(|x| -0.5 * x).collect::<Vec<_>>()) };
                    for (m, t_ns) in [(None, 0), (Some(&other), 1_700_000_000_123_456_789), (Some(&q), u64::MAX)] {
                        assert_eq!(scene_update(&cfg, &q, m, t_ns), reference::scene_update(&cfg, &q, m, t_ns));
                    }
                }
            }
        }
        // A q of the wrong size: an empty scene, as before.
        let cfg = design(&[0.05, 0.05], true);
        let q = q_spatial(&[[1.0, 0.0, 0.0]]);
        assert_eq!(scene_update(&cfg, &q, Some(&q), 3), reference::scene_update(&cfg, &q, Some(&q), 3));
    }

    #[test]
    fn nan_q_draws_nothing() {
        let cfg = design(&[0.06, 0.04], true);
        let good = q_spatial(&[[1.0, 2.0, 0.01], [3.0, -1.0, 0.0]]);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for i in 0..6 {
                let mut q = good;
                q.v[i] = bad;
                assert!(backbone_points(&cfg, &q, 10).is_empty());
                let s = scene_update(&cfg, &q, Some(&q), 5);
                let e = &s["entities"][0];
                assert!(e["lines"].as_array().unwrap().is_empty());
                assert!(e["spheres"].as_array().unwrap().is_empty());
                assert!(!serde_json::to_string(&s).unwrap().contains("null"));
                // A good q with a bad measured: q drawn, measured not.
                let s = scene_update(&cfg, &good, Some(&q), 5);
                assert_eq!(s["entities"][0]["lines"].as_array().unwrap().len(), 2);
                assert!(!serde_json::to_string(&s).unwrap().contains("null"));
            }
        }
        // A NaN bending length (a one-section form with its scalar missing) draws nothing too.
        let mut cfg = design(&[0.05], true);
        cfg.manipulator.sections[0].bending_length = f64::NAN;
        assert!(backbone_points(&cfg, &q_spatial(&[[0.0, 0.0, 0.0]]), 3).is_empty());
    }

    /// `v` against the JSON Schema `schema`, structurally: every `required` key present, types,
    /// `oneOf` consts, `minimum`/`maximum`, recursively through `properties` and `items`.
    fn check(schema: &Value, v: &Value, path: &str, errs: &mut Vec<String>) {
        if let Some(alts) = schema.get("oneOf").and_then(Value::as_array) {
            if !alts.iter().any(|a| a.get("const") == Some(v)) {
                errs.push(format!("{path}: {v} is none of the oneOf consts"));
            }
        }
        let ok = match schema.get("type").and_then(Value::as_str) {
            Some("object") => v.is_object(),
            Some("array") => v.is_array(),
            Some("string") => v.is_string(),
            Some("boolean") => v.is_boolean(),
            Some("integer") => v.is_u64() || v.is_i64(),
            Some("number") => v.as_f64().is_some_and(f64::is_finite),
            _ => true,
        };
        if !ok {
            errs.push(format!("{path}: {v} is not of type {}", schema["type"]));
            return;
        }
        if let (Some(min), Some(x)) = (schema.get("minimum").and_then(Value::as_f64), v.as_f64()) {
            if x < min {
                errs.push(format!("{path}: {x} < {min}"));
            }
        }
        if let (Some(max), Some(x)) = (schema.get("maximum").and_then(Value::as_f64), v.as_f64()) {
            if x > max {
                errs.push(format!("{path}: {x} > {max}"));
            }
        }
        if let Some(obj) = v.as_object() {
            for key in schema.get("required").and_then(Value::as_array).into_iter().flatten() {
                let key = key.as_str().unwrap();
                if !obj.contains_key(key) {
                    errs.push(format!("{path}: missing required {key}"));
                }
            }
            let props = schema.get("properties").and_then(Value::as_object);
            for (key, val) in obj {
                match props.and_then(|p| p.get(key)) {
                    Some(s) => check(s, val, &format!("{path}.{key}"), errs),
                    None => errs.push(format!("{path}: {key} is not in the schema")),
                }
            }
        }
        if let (Some(items), Some(arr)) = (schema.get("items"), v.as_array()) {
            for (i, x) in arr.iter().enumerate() {
                check(items, x, &format!("{path}[{i}]"), errs);
            }
        }
    }

    #[test]
    fn scene_update_matches_the_schema() {
        let schema: Value = serde_json::from_str(SCENE_UPDATE_SCHEMA).unwrap();
        assert_eq!(schema["title"], "foxglove.SceneUpdate");
        let cfg = design(&[0.06, 0.04], true);
        let q = q_spatial(&[[10.0, -5.0, 0.01], [20.0, 3.0, 0.02]]);
        let meas = q_spatial(&[[9.0, -4.0, 0.01], [21.0, 2.0, 0.02]]);
        for (m, n_lines) in [(None, 2), (Some(&meas), 3)] {
            let t_ns = 1_700_000_000_123_456_789;
            let s = scene_update(&cfg, &q, m, t_ns);
            let mut errs = Vec::new();
            check(&schema, &s, "", &mut errs);
            assert!(errs.is_empty(), "{errs:#?}");
            let e = &s["entities"][0];
            assert_eq!(e["timestamp"], json!({ "sec": 1_700_000_000u64, "nsec": 123_456_789 }));
            assert_eq!(e["frame_id"], FRAME_ID);
            assert_eq!(e["id"], ENTITY_ID);
            assert_eq!(e["lines"].as_array().unwrap().len(), n_lines);
            assert_eq!(e["spheres"].as_array().unwrap().len(), 2);
            // The commanded lines are the backbone's points.
            let pts = backbone_points(&cfg, &q, SEGMENTS_PER_SECTION);
            let last = e["lines"][1]["points"].as_array().unwrap().last().unwrap().clone();
            assert_eq!(last, reference::vec3(*pts.last().unwrap()));
        }
        // The checker itself catches a missing key and a wrong enum value.
        let mut s = scene_update(&cfg, &q, None, 0);
        s["entities"][0].as_object_mut().unwrap().remove("models");
        s["entities"][0]["lines"][0]["type"] = json!(7);
        let mut errs = Vec::new();
        check(&schema, &s, "", &mut errs);
        assert_eq!(errs.len(), 2, "{errs:#?}");
        // A NaN scene is still a valid message (no lines, no spheres).
        let nan = q_spatial(&[[f64::NAN, 0.0, 0.0], [0.0, 0.0, 0.0]]);
        let mut errs = Vec::new();
        check(&schema, &scene_update(&cfg, &nan, Some(&nan), 0), "", &mut errs);
        assert!(errs.is_empty(), "{errs:#?}");
    }
}
