//! The evaluation timeline PNG, after the paper's Fig. 4: below, the therapist's label as squares and the
//! model's decision as dots at "on" (1) and "off" (0), a dot drawn red where it disagrees with the label,
//! with P(assist) as a thin line; above, the error magnitude `e` that both were deciding from. Several
//! recordings are drawn one after another on one time axis. Text uses the font the trainer's loss plot
//! registers (DejaVu Sans, loaded at run time); without it the plot is drawn without text.

use std::path::Path;

use plotters::prelude::*;

use super::EvalSet;

/// What one timeline shows; all per-window slices have the same length.
#[derive(Debug, Clone, Copy)]
pub struct Timeline<'a> {
    /// Caption (e.g. the model and data).
    pub title: &'a str,
    /// The windows (times, error, segments).
    pub set: &'a EvalSet,
    /// The label per window.
    pub labels: &'a [bool],
    /// The decision per window.
    pub predictions: &'a [bool],
    /// P(assist) per window (empty for a policy without probabilities).
    pub probabilities: &'a [f32],
}

/// Time axis: each recording's times shifted so that the recordings follow one another.
fn concatenated_times(set: &EvalSet) -> Vec<f64> {
    let mut out = Vec::with_capacity(set.times.len());
    let mut offset = 0.0f64;
    let mut k = 0usize;
    for (_, n) in &set.segments {
        let ts = &set.times[k..k + n];
        if let (Some(&first), Some(&last)) = (ts.first(), ts.last()) {
            let shift = offset - first;
            out.extend(ts.iter().map(|t| t + shift));
            offset += last - first + 1.0;
        }
        k += n;
    }
    out
}

/// Draws `tl` to a `width`-pixel-wide PNG at `path`.
pub fn write_timeline_png(path: &Path, tl: &Timeline<'_>, width: u32) -> anyhow::Result<()> {
    draw(path, tl, width, crate::plot::font_available())
}

