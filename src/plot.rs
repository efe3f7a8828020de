//! The loss-curve PNG written next to a trained model (`model.loss.png`): training loss (and validation
//! loss, when there is one) per epoch on a log scale. Text needs a TTF, loaded at run time from
//! [`FONT_PATH`]; without it the curves and axes are still drawn, only without labels.

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;

/// The font used for captions and labels.
pub const FONT_PATH: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Registers [`FONT_PATH`] as plotters' `sans-serif` once; false when the file is absent or invalid.
/// Every plot in iART (loss curves, timelines, box plots, the demo's path) draws its text through this.
pub fn font_available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| match std::fs::read(FONT_PATH) {
        Ok(bytes) => {
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
        }
        Err(_) => false,
    })
}

/// The PNG path for a model path: `dir/name.onnx` → `dir/name.loss.png`.
pub fn loss_png_path(model: &Path) -> std::path::PathBuf {
    model.with_extension("loss.png")
}

/// Draws `losses` (and `val_losses` if non-empty) to a 800×500 PNG at `path`.
pub fn write_loss_png(path: &Path, losses: &[f32], val_losses: &[f32]) -> anyhow::Result<()> {
    draw(path, losses, val_losses, font_available())
}

fn draw(path: &Path, losses: &[f32], val_losses: &[f32], text: bool) -> anyhow::Result<()> {
    let err = |e: String| anyhow::anyhow!("cannot draw loss curve {}: {e}", path.display());
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let all = losses
        .iter()
        .chain(val_losses)
        .copied()
        .filter(|v| v.is_finite() && *v > 0.0);
    let (lo, hi) = all.fold((f32::INFINITY, 0.0f32), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    let (lo, hi) = if lo.is_finite() && hi > 0.0 {
        (lo * 0.8, hi * 1.25)
    } else {
        (1e-3, 1.0)
    };
    let n = losses.len().max(val_losses.len()).max(2);
    let mut builder = ChartBuilder::on(&root);
    builder.margin(15);
    if text {
        builder
            .caption("iart train: loss per epoch", ("sans-serif", 22))
            .x_label_area_size(40)
            .y_label_area_size(70);
    }
    let mut chart = builder
        .build_cartesian_2d(1f32..n as f32, (lo..hi).log_scale())
        .map_err(|e| err(e.to_string()))?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("epoch").y_desc("weighted MSE");
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(|e| err(e.to_string()))?;
    let series = |v: &[f32]| -> Vec<(f32, f32)> {
        v.iter()
            .enumerate()
            .filter(|(_, l)| l.is_finite() && **l > 0.0)
            .map(|(k, l)| (k as f32 + 1.0, *l))
            .collect()
    };
    let train = chart
        .draw_series(LineSeries::new(series(losses), BLUE.stroke_width(2)))
        .map_err(|e| err(e.to_string()))?;
    if text {
        train
            .label("training")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    }
    if !val_losses.is_empty() {
        let val = chart
            .draw_series(LineSeries::new(series(val_losses), RED.stroke_width(2)))
            .map_err(|e| err(e.to_string()))?;
        if text {
            val.label("validation")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
        }
    }
    if text {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn is_png(p: &Path) -> bool {
        std::fs::read(p)
            .map(|b| b.starts_with(b"\x89PNG\r\n\x1a\n") && b.len() > 1000)
            .unwrap_or(false)
    }

    #[test]
    fn draws_with_and_without_text() {
        let dir = tempfile::tempdir().unwrap();
        let losses: Vec<f32> = (1..50).map(|k| 0.3 / k as f32).collect();
        let with = dir.path().join("a.loss.png");
        write_loss_png(&with, &losses, &losses[5..]).unwrap();
        assert!(is_png(&with));
        let without = dir.path().join("b.loss.png");
        draw(&without, &losses, &[], false).unwrap();
        assert!(is_png(&without));
        assert_eq!(
            loss_png_path(Path::new("d/m.onnx")),
            Path::new("d/m.loss.png")
        );
    }
}
