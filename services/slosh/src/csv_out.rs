//! Atomic CSV output: rows go to a new file beside the target, renamed over
//! it only when complete, so a failed command never leaves a half-written
//! file behind and never writes through a link.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use crate::CliError;

/// A CSV writer over the temporary file.
pub type Rows<'a> = csv::Writer<BufWriter<&'a File>>;

/// Write `header`, then whatever `fill` writes, to `path` atomically.
pub fn write_atomic(
    path: &Path,
    header: &[&str],
    fill: impl FnOnce(&mut Rows<'_>) -> Result<(), csv::Error>,
) -> Result<(), CliError> {
    let name = path.display().to_string();
    let partial = slosh_outfile::Partial::create(path)
        .map_err(|e| CliError::Input(format!("{e}: cannot write there")))?;
    let failed = |e: &dyn std::fmt::Display| CliError::Failed(format!("{name}: {e}"));
    {
        let mut w = csv::Writer::from_writer(BufWriter::new(partial.file()));
        w.write_record(header).map_err(|e| failed(&e))?;
        fill(&mut w).map_err(|e| failed(&e))?;
        w.flush().map_err(|e| failed(&e))?;
    }
    partial.file().sync_all().map_err(|e| failed(&e))?;
    partial
        .commit()
        .map_err(|e| CliError::Failed(e.to_string()))
}
