//! Training data: turns recordings into labelled, weighted windows ([`Dataset`]), checks them (finite
//! features, long enough, both classes present), fits the normalisation the ONNX graph applies
//! ([`Normalizer`]) and splits off validation windows. Everything but [`load_files`] is pure.
//!
//! # Decisions
//! - **Window**: `window` consecutive rows of one recording (seq gaps are not bridged or split: the server's
//!   live window is also just the last `window` STATEs received), labelled by the action at its last row.
//! - **Label → target** ([`target_of`]): `label` 2 (on) → 1, `label` 1 (off) → 0. `label` 0 ("no key
//!   information") → the `assist` column when the row's `source` is the therapist (2), because in a
//!   demonstrate recording `assist` holds the therapist's latched key state (last non-zero label, off until
//!   the first); for any other source (warm-up, model, override) label 0 → 0 (off).
//! - **Features**: all 7 must be finite, except `rc`, which may be `+inf` (a straight segment); a NaN or
//!   any other infinity is an error naming the file, line and column.
//! - **Normalisation** ([`Normalizer::fit`]): `rc_max` = the 99th percentile (nearest rank) of the finite
//!   `rc` values over every sample of every window (overlapping windows count a row once per window it is
//!   in), or [`RC_MAX_FALLBACK`] when there is no finite positive `rc`; then `rc ← min(rc, rc_max)` and
//!   per-feature mean / population std over the same samples; a std below [`STD_FLOOR`] (a constant
//!   feature such as `is_track` in a track-only recording) becomes 1 so the feature normalises to 0 - mean.
//!   The std of `rc` is at least `rc_max / 4` ([`RC_STD_FRACTION`]): a demonstration on one curve has a
//!   nearly constant `rc` (a circle's radius, or the clamp on a line), and normalising by its tiny spread
//!   would put every other curve tens or hundreds of σ away; with the floor a curve of any radius up to
//!   `rc_max` lies within 4 σ. The fallback `rc_max` ([`RC_MAX_FALLBACK`], 200 mm) is larger than the
//!   Touch's workspace, so a bend that gentle is as good as straight.
//! - **Validation split**: the last `⌊n·val_split⌋` windows in data order (as Keras' `validation_split`), so
//!   the validation windows come from the end of the last recording(s) rather than overlapping the training
//!   windows around them.

use std::path::{Path, PathBuf};

use sha2::Digest;

use crate::recording::{self, Recording, RecordingError, Row, COLUMNS};
use iart_model::{ModelMeta, N_FEATURES, RC_INDEX};

/// `rc_max` when the data has no finite positive radius of curvature (every sample is on a straight line).
pub const RC_MAX_FALLBACK: f32 = 200.0;
/// The std of `rc` is at least this fraction of `rc_max` (see the module doc).
pub const RC_STD_FRACTION: f32 = 0.25;
/// A feature standard deviation below this is treated as a constant feature (std = 1).
pub const STD_FLOOR: f32 = 1e-3;
/// Percentile of the finite `rc` values used as `rc_max`.
pub const RC_PERCENTILE: f64 = 99.0;
/// `source` code of a therapist decision in a recording.
pub const SOURCE_THERAPIST: u8 = iart_protocol::Source::Therapist as u8;

