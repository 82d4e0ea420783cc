//! Atomic CSV output: rows go to a temp file in the target's directory,
//! which is renamed over the target only when complete, so a failed command
//! never leaves a half-written file behind.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::CliError;

/// A CSV writer over the temp file.
pub type Rows<'a> = csv::Writer<BufWriter<&'a File>>;

/// Write `header`, then whatever `fill` writes, to `path` atomically.
pub fn write_atomic(
    path: &Path,
    header: &[&str],
    fill: impl FnOnce(&mut Rows<'_>) -> Result<(), csv::Error>,
) -> Result<(), CliError> {
    let name = path.display().to_string();
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let tmp = tempfile::NamedTempFile::new_in(&dir)
        .map_err(|e| CliError::Input(format!("{name}: cannot write there: {e}")))?;
    let failed = |e: &dyn std::fmt::Display| CliError::Failed(format!("{name}: {e}"));
    {
        let mut w = csv::Writer::from_writer(BufWriter::new(tmp.as_file()));
        w.write_record(header).map_err(|e| failed(&e))?;
        fill(&mut w).map_err(|e| failed(&e))?;
        w.flush().map_err(|e| failed(&e))?;
    }
    tmp.as_file().sync_all().map_err(|e| failed(&e))?;
    tmp.persist(path).map_err(|e| failed(&e.error))?;
    Ok(())
}
