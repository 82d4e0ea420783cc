//! A root run never writes through a link someone planted in its output
//! directory, and refuses a directory another user owns (issue 23, item 1:
//! `runs/<run>` owned by nobody, `e2e.hgrm -> a root-only file`).

use std::os::unix::fs::{symlink, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use slosh_integration::*;

/// A file only root could have written: the target of the planted links.
fn victim(dir: &Path) -> PathBuf {
    let v = dir.join("victim");
    std::fs::write(&v, "root's secret").unwrap();
    std::fs::set_permissions(&v, std::fs::Permissions::from_mode(0o600)).unwrap();
    v
}

fn lockstep(cwd: &Path, run: &str, extra: &[&str]) -> std::process::Output {
    let child = Command::new(bin("slosh"))
        .current_dir(cwd)
        .arg("run")
        .arg(scenario("sec43"))
        .args(["--mode", "lockstep", "--run", run, "--json"])
        .args(extra)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    wait_output(child, Duration::from_secs(120), "slosh run")
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn a_run_refuses_an_output_directory_another_user_owns() {
    let _serial = serial();
    assert!(
        unsafe { libc::geteuid() } == 0,
        "needs root to give a directory to another user (CI runs as root)"
    );
    let cwd = scratch("out-theirs");
    let v = victim(&cwd);
    let run = run_name("relatk");
    let theirs = cwd.join("runs").join(&run);
    std::fs::create_dir_all(&theirs).unwrap();
    symlink(&v, theirs.join("e2e.hgrm")).unwrap();
    std::os::unix::fs::chown(&theirs, Some(65534), Some(65534)).unwrap();

    let o = lockstep(&cwd, &run, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let line = err.lines().find(|l| l.contains("owned by uid 65534"));
    assert!(
        line.is_some_and(|l| l.starts_with(&format!("slosh: runs/{run}: "))),
        "no line naming the directory and its owner: {err}"
    );
    assert_eq!(std::fs::read_to_string(&v).unwrap(), "root's secret");
    // Nothing started: no process wrote there.
    assert_eq!(files_in(&theirs), vec!["e2e.hgrm".to_string()]);
    let _ = std::fs::remove_dir_all(&cwd);
}

#[test]
fn links_planted_at_every_output_file_are_replaced_not_followed() {
    let _serial = serial();
    let cwd = scratch("out-links");
    let v = victim(&cwd);
    // Which files a run writes: a first run into a clean directory.
    let clean = cwd.join("clean");
    let clean_s = clean.display().to_string();
    let log = |d: &str| format!("{d}/flight.slog");
    let o = lockstep(
        &cwd,
        &run_name("outclean"),
        &["--out", &clean_s, "--record", &log(&clean_s)],
    );
    finished(&o, &[]);
    let names = files_in(&clean);
    for want in ["e2e.hgrm", "plant.json", "flight.slog", "run.json"] {
        assert!(names.iter().any(|n| n == want), "{want} not in {names:?}");
    }

    // The same run into a directory of ours where each of those names is
    // a link to the victim.
    let planted = cwd.join("planted");
    std::fs::create_dir(&planted).unwrap();
    std::fs::set_permissions(&planted, std::fs::Permissions::from_mode(0o700)).unwrap();
    for n in &names {
        symlink(&v, planted.join(n)).unwrap();
    }
    let planted_s = planted.display().to_string();
    let o = lockstep(
        &cwd,
        &run_name("outlinks"),
        &["--out", &planted_s, "--record", &log(&planted_s)],
    );
    let json = finished(&o, &[]).expect("the run's JSON");
    assert!(json["cycles"].as_u64().unwrap() > 1000, "{json}");
    assert_eq!(std::fs::read_to_string(&v).unwrap(), "root's secret");
    for n in &names {
        let m = std::fs::symlink_metadata(planted.join(n)).unwrap();
        assert!(m.is_file(), "{n} is still a link (or not a file)");
    }
    // The recording behind the replaced link is whole.
    let mut r = slosh_record::Reader::open(&planted.join("flight.slog")).unwrap();
    let records = r.by_ref().count();
    assert_eq!(r.end(), Some(&slosh_record::End::Complete));
    assert!(records > 1000, "{records} records");
    let _ = std::fs::remove_dir_all(&cwd);
}

#[test]
fn a_percentile_file_that_cannot_be_written_is_a_warning_and_the_run_completes() {
    let _serial = serial();
    let cwd = scratch("out-blocked");
    let out = cwd.join("blocked");
    std::fs::create_dir(&out).unwrap();
    std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o700)).unwrap();
    // A directory where the observer's percentile file goes: no rename
    // can replace it.
    std::fs::create_dir(out.join("eso_compute.hgrm")).unwrap();
    let out_s = out.display().to_string();
    let o = lockstep(&cwd, &run_name("outblocked"), &["--out", &out_s]);
    let json = finished(&o, &[]).expect("the run's JSON");
    assert!(json["cycles"].as_u64().unwrap() > 1000, "{json}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.lines()
            .any(|l| l.contains("percentile file not written") && l.contains("eso_compute.hgrm")),
        "no warning naming the file: {err}"
    );
    let _ = std::fs::remove_dir_all(&cwd);
}

/// The run's node counter in /dev/shm has a predictable name (iceoryx2 0.10
/// names it after the run's prefix alone). Planted there by another user
/// it made the run fail ("unable to generate unique node id", exit 1)
/// until the failed run removed it (issue 23, item 11).
#[test]
fn a_node_counter_planted_under_the_run_name_does_not_stop_the_run() {
    let _serial = serial();
    assert!(
        unsafe { libc::geteuid() } == 0,
        "needs root to plant a file of another user (CI runs as root)"
    );
    let run = run_name("planted");
    let name = slosh_wire::RunName::new(&run).unwrap();
    // The counter's name: join the run's domain once and leave.
    drop(slosh_wire::Stack::join(&name, "probe").unwrap());
    let counter = slosh_wire::run_files(&name)
        .into_iter()
        .find(|p| p.to_string_lossy().ends_with(".global_mgmt"))
        .expect("joining made the node counter");
    assert!(slosh_wire::release_run(&name).unwrap());
    assert!(!counter.exists());
    std::fs::write(&counter, [0xA5u8; 16]).unwrap();
    std::os::unix::fs::chown(&counter, Some(65534), Some(65534)).unwrap();
    std::fs::set_permissions(&counter, std::fs::Permissions::from_mode(0o600)).unwrap();

    let cwd = scratch("planted");
    let o = lockstep(&cwd, &run, &[]);
    let json = finished(&o, &[]).expect("the run's JSON");
    assert_eq!(json["cycles"].as_u64(), Some(12149), "{json}");
    assert!(
        shm_files(&run).is_empty(),
        "left behind: {:?}",
        shm_files(&run)
    );
    let _ = std::fs::remove_dir_all(&cwd);
}
