//! What a mission writes to its output directory besides the log:
//! `summary.json`, `trajectory.png` and `commands.csv` (the same for
//! `cpt sim` and `cpt run`).

use std::path::{Path, PathBuf};

use cpt_protocol::MissionConfig;

use crate::outcome::MissionRun;
use crate::plot;
use crate::report::Summary;

/// One command as `commands.csv` records it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandRow {
    /// Sample time, ns.
    pub t_ns: u64,
    pub heading_deg: f64,
    pub speed_mps: f64,
    /// The sample it answers (0: a safe command with no sample to answer).
    pub sample_seq: u64,
}

/// Write summary.json and trajectory.png (and likelihood.png) into `out`;
/// commands.csv is written as the mission runs ([`CommandsCsv`]).
pub fn write_mission(
    out: &Path,
    summary: &Summary,
    run: &MissionRun,
    cfg: &MissionConfig,
    (scenario_path, seed): (&Path, u64),
) -> Result<(), String> {
    let json = out.join("summary.json");
    let text = serde_json::to_string_pretty(summary).map_err(|e| e.to_string())?;
    std::fs::write(&json, text + "\n")
        .map_err(|e| format!("{}: cannot write: {e}", json.display()))?;
    let title = format!(
        "{} / {} seed {}: {}",
        cfg.mission.name,
        scenario_path
            .file_stem()
            .map_or(String::new(), |s| s.to_string_lossy().into_owned()),
        seed,
        run.outcome.name()
    );
    plot::trajectory(run, &cfg.oparea, &title, &out.join("trajectory.png"))
        .map_err(|e| e.to_string())?;
    plot::likelihoods(run, &cfg.oparea, &title, &out.join("likelihood.png"))
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// The columns of commands.csv.
const COMMAND_COLUMNS: [&str; 6] = [
    "sample_seq",
    "t_ns",
    "heading_deg",
    "speed_mps",
    "heading_bits",
    "speed_bits",
];

fn command_fields(c: &CommandRow) -> [String; 6] {
    [
        c.sample_seq.to_string(),
        c.t_ns.to_string(),
        c.heading_deg.to_string(),
        c.speed_mps.to_string(),
        format!("{:016x}", c.heading_deg.to_bits()),
        format!("{:016x}", c.speed_mps.to_bits()),
    ]
}

/// commands.csv, one row per command (the sample it answers, its time
/// and the exact bits of heading and speed), written row by row as a
/// mission runs (a 10-day mission
/// has 8.6 million commands: they are not kept).
pub struct CommandsCsv {
    path: PathBuf,
    w: csv::Writer<std::io::BufWriter<std::fs::File>>,
    failed: Option<String>,
}

impl CommandsCsv {
    pub fn create(path: &Path) -> Result<CommandsCsv, String> {
        let file = std::fs::File::create(path)
            .map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
        let mut w = csv::WriterBuilder::new()
            .terminator(csv::Terminator::Any(b'\n'))
            .from_writer(std::io::BufWriter::new(file));
        w.write_record(COMMAND_COLUMNS)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(CommandsCsv {
            path: path.to_path_buf(),
            w,
            failed: None,
        })
    }

    /// One row; the first failure is kept and returned by
    /// [`CommandsCsv::finish`].
    pub fn push(&mut self, c: &CommandRow) {
        if self.failed.is_none() {
            if let Err(e) = self.w.write_record(command_fields(c)) {
                self.failed = Some(format!("{}: {e}", self.path.display()));
            }
        }
    }

    pub fn finish(mut self) -> Result<(), String> {
        if let Some(e) = self.failed {
            return Err(e);
        }
        self.w
            .flush()
            .map_err(|e| format!("{}: {e}", self.path.display()))
    }
}

/// A CSV table: the header, then one record per row, each field already
/// formatted (so numbers read exactly as the rest of cpt prints them) and
/// quoted where it must be.
pub fn csv_text<R, F>(header: &[&str], rows: impl IntoIterator<Item = R>) -> String
where
    R: IntoIterator<Item = F>,
    F: AsRef<[u8]>,
{
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    // Writing into a Vec cannot fail; a record of another length than the
    // header is a bug of the caller, caught by the tests.
    w.write_record(header).expect("CSV header into memory");
    for r in rows {
        w.write_record(r).expect("CSV record into memory");
    }
    let bytes = w.into_inner().expect("CSV flush into memory");
    String::from_utf8(bytes).expect("CSV of UTF-8 fields is UTF-8")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_field_with_a_comma_or_a_quote_stays_one_field() {
        let text = csv_text(&["scenario", "seed"], [["a,\"b.toml", "3"]]);
        assert_eq!(text, "scenario,seed\n\"a,\"\"b.toml\",3\n");
        let mut r = csv::Reader::from_reader(text.as_bytes());
        let rec = r.records().next().unwrap().unwrap();
        assert_eq!(rec.len(), 2);
        assert_eq!(&rec[0], "a,\"b.toml");
    }
}
