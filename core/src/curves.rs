//! Reference curves: a 3D polyline resampled to uniform arc length ([`Curve`]), its CSV form, and a
//! library of named curves sized for the Geomagic Touch workspace (about ±80 mm), each starting at its
//! first point. Units are mm. Geometry queries on a curve (closest point, curvature) live in
//! [`crate::features`].

use serde::Serialize;

use crate::V3;

/// Default resampling spacing (mm) for CSV and library curves.
pub const DEFAULT_SPACING_MM: f64 = 1.0;
/// Largest number of resampled points a curve may have (guards against a tiny spacing).
pub const MAX_POINTS: usize = 200_000;
/// First and last input points closer than this (mm) make the curve closed.
pub const CLOSED_TOL_MM: f64 = 1e-6;
/// Number of segments used to sample a parametric library curve before resampling.
const DENSE_SEGMENTS: usize = 8000;

/// What went wrong building or parsing a curve.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CurveError {
    /// Fewer than two input points.
    #[error("a curve needs at least 2 points, got {0}")]
    TooFewPoints(usize),
    /// An input point has a NaN or infinite coordinate.
    #[error("point {index} has a non-finite coordinate")]
    NonFinite {
        /// Zero-based index of the offending input point.
        index: usize,
    },
    /// Spacing is not a positive finite number.
    #[error("spacing must be finite and > 0 mm, got {0}")]
    BadSpacing(f64),
    /// All input points coincide.
    #[error("the curve has zero length")]
    ZeroLength,
    /// The spacing is too fine for the curve's length.
    #[error("the curve would need {0} points at this spacing (at most {MAX_POINTS})")]
    TooManyPoints(usize),
    /// A CSV line could not be read; `line` and `column` are 1-based.
    #[error("line {line}, column {column} ({field}): {message}")]
    Csv {
        /// 1-based line number in the input text.
        line: usize,
        /// 1-based column (field) number.
        column: usize,
        /// Column name: `x`, `y`, `z` or `extra`.
        field: &'static str,
        /// What is wrong with it.
        message: String,
    },
    /// No library curve has this name.
    #[error("unknown curve {name:?}; known curves: {known}")]
    UnknownCurve {
        /// The name asked for.
        name: String,
        /// Comma-separated list of library names.
        known: String,
    },
    /// A parameter the curve does not take.
    #[error("curve {curve:?} has no parameter {param:?}; it takes: {known}")]
    UnknownParam {
        /// Curve name.
        curve: String,
        /// The parameter asked for.
        param: String,
        /// Comma-separated list of the curve's parameters.
        known: String,
    },
    /// A parameter value out of range or malformed.
    #[error("curve {curve:?}, parameter {param:?}: {message}")]
    BadParam {
        /// Curve name.
        curve: String,
        /// Parameter name.
        param: String,
        /// What is wrong with the value.
        message: String,
    },
}

/// A 3D polyline resampled to uniform arc length.
///
/// Invariants: at least two points; `points[k]` lies at arc length `k * spacing` along the input polyline;
/// the last point is at `length`; for a closed curve the last point equals the first.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Curve {
    /// Resampled vertices (mm); consecutive ones are `spacing` apart along the input polyline.
    points: Vec<V3>,
    /// Actual arc-length step (mm): the requested spacing shrunk so that it divides the length.
    spacing: f64,
    /// Whether the curve is a loop (first input point == last), so arc length wraps.
    closed: bool,
    /// Total arc length (mm) of the input polyline.
    length: f64,
}

