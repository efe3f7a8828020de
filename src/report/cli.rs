//! `iart report`: the realtime evaluation of a patient's assist sessions (or of given recordings).
//! Everything is read and scored before anything is written, so bad input leaves no output behind.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Args;

use super::{build, markdown, read_sessions, table, write_timeline, ReportError};
use iart_data::recording;
use iart_data::recording::{Recording, SessionMode, Sidecar};

/// Flags of `iart report`.
#[derive(Args, Debug, Clone)]
pub struct ReportArgs {
    /// Report on every assist-mode recording of this patient (`<data>/<patient>/*.csv`).
    #[arg(long, required_unless_present = "recordings")]
    pub patient: Option<String>,
    /// The recordings directory.
    #[arg(long, default_value = "data")]
    pub data: PathBuf,
    /// Assist-mode recordings to report on (instead of, or with, --patient).
    pub recordings: Vec<PathBuf>,
    /// Output folder for report.md and the timeline PNGs (default: `reports/<patient>` or `reports/`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the figures as JSON.
    #[arg(long)]
    pub json: bool,
    /// Skip the timeline plots.
    #[arg(long)]
    pub no_plots: bool,
}

/// Reads the sessions the flags name: given files (sidecar optional) plus the patient's assist recordings.
pub fn sessions(args: &ReportArgs) -> anyhow::Result<Vec<(Recording, Option<Sidecar>)>> {
    let mut out = read_sessions(&args.recordings)?;
    if let Some(patient) = &args.patient {
        iart_data::layout::validate_patient(patient)
            .map_err(|e| anyhow::anyhow!("--patient: {e}"))?;
        for p in recording::patient_recordings(&args.data, patient)? {
            let side = recording::read_sidecar(&p)?;
            match &side {
                Some(s) if s.mode == SessionMode::Assist => {
                    if s.patient != *patient {
                        bail!(
                            "{}: recording of patient {:?}, not {patient:?}",
                            p.display(),
                            s.patient
                        );
                    }
                    out.push((recording::read_file(&p)?, side));
                }
                _ => {}
            }
        }
        if out.is_empty() {
            return Err(ReportError::Empty(format!(
                " for patient {patient} in {}",
                args.data.join(patient).display()
            ))
            .into());
        }
    }
    Ok(out)
}

/// `iart report`.
pub fn run_report(args: ReportArgs) -> anyhow::Result<()> {
    let sess = sessions(&args)?;
    let (report, scored) = build(&sess)?;
    let out = args.out.clone().unwrap_or_else(|| match &args.patient {
        Some(p) => PathBuf::from("reports").join(p),
        None => PathBuf::from("reports"),
    });
    if out.is_file() {
        bail!("--out {} is a file; give a folder", out.display());
    }
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let mut plots = Vec::new();
    if !args.no_plots {
        for (f, sc) in report.sessions.iter().zip(&scored) {
            let name = format!(
                "{}.timeline.png",
                crate::eval::file_label(&sc.rec.path).trim_end_matches(".csv")
            );
            write_timeline(
                &out.join(&name),
                sc,
                &format!("{} (model {})", f.session, f.model),
            )?;
            plots.push((f.session.clone(), name));
        }
    }
    let md = out.join("report.md");
    std::fs::write(&md, markdown(&report, &plots))
        .with_context(|| format!("writing {}", md.display()))?;
    let js = out.join("report.json");
    std::fs::write(&js, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing {}", js.display()))?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", table(&report));
        println!("report → {}", md.display());
    }
    Ok(())
}
