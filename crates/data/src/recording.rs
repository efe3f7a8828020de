//! The session recording: one CSV of rows in exactly the column order of `PROTOCOL.md` plus a JSON sidecar.
//! It is the one dataset format of iART: the server writes it, the simulator writes it, and the trainer, the
//! evaluator and the harness read it. Floats are written in the shortest form that round-trips (so they read
//! back bit for bit, NaN payloads aside), in the layout of Rust's `Display` (no exponent, `1` for 1.0), with
//! non-finite values as `NaN`, `inf`, `-inf`. The reader tolerates
//! a torn last line (a crash mid-write) and names the file, line and column of anything else it cannot parse.

use std::fmt::Write as _;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use iart_core::features::{is_tracking, IS_TRACK};
use serde::{Deserialize, Serialize};

/// The CSV header, in the spec's order.
pub const COLUMNS: [&str; 16] = [
    "seq", "t", "ex", "ey", "ez", "e", "rc", "v", "is_track", "x", "y", "z", "label", "p_assist",
    "assist", "source",
];

/// One recorded sample: the STATE as received plus the decision sent back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub seq: u32,
    pub t: f64,
    /// `[ex, ey, ez, e, rc, v, is_track]`.
    pub features: [f32; 7],
    /// Cursor position (NaN allowed).
    pub pos: [f32; 3],
    /// 0 none, 1 off, 2 on: the therapist's key (demonstrate), shadow key (assist) or override (dagger).
    pub label: u8,
    /// The model's probability, NaN while the window is not full.
    pub p_assist: f32,
    /// 1 when assistance was on.
    pub assist: u8,
    /// 0 warm-up, 1 model, 2 therapist, 3 override.
    pub source: u8,
}

impl Row {
    /// The row of a STATE not (yet) answered: `p_assist` NaN, assistance off, source warm-up.
    pub fn of_state(s: &iart_protocol::State) -> Row {
        Row {
            seq: s.seq,
            t: s.t,
            features: s.features,
            pos: s.pos,
            label: s.label,
            p_assist: f32::NAN,
            assist: 0,
            source: 0,
        }
    }

    /// This row with the decision that answered it.
    pub fn answered_by(self, d: &iart_protocol::Decision) -> Row {
        Row {
            p_assist: d.p_assist,
            assist: d.assist,
            source: d.source,
            ..self
        }
    }

    /// The STATE this row records.
    pub fn state(&self) -> iart_protocol::State {
        iart_protocol::State {
            seq: self.seq,
            t: self.t,
            features: self.features,
            pos: self.pos,
            label: self.label,
        }
    }

    /// Whether the patient was tracking rather than returning to the start ([`is_tracking`]).
    pub fn tracking(&self) -> bool {
        is_tracking(self.features[IS_TRACK].into())
    }

    /// The action the row's label stands for: `Some(true)` for on, `Some(false)` for off, `None` for none.
    pub fn label_on(&self) -> Option<bool> {
        match self.label {
            2 => Some(true),
            1 => Some(false),
            _ => None,
        }
    }
}

/// Errors reading a recording; each names the file and, where it applies, the line and column.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("{path}: line {line}: header must be `{expected}`, found `{found}`")]
    Header {
        path: PathBuf,
        line: u64,
        expected: String,
        found: String,
    },
    #[error("{path}: line {line}, column `{column}`: {message}")]
    Field {
        path: PathBuf,
        line: u64,
        column: String,
        message: String,
    },
    #[error("{path}: line {line}: expected {expected} fields, found {found}")]
    Width {
        path: PathBuf,
        line: u64,
        expected: usize,
        found: usize,
    },
    /// A sidecar that is not the JSON of a [`Sidecar`].
    #[error("{path}: not a recording sidecar: {message}")]
    Sidecar { path: PathBuf, message: String },
}

/// A recording read back from disk.
#[derive(Debug, Clone)]
pub struct Recording {
    pub path: PathBuf,
    pub rows: Vec<Row>,
    /// True when the last line was incomplete (no trailing newline and unparsable) and was dropped.
    pub torn_tail: bool,
}