impl Curve {
    /// Resample a polyline to uniform arc length, with a step at most `spacing` mm.
    ///
    /// Consecutive duplicate points are ignored. The curve is closed when its first and last input points
    /// are within [`CLOSED_TOL_MM`].
    pub fn from_points(points: &[V3], spacing: f64) -> Result<Curve, CurveError> {
        if !(spacing.is_finite() && spacing > 0.0) {
            return Err(CurveError::BadSpacing(spacing));
        }
        if points.len() < 2 {
            return Err(CurveError::TooFewPoints(points.len()));
        }
        if let Some(index) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(CurveError::NonFinite { index });
        }
        let mut pts: Vec<V3> = Vec::with_capacity(points.len());
        let mut cum: Vec<f64> = Vec::with_capacity(points.len());
        for &p in points {
            match pts.last() {
                None => {
                    pts.push(p);
                    cum.push(0.0);
                }
                Some(&q) => {
                    let d = p.metric_distance(&q);
                    if d > 0.0 {
                        pts.push(p);
                        cum.push(cum[cum.len() - 1] + d);
                    }
                }
            }
        }
        let length = cum[cum.len() - 1];
        if pts.len() < 2 || length <= 1e-9 {
            return Err(CurveError::ZeroLength);
        }
        let closed = points[0].metric_distance(&points[points.len() - 1]) <= CLOSED_TOL_MM;
        let n_f = (length / spacing - 1e-9).ceil().max(1.0);
        if n_f + 1.0 > MAX_POINTS as f64 {
            return Err(CurveError::TooManyPoints(n_f as usize + 1));
        }
        let n = n_f as usize;
        let step = length / n as f64;
        let mut out = Vec::with_capacity(n + 1);
        let mut j = 0usize;
        for k in 0..=n {
            let s = if k == n { length } else { k as f64 * step };
            while j + 2 < cum.len() && cum[j + 1] < s {
                j += 1;
            }
            let seg = cum[j + 1] - cum[j];
            let u = ((s - cum[j]) / seg).clamp(0.0, 1.0);
            // a + (b − a)·u, as everywhere in core, rather than nalgebra's `lerp` (a·(1 − u) + b·u): the
            // resampled points, and so every simulation, keep the bits they had on plain arrays.
            out.push(pts[j] + (pts[j + 1] - pts[j]) * u);
        }
        if closed {
            out[n] = out[0];
        }
        Ok(Curve {
            points: out,
            spacing: step,
            closed,
            length,
        })
    }

    /// Parse `x,y,z` lines (optional header line, blank lines and `#` comments ignored) and resample at
    /// [`DEFAULT_SPACING_MM`].
    pub fn from_csv_str(text: &str) -> Result<Curve, CurveError> {
        Curve::from_csv_str_with_spacing(text, DEFAULT_SPACING_MM)
    }

    /// As [`Curve::from_csv_str`], with an explicit spacing (mm).
    pub fn from_csv_str_with_spacing(text: &str, spacing: f64) -> Result<Curve, CurveError> {
        let points = parse_csv_points(text)?;
        Curve::from_points(&points, spacing)
    }

    /// The resampled points as CSV with an `x,y,z` header; floats are written so they read back exactly.
    pub fn to_csv_string(&self) -> String {
        let mut s = String::with_capacity(self.points.len() * 32 + 8);
        s.push_str("x,y,z\n");
        for p in &self.points {
            s.push_str(&format!("{},{},{}\n", p[0], p[1], p[2]));
        }
        s
    }

    /// Resampled vertices (mm).
    pub fn points(&self) -> &[V3] {
        &self.points
    }

    /// Arc-length step between consecutive points (mm).
    pub fn spacing(&self) -> f64 {
        self.spacing
    }

    /// Whether arc length wraps around (a loop).
    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// Total arc length (mm).
    pub fn length(&self) -> f64 {
        self.length
    }

    /// Number of segments (`points().len() - 1`).
    pub fn segment_count(&self) -> usize {
        self.points.len() - 1
    }

    /// The start point (= first point).
    pub fn start(&self) -> V3 {
        self.points[0]
    }

    /// The end point (= last point; equals the start for a closed curve).
    pub fn end(&self) -> V3 {
        self.points[self.points.len() - 1]
    }

    /// Wrap (closed) or clamp (open) an arc length into `[0, length]`.
    pub fn normalize_s(&self, s: f64) -> f64 {
        if self.closed {
            let w = s.rem_euclid(self.length);
            if w >= self.length {
                0.0
            } else {
                w
            }
        } else {
            s.clamp(0.0, self.length)
        }
    }

    /// The point at arc length `s` (mm), interpolated on the resampled polyline.
    pub fn point_at(&self, s: f64) -> V3 {
        let s = self.normalize_s(s);
        let n = self.segment_count();
        let f = s / self.spacing;
        let i = (f.floor() as usize).min(n - 1);
        let u = (f - i as f64).clamp(0.0, 1.0);
        self.points[i] + (self.points[i + 1] - self.points[i]) * u
    }

    /// Unit tangent of the segment containing arc length `s`.
    pub fn tangent_at(&self, s: f64) -> V3 {
        let s = self.normalize_s(s);
        let n = self.segment_count();
        let i = ((s / self.spacing).floor() as usize).min(n - 1);
        let d = self.points[i + 1] - self.points[i];
        let l = d.norm();
        if l > 0.0 {
            d * (1.0 / l)
        } else {
            V3::new(1.0, 0.0, 0.0)
        }
    }
}

const COLUMN_NAMES: [&str; 3] = ["x", "y", "z"];

fn column_name(i: usize) -> &'static str {
    COLUMN_NAMES.get(i).copied().unwrap_or("extra")
}

/// Parse `x,y,z` CSV text into raw points (no resampling). The first non-blank, non-`#` line is a header
/// when none of its fields is a number. Errors name the 1-based line and column.
pub fn parse_csv_points(text: &str) -> Result<Vec<V3>, CurveError> {
    let mut out = Vec::new();
    let mut first = true;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = trimmed.split(',').map(str::trim).collect();
        if first {
            first = false;
            if fields.iter().all(|f| f.parse::<f64>().is_err()) {
                if fields.len() != 3 {
                    return Err(CurveError::Csv {
                        line,
                        column: fields.len().min(3) + 1,
                        field: column_name(fields.len().min(3)),
                        message: format!(
                            "header must have 3 columns (x,y,z), found {}",
                            fields.len()
                        ),
                    });
                }
                continue;
            }
        }
        if fields.len() > 3 {
            return Err(CurveError::Csv {
                line,
                column: 4,
                field: "extra",
                message: format!("expected 3 fields (x,y,z), found {}", fields.len()),
            });
        }
        let mut p = V3::zeros();
        for (c, slot) in p.iter_mut().enumerate() {
            let Some(f) = fields.get(c) else {
                return Err(CurveError::Csv {
                    line,
                    column: c + 1,
                    field: column_name(c),
                    message: format!("missing field (expected 3, found {})", fields.len()),
                });
            };
            let v: f64 = f.parse().map_err(|_| CurveError::Csv {
                line,
                column: c + 1,
                field: column_name(c),
                message: format!("not a number: {f:?}"),
            })?;
            if !v.is_finite() {
                return Err(CurveError::Csv {
                    line,
                    column: c + 1,
                    field: column_name(c),
                    message: format!("value must be finite, got {f:?}"),
                });
            }
            *slot = v;
        }
        out.push(p);
    }
    Ok(out)
}

