//! Output files: never written through a planted link, never into a
//! directory someone else can write to, whole or not at all.

use std::os::unix::fs::{symlink, MetadataExt, PermissionsExt};
use std::path::Path;

use slosh_outfile::{check_dir, create_fresh, output_dir, prepare_dir, write, Partial};

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

/// A file only its owner could have written, as the victim of a planted link.
fn victim(dir: &Path) -> std::path::PathBuf {
    let v = dir.join("victim");
    std::fs::write(&v, "secret").unwrap();
    std::fs::set_permissions(&v, std::fs::Permissions::from_mode(0o600)).unwrap();
    v
}

#[test]
fn a_new_output_directory_is_owner_only() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("runs/a");
    prepare_dir(&d).unwrap();
    for p in [t.path().join("runs"), d.clone()] {
        assert_eq!(
            std::fs::metadata(&p).unwrap().mode() & 0o777,
            0o700,
            "{p:?}"
        );
    }
    // Prepared again: it is ours and fit.
    prepare_dir(&d).unwrap();
}

#[test]
fn an_output_directory_named_like_a_file_is_refused_and_not_made() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("stats.CSV");
    let e = output_dir(&d).unwrap_err().to_string();
    assert!(
        e.contains("a .csv file name, but this command writes a directory"),
        "{e}"
    );
    assert!(!d.exists());
    // A plain name, or such a directory that already exists, is fine.
    output_dir(&t.path().join("stats")).unwrap();
    std::fs::create_dir(t.path().join("old.json")).unwrap();
    std::fs::set_permissions(
        t.path().join("old.json"),
        std::fs::Permissions::from_mode(0o700),
    )
    .unwrap();
    output_dir(&t.path().join("old.json")).unwrap();
}

#[test]
fn a_directory_others_can_write_to_is_refused() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("open");
    std::fs::create_dir(&d).unwrap();
    std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o777)).unwrap();
    let e = prepare_dir(&d).unwrap_err().to_string();
    assert!(e.contains("writable by group or others (mode 0777)"), "{e}");
    assert!(e.starts_with(&d.display().to_string()), "{e}");
    // Sticky, as /tmp: others cannot replace what we write, so it may be used.
    std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o1777)).unwrap();
    prepare_dir(&d).unwrap();
}

#[test]
fn a_directory_owned_by_another_user_is_refused() {
    assert!(
        is_root(),
        "needs root to give a directory to another user (CI runs as root)"
    );
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("theirs");
    std::fs::create_dir(&d).unwrap();
    std::os::unix::fs::chown(&d, Some(65534), Some(65534)).unwrap();
    let e = check_dir(&d).unwrap_err().to_string();
    assert!(e.contains("owned by uid 65534"), "{e}");
    // A link to our own directory, planted by them, is refused as well.
    let ours = t.path().join("ours");
    std::fs::create_dir(&ours).unwrap();
    let link = t.path().join("link");
    symlink(&ours, &link).unwrap();
    std::os::unix::fs::lchown(&link, Some(65534), Some(65534)).unwrap();
    let e = check_dir(&link).unwrap_err().to_string();
    assert!(e.contains("a link owned by uid 65534"), "{e}");
}

#[test]
fn a_planted_link_is_replaced_never_followed() {
    let t = tempfile::tempdir().unwrap();
    let v = victim(t.path());
    let out = t.path().join("out");
    prepare_dir(&out).unwrap();
    let target = out.join("e2e.hgrm");
    symlink(&v, &target).unwrap();
    write(&target, b"histogram").unwrap();
    assert_eq!(std::fs::read_to_string(&v).unwrap(), "secret");
    assert!(!std::fs::symlink_metadata(&target)
        .unwrap()
        .file_type()
        .is_symlink());
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "histogram");

    // The live log's way: the link is removed, a new file made.
    let log = out.join("flight.slog");
    symlink(&v, &log).unwrap();
    use std::io::Write;
    create_fresh(&log).unwrap().write_all(b"log").unwrap();
    assert_eq!(std::fs::read_to_string(&v).unwrap(), "secret");
    assert_eq!(std::fs::read_to_string(&log).unwrap(), "log");
}

#[test]
fn an_uncommitted_file_leaves_nothing_and_no_directory_is_made() {
    let t = tempfile::tempdir().unwrap();
    let target = t.path().join("table.csv");
    {
        let p = Partial::create(&target).unwrap();
        use std::io::Write;
        p.file().write_all(b"half").unwrap();
    }
    assert_eq!(std::fs::read_dir(t.path()).unwrap().count(), 0);

    let e = write(&t.path().join("missing/x.csv"), b"x")
        .unwrap_err()
        .to_string();
    assert!(e.contains("does not exist"), "{e}");
    assert!(!t.path().join("missing").exists());
}

#[test]
fn a_new_file_follows_the_umask_not_tempfiles_0600() {
    let t = tempfile::tempdir().unwrap();
    let f = t.path().join("fig.png");
    write(&f, b"png").unwrap();
    // SAFETY: umask only reads/sets the process' creation mask.
    let mask = unsafe {
        let m = libc::umask(0o022);
        libc::umask(m);
        m
    };
    assert_eq!(std::fs::metadata(&f).unwrap().mode() & 0o777, 0o666 & !mask);
}

#[test]
fn the_input_itself_or_a_link_to_it_is_refused_as_output() {
    let t = tempfile::tempdir().unwrap();
    let log = t.path().join("run.slog");
    std::fs::write(&log, "log").unwrap();
    let e = slosh_outfile::not_the_input(&log, &log)
        .unwrap_err()
        .to_string();
    assert!(e.contains("is the input"), "{e}");
    let link = t.path().join("alias.slog");
    symlink(&log, &link).unwrap();
    assert!(slosh_outfile::not_the_input(&link, &log).is_err());
    let hard = t.path().join("hard.slog");
    std::fs::hard_link(&log, &hard).unwrap();
    assert!(slosh_outfile::not_the_input(&hard, &log).is_err());
    // Another file, or one not there yet, is fine.
    slosh_outfile::not_the_input(&t.path().join("new.slog"), &log).unwrap();
    std::fs::write(t.path().join("other"), "x").unwrap();
    slosh_outfile::not_the_input(&t.path().join("other"), &log).unwrap();
}