/// Formats a float so that it parses back to the same value; non-finite as `NaN`, `inf`, `-inf`.
/// The text is Rust's `Display` of the value (the shortest digits that round-trip, never an exponent),
/// produced by `ryu` where its form agrees: `ryu` writes `1.0` for Display's `1`, and an exponent
/// outside 10⁻⁵..10¹⁶, where this falls back to Display.
pub fn fmt_f64(out: &mut String, v: f64) {
    push_float(out, v, v.is_finite(), v.is_nan(), v > 0.0);
}

/// As [`fmt_f64`] for `f32` (shortest form of the `f32`, not of its widening).
pub fn fmt_f32(out: &mut String, v: f32) {
    push_float(out, v, v.is_finite(), v.is_nan(), v > 0.0);
}

/// The body of [`fmt_f64`] and [`fmt_f32`]: `v` (whose class the caller tells) as Display would write it.
fn push_float<F: ryu::Float + std::fmt::Display>(
    out: &mut String,
    v: F,
    finite: bool,
    nan: bool,
    positive: bool,
) {
    if !finite {
        out.push_str(match (nan, positive) {
            (true, _) => "NaN",
            (false, true) => "inf",
            (false, false) => "-inf",
        });
        return;
    }
    let mut buf = ryu::Buffer::new();
    let s = buf.format_finite(v);
    if s.contains('e') {
        let _ = write!(out, "{v}");
    } else {
        out.push_str(s.strip_suffix(".0").unwrap_or(s));
    }
}

/// Appends one CSV line (with `\n`) for `row` to `out`.
pub fn format_row(out: &mut String, row: &Row) {
    let mut int = itoa::Buffer::new();
    out.push_str(int.format(row.seq));
    out.push(',');
    fmt_f64(out, row.t);
    for f in row.features.iter().chain(row.pos.iter()) {
        out.push(',');
        fmt_f32(out, *f);
    }
    out.push(',');
    out.push_str(int.format(row.label));
    out.push(',');
    fmt_f32(out, row.p_assist);
    out.push(',');
    out.push_str(int.format(row.assist));
    out.push(',');
    out.push_str(int.format(row.source));
    out.push('\n');
}

/// The header line, with `\n`.
pub fn header_line() -> String {
    let mut s = COLUMNS.join(",");
    s.push('\n');
    s
}

/// A buffered CSV writer over any `Write`. It writes the header on creation; the caller decides when to flush.
pub struct RecordingWriter<W: Write> {
    inner: W,
    buf: String,
    rows: u64,
}

impl<W: Write> RecordingWriter<W> {
    /// Writes the header to `inner` and returns the writer.
    pub fn new(mut inner: W) -> io::Result<Self> {
        inner.write_all(header_line().as_bytes())?;
        Ok(Self {
            inner,
            buf: String::with_capacity(4096),
            rows: 0,
        })
    }

    /// Buffers one row; it reaches `inner` on the next [`flush`](Self::flush) (or when the buffer grows large).
    pub fn push(&mut self, row: &Row) -> io::Result<()> {
        format_row(&mut self.buf, row);
        self.rows += 1;
        if self.buf.len() >= 64 * 1024 {
            self.write_out()?;
        }
        Ok(())
    }

    /// Rows pushed so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    fn write_out(&mut self) -> io::Result<()> {
        if !self.buf.is_empty() {
            self.inner.write_all(self.buf.as_bytes())?;
            self.buf.clear();
        }
        Ok(())
    }

    /// Writes buffered rows to `inner` and flushes it.
    pub fn flush(&mut self) -> io::Result<()> {
        self.write_out()?;
        self.inner.flush()
    }

    /// The underlying writer, after a flush.
    pub fn into_inner(mut self) -> io::Result<W> {
        self.flush()?;
        Ok(self.inner)
    }

    /// The underlying writer (for `sync_all` on a file).
    pub fn get_ref(&self) -> &W {
        &self.inner
    }
}