/// A named-curve parameter, its default, unit and accepted range (inclusive).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ParamInfo {
    /// Parameter name as given on the command line (`name=value`).
    pub name: &'static str,
    /// Value used when the parameter is not given.
    pub default: f64,
    /// Unit, for help texts.
    pub unit: &'static str,
    /// Smallest accepted value.
    pub min: f64,
    /// Largest accepted value.
    pub max: f64,
    /// One-line description.
    pub help: &'static str,
}

/// A library curve: name, description and parameters.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CurveInfo {
    /// Name passed to [`named`] / [`build`].
    pub name: &'static str,
    /// One-line description.
    pub description: &'static str,
    /// Whether the curve is a loop with its default parameters.
    pub closed: bool,
    /// Accepted parameters (every curve also takes `spacing`).
    pub params: Vec<ParamInfo>,
}

const fn p(
    name: &'static str,
    default: f64,
    unit: &'static str,
    min: f64,
    max: f64,
    help: &'static str,
) -> ParamInfo {
    ParamInfo {
        name,
        default,
        unit,
        min,
        max,
        help,
    }
}

const SPACING: ParamInfo = p(
    "spacing",
    DEFAULT_SPACING_MM,
    "mm",
    0.05,
    20.0,
    "resampling step along the curve",
);

type Table = (&'static str, &'static str, bool, &'static [ParamInfo]);

const TABLE: &[Table] = &[
    (
        "line",
        "straight segment from p1 to p2",
        false,
        &[
            p("x1", -60.0, "mm", -200.0, 200.0, "start x"),
            p("y1", -20.0, "mm", -200.0, 200.0, "start y"),
            p("z1", -10.0, "mm", -200.0, 200.0, "start z"),
            p("x2", 60.0, "mm", -200.0, 200.0, "end x"),
            p("y2", 20.0, "mm", -200.0, 200.0, "end y"),
            p("z2", 10.0, "mm", -200.0, 200.0, "end z"),
        ],
    ),
    (
        "circle",
        "circle about the origin in a plane tilted about the x axis",
        true,
        &[
            p("radius", 40.0, "mm", 1.0, 150.0, "circle radius"),
            p(
                "tilt_deg",
                30.0,
                "deg",
                -90.0,
                90.0,
                "tilt of the plane about x",
            ),
        ],
    ),
    (
        "helix",
        "helix about the z axis, centred on the origin",
        false,
        &[
            p("radius", 30.0, "mm", 1.0, 100.0, "helix radius"),
            p("pitch", 10.0, "mm", 0.5, 100.0, "rise per turn"),
            p("turns", 3.0, "", 0.1, 20.0, "number of turns"),
        ],
    ),
    (
        "figure8",
        "3D Lissajous figure eight; its two branches pass `gap` mm apart at the crossing",
        true,
        &[
            p("width", 60.0, "mm", 5.0, 150.0, "half width (x amplitude)"),
            p("height", 30.0, "mm", 5.0, 150.0, "y amplitude"),
            p("depth", 20.0, "mm", 0.0, 100.0, "z bulge of the lobes"),
            p(
                "gap",
                3.0,
                "mm",
                0.0,
                40.0,
                "3D distance between the branches at the crossing",
            ),
        ],
    ),
    (
        "trefoil",
        "trefoil knot",
        true,
        &[p(
            "scale",
            18.0,
            "mm",
            1.0,
            30.0,
            "size (extent is about 3x scale)",
        )],
    ),
    (
        "spiral",
        "Archimedean spiral in the xy plane rising along z, from the inside out",
        false,
        &[
            p("r_start", 10.0, "mm", 0.0, 150.0, "start radius"),
            p("r_end", 60.0, "mm", 1.0, 150.0, "end radius"),
            p("turns", 3.0, "", 0.1, 20.0, "number of turns"),
            p(
                "rise",
                20.0,
                "mm",
                -100.0,
                100.0,
                "z rise from start to end",
            ),
        ],
    ),
    (
        "sinusoid",
        "sine wave along x in the xy plane (optionally bent along z)",
        false,
        &[
            p("length", 120.0, "mm", 5.0, 300.0, "extent along x"),
            p("amplitude", 25.0, "mm", 0.0, 100.0, "y amplitude"),
            p("cycles", 2.0, "", 0.1, 20.0, "number of periods"),
            p(
                "depth",
                0.0,
                "mm",
                -100.0,
                100.0,
                "z bulge (half sine over the length)",
            ),
        ],
    ),
    (
        "square",
        "square with sharp corners, starting mid-way along the bottom side",
        true,
        &[
            p("side", 80.0, "mm", 5.0, 150.0, "side length"),
            p(
                "tilt_deg",
                0.0,
                "deg",
                -90.0,
                90.0,
                "tilt of the plane about x",
            ),
        ],
    ),
    (
        "zigzag",
        "zigzag with sharp corners along x",
        false,
        &[
            p("width", 120.0, "mm", 5.0, 300.0, "extent along x"),
            p(
                "amplitude",
                20.0,
                "mm",
                1.0,
                100.0,
                "half height of the teeth",
            ),
            p("teeth", 4.0, "", 1.0, 40.0, "number of teeth (rounded)"),
        ],
    ),
    (
        "stadium",
        "two straight sides joined by half circles, starting mid-way along the bottom side",
        true,
        &[
            p(
                "side",
                70.0,
                "mm",
                0.0,
                150.0,
                "length of each straight side",
            ),
            p(
                "radius",
                20.0,
                "mm",
                1.0,
                75.0,
                "radius of the half circles",
            ),
            p(
                "tilt_deg",
                0.0,
                "deg",
                -90.0,
                90.0,
                "tilt of the plane about x",
            ),
        ],
    ),
    (
        "rounded_square",
        "square with rounded corners, starting mid-way along the bottom side",
        true,
        &[
            p("side", 80.0, "mm", 5.0, 150.0, "side length"),
            p(
                "radius",
                10.0,
                "mm",
                0.5,
                75.0,
                "corner radius (at most half the side)",
            ),
            p(
                "tilt_deg",
                0.0,
                "deg",
                -90.0,
                90.0,
                "tilt of the plane about x",
            ),
        ],
    ),
    (
        "meander",
        "parallel straight legs along x joined by tight turns, from the bottom leg up",
        false,
        &[
            p("legs", 4.0, "", 2.0, 12.0, "number of legs (rounded)"),
            p(
                "length",
                80.0,
                "mm",
                5.0,
                250.0,
                "length of the straight legs",
            ),
            p(
                "pitch",
                20.0,
                "mm",
                1.0,
                60.0,
                "distance between neighbouring legs",
            ),
            p(
                "radius",
                5.0,
                "mm",
                0.5,
                30.0,
                "corner radius (at most half the pitch: a hairpin)",
            ),
        ],
    ),
    (
        "lissajous",
        "3D Lissajous loop x = width sin(fx t + phase), y = height sin(fy t), crossing itself",
        true,
        &[
            p("width", 50.0, "mm", 5.0, 150.0, "x amplitude"),
            p("height", 40.0, "mm", 5.0, 150.0, "y amplitude"),
            p("fx", 3.0, "", 1.0, 8.0, "x frequency (rounded)"),
            p("fy", 2.0, "", 1.0, 8.0, "y frequency (rounded)"),
            p("phase_deg", 45.0, "deg", -180.0, 180.0, "x phase"),
            p(
                "depth",
                5.0,
                "mm",
                0.0,
                100.0,
                "z amplitude (z = depth sin t)",
            ),
        ],
    ),
    (
        "rose",
        "rose (clover) whose petals all pass the centre, lifted along z so the branches pass apart",
        true,
        &[
            p("radius", 40.0, "mm", 5.0, 150.0, "petal length"),
            p(
                "petals",
                3.0,
                "",
                3.0,
                9.0,
                "number of petals (rounded to an odd number)",
            ),
            p(
                "lift",
                4.0,
                "mm",
                0.0,
                50.0,
                "z amplitude (z = lift sin 2 theta)",
            ),
        ],
    ),
];

/// Every library curve with its parameters.
pub fn library() -> Vec<CurveInfo> {
    TABLE.iter().map(to_info).collect()
}

fn to_info(t: &Table) -> CurveInfo {
    let mut params = t.3.to_vec();
    params.push(SPACING);
    CurveInfo {
        name: t.0,
        description: t.1,
        closed: t.2,
        params,
    }
}

/// The library entry named `name`.
pub fn info(name: &str) -> Option<CurveInfo> {
    TABLE.iter().find(|t| t.0 == name).map(to_info)
}

/// Build a library curve; `None` for an unknown name or an invalid parameter (use [`build`] for the reason).
pub fn named<S: AsRef<str>>(name: &str, params: &[(S, f64)]) -> Option<Curve> {
    build(name, params).ok()
}

/// Parse `name=value` pairs separated by commas (`"radius=50,tilt_deg=20"`); empty input gives no pairs.
pub fn parse_params(spec: &str) -> Result<Vec<(String, f64)>, CurveError> {
    let mut out = Vec::new();
    for part in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (k, v) = part.split_once('=').ok_or_else(|| CurveError::BadParam {
            curve: String::new(),
            param: part.to_string(),
            message: "expected name=value".to_string(),
        })?;
        let value: f64 = v.trim().parse().map_err(|_| CurveError::BadParam {
            curve: String::new(),
            param: k.trim().to_string(),
            message: format!("not a number: {:?}", v.trim()),
        })?;
        out.push((k.trim().to_string(), value));
    }
    Ok(out)
}

