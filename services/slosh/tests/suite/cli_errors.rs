//! Bad input to the `slosh` binary: exactly one stderr line naming the file,
//! the field and the reason, and exit code 2.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn slosh(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_slosh"))
        .args(args)
        .output()
        .expect("run slosh")
}

fn table41() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios/table41.toml")
}

/// Assert exit 2 and one stderr line containing every `parts`; return it.
fn one_line_error(out: &Output, parts: &[&str]) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    assert_eq!(err.lines().count(), 1, "not one line: {err:?}");
    for p in parts {
        assert!(err.contains(p), "{err:?} lacks {p:?}");
    }
    assert!(out.stdout.is_empty(), "stdout on error: {:?}", out.stdout);
    err.trim_end().to_string()
}

const GOOD: &str = "start = { x = 0.0, y = 3.0 }\ngoal = { x = 10.0, y = 2.0 }\n";
const RECT: &str =
    "[[obstacles]]\nkind = \"rect\"\nx_min = 1.0\nx_max = 2.0\ny_min = 1.0\ny_max = 5.0\n";

#[test]
fn bad_scenarios_give_one_line_file_field_reason() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, String, &str, &str); 7] = [
        (
            "missing.toml",
            "start = { x = 0.0, y = 0.0 }\n".into(),
            "goal",
            "missing",
        ),
        (
            "wrongtype.toml",
            format!("{GOOD}[limits]\neta_max = \"0.01\"\n"),
            "limits.eta_max",
            "invalid type",
        ),
        (
            "negradius.toml",
            format!("{GOOD}[model]\nradius = -0.05\n"),
            "model.radius",
            "must be > 0, got -0.05",
        ),
        (
            "goalinside.toml",
            format!("start = {{ x = 0.0, y = 3.0 }}\ngoal = {{ x = 1.5, y = 3.0 }}\n{RECT}"),
            "goal",
            "obstacles[0]",
        ),
        (
            "etageom.toml",
            format!("{GOOD}[limits]\neta_max = 0.09\n"),
            "limits.eta_max",
            "largest sloshing height",
        ),
        (
            "unknown.toml",
            format!("{GOOD}[planner]\nsegmentz = 100\n"),
            "planner.segmentz",
            "unknown field",
        ),
        (
            "sec43.toml",
            format!("{GOOD}[limits]\neta_max = -0.01\n"),
            "limits.eta_max",
            "must be > 0, got -0.01",
        ),
    ];
    for (name, text, field, reason) in &cases {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let out = slosh(&["model", path.to_str().unwrap(), "--json"]);
        let line = one_line_error(&out, &[name, field, reason]);
        // The line is `slosh: FILE: field: reason`.
        assert!(line.contains(&format!("{name}: {field}: ")), "{line}");
    }
    // The example of the issue, verbatim; the file named as given.
    let given = dir.path().join("sec43.toml");
    let out = slosh(&["model", given.to_str().unwrap()]);
    let line = one_line_error(&out, &[]);
    assert_eq!(
        line,
        format!(
            "slosh: {}: limits.eta_max: must be > 0, got -0.01",
            given.display()
        )
    );
    // simulate-input validates the scenario the same way.
    let csv = dir.path().join("u.csv");
    std::fs::write(&csv, "t,ux,uy\n0,0,0\n1,0,0\n").unwrap();
    let out = slosh(&[
        "simulate-input",
        dir.path().join("negradius.toml").to_str().unwrap(),
        "--input",
        csv.to_str().unwrap(),
        "--out",
        dir.path().join("x.csv").to_str().unwrap(),
    ]);
    one_line_error(&out, &["negradius.toml", "model.radius"]);
    let out = slosh(&["model", dir.path().join("absent.toml").to_str().unwrap()]);
    one_line_error(&out, &["absent.toml"]);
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
fn bad_input_csv_names_file_line_and_column_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            "nonmono.csv",
            "t,ux,uy\n0,0,0\n0.2,0.1,0\n0.1,0.1,0\n",
            "line 4, column t",
            "increasing",
        ),
        (
            "equal.csv",
            "t,ux,uy\n0,0,0\n0,0.1,0\n",
            "line 3, column t",
            "increasing",
        ),
        (
            "nan.csv",
            "t,ux,uy\n0,0,0\n0.1,NaN,0\n",
            "line 3, column ux",
            "finite",
        ),
        (
            "text.csv",
            "t,ux,uy\n0,0,0\n0.1,0,fast\n",
            "line 3, column uy",
            "not a number",
        ),
        (
            "nocol.csv",
            "t,ux\n0,0\n0.1,0\n",
            "line 1",
            "missing column \"uy\"",
        ),
        ("short.csv", "t,ux,uy\n0,0,0\n0.1,0\n", "line 3", "fields"),
        ("empty.csv", "t,ux,uy\n", "empty.csv", "no data rows"),
    ];
    for (name, text, at, reason) in cases {
        let input = dir.path().join(name);
        std::fs::write(&input, text).unwrap();
        let out_path = dir.path().join("x.csv");
        let before = files_in(dir.path());
        let out = slosh(&[
            "simulate-input",
            table41().to_str().unwrap(),
            "--input",
            input.to_str().unwrap(),
            "--out",
            out_path.to_str().unwrap(),
        ]);
        one_line_error(&out, &[name, at, reason]);
        assert_eq!(files_in(dir.path()), before, "{name}: files left behind");
    }
    // An --out directory that does not exist is the user's error too.
    let input = dir.path().join("ok.csv");
    std::fs::write(&input, "t,ux,uy\n0,0,0\n0.1,0,0\n").unwrap();
    let out = slosh(&[
        "simulate-input",
        table41().to_str().unwrap(),
        "--input",
        input.to_str().unwrap(),
        "--out",
        dir.path().join("no/such/dir/x.csv").to_str().unwrap(),
    ]);
    one_line_error(&out, &["x.csv"]);
}

