//! The independent MCAP reader's interpreter: Python with the `mcap`
//! package. The test finds or makes it itself, so `cargo test` needs only
//! python3 with venv and pip on a fresh machine (the README's list).

use std::path::{Path, PathBuf};
use std::process::Command;

/// The `mcap` release the reader is tested with (PyPI).
const MCAP_PY: &str = "1.6.0";

fn imports_mcap(python: &Path) -> bool {
    Command::new(python)
        .args(["-c", "import mcap"])
        .output()
        .is_ok_and(|o| o.status.success())
}

fn run(cmd: &mut Command, what: &str) {
    match cmd.output() {
        Ok(o) if o.status.success() => {}
        Ok(o) => panic!(
            "{what} failed: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => panic!("{what}: {e}"),
    }
}

/// A Python that can `import mcap`: python3 itself where it can, else a
/// virtual environment made once under target/ with the pinned package.
/// Panics with the reason when neither can be had: the test fails, it
/// never skips.
pub fn python_with_mcap() -> PathBuf {
    let system = PathBuf::from("python3");
    if imports_mcap(&system) {
        return system;
    }
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("py-mcap-{MCAP_PY}"));
    let python = venv.join("bin/python3");
    if imports_mcap(&python) {
        return python;
    }
    // Made aside and renamed, so tests running at once never see half an
    // environment.
    let partial = venv.with_extension(format!("partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&partial);
    run(
        Command::new("python3").args(["-m", "venv"]).arg(&partial),
        "python3 -m venv (Debian: apt-get install python3-venv)",
    );
    run(
        Command::new(partial.join("bin/python3")).args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            &format!("mcap=={MCAP_PY}"),
        ]),
        &format!("pip install mcap=={MCAP_PY} (needs PyPI)"),
    );
    if std::fs::rename(&partial, &venv).is_err() {
        // Another test made it first.
        let _ = std::fs::remove_dir_all(&partial);
    }
    assert!(
        imports_mcap(&python),
        "{}: cannot import mcap after installing it",
        python.display()
    );
    python
}