/// Build a library curve, with clear errors for unknown names, unknown parameters and out-of-range values.
pub fn build<S: AsRef<str>>(name: &str, params: &[(S, f64)]) -> Result<Curve, CurveError> {
    let info = info(name).ok_or_else(|| CurveError::UnknownCurve {
        name: name.to_string(),
        known: TABLE.iter().map(|t| t.0).collect::<Vec<_>>().join(", "),
    })?;
    let mut values: Vec<f64> = info.params.iter().map(|p| p.default).collect();
    for (k, v) in params {
        let k = k.as_ref();
        let idx = info
            .params
            .iter()
            .position(|p| p.name == k)
            .ok_or_else(|| CurveError::UnknownParam {
                curve: name.to_string(),
                param: k.to_string(),
                known: info
                    .params
                    .iter()
                    .map(|p| p.name)
                    .collect::<Vec<_>>()
                    .join(", "),
            })?;
        let pi = info.params[idx];
        if !v.is_finite() || *v < pi.min || *v > pi.max {
            return Err(CurveError::BadParam {
                curve: name.to_string(),
                param: k.to_string(),
                message: format!("{v} is outside [{}, {}] {}", pi.min, pi.max, pi.unit),
            });
        }
        values[idx] = *v;
    }
    let get = |n: &str| values[info.params.iter().position(|p| p.name == n).unwrap()];
    let spacing = get("spacing");
    use std::f64::consts::{FRAC_PI_2, PI, TAU};
    let pts: Vec<V3> = match name {
        "line" => vec![
            V3::new(get("x1"), get("y1"), get("z1")),
            V3::new(get("x2"), get("y2"), get("z2")),
        ],
        "circle" => {
            let (r, tilt) = (get("radius"), get("tilt_deg").to_radians());
            dense(0.0, TAU, |t| {
                tilt_x(V3::new(r * t.cos(), r * t.sin(), 0.0), tilt)
            })
        }
        "helix" => {
            let (r, pitch, turns) = (get("radius"), get("pitch"), get("turns"));
            let z0 = -pitch * turns / 2.0;
            dense(0.0, TAU * turns, |t| {
                V3::new(r * t.cos(), r * t.sin(), z0 + pitch * t / TAU)
            })
        }
        "figure8" => {
            let (a, b, h, g) = (get("width"), get("height"), get("depth"), get("gap"));
            // Crossing at t = pi (z = -g/2) and t = 2 pi (z = +g/2): the branches are g apart there.
            dense(FRAC_PI_2, FRAC_PI_2 + TAU, |t| {
                V3::new(
                    a * t.sin(),
                    b * (2.0 * t).sin(),
                    h * t.sin().powi(2) + 0.5 * g * t.cos(),
                )
            })
        }
        "trefoil" => {
            let k = get("scale");
            dense(0.0, TAU, |t| {
                V3::new(
                    k * (t.sin() + 2.0 * (2.0 * t).sin()),
                    k * (t.cos() - 2.0 * (2.0 * t).cos()),
                    -k * (3.0 * t).sin(),
                )
            })
        }
        "spiral" => {
            let (r0, r1, turns, rise) = (get("r_start"), get("r_end"), get("turns"), get("rise"));
            dense(0.0, 1.0, |u| {
                let r = r0 + (r1 - r0) * u;
                let th = TAU * turns * u;
                V3::new(r * th.cos(), r * th.sin(), rise * (u - 0.5))
            })
        }
        "sinusoid" => {
            let (len, amp, cyc, depth) =
                (get("length"), get("amplitude"), get("cycles"), get("depth"));
            dense(0.0, 1.0, |u| {
                V3::new(
                    -len / 2.0 + len * u,
                    amp * (TAU * cyc * u).sin(),
                    depth * (PI * u).sin(),
                )
            })
        }
        "square" => {
            let (h, tilt) = (get("side") / 2.0, get("tilt_deg").to_radians());
            [[0.0, -h], [h, -h], [h, h], [-h, h], [-h, -h], [0.0, -h]]
                .iter()
                .map(|q| tilt_x(V3::new(q[0], q[1], 0.0), tilt))
                .collect()
        }
        "zigzag" => {
            let (w, amp, teeth) = (
                get("width"),
                get("amplitude"),
                get("teeth").round() as usize,
            );
            let n = 2 * teeth.max(1);
            (0..=n)
                .map(|k| {
                    let y = if k % 2 == 1 { amp } else { -amp };
                    V3::new(-w / 2.0 + w * k as f64 / n as f64, y, 0.0)
                })
                .collect()
        }
        "stadium" => {
            let (side, r, tilt) = (get("side"), get("radius"), get("tilt_deg").to_radians());
            rounded_rect(side / 2.0 + r, r, r)
                .into_iter()
                .map(|q| tilt_x(q, tilt))
                .collect()
        }
        "rounded_square" => {
            let (h, tilt) = (get("side") / 2.0, get("tilt_deg").to_radians());
            rounded_rect(h, h, get("radius").min(h))
                .into_iter()
                .map(|q| tilt_x(q, tilt))
                .collect()
        }
        "meander" => {
            let legs = get("legs").round() as usize;
            let (len, d) = (get("length"), get("pitch"));
            meander(legs.max(2), len, d, get("radius").min(d / 2.0))
        }
        "lissajous" => {
            let (a, b, h) = (get("width"), get("height"), get("depth"));
            let (fx, fy) = (get("fx").round(), get("fy").round());
            let ph = get("phase_deg").to_radians();
            dense(0.0, TAU, |t| {
                V3::new(a * (fx * t + ph).sin(), b * (fy * t).sin(), h * t.sin())
            })
        }
        "rose" => {
            let (r, lift) = (get("radius"), get("lift"));
            // An odd k traces k petals over half a turn; every petal passes the centre.
            let k = get("petals").round();
            let k = if k % 2.0 == 0.0 { k + 1.0 } else { k };
            dense(0.0, PI, |th| {
                let rho = r * (k * th).cos();
                V3::new(rho * th.cos(), rho * th.sin(), lift * (2.0 * th).sin())
            })
        }
        _ => unreachable!("every TABLE entry is built above"),
    };
    let mut pts = pts;
    if info.closed {
        // Make the loop exact despite floating-point error in the parametric end point.
        let first = pts[0];
        let last = pts.len() - 1;
        pts[last] = first;
    }
    Curve::from_points(&pts, spacing)
}