#[test]
fn bad_arguments_exit_2() {
    let out = slosh(&["model"]);
    assert_eq!(out.status.code(), Some(2));
    let out = slosh(&[
        "simulate-input",
        "a.toml",
        "--input",
        "u.csv",
        "--out",
        "x.csv",
        "--integrator",
        "euler",
    ]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn an_out_directory_named_like_a_file_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("report.json");
    let scenarios = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios");
    let o = slosh(&[
        "report",
        "--out",
        out.to_str().unwrap(),
        "--scenarios",
        scenarios.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--out") && err.contains("a .json file name"),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn a_bad_live_address_is_refused_before_anything_starts() {
    let sec43 = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy/scenarios/sec43.toml")
        .display()
        .to_string();
    for (args, part) in [
        // A bare --live before the scenario took its path as the address.
        (
            vec!["--live", sec43.as_str()],
            "is not HOST:PORT (a bare --live goes after the scenario",
        ),
        (
            vec![sec43.as_str(), "--live", "127.0.0.1:99999"],
            "the port must be 0-65535",
        ),
    ] {
        let mut v = vec!["run"];
        v.extend(args);
        v.extend(["--run", "live-refused"]);
        let out = slosh(&v);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(part) && err.contains("--live"), "{err}");
        assert!(!err.contains("live view on"), "{err}");
    }
}

#[test]
fn control_plane_times_and_swap_gains_are_bounded_and_checked_before_anything() {
    // None of these reaches the run (there is none): each is refused by
    // its own check first, exit 2 with one line naming the flag.
    let run = ["--run", "no-such-run"];
    for (args, parts) in [
        (
            vec!["swap", "--to", "lqr", "--timeout", "1e300"],
            vec!["--timeout: must be a number of seconds in (0, 3600], got 1e300"],
        ),
        (
            vec!["retarget", "--goal", "1,1", "--timeout", "inf"],
            vec!["--timeout", "got inf"],
        ),
        (
            vec!["retarget", "--goal", "1,1", "--lead", "3600"],
            vec!["--lead: must be a number of seconds in (0, 60], got 3600"],
        ),
        (
            vec!["retarget", "--goal", "1,1", "--lead", "1e300"],
            vec!["--lead", "got 1e300"],
        ),
    ] {
        let mut all = args.clone();
        all.extend(run);
        let e = one_line_error(&slosh(&all), &parts);
        assert!(e.len() < 120, "{e}");
    }
    let dir = tempfile::tempdir().unwrap();
    for (law, text, field) in [
        ("tsmc", "[tsmc]\nk1 = -1.0\n", "k1"),
        ("smc", "[smc]\nlambda = [1.1, nan, 0.2, 0.2]\n", "lambda"),
    ] {
        let g = dir.path().join(format!("{law}.toml"));
        std::fs::write(&g, text).unwrap();
        let out = slosh(&[
            "swap",
            "--to",
            law,
            "--gains",
            g.to_str().unwrap(),
            "--run",
            "no-such-run",
        ]);
        one_line_error(&out, &["--gains", &format!("{law}.toml"), field]);
    }
}

#[test]
fn replay_and_export_refuse_to_write_over_their_input() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("sim.slog");
    let sec43 = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios/sec43.toml");
    let o = slosh(&[
        "sim",
        sec43.to_str().unwrap(),
        "--controller",
        "tsmc",
        "--record",
        log.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let before = std::fs::read(&log).unwrap();
    let l = log.to_str().unwrap();
    one_line_error(
        &slosh(&["replay", l, "--out", l]),
        &["--out", "is the input"],
    );
    one_line_error(
        &slosh(&["export", l, "--mcap", l]),
        &["--mcap", "is the input"],
    );
    assert_eq!(
        std::fs::read(&log).unwrap(),
        before,
        "the recording changed"
    );
    // No command makes a directory it was not given (issue 23, item 8:
    // `replay --out /nonexistent/x.slog` created /nonexistent).
    let missing = dir.path().join("missing");
    let out = missing.join("x.slog");
    one_line_error(
        &slosh(&["replay", l, "--out", out.to_str().unwrap()]),
        &["does not exist"],
    );
    // Nor does export, for its MCAP file or its CSV directory's parent.
    one_line_error(
        &slosh(&["export", l, "--mcap", out.to_str().unwrap()]),
        &["--mcap", "does not exist"],
    );
    let csv = missing.join("csv");
    one_line_error(
        &slosh(&["export", l, "--csv", csv.to_str().unwrap()]),
        &["--csv", "does not exist"],
    );
    assert!(!missing.exists(), "made {}", missing.display());
}

#[test]
fn settings_a_stage_refuses_stop_a_run_before_any_process_starts() {
    // Before: the launcher started every process and one then exited 2.
    let dir = tempfile::tempdir().unwrap();
    let sec43 = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../deploy/scenarios/sec43.toml"
    ))
    .unwrap();
    let ceps = format!("{sec43}\n[cbf]\nc_eps = 0.0\n");
    let horizon = sec43.replace("horizon = 8", "horizon = 200");
    assert_ne!(horizon, sec43);
    for (name, text, law, field) in [
        ("ceps.toml", ceps, "tsmc", "cbf.c_eps"),
        ("horizon.toml", horizon, "lmpc", "controller.lmpc.horizon"),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let out_dir = dir.path().join(format!("{name}.out"));
        let o = slosh(&[
            "run",
            path.to_str().unwrap(),
            "--controller",
            law,
            "--out",
            out_dir.to_str().unwrap(),
        ]);
        let line = one_line_error(&o, &[name, field]);
        // The launcher's line, not a child's: nothing was started.
        assert!(line.starts_with("slosh: "), "{line}");
        assert!(!out_dir.exists(), "{name}: an output directory");
    }
}