/// Writes `rows` as a complete recording to `path` (creating parent directories), fsynced.
pub fn write_file(path: &Path, rows: &[Row]) -> Result<(), RecordingError> {
    let io_err = |source| RecordingError::Io {
        path: path.to_path_buf(),
        source,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io_err)?;
    }
    let file = std::fs::File::create(path).map_err(io_err)?;
    let mut w = RecordingWriter::new(io::BufWriter::new(file)).map_err(io_err)?;
    for r in rows {
        w.push(r).map_err(io_err)?;
    }
    let file = w
        .into_inner()
        .map_err(io_err)?
        .into_inner()
        .map_err(|e| io_err(e.into_error()))?;
    file.sync_all().map_err(io_err)
}

fn parse_field<T: std::str::FromStr>(
    path: &Path,
    line: u64,
    column: usize,
    text: &str,
    what: &str,
) -> Result<T, RecordingError> {
    text.trim().parse::<T>().map_err(|_| RecordingError::Field {
        path: path.to_path_buf(),
        line,
        column: COLUMNS[column].to_string(),
        message: format!("`{text}` is not {what}"),
    })
}

/// Parses one data line (without its newline). `line` is 1-based, for messages.
pub fn parse_row(path: &Path, line: u64, text: &str) -> Result<Row, RecordingError> {
    let fields: Vec<&str> = text.split(',').collect();
    if fields.len() != COLUMNS.len() {
        return Err(RecordingError::Width {
            path: path.to_path_buf(),
            line,
            expected: COLUMNS.len(),
            found: fields.len(),
        });
    }
    let f32_at = |i: usize| parse_field::<f32>(path, line, i, fields[i], "a number");
    let u8_at = |i: usize, max: u8| -> Result<u8, RecordingError> {
        let v = parse_field::<u8>(path, line, i, fields[i], "an integer code")?;
        if v > max {
            return Err(RecordingError::Field {
                path: path.to_path_buf(),
                line,
                column: COLUMNS[i].to_string(),
                message: format!("code {v} is out of range 0..={max}"),
            });
        }
        Ok(v)
    };
    let mut features = [0f32; 7];
    for (k, f) in features.iter_mut().enumerate() {
        *f = f32_at(2 + k)?;
    }
    Ok(Row {
        seq: parse_field(path, line, 0, fields[0], "an unsigned integer")?,
        t: parse_field(path, line, 1, fields[1], "a number")?,
        features,
        pos: [f32_at(9)?, f32_at(10)?, f32_at(11)?],
        label: u8_at(12, 2)?,
        p_assist: f32_at(13)?,
        assist: u8_at(14, 1)?,
        source: u8_at(15, 3)?,
    })
}

/// Parses a whole recording from text. A last line without a newline that fails to parse is a torn write and
/// is dropped (`torn_tail`); any other bad line is an error naming `path`, the line and the column.
pub fn parse_str(path: &Path, text: &str) -> Result<Recording, RecordingError> {
    let mut lines = text.split_inclusive('\n').enumerate();
    let header = match lines.next() {
        Some((_, h)) => h.trim_end_matches(['\n', '\r']),
        None => "",
    };
    let expected = COLUMNS.join(",");
    if header != expected {
        return Err(RecordingError::Header {
            path: path.to_path_buf(),
            line: 1,
            expected,
            found: header.to_string(),
        });
    }
    let mut rows = Vec::new();
    let mut torn_tail = false;
    for (i, raw) in lines {
        let line = i as u64 + 1;
        let complete = raw.ends_with('\n');
        let body = raw.trim_end_matches(['\n', '\r']);
        if body.is_empty() {
            continue;
        }
        match parse_row(path, line, body) {
            Ok(r) => rows.push(r),
            Err(_) if !complete => {
                torn_tail = true;
            }
            Err(e) => return Err(e),
        }
    }
    Ok(Recording {
        path: path.to_path_buf(),
        rows,
        torn_tail,
    })
}

/// Reads a recording CSV from disk.
pub fn read_file(path: &Path) -> Result<Recording, RecordingError> {
    let text = std::fs::read_to_string(path).map_err(|source| RecordingError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_str(path, &text)
}

/// A session's mode as the sidecar names it (the HELLO mode of `iart_protocol::Mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SessionMode {
    /// The therapist decides with a key: training data (χ).
    Demonstrate,
    /// The model decides; `label` is the therapist's shadow key.
    Assist,
    /// The model decides unless the patient overrides: overrides are χ_o.
    Dagger,
}