fn dense(t0: f64, t1: f64, f: impl Fn(f64) -> V3) -> Vec<V3> {
    (0..=DENSE_SEGMENTS)
        .map(|k| f(t0 + (t1 - t0) * k as f64 / DENSE_SEGMENTS as f64))
        .collect()
}

/// Points per quarter circle of a rounded corner, before resampling.
const ARC_POINTS: usize = 64;

/// Quarter-circle (or any) arc about `c` of radius `r` in the xy plane from angle `a0` to `a1`
/// (radians), without its first point.
fn arc(c: [f64; 2], r: f64, a0: f64, a1: f64) -> impl Iterator<Item = V3> {
    (1..=ARC_POINTS).map(move |k| {
        let a = a0 + (a1 - a0) * k as f64 / ARC_POINTS as f64;
        V3::new(c[0] + r * a.cos(), c[1] + r * a.sin(), 0.0)
    })
}

/// Closed rectangle `[-hw, hw] x [-hh, hh]` in the xy plane with corners rounded to radius `r`
/// (`r <= min(hw, hh)`), counter-clockwise from the middle of the bottom side. The straight sides are
/// their two end points only, so their resampled points are collinear (`rc` = inf there).
fn rounded_rect(hw: f64, hh: f64, r: f64) -> Vec<V3> {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (xr, yr) = (hw - r, hh - r);
    let mut pts = vec![V3::new(0.0, -hh, 0.0), V3::new(xr, -hh, 0.0)];
    pts.extend(arc([xr, -yr], r, -FRAC_PI_2, 0.0));
    pts.push(V3::new(hw, yr, 0.0));
    pts.extend(arc([xr, yr], r, 0.0, FRAC_PI_2));
    pts.push(V3::new(-xr, hh, 0.0));
    pts.extend(arc([-xr, yr], r, FRAC_PI_2, PI));
    pts.push(V3::new(-hw, -yr, 0.0));
    pts.extend(arc([-xr, -yr], r, PI, 1.5 * PI));
    pts.push(V3::new(0.0, -hh, 0.0));
    pts
}

