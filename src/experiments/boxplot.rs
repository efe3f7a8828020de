//! Box plots (PNG) of one quantity for a few groups — quartile box, median line, 1.5·IQR whiskers, mean
//! as a diamond — drawn with plotters' primitives (no extra plotters feature needed). Text uses the
//! DejaVu font the other plots use; without it the plot is drawn without text.

use std::path::Path;

use plotters::prelude::*;

use crate::report::BoxStats;

/// Draws one box per `(name, stats)` group; `y_desc` labels the value axis.
pub fn write_boxplot_png(
    path: &Path,
    title: &str,
    y_desc: &str,
    groups: &[(String, BoxStats)],
) -> anyhow::Result<()> {
    let err = |e: String| anyhow::anyhow!("cannot draw box plot {}: {e}", path.display());
    if groups.is_empty() {
        anyhow::bail!("cannot draw box plot {}: no groups", path.display());
    }
    let text = crate::plot::font_available();
    let y_max = groups
        .iter()
        .map(|(_, b)| b.hi.max(b.mean))
        .fold(1e-6f64, f64::max)
        * 1.1;
    let y_min = groups
        .iter()
        .map(|(_, b)| b.lo.min(b.mean))
        .fold(0.0f64, f64::min);
    let root = BitMapBackend::new(path, (300 + 200 * groups.len() as u32, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| err(x.to_string()))?;
    let root = if text {
        root.titled(title, ("sans-serif", 20))
            .map_err(|x| err(x.to_string()))?
    } else {
        root
    };
    let mut b = ChartBuilder::on(&root);
    b.margin(15);
    if text {
        b.x_label_area_size(40).y_label_area_size(60);
    }
    let n = groups.len();
    let mut chart = b
        .build_cartesian_2d(-0.5f64..(n as f64 - 0.5), y_min..y_max)
        .map_err(|x| err(x.to_string()))?;
    let names: Vec<String> = groups
        .iter()
        .map(|(g, b)| format!("{g} (n={})", b.n))
        .collect();
    let fmt = |x: &f64| {
        let k = x.round();
        if (x - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < names.len() {
            names[k as usize].clone()
        } else {
            String::new()
        }
    };
    let mut mesh = chart.configure_mesh();
    mesh.disable_x_mesh();
    if text {
        mesh.y_desc(y_desc).x_labels(n).x_label_formatter(&fmt);
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(|x| err(x.to_string()))?;
    let colours = [
        RGBColor(0, 114, 178),
        RGBColor(213, 94, 0),
        RGBColor(0, 158, 115),
        RGBColor(204, 121, 167),
    ];
    for (k, (_, s)) in groups.iter().enumerate() {
        let x = k as f64;
        let c = colours[k % colours.len()];
        let w = 0.3;
        chart
            .draw_series([
                Rectangle::new([(x - w, s.q1), (x + w, s.q3)], c.mix(0.25).filled()),
                Rectangle::new([(x - w, s.q1), (x + w, s.q3)], c.stroke_width(2)),
            ])
            .map_err(|e| err(e.to_string()))?;
        chart
            .draw_series([
                PathElement::new(
                    vec![(x - w, s.median), (x + w, s.median)],
                    c.stroke_width(3),
                ),
                PathElement::new(vec![(x, s.q3), (x, s.hi)], c.stroke_width(1)),
                PathElement::new(vec![(x, s.q1), (x, s.lo)], c.stroke_width(1)),
                PathElement::new(
                    vec![(x - w / 2.0, s.hi), (x + w / 2.0, s.hi)],
                    c.stroke_width(1),
                ),
                PathElement::new(
                    vec![(x - w / 2.0, s.lo), (x + w / 2.0, s.lo)],
                    c.stroke_width(1),
                ),
            ])
            .map_err(|e| err(e.to_string()))?;
        chart
            .draw_series([EmptyElement::at((x, s.mean))
                + Polygon::new(vec![(0, -5), (5, 0), (0, 5), (-5, 0)], BLACK.filled())])
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|x| err(x.to_string()))?;
    Ok(())
}