impl SessionMode {
    /// Every mode.
    pub const ALL: [SessionMode; 3] = [
        SessionMode::Demonstrate,
        SessionMode::Assist,
        SessionMode::Dagger,
    ];

    /// The sidecar's word for it.
    pub fn as_str(self) -> &'static str {
        match self {
            SessionMode::Demonstrate => "demonstrate",
            SessionMode::Assist => "assist",
            SessionMode::Dagger => "dagger",
        }
    }
}

impl std::fmt::Display for SessionMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for SessionMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        SessionMode::ALL
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| format!("unknown mode {s:?} (expected demonstrate, assist or dagger)"))
    }
}

impl From<iart_protocol::Mode> for SessionMode {
    fn from(m: iart_protocol::Mode) -> Self {
        match m {
            iart_protocol::Mode::Demonstrate => SessionMode::Demonstrate,
            iart_protocol::Mode::Assist => SessionMode::Assist,
            iart_protocol::Mode::Dagger => SessionMode::Dagger,
        }
    }
}

/// How a session ended, the sidecar's `ended`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Ended {
    /// Still running (or its server died: see [`recording_in_progress`]).
    Open,
    /// The client said BYE.
    Bye,
    /// The peer closed the connection.
    Disconnect,
    /// A fatal ERROR closed it.
    Error,
    /// Nothing arrived, or the peer stopped reading, for the idle timeout.
    Idle,
    /// The server shut down.
    Shutdown,
    /// Left `open` by a server that died; marked so by the next one to start.
    Crashed,
}

impl Ended {
    /// The sidecar's word for it.
    pub fn as_str(self) -> &'static str {
        match self {
            Ended::Open => "open",
            Ended::Bye => "bye",
            Ended::Disconnect => "disconnect",
            Ended::Error => "error",
            Ended::Idle => "idle",
            Ended::Shutdown => "shutdown",
            Ended::Crashed => "crashed",
        }
    }
}