/// `legs` straight legs of length `len` along x, `d` apart in y and centred on the origin, joined at
/// alternate ends by a quarter circle of radius `r`, a straight piece of `d - 2r` and another quarter
/// circle (a half circle, a hairpin, when `r = d / 2`). Starts at the left end of the bottom leg.
fn meander(legs: usize, len: f64, d: f64, r: f64) -> Vec<V3> {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (xl, xr) = (-len / 2.0, len / 2.0);
    let y0 = -((legs - 1) as f64) * d / 2.0;
    let mut pts = vec![V3::new(xl, y0, 0.0)];
    for i in 0..legs {
        let y = y0 + i as f64 * d;
        let right = i % 2 == 0;
        pts.push(V3::new(if right { xr } else { xl }, y, 0.0));
        if i + 1 == legs {
            break;
        }
        if right {
            pts.extend(arc([xr, y + r], r, -FRAC_PI_2, 0.0));
            pts.push(V3::new(xr + r, y + d - r, 0.0));
            pts.extend(arc([xr, y + d - r], r, 0.0, FRAC_PI_2));
        } else {
            pts.extend(arc([xl, y + r], r, -FRAC_PI_2, -PI));
            pts.push(V3::new(xl - r, y + d - r, 0.0));
            pts.extend(arc([xl, y + d - r], r, PI, FRAC_PI_2));
        }
    }
    pts
}