fn draw(path: &Path, tl: &Timeline<'_>, width: u32, text: bool) -> anyhow::Result<()> {
    let err = |e: String| anyhow::anyhow!("cannot draw timeline {}: {e}", path.display());
    let n = tl.set.len();
    if n == 0 || tl.labels.len() != n || tl.predictions.len() != n {
        anyhow::bail!(
            "cannot draw timeline {}: {} windows, {} labels, {} predictions",
            path.display(),
            n,
            tl.labels.len(),
            tl.predictions.len()
        );
    }
    let t = concatenated_times(tl.set);
    let e: Vec<f64> = tl
        .set
        .current_samples()
        .iter()
        .map(|s| s[super::baselines::E_INDEX] as f64)
        .collect();
    let (t0, t1) = (t[0], t[n - 1].max(t[0] + 1e-3));
    let e_max = e
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(1.0f64, f64::max)
        * 1.1;

    let root = BitMapBackend::new(path, (width, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| err(x.to_string()))?;
    let root = if text {
        root.titled(tl.title, ("sans-serif", 20))
            .map_err(|x| err(x.to_string()))?
    } else {
        root
    };
    let (upper, lower) = root.split_vertically(220);

    let mut b = ChartBuilder::on(&upper);
    b.margin(10);
    if text {
        b.x_label_area_size(25).y_label_area_size(60);
    }
    let mut top = b
        .build_cartesian_2d(t0..t1, 0.0..e_max)
        .map_err(|x| err(x.to_string()))?;
    let mut mesh = top.configure_mesh();
    if text {
        mesh.y_desc("e (mm)");
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(|x| err(x.to_string()))?;
    top.draw_series(LineSeries::new(
        t.iter().copied().zip(e.iter().copied()),
        BLACK.stroke_width(1),
    ))
    .map_err(|x| err(x.to_string()))?;

    let mut b = ChartBuilder::on(&lower);
    b.margin(10);
    if text {
        b.x_label_area_size(40).y_label_area_size(60);
    }
    let mut bottom = b
        .build_cartesian_2d(t0..t1, -0.25f64..1.25)
        .map_err(|x| err(x.to_string()))?;
    let mut mesh = bottom.configure_mesh();
    mesh.y_labels(3).disable_y_mesh();
    if text {
        mesh.x_desc("time (s)").y_desc("assist (1 on, 0 off)");
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(|x| err(x.to_string()))?;
    if tl.probabilities.len() == n {
        bottom
            .draw_series(LineSeries::new(
                t.iter()
                    .copied()
                    .zip(tl.probabilities.iter().map(|&p| p as f64)),
                RGBColor(150, 150, 150).stroke_width(1),
            ))
            .map_err(|x| err(x.to_string()))?;
    }
    let square = |x: f64, y: f64| {
        EmptyElement::at((x, y))
            + Rectangle::new([(-4, -4), (4, 4)], RGBColor(0, 130, 0).stroke_width(1))
    };
    let labels = bottom
        .draw_series(
            t.iter()
                .zip(tl.labels)
                .map(|(&x, &l)| square(x, if l { 1.0 } else { 0.0 })),
        )
        .map_err(|x| err(x.to_string()))?;
    if text {
        labels.label("label (therapist)").legend(|(x, y)| {
            Rectangle::new(
                [(x - 4, y - 4), (x + 4, y + 4)],
                RGBColor(0, 130, 0).stroke_width(1),
            )
        });
    }
    let dot = |x: f64, p: bool, ok: bool| {
        let c = if ok { BLUE.filled() } else { RED.filled() };
        Circle::new((x, if p { 1.0 } else { 0.0 }), 2, c)
    };
    let hits = bottom
        .draw_series(
            t.iter()
                .zip(tl.predictions.iter().zip(tl.labels))
                .filter(|(_, (p, l))| p == l)
                .map(|(&x, (&p, _))| dot(x, p, true)),
        )
        .map_err(|x| err(x.to_string()))?;
    if text {
        hits.label("prediction")
            .legend(|(x, y)| Circle::new((x, y), 3, BLUE.filled()));
    }
    let misses = bottom
        .draw_series(
            t.iter()
                .zip(tl.predictions.iter().zip(tl.labels))
                .filter(|(_, (p, l))| p != l)
                .map(|(&x, (&p, _))| dot(x, p, false)),
        )
        .map_err(|x| err(x.to_string()))?;
    if text {
        misses
            .label("prediction ≠ label")
            .legend(|(x, y)| Circle::new((x, y), 3, RED.filled()));
        bottom
            .configure_series_labels()
            .position(SeriesLabelPosition::MiddleRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|x| err(x.to_string()))?;
    }
    root.present().map_err(|x| err(x.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use iart_data::recording::{Recording, Row};

    fn set() -> EvalSet {
        let rec = |name: &str, t0: f64| Recording {
            path: name.into(),
            rows: (0..40)
                .map(|k| Row {
                    seq: k,
                    t: t0 + k as f64 / 30.0,
                    features: [0.0, 0.0, 0.0, (k % 10) as f32, 40.0, 1.0, 1.0],
                    pos: [0.0; 3],
                    label: if k % 10 > 5 { 2 } else { 1 },
                    p_assist: f32::NAN,
                    assist: 0,
                    source: 2,
                })
                .collect(),
            torn_tail: false,
        };
        EvalSet::from_recordings(&[rec("a.csv", 5.0), rec("b.csv", 0.0)], 4).unwrap()
    }

    #[test]
    fn times_of_recordings_follow_one_another() {
        let s = set();
        let t = concatenated_times(&s);
        assert_eq!(t.len(), 2 * 37);
        assert_eq!(t[0], 0.0);
        assert!(t.windows(2).all(|w| w[1] > w[0]), "monotone");
        assert!((t[37] - (36.0 / 30.0 + 1.0)).abs() < 1e-9);
    }

    #[test]
    fn draws_with_and_without_text_and_refuses_mismatched_input() {
        let s = set();
        let labels = s.labels();
        let preds: Vec<bool> = labels
            .iter()
            .enumerate()
            .map(|(k, &l)| if k % 7 == 0 { !l } else { l })
            .collect();
        let probs: Vec<f32> = preds.iter().map(|&p| if p { 0.8 } else { 0.2 }).collect();
        let dir = tempfile::tempdir().unwrap();
        let tl = Timeline {
            title: "test",
            set: &s,
            labels: &labels,
            predictions: &preds,
            probabilities: &probs,
        };
        for (name, text) in [("a.png", true), ("b.png", false)] {
            let p = dir.path().join(name);
            if text {
                write_timeline_png(&p, &tl, 900).unwrap();
            } else {
                draw(&p, &tl, 900, false).unwrap();
            }
            let bytes = std::fs::read(&p).unwrap();
            assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 1000);
        }
        let short = Timeline {
            predictions: &preds[1..],
            ..tl
        };
        assert!(write_timeline_png(&dir.path().join("c.png"), &short, 900).is_err());
    }
}