/// Errors building a data set; each names the file and, where it applies, the line and column.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The recording could not be read or parsed (names file, line, column).
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// A feature is NaN or an infinity other than `rc = +inf`.
    #[error("{}: line {line}, column `{column}`: feature value {value} is not allowed (features must be finite; only rc may be +inf)", path.display())]
    NonFinite {
        /// The recording.
        path: PathBuf,
        /// 1-based line in the file.
        line: u64,
        /// Column name.
        column: &'static str,
        /// The value (NaN or ±inf).
        value: f32,
    },
    /// The header lacks columns the trainer needs.
    #[error("{}: line {line}: missing column(s) {}; the header must be `{}`", path.display(), missing.iter().map(|c| format!("`{c}`")).collect::<Vec<_>>().join(", "), COLUMNS.join(","))]
    MissingColumns {
        /// The recording.
        path: PathBuf,
        /// The header line (1).
        line: u64,
        /// Expected columns absent from the header.
        missing: Vec<&'static str>,
    },
    /// Fewer rows than one window.
    #[error("{}: {rows} data rows, fewer than one window of {window} samples", path.display())]
    TooShort {
        /// The recording.
        path: PathBuf,
        /// Rows it has.
        rows: usize,
        /// Window length asked for.
        window: usize,
    },
    /// A window end index outside the recording.
    #[error("{}: window ending at row {index} needs rows {}..={index}, but the recording has {rows} rows", path.display(), index.wrapping_sub(window - 1))]
    BadIndex {
        /// The recording.
        path: PathBuf,
        /// The 0-based row index asked for.
        index: usize,
        /// Rows the recording has.
        rows: usize,
        /// Window length.
        window: usize,
    },
    /// A sample weight that is not finite and positive.
    #[error("{}: sample weight {weight} must be finite and > 0", path.display())]
    BadWeight {
        /// The recording the windows came from.
        path: PathBuf,
        /// The weight.
        weight: f32,
    },
    /// Every window has the same target.
    #[error("{files}: all {windows} windows are labelled `{class}` (column `label`, or `assist` for therapist rows with label 0); training needs both on and off windows")]
    OneClass {
        /// The files, comma-separated.
        files: String,
        /// Number of windows.
        windows: usize,
        /// `on` or `off`.
        class: &'static str,
    },
    /// No windows at all.
    #[error("no training windows (no recordings given)")]
    Empty,
    /// Two data sets with different window lengths were merged.
    #[error("cannot merge windows of {a} samples with windows of {b} samples")]
    WindowMismatch {
        /// This set's window.
        a: usize,
        /// The other set's window.
        b: usize,
    },
}

/// Where a block of windows came from; becomes the model's provenance.
#[derive(Debug, Clone, PartialEq)]
pub struct DataSource {
    /// The recording file.
    pub path: PathBuf,
    /// Hex sha256 of the file's bytes (empty when the recording did not come from [`load_files`]).
    pub sha256: String,
    /// Data rows in the recording.
    pub rows: usize,
    /// Windows taken from it.
    pub windows: usize,
    /// Their sample weight.
    pub weight: f32,
}

/// Labelled, weighted windows of raw features (rc unclamped, not normalised).
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Samples per window.
    pub window: usize,
    /// `n × window × 7` raw features, sample-major (`[n][t][f]`, the layout `Policy::predict` takes).
    pub windows: Vec<f32>,
    /// `n` targets, 0 (off) or 1 (on).
    pub targets: Vec<f32>,
    /// `n` sample weights (1 for ordinary windows, β for DAgger overrides).
    pub weights: Vec<f32>,
    /// Where the windows came from, in order.
    pub sources: Vec<DataSource>,
}

/// The training target of a row (see the module doc): `label_on()`, or for label 0 the therapist's latched
/// `assist` state.
pub fn target_of(row: &Row) -> bool {
    row.label_on()
        .unwrap_or(row.source == SOURCE_THERAPIST && row.assist == 1)
}

/// The 1-based file line of data row `k`: row `k` is the `k`-th non-empty line after the header. Reads
/// the file again (only on an error path); falls back to `k + 2` when it cannot.
fn line_of_row(path: &Path, k: usize) -> u64 {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|text| {
            text.split_inclusive('\n')
                .enumerate()
                .skip(1)
                .filter(|(_, l)| !l.trim_end_matches(['\n', '\r']).is_empty())
                .nth(k)
                .map(|(i, _)| i as u64 + 1)
        })
        .unwrap_or(k as u64 + 2)
}

/// Checks that every feature of `rec` is allowed (finite, or `rc = +inf`) and that it holds at least one
/// window.
pub fn check_recording(rec: &Recording, window: usize) -> Result<(), DataError> {
    for (k, row) in rec.rows.iter().enumerate() {
        for (f, &v) in row.features.iter().enumerate() {
            let ok = v.is_finite() || (f == RC_INDEX && v == f32::INFINITY);
            if !ok {
                return Err(DataError::NonFinite {
                    path: rec.path.clone(),
                    line: line_of_row(&rec.path, k),
                    column: COLUMNS[2 + f],
                    value: v,
                });
            }
        }
    }
    if rec.rows.len() < window {
        return Err(DataError::TooShort {
            path: rec.path.clone(),
            rows: rec.rows.len(),
            window,
        });
    }
    Ok(())
}

impl Dataset {
    /// An empty set of `window`-sample windows.
    pub fn new(window: usize) -> Self {
        assert!(window > 0, "window must be at least 1");
        Dataset {
            window,
            windows: Vec::new(),
            targets: Vec::new(),
            weights: Vec::new(),
            sources: Vec::new(),
        }
    }