fn tilt_x(q: V3, a: f64) -> V3 {
    V3::new(
        q[0],
        q[1] * a.cos() - q[2] * a.sin(),
        q[1] * a.sin() + q[2] * a.cos(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resample_is_uniform_and_keeps_length() {
        let c = Curve::from_points(
            &[
                V3::new(0.0, 0.0, 0.0),
                V3::new(10.0, 0.0, 0.0),
                V3::new(10.0, 7.5, 0.0),
            ],
            1.0,
        )
        .unwrap();
        assert!((c.length() - 17.5).abs() < 1e-12);
        assert_eq!(c.segment_count(), 18);
        assert!((c.spacing() - 17.5 / 18.0).abs() < 1e-12);
        assert_eq!(c.end(), V3::new(10.0, 7.5, 0.0));
        assert!(!c.is_closed());
        // Vertices sit at multiples of the spacing along the input polyline (the corner at s = 10 falls
        // between vertices 10 and 11, so the resampled polyline cuts it slightly).
        let sp = c.spacing();
        assert!(c.points()[10].metric_distance(&V3::new(10.0 * sp, 0.0, 0.0)) < 1e-12);
        assert!(c.points()[11].metric_distance(&V3::new(10.0, 11.0 * sp - 10.0, 0.0)) < 1e-12);
    }

    #[test]
    fn closed_detected_and_wraps() {
        let c = build("circle", &[("radius", 20.0)]).unwrap();
        assert!(c.is_closed());
        assert_eq!(c.start(), c.end());
        let l = c.length();
        assert!(c.point_at(-1.0).metric_distance(&c.point_at(l - 1.0)) < 1e-9);
        assert!((l - 2.0 * std::f64::consts::PI * 20.0).abs() < 0.01);
    }

    #[test]
    fn from_points_errors() {
        assert_eq!(
            Curve::from_points(&[V3::zeros()], 1.0),
            Err(CurveError::TooFewPoints(1))
        );
        assert_eq!(
            Curve::from_points(&[V3::zeros(), V3::zeros()], 1.0),
            Err(CurveError::ZeroLength)
        );
        assert_eq!(
            Curve::from_points(&[V3::zeros(), V3::new(f64::NAN, 0.0, 0.0)], 1.0),
            Err(CurveError::NonFinite { index: 1 })
        );
        assert!(matches!(
            Curve::from_points(&[V3::zeros(), V3::new(1.0, 0.0, 0.0)], 0.0),
            Err(CurveError::BadSpacing(_))
        ));
        assert!(matches!(
            Curve::from_points(&[V3::zeros(), V3::new(1.0e6, 0.0, 0.0)], 0.001),
            Err(CurveError::TooManyPoints(_))
        ));
    }

    #[test]
    fn csv_round_trip_is_exact() {
        let c = build("trefoil", &[] as &[(&str, f64)]).unwrap();
        let text = c.to_csv_string();
        assert!(text.starts_with("x,y,z\n"));
        let back = parse_csv_points(&text).unwrap();
        assert_eq!(back, c.points());
        // Resampling the exported points again keeps them to within the chord error (well under 0.1 mm).
        let c2 = Curve::from_csv_str_with_spacing(&text, c.spacing()).unwrap();
        assert_eq!(c2.segment_count(), c.segment_count());
        for (a, b) in c2.points().iter().zip(c.points()) {
            assert!(a.metric_distance(b) < 0.1);
        }
    }

    #[test]
    fn csv_without_header_with_comments_and_crlf() {
        let c = Curve::from_csv_str("# a comment\r\n0,0,0\r\n\r\n 3 , 4 , 0 \r\n").unwrap();
        assert!((c.length() - 5.0).abs() < 1e-12);
    }

    #[test]
    fn csv_errors_name_line_and_column() {
        let e = Curve::from_csv_str("x,y,z\n0,0,0\n1,abc,0\n").unwrap_err();
        assert_eq!(
            e,
            CurveError::Csv {
                line: 3,
                column: 2,
                field: "y",
                message: "not a number: \"abc\"".into()
            }
        );
        assert_eq!(e.to_string(), "line 3, column 2 (y): not a number: \"abc\"");
        let e = Curve::from_csv_str("0,0,0\n1,2\n").unwrap_err();
        assert!(matches!(
            e,
            CurveError::Csv {
                line: 2,
                column: 3,
                field: "z",
                ..
            }
        ));
        let e = Curve::from_csv_str("0,0,0\n1,2,3,4\n").unwrap_err();
        assert!(matches!(
            e,
            CurveError::Csv {
                line: 2,
                column: 4,
                ..
            }
        ));
        let e = Curve::from_csv_str("0,0,0\n1,2,inf\n").unwrap_err();
        assert!(matches!(
            e,
            CurveError::Csv {
                line: 2,
                column: 3,
                ..
            }
        ));
        // A typo on the first data line is not silently taken as a header.
        let e = Curve::from_csv_str("0,0,0x\n1,2,3\n").unwrap_err();
        assert!(matches!(
            e,
            CurveError::Csv {
                line: 1,
                column: 3,
                ..
            }
        ));
        let e = Curve::from_csv_str("x,y\n1,2,3\n").unwrap_err();
        assert!(matches!(e, CurveError::Csv { line: 1, .. }));
        assert_eq!(
            Curve::from_csv_str("x,y,z\n"),
            Err(CurveError::TooFewPoints(0))
        );
    }

    #[test]
    fn library_curves_build_fit_workspace_and_start_at_first_point() {
        for info in library() {
            let c = build(info.name, &[] as &[(&str, f64)]).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(c.is_closed(), info.closed, "{}", info.name);
            assert_eq!(c.start(), c.points()[0]);
            for p in c.points() {
                for v in p {
                    assert!(v.abs() <= 80.0, "{} leaves the workspace: {p:?}", info.name);
                }
            }
            assert!(c.length() > 50.0, "{}", info.name);
            assert!(named(info.name, &[("spacing", 2.0)]).is_some());
        }
    }

    #[test]
    fn figure8_branches_come_within_gap_at_crossing() {
        let c = build("figure8", &[("gap", 3.0)]).unwrap();
        let pts = c.points();
        let n = pts.len();
        // Smallest distance between points at least a quarter of the loop apart along the curve.
        let mut best = f64::INFINITY;
        for i in 0..n {
            for j in (i + n / 4)..(i + 3 * n / 4).min(n) {
                best = best.min(pts[i].metric_distance(&pts[j]));
            }
        }
        assert!(best > 2.5 && best < 3.5, "closest approach {best}");
    }

    #[test]
    fn no_library_curve_takes_a_parameter_twice() {
        // A curve parameter named like the resampling `spacing` would shadow it.
        for info in library() {
            let mut names: Vec<&str> = info.params.iter().map(|p| p.name).collect();
            names.sort_unstable();
            let n = names.len();
            names.dedup();
            assert_eq!(names.len(), n, "{}", info.name);
        }
    }

    #[test]
    fn rounded_shapes_are_as_long_as_their_straight_runs_and_arcs() {
        use std::f64::consts::PI;
        let close = |c: &Curve, expect: f64| (c.length() - expect).abs() < 1e-3 * expect;
        let c = build(
            "stadium",
            &[("side", 70.0), ("radius", 20.0), ("tilt_deg", 30.0)],
        )
        .unwrap();
        assert!(c.is_closed() && close(&c, 2.0 * 70.0 + 2.0 * PI * 20.0));
        let c = build("rounded_square", &[("side", 80.0), ("radius", 10.0)]).unwrap();
        assert!(close(&c, 4.0 * 60.0 + 2.0 * PI * 10.0));
        // The corner radius is at most half the side (then it is a circle).
        let c = build("rounded_square", &[("side", 40.0), ("radius", 75.0)]).unwrap();
        assert!(close(&c, PI * 40.0));
        let (legs, len, d, r) = (4.0, 60.0, 20.0, 5.0);
        let c = build(
            "meander",
            &[("legs", legs), ("length", len), ("pitch", d), ("radius", r)],
        )
        .unwrap();
        assert!(!c.is_closed());
        assert!(close(
            &c,
            legs * len + (legs - 1.0) * (PI * r + d - 2.0 * r)
        ));
        assert_eq!(c.start(), V3::new(-30.0, -30.0, 0.0));
        // A radius over half the pitch makes hairpins.
        let c = build(
            "meander",
            &[("legs", 2.0), ("pitch", 10.0), ("radius", 30.0)],
        )
        .unwrap();
        assert!(close(&c, 2.0 * 80.0 + PI * 5.0));
    }

    #[test]
    fn rose_petals_round_to_an_odd_number_and_lissajous_loops_close() {
        let a = build("rose", &[("petals", 4.0)]).unwrap();
        let b = build("rose", &[("petals", 5.0)]).unwrap();
        assert_eq!(a, b);
        assert!(
            a.is_closed() && a.length() > build("rose", &[] as &[(&str, f64)]).unwrap().length()
        );
        let c = build("lissajous", &[("fx", 3.0), ("fy", 2.0)]).unwrap();
        assert!(c.is_closed());
        assert_eq!(c.start(), c.end());
    }

    #[test]
    fn build_errors() {
        assert!(matches!(
            build("nope", &[] as &[(&str, f64)]),
            Err(CurveError::UnknownCurve { .. })
        ));
        assert!(matches!(
            build("circle", &[("radius", 0.0)]),
            Err(CurveError::BadParam { .. })
        ));
        assert!(matches!(
            build("circle", &[("radios", 10.0)]),
            Err(CurveError::UnknownParam { .. })
        ));
        assert!(named("circle", &[("radius", f64::NAN)]).is_none());
        assert_eq!(
            parse_params("radius=50, tilt_deg = 20").unwrap(),
            vec![("radius".to_string(), 50.0), ("tilt_deg".to_string(), 20.0)]
        );
        assert!(parse_params("radius").is_err());
        assert!(parse_params("radius=x").is_err());
    }
}
