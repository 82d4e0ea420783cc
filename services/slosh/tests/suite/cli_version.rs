//! `slosh --version` names the sources: the crate version and the git
//! revision it was built from ("unknown" outside a git checkout).

use std::process::Command;

#[test]
fn version_carries_the_git_revision() {
    let o = Command::new(env!("CARGO_BIN_EXE_slosh"))
        .arg("--version")
        .output()
        .expect("run slosh --version");
    assert!(o.status.success());
    let v = String::from_utf8_lossy(&o.stdout).trim().to_string();
    let prefix = format!("slosh {} (git ", env!("CARGO_PKG_VERSION"));
    let rev = v
        .strip_prefix(&prefix)
        .and_then(|r| r.strip_suffix(')'))
        .unwrap_or_else(|| panic!("'{v}' is not '{prefix}REV)'"));
    assert!(
        rev == "unknown" || (rev.len() == 12 && rev.chars().all(|c| c.is_ascii_hexdigit())),
        "revision '{rev}'"
    );
}