    /// The windows `idx` (in that order) as a data set of their own; the sources are kept as they are.
    pub fn select(&self, idx: &[usize]) -> Dataset {
        let wl = self.window_len();
        Dataset {
            window: self.window,
            windows: idx
                .iter()
                .flat_map(|&i| self.windows[i * wl..(i + 1) * wl].iter().copied())
                .collect(),
            targets: idx.iter().map(|&i| self.targets[i]).collect(),
            weights: idx.iter().map(|&i| self.weights[i]).collect(),
            sources: self.sources.clone(),
        }
    }

    /// Number of windows.
    pub fn len(&self) -> usize {
        self.targets.len()
    }

    /// True when there are no windows.
    pub fn is_empty(&self) -> bool {
        self.targets.is_empty()
    }

    /// Floats per window (`window × 7`).
    pub fn window_len(&self) -> usize {
        self.window * N_FEATURES
    }

    /// Window `k`'s raw features.
    pub fn window_at(&self, k: usize) -> &[f32] {
        let wl = self.window_len();
        &self.windows[k * wl..(k + 1) * wl]
    }

    /// Adds every window of `rec` (ending at rows `window−1 ..= n−1`) with weight `weight`; returns how
    /// many. Checks the recording first ([`check_recording`]).
    pub fn push_recording(&mut self, rec: &Recording, weight: f32) -> Result<usize, DataError> {
        self.push_recording_hashed(rec, weight, String::new())
    }

    fn push_recording_hashed(
        &mut self,
        rec: &Recording,
        weight: f32,
        sha256: String,
    ) -> Result<usize, DataError> {
        check_recording(rec, self.window)?;
        let ends: Vec<usize> = (self.window - 1..rec.rows.len()).collect();
        self.push_windows(rec, &ends, weight, sha256)
    }

    /// Adds the windows of `rec` that end at the 0-based row `indices` (each needs `window − 1` rows before
    /// it), each with weight `weight` — how DAgger adds β-weighted override windows. Returns how many.
    pub fn windows_ending_at(
        &mut self,
        rec: &Recording,
        indices: &[usize],
        weight: f32,
    ) -> Result<usize, DataError> {
        check_recording(rec, self.window)?;
        self.push_windows(rec, indices, weight, String::new())
    }

    fn push_windows(
        &mut self,
        rec: &Recording,
        ends: &[usize],
        weight: f32,
        sha256: String,
    ) -> Result<usize, DataError> {
        if !(weight.is_finite() && weight > 0.0) {
            return Err(DataError::BadWeight {
                path: rec.path.clone(),
                weight,
            });
        }
        let w = self.window;
        if let Some(&bad) = ends.iter().find(|&&e| e + 1 < w || e >= rec.rows.len()) {
            return Err(DataError::BadIndex {
                path: rec.path.clone(),
                index: bad,
                rows: rec.rows.len(),
                window: w,
            });
        }
        self.windows.reserve(ends.len() * self.window_len());
        for &e in ends {
            for row in &rec.rows[e + 1 - w..=e] {
                self.windows.extend_from_slice(&row.features);
            }
            self.targets
                .push(if target_of(&rec.rows[e]) { 1.0 } else { 0.0 });
            self.weights.push(weight);
        }
        self.sources.push(DataSource {
            path: rec.path.clone(),
            sha256,
            rows: rec.rows.len(),
            windows: ends.len(),
            weight,
        });
        Ok(ends.len())
    }

    /// Appends all of `other`'s windows (same window length).
    pub fn extend(&mut self, other: Dataset) -> Result<(), DataError> {
        if other.window != self.window {
            return Err(DataError::WindowMismatch {
                a: self.window,
                b: other.window,
            });
        }
        self.windows.extend(other.windows);
        self.targets.extend(other.targets);
        self.weights.extend(other.weights);
        self.sources.extend(other.sources);
        Ok(())
    }

    /// `Err` unless there is at least one window and both targets occur.
    pub fn check_trainable(&self) -> Result<(), DataError> {
        if self.is_empty() {
            return Err(DataError::Empty);
        }
        let on = self.targets.iter().filter(|&&y| y > 0.5).count();
        if on == 0 || on == self.len() {
            let mut files: Vec<String> = self
                .sources
                .iter()
                .map(|s| s.path.display().to_string())
                .collect();
            files.dedup();
            return Err(DataError::OneClass {
                files: files.join(", "),
                windows: self.len(),
                class: if on == 0 { "off" } else { "on" },
            });
        }
        Ok(())
    }

