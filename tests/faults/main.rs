//! Live swap, veto, watchdogs and crash cleanliness with the real processes
//! (`cargo build --workspace` first). No wall-clock assertions: deadline
//! misses are reported, not asserted. Each fault of DESIGN.md's model is
//! one test with its own run and its own outcome assertions, grouped by
//! what happens: swaps, injected faults, killed processes, and what the
//! stack refuses; the shared set-up lives here and in tests/lib.rs.

mod injections;
mod isolation;
mod kills;
mod swaps;

use std::time::Duration;

use serde_json::Value;
use slosh_integration::*;

fn sec43() -> String {
    scenario("sec43").display().to_string()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Bound on |Δu| at a switch (m/s²). During warm-up the shadow sends
/// u = u_{k−1} (the newest Actuation it saw) and is refused only if its
/// law's own output is not finite; the gate applies the shadow's command at the switch, so
/// |Δu| = |CBF(u_{k−1}) − u_{k−1}| = 0 while the CBF is inactive. If
/// Actuation{k−1} reached the shadow late (realtime), it sent u_{k−2} and
/// |Δu| ≤ |u_{k−1} − u_{k−2}|, one period's change of a smooth law
/// (≲ 1e-2 m/s² here). After the switch the law's offset to u_{k−1} fades
/// with τ = 50 ms (init_bumpless at activation), so u stays continuous.
const DU_BOUND: f64 = 0.05;

/// Until the launcher `child` has started its safety filter.
fn wait_for_safety(child: &std::process::Child) {
    let t0 = std::time::Instant::now();
    while !children_of(child.id())
        .iter()
        .any(|p| exe_name(*p).as_deref() == Some("slosh-safety"))
    {
        assert!(t0.elapsed() < Duration::from_secs(60), "no slosh-safety");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// What a swap or a restart must leave: the move completed on target
/// (final error ≤ 20 mm as the issue asks; bench/scripts/swap_kill.py
/// measures ≤ 2.2 mm over 30 runs, but one two-swap test run ended beyond
/// 5 mm, not yet explained), η̄ within its limit, no plant safe stop, and no
/// command that arrived too late unless the machine itself stalled then
/// (this VM loses its CPUs for 10-250 ms now and then; then every process
/// is late and the canary shows it: `stale_stack` counts the others).
fn assert_move_as_good_as_without_faults(r: &Value) {
    assert!(
        f(&r["final_error"]) <= 0.02,
        "final error {} m; swaps {} alarms {}",
        r["final_error"],
        r["swaps"],
        r["alarms"]
    );
    assert!(f(&r["max_eta"]) <= f(&r["eta_max"]), "eta {}", r["max_eta"]);
    assert!(
        r["safe_stop_from"].is_null(),
        "plant safe stop at {}",
        r["safe_stop_from"]
    );
    // A swap or a restart costs the loop no deadline of its own: at most
    // what this VM's own stalls leave attributed to the stack.
    let stack = r["misses_stack"].as_u64().unwrap_or(0);
    assert!(
        stack <= 2 * STACK_MISS_NOISE,
        "{stack} stack-attributed misses"
    );
    // A stale command is excused only where the machine itself stalled:
    // the launcher attributes each stale veto as it does a deadline miss
    // (the canary late within the two periods the command aged).
    // (No canary in lockstep: no stale veto at all.)
    let stale_stack = r["stale_stack"]
        .as_u64()
        .unwrap_or_else(|| r["vetoes_by_reason"]["stale"].as_u64().unwrap());
    assert!(
        stale_stack == 0,
        "{stale_stack} stale vetoes while the canary was on time: {} (misses stack {}, machine {})",
        r["vetoes_by_reason"],
        r["misses_stack"],
        r["misses_machine"]
    );
}

/// Cycle of the first alarm whose text contains `what`.
fn alarm_cycle(r: &Value, what: &str) -> u64 {
    r["alarms"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["text"].as_str().unwrap_or("").contains(what))
        .and_then(|a| a["cycle"].as_u64())
        .unwrap_or_else(|| panic!("no alarm '{what}': {}", r["alarms"]))
}

/// Cycles from a process's death to its replacement at work (measured
/// ~105 here, the spawn and warm-up of a new process).
const RECOVERY_CYCLES: u64 = 1000;
/// Stack-attributed misses this VM makes in a 14 s run by itself (0-4 in
/// bench/scripts/swap_kill.py; a kill here gave 0-1).
const STACK_MISS_NOISE: u64 = 5;

/// sec43 with another `faults.on_controller_silent` policy.
fn sec43_with_policy(tag: &str, policy: &str) -> String {
    let text = std::fs::read_to_string(scenario("sec43")).unwrap();
    let p = scratch(&format!("{tag}-scn")).join("sec43.toml");
    std::fs::write(
        &p,
        format!("{text}\n[faults]\non_controller_silent = {policy}\n"),
    )
    .unwrap();
    p.display().to_string()
}

/// `slosh status --run RUN --json`, which must succeed.
fn status_of(run: &str) -> Value {
    let o = std::process::Command::new(bin("slosh"))
        .args(["status", "--run", run, "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("status json")
}
