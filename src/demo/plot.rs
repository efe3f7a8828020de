//! The demo's path figure (`path.png`), in the manner of the paper's Fig. 6: the cursor's path in two
//! projections (x–y and x–z, device frame, mm) over the reference curve, with the stretches where the
//! robot assisted drawn in a different colour (and the return to the start in grey). Text uses the font
//! of the trainer's loss plot ([`crate::plot::FONT_PATH`]); without it the figure is drawn unlabelled.

use std::path::Path;

use iart_core::V3;
use plotters::prelude::*;

use super::summary::Sample;

/// How a stretch of the path is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// Tracking, no assistance.
    Free,
    /// Assistance on (either phase).
    Assisted,
    /// Returning to the start, no assistance.
    Returning,
}

impl Kind {
    fn of(s: &Sample) -> Kind {
        if s.assisted() {
            Kind::Assisted
        } else if s.tracking() {
            Kind::Free
        } else {
            Kind::Returning
        }
    }
    fn style(self) -> ShapeStyle {
        match self {
            Kind::Free => RGBColor(30, 80, 200).stroke_width(2),
            Kind::Assisted => RGBColor(220, 30, 30).stroke_width(3),
            Kind::Returning => RGBColor(170, 170, 170).stroke_width(1),
        }
    }
    fn label(self) -> &'static str {
        match self {
            Kind::Free => "path, not assisted",
            Kind::Assisted => "path, assisted",
            Kind::Returning => "returning to the start",
        }
    }
}

/// Runs of consecutive samples of one kind; each run starts at the previous run's last point so the
/// path stays continuous.
fn runs(path: &[(f64, f64)], kinds: &[Kind]) -> Vec<(Kind, Vec<(f64, f64)>)> {
    let mut out: Vec<(Kind, Vec<(f64, f64)>)> = Vec::new();
    for (k, (&p, &kind)) in path.iter().zip(kinds).enumerate() {
        match out.last_mut() {
            Some((last, pts)) if *last == kind => pts.push(p),
            _ => {
                let mut pts = Vec::new();
                if k > 0 {
                    pts.push(path[k - 1]);
                }
                pts.push(p);
                out.push((kind, pts));
            }
        }
    }
    out
}

/// Axis range covering `values` with a 5 % margin (a unit range when there is nothing finite).
fn range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return -1.0..1.0;
    }
    let pad = ((hi - lo) * 0.05).max(1.0);
    (lo - pad)..(hi + pad)
}

/// Draws the path of `samples` over `reference` (mm) to a 1400×700 PNG at `path`; `title` goes on top.
pub fn write_path_png(
    path: &Path,
    reference: &[V3],
    samples: &[Sample],
    title: &str,
) -> anyhow::Result<()> {
    draw(
        path,
        reference,
        samples,
        title,
        crate::plot::font_available(),
    )
}

fn draw(
    out: &Path,
    reference: &[V3],
    samples: &[Sample],
    title: &str,
    text: bool,
) -> anyhow::Result<()> {
    let err = |e: String| anyhow::anyhow!("cannot draw path plot {}: {e}", out.display());
    let root = BitMapBackend::new(out, (1400, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let root = if text {
        root.titled(title, ("sans-serif", 20))
            .map_err(|e| err(e.to_string()))?
    } else {
        root
    };
    let panels = root.split_evenly((1, 2));
    let pos: Vec<V3> = samples
        .iter()
        .map(|s| V3::from(s.row.pos.map(f64::from)))
        .collect();
    let kinds: Vec<Kind> = samples.iter().map(Kind::of).collect();
    for (panel, (axis, name)) in panels.iter().zip([(1usize, "y"), (2usize, "z")]) {
        let all = || reference.iter().chain(pos.iter());
        let xr = range(all().map(|p| p[0]));
        let yr = range(all().map(|p| p[axis]));
        let mut b = ChartBuilder::on(panel);
        b.margin(15);
        if text {
            b.caption(format!("x–{name} projection"), ("sans-serif", 18))
                .x_label_area_size(40)
                .y_label_area_size(55);
        }
        let mut chart = b
            .build_cartesian_2d(xr, yr)
            .map_err(|e| err(e.to_string()))?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc("x (mm)").y_desc(format!("{name} (mm)"));
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw().map_err(|e| err(e.to_string()))?;
        let refline = chart
            .draw_series(LineSeries::new(
                reference.iter().map(|p| (p[0], p[axis])),
                BLACK.stroke_width(1),
            ))
            .map_err(|e| err(e.to_string()))?;
        if text {
            refline
                .label("reference curve")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        }
        let xy: Vec<(f64, f64)> = pos.iter().map(|p| (p[0], p[axis])).collect();
        let mut legend_done = [false; 3];
        for (kind, pts) in runs(&xy, &kinds) {
            let pts: Vec<(f64, f64)> = pts
                .into_iter()
                .filter(|(a, b)| a.is_finite() && b.is_finite())
                .collect();
            let style = kind.style();
            let series = chart
                .draw_series(LineSeries::new(pts, style))
                .map_err(|e| err(e.to_string()))?;
            let slot = kind as usize;
            if text && !legend_done[slot] {
                legend_done[slot] = true;
                series
                    .label(kind.label())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            }
        }
        if let Some(start) = reference.first() {
            chart
                .draw_series(std::iter::once(Circle::new(
                    (start[0], start[axis]),
                    5,
                    GREEN.filled(),
                )))
                .map_err(|e| err(e.to_string()))?;
        }
        if text {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(k: u32, assist: bool, tracking: bool) -> Sample {
        let a = k as f32 * 0.2;
        Sample {
            row: iart_data::recording::Row {
                seq: k,
                t: k as f64 / 30.0,
                features: [
                    0.0,
                    0.0,
                    0.0,
                    1.0,
                    50.0,
                    10.0,
                    if tracking { 1.0 } else { 0.0 },
                ],
                pos: [40.0 * a.cos(), 40.0 * a.sin(), k as f32],
                label: 1,
                p_assist: f32::NAN,
                assist: u8::from(assist),
                source: 0,
            },
            latency_s: 0.001,
        }
    }

    #[test]
    fn runs_are_continuous_and_split_by_kind() {
        let path = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (3.0, 0.0)];
        let kinds = [Kind::Free, Kind::Free, Kind::Assisted, Kind::Free];
        let r = runs(&path, &kinds);
        assert_eq!(r.len(), 3);
        assert_eq!(r[1], (Kind::Assisted, vec![(1.0, 0.0), (2.0, 0.0)]));
        assert_eq!(r[2], (Kind::Free, vec![(2.0, 0.0), (3.0, 0.0)]));
    }

    #[test]
    fn draws_with_and_without_text() {
        let dir = tempfile::tempdir().unwrap();
        let reference: Vec<V3> = (0..60)
            .map(|k| {
                V3::new(
                    40.0 * (k as f64 * 0.1).cos(),
                    40.0 * (k as f64 * 0.1).sin(),
                    0.0,
                )
            })
            .collect();
        let samples: Vec<Sample> = (0..60)
            .map(|k| s(k, (20..35).contains(&k), k < 50))
            .collect();
        for text in [true, false] {
            let p = dir.path().join(format!("p{text}.png"));
            draw(
                &p,
                &reference,
                &samples,
                "demo",
                text && crate::plot::font_available(),
            )
            .unwrap();
            let b = std::fs::read(&p).unwrap();
            assert!(b.starts_with(b"\x89PNG\r\n\x1a\n") && b.len() > 1000);
        }
    }
}