    /// Windows with target 1.
    pub fn positives(&self) -> usize {
        self.targets.iter().filter(|&&y| y > 0.5).count()
    }

    /// `n` random windows (features uniform in [−1, 1], `rc` in [10, 500] with every 10th `+inf`, random
    /// targets), for benchmarks and tests that need volume, not meaning.
    pub fn synthetic(n: usize, window: usize, seed: u64) -> Self {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let mut ds = Dataset::new(window);
        ds.windows = (0..n * window)
            .flat_map(|k| {
                let mut s: [f32; 7] = std::array::from_fn(|_| rng.random_range(-1.0f32..1.0));
                s[RC_INDEX] = if k % 10 == 0 {
                    f32::INFINITY
                } else {
                    rng.random_range(10.0..500.0)
                };
                s
            })
            .collect();
        ds.targets = (0..n)
            .map(|k| {
                if k % 2 == 0 || rng.random_bool(0.3) {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        ds.weights = vec![1.0; n];
        ds.sources.push(DataSource {
            path: PathBuf::from("<synthetic>"),
            sha256: String::new(),
            rows: n * window,
            windows: n,
            weight: 1.0,
        });
        ds
    }
}

/// A header error whose header lacks some expected columns becomes [`DataError::MissingColumns`].
fn missing_columns(e: RecordingError, text: &str) -> DataError {
    if let RecordingError::Header { path, line, .. } = &e {
        let header = text.lines().next().unwrap_or("");
        let have: Vec<&str> = header.split(',').map(str::trim).collect();
        let missing: Vec<&'static str> = COLUMNS
            .iter()
            .copied()
            .filter(|c| !have.contains(c))
            .collect();
        if !missing.is_empty() {
            return DataError::MissingColumns {
                path: path.clone(),
                line: *line,
                missing,
            };
        }
    }
    DataError::Recording(e)
}

/// Reads, hashes and windows each recording (weight 1), then checks the whole set is trainable. The only
/// function here that touches files.
pub fn load_files(paths: &[PathBuf], window: usize) -> Result<Dataset, DataError> {
    let mut ds = Dataset::new(window);
    for p in paths {
        let bytes = std::fs::read(p).map_err(|source| RecordingError::Io {
            path: p.clone(),
            source,
        })?;
        let sha = hex::encode(sha2::Sha256::digest(&bytes));
        let text = String::from_utf8_lossy(&bytes);
        let rec = recording::parse_str(p, &text).map_err(|e| missing_columns(e, &text))?;
        ds.push_recording_hashed(&rec, 1.0, sha)?;
    }
    ds.check_trainable()?;
    Ok(ds)
}

/// The input transform of the ONNX graph: `x ← (min(x, rc_max at rc) − mean) / std`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normalizer {
    /// Clamp applied to `rc` (feature 4) before normalising.
    pub rc_max: f32,
    /// Per-feature mean.
    pub mean: [f32; 7],
    /// Per-feature standard deviation (all > 0).
    pub std: [f32; 7],
}

impl Normalizer {
    /// Fits `rc_max`, mean and std to the samples of `ds` (see the module doc for the rules).
    pub fn fit(ds: &Dataset) -> Self {
        let mut rcs: Vec<f32> = ds
            .windows
            .chunks_exact(N_FEATURES)
            .map(|s| s[RC_INDEX])
            .filter(|v| v.is_finite() && *v > 0.0)
            .collect();
        rcs.sort_by(f32::total_cmp);
        let rc_max =
            iart_core::stats::nearest_rank(&rcs, RC_PERCENTILE / 100.0).unwrap_or(RC_MAX_FALLBACK);
        let mut sum = [0.0f64; 7];
        let mut sq = [0.0f64; 7];
        let mut n = 0usize;
        for s in ds.windows.chunks_exact(N_FEATURES) {
            for f in 0..N_FEATURES {
                let v = if f == RC_INDEX {
                    s[f].min(rc_max)
                } else {
                    s[f]
                } as f64;
                sum[f] += v;
                sq[f] += v * v;
            }
            n += 1;
        }
        let mut mean = [0.0f32; 7];
        let mut std = [1.0f32; 7];
        if n > 0 {
            for f in 0..N_FEATURES {
                let m = sum[f] / n as f64;
                let var = (sq[f] / n as f64 - m * m).max(0.0);
                mean[f] = m as f32;
                let s = var.sqrt() as f32;
                std[f] = if f == RC_INDEX {
                    s.max(rc_max * RC_STD_FRACTION).max(STD_FLOOR)
                } else if s < STD_FLOOR {
                    1.0
                } else {
                    s
                };
            }
        }
        Normalizer { rc_max, mean, std }
    }

    /// The normalisation stored in a model's metadata.
    pub fn from_meta(meta: &ModelMeta) -> Self {
        Normalizer {
            rc_max: meta.rc_max,
            mean: meta.mean,
            std: meta.std,
        }
    }

    /// Writes `rc_max`, mean and std into `meta`.
    pub fn write_meta(&self, meta: &mut ModelMeta) {
        meta.rc_max = self.rc_max;
        meta.mean = self.mean;
        meta.std = self.std;
    }

    /// Normalises raw samples (`… × 7`) exactly as the graph does (Min, Sub, Div in f32).
    pub fn apply(&self, raw: &[f32]) -> Vec<f32> {
        let mut out = raw.to_vec();
        for s in out.chunks_exact_mut(N_FEATURES) {
            s[RC_INDEX] = s[RC_INDEX].min(self.rc_max);
            for ((v, m), sd) in s.iter_mut().zip(&self.mean).zip(&self.std) {
                *v = (*v - m) / sd;
            }
        }
        out
    }
}

/// Splits `0..n` into training and validation indices: the last `⌊n·val_split⌋` are validation.
pub fn split_indices(n: usize, val_split: f64) -> (Vec<usize>, Vec<usize>) {
    let n_val = ((n as f64) * val_split.clamp(0.0, 1.0)).floor() as usize;
    let n_val = n_val.min(n);
    ((0..n - n_val).collect(), (n - n_val..n).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(seq: u32, label: u8, assist: u8, source: u8) -> Row {
        Row {
            seq,
            t: seq as f64 / 30.0,
            features: [seq as f32, 0.5, -0.5, 1.0, 50.0 + seq as f32, 2.0, 1.0],
            pos: [0.0; 3],
            label,
            p_assist: f32::NAN,
            assist,
            source,
        }
    }

    fn rec(rows: Vec<Row>) -> Recording {
        Recording {
            path: PathBuf::from("mem.csv"),
            rows,
            torn_tail: false,
        }
    }

    #[test]
    fn label_semantics() {
        assert!(target_of(&row(0, 2, 0, 1)));
        assert!(!target_of(&row(0, 1, 1, 2)));
        assert!(target_of(&row(0, 0, 1, SOURCE_THERAPIST)));
        assert!(!target_of(&row(0, 0, 0, SOURCE_THERAPIST)));
        assert!(
            !target_of(&row(0, 0, 1, 1)),
            "model's own decision is not a label"
        );
        assert!(!target_of(&row(0, 0, 1, 3)));
    }

    #[test]
    fn windows_are_consecutive_rows_labelled_by_their_last_row() {
        let rows: Vec<Row> = (0..10)
            .map(|k| row(k, if k >= 6 { 2 } else { 1 }, 0, 2))
            .collect();
        let mut ds = Dataset::new(4);
        assert_eq!(ds.push_recording(&rec(rows), 1.0).unwrap(), 7);
        assert_eq!(ds.windows.len(), 7 * 4 * 7);
        // Window k covers rows k..k+3; ex holds the seq.
        for k in 0..7 {
            let w = ds.window_at(k);
            let ex: Vec<f32> = (0..4).map(|t| w[t * 7]).collect();
            assert_eq!(
                ex,
                vec![k as f32, k as f32 + 1.0, k as f32 + 2.0, k as f32 + 3.0]
            );
        }
        assert_eq!(ds.targets, vec![0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]);
        assert!(ds.check_trainable().is_ok());
    }

    #[test]
    fn windows_ending_at_takes_weight_and_rejects_bad_indices() {
        let r = rec((0..10).map(|k| row(k, 2, 0, 3)).collect());
        let mut ds = Dataset::new(3);
        assert_eq!(ds.windows_ending_at(&r, &[2, 9], 20.0).unwrap(), 2);
        assert_eq!(ds.weights, vec![20.0, 20.0]);
        assert_eq!(ds.window_at(1)[0], 7.0);
        let e = ds
            .windows_ending_at(&r, &[1], 20.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("mem.csv") && e.contains("row 1"), "{e}");
        assert!(ds.windows_ending_at(&r, &[10], 20.0).is_err());
        assert!(ds.windows_ending_at(&r, &[5], 0.0).is_err());
        assert!(ds.windows_ending_at(&r, &[5], f32::NAN).is_err());
        assert_eq!(ds.len(), 2, "failed calls add nothing");
    }

    #[test]
    fn nan_and_negative_infinity_are_rejected_plus_infinity_rc_is_not() {
        let mut rows: Vec<Row> = (0..5).map(|k| row(k, 1, 0, 2)).collect();
        rows[1].features[RC_INDEX] = f32::INFINITY;
        assert!(check_recording(&rec(rows.clone()), 3).is_ok());
        rows[3].features[5] = f32::NAN;
        let e = check_recording(&rec(rows.clone()), 3)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("mem.csv") && e.contains("line 5") && e.contains("`v`"),
            "{e}"
        );
        rows[3].features[5] = 1.0;
        rows[2].features[RC_INDEX] = f32::NEG_INFINITY;
        let e = check_recording(&rec(rows), 3).unwrap_err().to_string();
        assert!(e.contains("line 4") && e.contains("`rc`"), "{e}");
    }

    #[test]
    fn one_class_and_too_short_are_errors() {
        let mut ds = Dataset::new(3);
        ds.push_recording(&rec((0..6).map(|k| row(k, 1, 0, 2)).collect()), 1.0)
            .unwrap();
        let e = ds.check_trainable().unwrap_err().to_string();
        assert!(e.contains("mem.csv") && e.contains("`off`"), "{e}");
        let e =
            Dataset::new(30).push_recording(&rec((0..6).map(|k| row(k, 1, 0, 2)).collect()), 1.0);
        assert!(e.unwrap_err().to_string().contains("6 data rows"));
        assert!(matches!(
            Dataset::new(3).check_trainable(),
            Err(DataError::Empty)
        ));
    }

    #[test]
    fn normalizer_clamps_rc_at_the_99th_percentile_and_floors_std() {
        let mut rows: Vec<Row> = (0..200).map(|k| row(k, (k % 2 + 1) as u8, 0, 2)).collect();
        rows[7].features[RC_INDEX] = f32::INFINITY;
        let mut ds = Dataset::new(1);
        ds.push_recording(&rec(rows), 1.0).unwrap();
        let n = Normalizer::fit(&ds);
        // Finite rc are 50..=249 minus row 7's; the 99th percentile by nearest rank of 199 values is the 198th.
        let mut finite: Vec<f32> = (0..200)
            .filter(|&k| k != 7)
            .map(|k| 50.0 + k as f32)
            .collect();
        finite.sort_by(f32::total_cmp);
        assert_eq!(n.rc_max, finite[197]);
        assert_eq!(n.std[6], 1.0, "constant is_track gets std 1");
        assert!((n.mean[1] - 0.5).abs() < 1e-6);
        let x = n.apply(&ds.windows[7 * 7..8 * 7]);
        assert!((x[RC_INDEX] - (n.rc_max - n.mean[RC_INDEX]) / n.std[RC_INDEX]).abs() < 1e-6);
        assert!(x.iter().all(|v| v.is_finite()));
        let straight = rec((0..5)
            .map(|k| Row {
                features: [0.0, 0.0, 0.0, 0.0, f32::INFINITY, 0.0, 1.0],
                ..row(k, 1, 0, 2)
            })
            .collect());
        let mut ds = Dataset::new(2);
        ds.push_recording(&straight, 1.0).unwrap();
        let line = Normalizer::fit(&ds);
        assert_eq!(line.rc_max, RC_MAX_FALLBACK);
        assert_eq!(line.std[RC_INDEX], RC_MAX_FALLBACK * RC_STD_FRACTION);
        // A circle of radius 40 seen from a line demonstration stays within a few σ.
        let x = line.apply(&[0.0, 0.0, 0.0, 0.0, 40.0, 0.0, 1.0]);
        assert!(x[RC_INDEX].abs() < 4.0, "{}", x[RC_INDEX]);
    }

    #[test]
    fn split_keeps_the_tail_for_validation() {
        let (t, v) = split_indices(10, 0.25);
        assert_eq!(t, (0..8).collect::<Vec<_>>());
        assert_eq!(v, vec![8, 9]);
        assert_eq!(split_indices(10, 0.0).1.len(), 0);
    }
}
