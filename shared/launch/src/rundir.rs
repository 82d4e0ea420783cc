//! The launcher's per-user runtime directory: the run locks and the gains
//! files `slosh swap` hands to a running launcher live here, never under a
//! predictable name in world-writable /tmp.
//!
//! Where: `$RUNTIME_DIRECTORY` (systemd's RuntimeDirectory=, already private
//! to the unit), else `$XDG_RUNTIME_DIR/slosh`, else `/tmp/slosh-<uid>`.
//! Whichever it is, it must be a real directory (not a symlink) owned by
//! this user with no group or other access; it is created 0700 if missing
//! and refused otherwise, so another user cannot pre-create it to read or
//! plant files. Files in it are opened with O_NOFOLLOW and created 0600.

use std::fs::{File, OpenOptions};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

use slosh_wire::RunName;

use crate::LaunchError;

/// The runtime directory of this user (created, checked).
pub fn runtime_dir() -> Result<PathBuf, LaunchError> {
    let dir = match (
        std::env::var_os("RUNTIME_DIRECTORY"),
        std::env::var_os("XDG_RUNTIME_DIR"),
    ) {
        // systemd may list several, separated by ':'; the first is ours.
        (Some(r), _) if !r.is_empty() => {
            let r = r.to_string_lossy().into_owned();
            PathBuf::from(r.split(':').next().unwrap_or_default())
        }
        (_, Some(x)) if !x.is_empty() => Path::new(&x).join("slosh"),
        // SAFETY: geteuid has no preconditions.
        _ => std::env::temp_dir().join(format!("slosh-{}", unsafe { libc::geteuid() })),
    };
    private_dir(&dir)?;
    Ok(dir)
}

/// Create `dir` 0700 if missing; refuse it unless it is a directory of
/// this user that only this user can enter.
pub fn private_dir(dir: &Path) -> Result<(), LaunchError> {
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(LaunchError::Failed(format!("{}: {e}", dir.display()))),
    }
    let refuse = |why: String| {
        LaunchError::Failed(format!(
            "{}: {why}; refusing to keep run files there (remove it, or set XDG_RUNTIME_DIR)",
            dir.display()
        ))
    };
    let m = std::fs::symlink_metadata(dir).map_err(|e| refuse(e.to_string()))?;
    if !m.file_type().is_dir() {
        return Err(refuse("not a directory (a symlink?)".into()));
    }
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    if m.uid() != me {
        return Err(refuse(format!("owned by uid {}, not {me}", m.uid())));
    }
    if m.mode() & 0o077 != 0 {
        return Err(refuse(format!(
            "mode {:o} lets others in (need 700)",
            m.mode() & 0o777
        )));
    }
    Ok(())
}

/// Open (creating 0600) `path` for writing without following a symlink.
pub fn open_private(path: &Path, create_new: bool) -> Result<File, LaunchError> {
    let mut o = OpenOptions::new();
    o.write(true)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC);
    if create_new {
        o.create_new(true);
    } else {
        o.create(true).truncate(false);
    }
    o.open(path)
        .map_err(|e| LaunchError::Failed(format!("{}: {e}", path.display())))
}

/// Read `path` if it is a regular file of this user (no symlink followed).
pub fn read_private(path: &Path) -> Option<String> {
    use std::io::Read;
    let mut f = OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
        .open(path)
        .ok()?;
    let m = f.metadata().ok()?;
    // SAFETY: geteuid has no preconditions.
    if !m.file_type().is_file() || m.uid() != unsafe { libc::geteuid() } {
        return None;
    }
    let mut s = String::new();
    f.read_to_string(&mut s).ok()?;
    Some(s)
}

/// Where `slosh swap --gains` puts the gains of request `seq` of `run`.
pub fn swap_gains_path(run: &RunName, seq: u64) -> Result<PathBuf, LaunchError> {
    Ok(runtime_dir()?.join(format!("{}.swap-{seq}.toml", run.as_str())))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("slosh-rundir-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        let _ = std::fs::remove_file(&d);
        d
    }

    #[test]
    fn a_missing_directory_is_created_private() {
        let d = scratch("new");
        private_dir(&d).unwrap();
        let m = std::fs::metadata(&d).unwrap();
        assert_eq!(m.mode() & 0o777, 0o700);
        // And accepted again as it is.
        private_dir(&d).unwrap();
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_directory_others_can_enter_or_a_symlink_is_refused() {
        let d = scratch("open");
        std::fs::create_dir(&d).unwrap();
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o755)).unwrap();
        let e = private_dir(&d).unwrap_err().to_string();
        assert!(e.contains("mode 755"), "{e}");
        let l = scratch("link");
        std::os::unix::fs::symlink(&d, &l).unwrap();
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o700)).unwrap();
        let e = private_dir(&l).unwrap_err().to_string();
        assert!(e.contains("not a directory"), "{e}");
        std::fs::remove_file(&l).unwrap();
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn files_are_never_opened_through_a_planted_symlink() {
        let d = scratch("files");
        private_dir(&d).unwrap();
        let target = d.join("target");
        std::fs::write(&target, "secret").unwrap();
        let planted = d.join("x.lock");
        std::os::unix::fs::symlink(&target, &planted).unwrap();
        assert!(open_private(&planted, false).is_err());
        assert!(read_private(&planted).is_none());
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "secret");
        let f = d.join("ok.toml");
        open_private(&f, true).unwrap();
        assert_eq!(std::fs::metadata(&f).unwrap().mode() & 0o777, 0o600);
        assert!(
            open_private(&f, true).is_err(),
            "create_new on an existing file"
        );
        assert_eq!(read_private(&f).as_deref(), Some(""));
        std::fs::remove_dir_all(&d).unwrap();
    }
}
