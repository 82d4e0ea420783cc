//! `slosh completions SHELL` prints a script that completes every command.

use std::process::Command;

#[test]
fn completions_name_every_subcommand_and_a_bad_shell_exits_2() {
    let o = Command::new(env!("CARGO_BIN_EXE_slosh"))
        .args(["completions", "bash"])
        .output()
        .unwrap();
    assert!(o.status.success());
    let script = String::from_utf8_lossy(&o.stdout);
    assert!(script.contains("complete -F _slosh"), "not a bash script");
    for cmd in [
        "run",
        "sim",
        "swap",
        "retarget",
        "export",
        "doctor",
        "completions",
    ] {
        assert!(script.contains(cmd), "{cmd} missing");
    }
    // Flags of a subcommand complete too.
    assert!(script.contains("--record") && script.contains("--hold"));
    // Named values complete to their names, not to file names: --controller
    // of sim, run and replay, swap's --to; --cbf of sim and run; --mode.
    let offers = |words: &str| script.matches(&format!("compgen -W \"{words}\"")).count();
    assert_eq!(offers("tsmc lmpc smc lqr"), 4, "laws");
    assert_eq!(offers("closed-form qp none"), 2, "filters");
    assert_eq!(offers("realtime lockstep"), 1, "modes");
    let o = Command::new(env!("CARGO_BIN_EXE_slosh"))
        .args(["completions", "tcsh"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}
