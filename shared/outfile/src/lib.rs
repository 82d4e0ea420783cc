//! Output files written safely, also by a root run whose output directory
//! someone else could have prepared.
//!
//! - A directory that will hold output is created owner-only, or, if it
//!   exists, must belong to the caller (or root) and be writable by no one
//!   else ([`prepare_dir`]); otherwise another user could plant or swap
//!   files in it while the run writes.
//! - A file is written to a fresh temporary file in its directory (created
//!   exclusively, so never through a link) and renamed over the target when
//!   complete ([`Partial`], [`write`]): a link planted at the target is
//!   replaced, never followed, and a failed write leaves nothing behind.
//! - A file that must be visible while it grows (the recorder's live log)
//!   replaces whatever is at its path with a new file created exclusively
//!   ([`create_fresh`]).

use std::ffi::OsString;
use std::fs::{DirBuilder, File, OpenOptions, Permissions};
use std::io::Write;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// An output path that cannot be used, and why.
#[derive(Debug, thiserror::Error)]
#[error("{}: {reason}", path.display())]
pub struct OutError {
    /// The file or directory.
    pub path: PathBuf,
    /// Why, in a few words.
    pub reason: String,
}

impl OutError {
    fn new(path: &Path, reason: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }

    fn io(path: &Path, e: std::io::Error) -> Self {
        Self::new(path, e.to_string())
    }
}

fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// File types a command writes ([`output_dir`] refuses them as directory
/// names).
const FILE_TYPES: [&str; 7] = ["csv", "json", "slog", "mcap", "toml", "png", "svg"];

/// [`prepare_dir`] for a command's `--out` that names a directory (`run`,
/// `report`, `plot`): a name that looks like a file (`x.csv`) is refused,
/// not made a directory. The rule across commands: `--out` names a file
/// where a command writes one (`sim`, `plan`, `simulate-input`, `replay`)
/// and a directory where it writes several.
pub fn output_dir(dir: &Path) -> Result<(), OutError> {
    let ext = dir
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if let Some(e) = ext.filter(|e| FILE_TYPES.contains(&e.as_str())) {
        if !dir.is_dir() {
            return Err(OutError::new(
                dir,
                format!("a .{e} file name, but this command writes a directory of files here"),
            ));
        }
    }
    prepare_dir(dir)
}

/// Create `dir` (and missing parents) with mode 0700, or check the existing
/// one with [`check_dir`].
pub fn prepare_dir(dir: &Path) -> Result<(), OutError> {
    match std::fs::symlink_metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(dir)
            .map_err(|e| OutError::io(dir, e))?,
        Err(e) => return Err(OutError::io(dir, e)),
        Ok(_) => {}
    }
    check_dir(dir)
}

/// An existing directory fit for output: the caller or root owns it (and
/// the link to it, if it is one), and neither group nor others can write to
/// it unless it is sticky (as /tmp: there no one can remove or rename
/// another's file, so a planted link makes a write fail, not follow).
pub fn check_dir(dir: &Path) -> Result<(), OutError> {
    let me = euid();
    let link = std::fs::symlink_metadata(dir).map_err(|e| OutError::io(dir, e))?;
    if link.file_type().is_symlink() && link.uid() != me && link.uid() != 0 {
        return Err(OutError::new(
            dir,
            format!(
                "a link owned by uid {}, not by this user (uid {me}): refusing to write there",
                link.uid()
            ),
        ));
    }
    let m = std::fs::metadata(dir).map_err(|e| OutError::io(dir, e))?;
    if !m.is_dir() {
        return Err(OutError::new(dir, "not a directory"));
    }
    if m.uid() != me && m.uid() != 0 {
        return Err(OutError::new(
            dir,
            format!(
                "owned by uid {}, not by this user (uid {me}): refusing to write there",
                m.uid()
            ),
        ));
    }
    if m.mode() & 0o022 != 0 && m.mode() & 0o1000 == 0 {
        return Err(OutError::new(
            dir,
            format!(
                "writable by group or others (mode {:04o}): refusing to write there (chmod go-w)",
                m.mode() & 0o7777
            ),
        ));
    }
    Ok(())
}

/// The directory a file at `path` goes into (`.` for a bare name).
fn parent(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// Whether `path` names a file whose directory exists, checked before the
/// work that produces it (a command then refuses at once, as bad input);
/// its file name.
pub fn can_create(path: &Path) -> Result<&std::ffi::OsStr, OutError> {
    let name = path
        .file_name()
        .ok_or_else(|| OutError::new(path, "not a file name"))?;
    let dir = parent(path);
    if !dir.is_dir() {
        return Err(OutError::new(
            path,
            format!("its directory {} does not exist", dir.display()),
        ));
    }
    Ok(name)
}

/// A file being written: a new temporary file beside its target, renamed
/// over the target by [`Partial::commit`]; dropped uncommitted, it is
/// removed. The directory must exist: nothing is created outside it.
pub struct Partial {
    tmp: tempfile::NamedTempFile,
    path: PathBuf,
}

impl Partial {
    /// Start writing `path`.
    pub fn create(path: &Path) -> Result<Self, OutError> {
        let name = can_create(path)?;
        let mut prefix = OsString::from(".");
        prefix.push(name);
        prefix.push(".");
        let dir = parent(path);
        let tmp = tempfile::Builder::new()
            .prefix(&prefix)
            .suffix(".partial")
            // Subject to the umask, like any new file (tempfile's own 0600
            // would hide plots and tables from the caller's group).
            .permissions(Permissions::from_mode(0o666))
            .tempfile_in(dir)
            .map_err(|e| OutError::io(path, e))?;
        Ok(Self {
            tmp,
            path: path.to_path_buf(),
        })
    }

    /// The file to write to.
    pub fn file(&self) -> &File {
        self.tmp.as_file()
    }

    /// The target path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Rename the written file over the target (a link there is replaced,
    /// not followed).
    pub fn commit(self) -> Result<(), OutError> {
        let path = self.path;
        self.tmp
            .persist(&path)
            .map(drop)
            .map_err(|e| OutError::io(&path, e.error))
    }
}

/// Write `bytes` to `path` whole or not at all, never through a link.
pub fn write(path: &Path, bytes: &[u8]) -> Result<(), OutError> {
    let p = Partial::create(path)?;
    p.file()
        .write_all(bytes)
        .map_err(|e| OutError::io(path, e))?;
    p.commit()
}

/// A new, empty file at `path`, visible there while it is written: whatever
/// was at `path` (a file, a link) is removed first, and the new file is
/// created exclusively, so a link planted in between makes this fail
/// rather than be followed.
pub fn create_fresh(path: &Path) -> Result<File, OutError> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.is_dir() => return Err(OutError::new(path, "is a directory")),
        Ok(_) => std::fs::remove_file(path).map_err(|e| OutError::io(path, e))?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(OutError::io(path, e)),
    }
    OpenOptions::new()
        .write(true)
        .create_new(true)
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)
        .map_err(|e| OutError::io(path, e))
}

/// Refuse an output path that names the input file (itself, or a link to
/// it): writing it would replace what is being read.
pub fn not_the_input(out: &Path, input: &Path) -> Result<(), OutError> {
    let (Ok(o), Ok(i)) = (std::fs::metadata(out), std::fs::metadata(input)) else {
        // Either is missing: nothing to overwrite (a missing input fails
        // where it is read).
        return Ok(());
    };
    if o.dev() == i.dev() && o.ino() == i.ino() {
        return Err(OutError::new(
            out,
            format!(
                "is the input {}: refusing to write over it",
                input.display()
            ),
        ));
    }
    Ok(())
}
