//! Session recordings on disk for the assist server: creates `data/<patient>/<session>.csv` (never
//! overwriting an existing file) and its JSON sidecar, buffers rows in memory, writes them out when the
//! connection handler asks (at least once a second, and on BYE, disconnect, error and shutdown), and on
//! close fsyncs the CSV and atomically rewrites the sidecar with the sample count, gaps and end reason.
//! Session ids are `<UTC yyyymmddThhmmss>-<8 hex>`: a per-process random start plus a counter.

use std::fs::{File, OpenOptions};
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::OnceLock;
use std::time::{SystemTime, UNIX_EPOCH};

use iart_data::layout::atomic_write;
use iart_data::recording::{sidecar_path, Ended, RecordingWriter, Row, Sidecar};
use iart_data::time::compact_utc;

/// A new session id `<UTC yyyymmddThhmmss>-<8 hex>`, unique within the process.
pub fn new_session_id(now: SystemTime) -> String {
    static COUNTER: OnceLock<AtomicU32> = OnceLock::new();
    let c = COUNTER.get_or_init(|| AtomicU32::new(rand::random::<u32>() & 0xffff_0000));
    let n = c.fetch_add(1, Ordering::Relaxed);
    let secs = now.duration_since(UNIX_EPOCH).unwrap_or_default().as_secs() as i64;
    format!("{}-{n:08x}", compact_utc(secs))
}

fn write_sidecar(path: &Path, sidecar: &Sidecar) -> io::Result<()> {
    let mut text = serde_json::to_vec_pretty(sidecar).map_err(io::Error::other)?;
    text.push(b'\n');
    atomic_write(path, &text)
}

/// One session's open recording.
pub struct SessionRecording {
    /// The CSV file, for messages.
    csv_path: PathBuf,
    /// The CSV's path relative to the data directory (`<patient>/<session>.csv`), sent in BYE_ACK.
    relative: String,
    /// Buffered writer over the CSV file.
    writer: RecordingWriter<File>,
    /// The sidecar, rewritten on close.
    sidecar: Sidecar,
}

impl SessionRecording {
    /// Creates `data_dir/<patient>/<session>.csv` (and the directory) plus the sidecar with `ended = "open"`.
    /// `sidecar.patient` and `sidecar.session` name the file. Fails if the file already exists.
    pub fn create(data_dir: &Path, sidecar: Sidecar) -> io::Result<Self> {
        let dir = data_dir.join(&sidecar.patient);
        std::fs::create_dir_all(&dir).map_err(|e| {
            io::Error::new(e.kind(), format!("cannot create {}: {e}", dir.display()))
        })?;
        let name = format!("{}.csv", sidecar.session);
        let csv_path = dir.join(&name);
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&csv_path)
            .map_err(|e| {
                io::Error::new(
                    e.kind(),
                    format!("cannot create {}: {e}", csv_path.display()),
                )
            })?;
        // Held while the file is open: tells a later server whether this session is live or crashed.
        file.try_lock()
            .map_err(|e| io::Error::other(format!("cannot lock {}: {e}", csv_path.display())))?;
        let writer = RecordingWriter::new(file).map_err(|e| {
            io::Error::new(
                e.kind(),
                format!("cannot write {}: {e}", csv_path.display()),
            )
        })?;
        write_sidecar(&sidecar_path(&csv_path), &sidecar).map_err(|e| {
            io::Error::new(
                e.kind(),
                format!("cannot write {}: {e}", sidecar_path(&csv_path).display()),
            )
        })?;
        let relative = format!("{}/{name}", sidecar.patient);
        Ok(SessionRecording {
            csv_path,
            relative,
            writer,
            sidecar,
        })
    }

    /// Buffers one row (an I/O error is only possible when the buffer spills).
    pub fn push(&mut self, row: &Row) -> io::Result<()> {
        self.writer.push(row).map_err(|e| self.named(e))
    }

    /// Rows pushed so far.
    pub fn samples(&self) -> u64 {
        self.writer.rows()
    }

    /// Writes buffered rows to the file (no fsync).
    pub fn flush(&mut self) -> io::Result<()> {
        self.writer.flush().map_err(|e| self.named(e))
    }

    /// The CSV path relative to the data directory.
    pub fn relative(&self) -> &str {
        &self.relative
    }

    /// The CSV path.
    pub fn csv_path(&self) -> &Path {
        &self.csv_path
    }

    /// The sidecar as it will be written on close (for filling in counts and extras).
    pub fn sidecar_mut(&mut self) -> &mut Sidecar {
        &mut self.sidecar
    }

    /// Flushes, fsyncs the CSV and rewrites the sidecar with `samples`, `ended` and what the caller set.
    /// When the file cannot take the rest (a full disk, a file-size limit), the sidecar still gets
    /// rewritten, with `ended: "error"`, the rows that did reach the disk (a torn last line not counted)
    /// and the write error, and the error is returned. Blocking: run it on a blocking thread.
    pub fn close(mut self, ended: Ended) -> io::Result<()> {
        let written = self
            .flush()
            .and_then(|()| self.writer.get_ref().sync_all().map_err(|e| self.named(e)));
        if let Err(e) = written {
            count_rows_on_disk(&mut self.sidecar, &self.csv_path, Ended::Error);
            self.sidecar
                .extra
                .insert("write_error".into(), e.to_string().into());
            // Best effort: the sidecar is small, but a disk that is full may refuse it too.
            let _ = write_sidecar(&sidecar_path(&self.csv_path), &self.sidecar);
            return Err(e);
        }
        self.sidecar.samples = self.writer.rows();
        self.sidecar.ended = ended;
        let side = sidecar_path(&self.csv_path);
        // The atomic write fsyncs the directory too, so the CSV's and the sidecar's names survive a crash.
        write_sidecar(&side, &self.sidecar)
            .map_err(|e| io::Error::new(e.kind(), format!("cannot write {}: {e}", side.display())))
    }

    fn named(&self, e: io::Error) -> io::Error {
        io::Error::new(e.kind(), format!("{}: {e}", self.csv_path.display()))
    }
}