impl std::fmt::Display for Ended {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The JSON sidecar written next to each CSV (`<name>.json`): who, what, when, with which model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sidecar {
    pub protocol_version: u16,
    pub session: String,
    pub client: String,
    pub patient: String,
    /// `demonstrate`, `assist` or `dagger`.
    pub mode: SessionMode,
    /// The model asked for in HELLO (empty = current/default).
    pub model_requested: String,
    /// The id of the model that served the session.
    pub model: String,
    /// Start time, RFC 3339 UTC.
    pub started_utc: String,
    /// Start time, Unix seconds.
    pub started_unix: f64,
    /// Rows written; filled in on close.
    pub samples: u64,
    /// Gaps in `seq` seen (recorded, not rejected).
    pub seq_gaps: u64,
    /// How the session ended (`open` while it runs).
    pub ended: Ended,
    /// Free-form extras (the simulator's subject, curve, therapist, seed...).
    #[serde(default, skip_serializing_if = "serde_json::Map::is_empty")]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// The sidecar path for a recording CSV: the same name with `.json`.
pub fn sidecar_path(csv: &Path) -> PathBuf {
    csv.with_extension("json")
}

/// Reads and parses the sidecar file `json` (the one home of that rule for every reader).
pub fn read_sidecar_file(json: &Path) -> Result<Sidecar, RecordingError> {
    let text = std::fs::read_to_string(json).map_err(|source| RecordingError::Io {
        path: json.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| RecordingError::Sidecar {
        path: json.to_path_buf(),
        message: e.to_string(),
    })
}

/// The sidecar of the recording `csv` ([`sidecar_path`]), `None` when there is no such file.
pub fn read_sidecar(csv: &Path) -> Result<Option<Sidecar>, RecordingError> {
    match read_sidecar_file(&sidecar_path(csv)) {
        Err(RecordingError::Io { source, .. }) if source.kind() == io::ErrorKind::NotFound => {
            Ok(None)
        }
        other => other.map(Some),
    }
}

/// Whether a process is still writing the recording `csv`: the server holds an exclusive advisory lock
/// on every CSV it has open (`std::fs::File::lock`), which the OS releases when the process ends, however
/// it ends. A sidecar that says `open` on an unlocked CSV belongs to a server that crashed.
pub fn recording_in_progress(csv: &Path) -> bool {
    match std::fs::File::open(csv) {
        Ok(f) => matches!(f.try_lock(), Err(std::fs::TryLockError::WouldBlock)),
        Err(_) => false,
    }
}

/// The recordings of `patient`: `<data_dir>/<patient>/*.csv`, sorted by name (none when the folder does
/// not exist).
pub fn patient_recordings(data_dir: &Path, patient: &str) -> Result<Vec<PathBuf>, RecordingError> {
    let dir = data_dir.join(patient);
    let mut out = Vec::new();
    match std::fs::read_dir(&dir) {
        Ok(rd) => {
            for e in rd {
                let e = e.map_err(|source| RecordingError::Io {
                    path: dir.clone(),
                    source,
                })?;
                let p = e.path();
                if p.extension().is_some_and(|x| x == "csv") && p.is_file() {
                    out.push(p);
                }
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(source) => return Err(RecordingError::Io { path: dir, source }),
    }
    out.sort();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn a_state_answered_by_a_decision_is_one_row_and_gives_the_state_back() {
        let st = iart_protocol::State {
            seq: 7,
            t: 0.25,
            features: [1.0, -2.0, 0.5, 2.3, f32::INFINITY, 30.0, 1.0],
            pos: [f32::NAN, 1.0, 2.0],
            label: 2,
        };
        let open = Row::of_state(&st);
        assert!(open.p_assist.is_nan() && open.assist == 0 && open.source == 0);
        let d = iart_protocol::Decision {
            seq: 7,
            p_assist: 0.8,
            assist: 1,
            source: 1,
        };
        let row = open.answered_by(&d);
        assert_eq!((row.p_assist, row.assist, row.source), (0.8, 1, 1));
        let back = row.state();
        assert_eq!((back.seq, back.t, back.label), (st.seq, st.t, st.label));
        assert_eq!(
            back.features.map(f32::to_bits),
            st.features.map(f32::to_bits)
        );
        assert_eq!(back.pos.map(f32::to_bits), st.pos.map(f32::to_bits));
    }

    #[test]
    fn a_missing_sidecar_is_none_a_written_one_reads_back_and_a_bad_one_names_its_file() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("s.csv");
        assert!(read_sidecar(&csv).unwrap().is_none(), "no sidecar: None");
        let side = Sidecar {
            protocol_version: 1,
            session: "s".into(),
            client: "test".into(),
            patient: "p1".into(),
            mode: SessionMode::Assist,
            model_requested: String::new(),
            model: "m@1".into(),
            started_utc: "1970-01-01T00:00:00Z".into(),
            started_unix: 0.0,
            samples: 3,
            seq_gaps: 0,
            ended: Ended::Bye,
            extra: serde_json::Map::new(),
        };
        let text = serde_json::to_string(&side).unwrap();
        assert!(
            text.contains("\"mode\":\"assist\"") && text.contains("\"ended\":\"bye\""),
            "the enums keep the sidecar's words: {text}"
        );
        std::fs::write(sidecar_path(&csv), &text).unwrap();
        assert_eq!(read_sidecar(&csv).unwrap(), Some(side));
        std::fs::write(sidecar_path(&csv), "{\"protocol_version\": 1").unwrap();
        let e = read_sidecar(&csv).unwrap_err();
        assert!(matches!(e, RecordingError::Sidecar { .. }), "{e:?}");
        assert!(e.to_string().contains("s.json"), "{e}");
        for (from, to) in [("\"assist\"", "\"teach\""), ("\"bye\"", "\"gone\"")] {
            std::fs::write(sidecar_path(&csv), text.replace(from, to)).unwrap();
            let e = read_sidecar(&csv).unwrap_err().to_string();
            assert!(
                e.contains("s.json") && e.contains(&to[1..to.len() - 1]),
                "{e}"
            );
        }
    }

    fn row(seq: u32) -> Row {
        Row {
            seq,
            t: seq as f64 / 30.0 + 1e-9,
            features: [0.1, -2.5e-7, 3.0, 1.0 / 3.0, f32::INFINITY, 12.75, 1.0],
            pos: [f32::NAN, -0.0, f32::MIN_POSITIVE],
            label: (seq % 3) as u8,
            p_assist: if seq < 2 { f32::NAN } else { 0.123_456_79 },
            assist: (seq % 2) as u8,
            source: (seq % 4) as u8,
        }
    }

    fn same(a: &Row, b: &Row) -> bool {
        let fe = |x: f32, y: f32| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan());
        a.seq == b.seq
            && a.t.to_bits() == b.t.to_bits()
            && a.features.iter().zip(&b.features).all(|(x, y)| fe(*x, *y))
            && a.pos.iter().zip(&b.pos).all(|(x, y)| fe(*x, *y))
            && fe(a.p_assist, b.p_assist)
            && (a.label, a.assist, a.source) == (b.label, b.assist, b.source)
    }

    #[test]
    fn rows_round_trip_bit_for_bit() {
        let rows: Vec<Row> = (0..50).map(row).collect();
        let mut w = RecordingWriter::new(Vec::new()).unwrap();
        for r in &rows {
            w.push(r).unwrap();
        }
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        assert!(
            text.starts_with("seq,t,ex,ey,ez,e,rc,v,is_track,x,y,z,label,p_assist,assist,source\n")
        );
        assert!(text.contains(",inf,") && text.contains("NaN"));
        let back = parse_str(Path::new("mem.csv"), &text).unwrap();
        assert!(!back.torn_tail);
        assert_eq!(back.rows.len(), rows.len());
        for (a, b) in rows.iter().zip(&back.rows) {
            assert!(same(a, b), "{a:?} != {b:?}");
        }
    }

    /// Whether `ours` is as good a text of `v` as Display's: it parses back to the same bits, it is as
    /// short, and it is Display's text or (on an exact tie between two shortest forms, which `ryu`
    /// breaks to even and Display upwards) differs from it only in the last digit.
    fn as_good_as_display<T>(v: T, ours: &str) -> bool
    where
        T: std::fmt::Display + std::str::FromStr + PartialEq + Copy,
    {
        let display = format!("{v}");
        let back = ours.parse::<T>().ok();
        let (a, b) = (ours.as_bytes(), display.as_bytes());
        back == Some(v)
            && a.len() == b.len()
            && a[..a.len() - 1] == b[..b.len() - 1]
            && a[a.len() - 1].abs_diff(b[b.len() - 1]) <= 1
    }

    /// The first value whose [`fmt_f32`] text is not [`as_good_as_display`], and how many of the
    /// others differ from Display's text at all (ties).
    fn first_f32_difference(values: impl Iterator<Item = f32>) -> (Option<(f32, String)>, usize) {
        let mut ours = String::new();
        let mut ties = 0;
        let bad = values.filter(|v| !v.is_nan()).find_map(|v| {
            ours.clear();
            fmt_f32(&mut ours, v);
            if !as_good_as_display(v, &ours) {
                return Some((v, ours.clone()));
            }
            ties += usize::from(ours != format!("{v}"));
            None
        });
        (bad, ties)
    }

    /// Values around every place where the form changes: zero, integers, the exponent bounds of
    /// `ryu`'s plain form, the smallest normal and subnormal, the largest finite, infinities.
    fn f32_edges() -> Vec<f32> {
        let mut v = vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.5,
            1e-5,
            1e-6,
            1e-7,
            9.999_999e-6,
            1e15,
            1e16,
            1e17,
            16_777_216.0,
            123_456_790.0,
            f32::MIN_POSITIVE,
            f32::from_bits(1),
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ];
        let near: Vec<f32> = v
            .iter()
            .filter(|x| x.is_finite() && **x != 0.0)
            .flat_map(|x| {
                [
                    f32::from_bits(x.to_bits() - 1),
                    f32::from_bits(x.to_bits() + 1),
                ]
            })
            .collect();
        v.extend(near);
        v
    }

    #[test]
    fn the_fast_float_form_round_trips_and_is_as_short_as_displays_on_edges_and_random_values() {
        assert_eq!(first_f32_difference(f32_edges().into_iter()), (None, 0));
        let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
        let random_bits = (0..400_000).map(|_| f32::from_bits(rng.random::<u32>()));
        let (bad, ties) = first_f32_difference(random_bits);
        assert_eq!(bad, None);
        assert!(ties < 2_000, "{ties} of 400,000 differ from Display's text");
        // Values of the size a recording holds: mm, mm/s, s, probabilities.
        let mut rng = rand_pcg::Pcg64::seed_from_u64(12);
        let typical = (0..400_000).map(|_| rng.random_range(-300.0f32..300.0));
        let (bad, ties) = first_f32_difference(typical);
        assert_eq!(bad, None);
        assert!(ties < 1_000, "{ties} of 400,000 differ from Display's text");
        // The tie that showed the difference: 46751.5625 is exact, so ...562 and ...563 are both shortest.
        let exact = 46_751.0f32 + 0.5625;
        let mut tie = String::new();
        fmt_f32(&mut tie, exact);
        assert!(as_good_as_display(exact, &tie), "{tie}");
        let mut rng = rand_pcg::Pcg64::seed_from_u64(13);
        let mut ours = String::new();
        for _ in 0..200_000 {
            let v = f64::from_bits(rng.random::<u64>());
            let t = rng.random_range(0.0f64..7200.0);
            for x in [v, t] {
                if x.is_nan() {
                    continue;
                }
                ours.clear();
                fmt_f64(&mut ours, x);
                assert!(as_good_as_display(x, &ours), "f64 {x:e}: {ours}");
            }
        }
        for (x, want) in [
            (f32::NAN, "NaN"),
            (f32::INFINITY, "inf"),
            (f32::NEG_INFINITY, "-inf"),
        ] {
            ours.clear();
            fmt_f32(&mut ours, x);
            assert_eq!(ours, want);
        }
    }

    #[test]
    fn torn_last_line_is_dropped() {
        let mut text = header_line();
        format_row(&mut text, &row(1));
        format_row(&mut text, &row(2));
        text.push_str("3,0.1,0.5,0.2"); // crash mid-write
        let back = parse_str(Path::new("torn.csv"), &text).unwrap();
        assert!(back.torn_tail);
        assert_eq!(back.rows.len(), 2);
    }

    #[test]
    fn bad_field_names_file_line_and_column() {
        let mut text = header_line();
        format_row(&mut text, &row(1));
        let mut bad = String::new();
        format_row(&mut bad, &row(2));
        text.push_str(&bad.replacen("12.75", "fast", 1));
        format_row(&mut text, &row(3));
        let err = parse_str(Path::new("d/p1.csv"), &text)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("d/p1.csv") && err.contains("line 3") && err.contains("`v`"),
            "{err}"
        );
    }

    #[test]
    fn wrong_header_and_width_and_code_are_errors() {
        let err = parse_str(Path::new("h.csv"), "seq,t\n1,2\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("h.csv") && err.contains("header"), "{err}");
        let mut text = header_line();
        text.push_str("1,2,3\n");
        let err = parse_str(Path::new("w.csv"), &text)
            .unwrap_err()
            .to_string();
        assert!(err.contains("line 2") && err.contains("16"), "{err}");
        let mut text = header_line();
        let mut l = String::new();
        format_row(&mut l, &Row { label: 2, ..row(5) });
        text.push_str(&l.replacen(",2,0.12345679,", ",7,0.12345679,", 1));
        let err = parse_str(Path::new("c.csv"), &text)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("`label`") && err.contains("out of range"),
            "{err}"
        );
    }

    #[test]
    fn write_file_creates_dirs_and_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a/b/rec.csv");
        let rows: Vec<Row> = (0..5).map(row).collect();
        write_file(&p, &rows).unwrap();
        let back = read_file(&p).unwrap();
        assert_eq!(back.rows.len(), 5);
        assert!(read_file(&dir.path().join("missing.csv"))
            .unwrap_err()
            .to_string()
            .contains("missing.csv"));
    }
}