/// Sets the sidecar of a recording its server could not finish (`ended`: `error` or `crashed`) from what is
/// on disk: `samples` = the whole rows in `csv` (a torn last line not counted; 0 if it cannot be read), and
/// `extra.torn_tail`. Returns both.
fn count_rows_on_disk(sidecar: &mut Sidecar, csv: &Path, ended: Ended) -> (u64, bool) {
    let (samples, torn_tail) = match iart_data::recording::read_file(csv) {
        Ok(rec) => (rec.rows.len() as u64, rec.torn_tail),
        Err(_) => (0, false),
    };
    sidecar.samples = samples;
    sidecar.ended = ended;
    sidecar.extra.insert("torn_tail".into(), torn_tail.into());
    (samples, torn_tail)
}

/// A session recovered by [`recover_crashed`].
#[derive(Debug, Clone, PartialEq)]
pub struct Recovered {
    /// The recording's CSV.
    pub csv: PathBuf,
    /// The complete rows it holds (what its sidecar now says).
    pub samples: u64,
    /// Whether the last line was torn by the crash (it is not counted and readers drop it).
    pub torn_tail: bool,
}

/// Finds the sessions under `data_dir/<patient>/` whose sidecar says `open` but whose CSV no process
/// holds ([`iart_data::recording::recording_in_progress`]): their server died. Each sidecar is rewritten with
/// the rows that made it to disk and `ended = "crashed"` (the recovery time in `extra`). A live session of
/// another server on the same data directory keeps its lock and is left alone. Sidecars that cannot be
/// read are skipped (retrain reports them).
pub fn recover_crashed(data_dir: &Path) -> io::Result<Vec<Recovered>> {
    let mut out = Vec::new();
    let patients = match std::fs::read_dir(data_dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(e),
    };
    for dir in patients.flatten().map(|e| e.path()).filter(|p| p.is_dir()) {
        let mut sides: Vec<PathBuf> = std::fs::read_dir(&dir)?
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        sides.sort();
        for side in sides {
            let Ok(mut sidecar) = iart_data::recording::read_sidecar_file(&side) else {
                continue;
            };
            let csv = side.with_extension("csv");
            if sidecar.ended != Ended::Open || iart_data::recording::recording_in_progress(&csv) {
                continue;
            }
            let (samples, torn_tail) = count_rows_on_disk(&mut sidecar, &csv, Ended::Crashed);
            let now = SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64());
            sidecar.extra.insert("recovered_unix".into(), now.into());
            write_sidecar(&side, &sidecar)?;
            out.push(Recovered {
                csv,
                samples,
                torn_tail,
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn session_ids_are_utc_stamped_and_unique_within_the_process() {
        let a = new_session_id(UNIX_EPOCH);
        let b = new_session_id(UNIX_EPOCH);
        assert_ne!(a, b);
        assert!(a.starts_with("19700101T000000-") && a.len() == 24, "{a}");
    }
}
