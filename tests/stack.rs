//! The multi-process stack, end to end: these tests start the real binaries
//! (target/<profile>/slosh and slosh-*; `cargo build --workspace` first) and
//! check what they produce against the in-process simulator and /proc.

use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::Value;
use slosh_control::sim;
use slosh_control::{CbfForm, Law};
use slosh_integration::*;
use slosh_scenario::Scenario;

fn sec43() -> String {
    scenario("sec43").display().to_string()
}

/// The in-process closed loop of `slosh sim` for the same settings.
fn in_process(law: Law, cbf: Option<CbfForm>) -> sim::SimResult {
    let s = Scenario::load(scenario("sec43")).expect("sec43 loads");
    let plan = slosh_plan::plan_scenario(&s).expect("sec43 plans");
    sim::run(&s, &*plan.trajectory, law, cbf, s.disturbance.seed).expect("sim runs")
}

/// The plant's per-cycle rows of a run (`--plant-rows`).
fn plant_rows(out: &std::path::Path) -> Vec<Value> {
    let text = std::fs::read_to_string(out.join("plant_rows.json")).expect("plant_rows.json");
    serde_json::from_str(&text).expect("rows parse")
}

/// Every realtime stage's loop called the allocator not once (its wait is
/// slosh_node::wait, its sends recycle their state: slosh_wire::variant).
fn assert_the_loop_allocates_nothing(out: &std::path::Path) {
    for file in ["plant.json", "eso.json", "controller-1.json", "safety.json"] {
        let text = std::fs::read_to_string(out.join(file)).expect(file);
        let v: Value = serde_json::from_str(&text).expect("report parses");
        assert!(v["cycles"].as_u64() > Some(0), "{file}: no cycles");
        assert_eq!(
            v["loop_allocations"].as_u64(),
            Some(0),
            "{file}: the loop allocated"
        );
    }
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// The stack's indices equal the in-process loop's bit for bit (the JSON
/// round-trips f64 exactly).
fn assert_indices_equal(run: &Value, i: &slosh_control::IndicesSummary) {
    for (axis, a) in [("x1", i.x1), ("y1", i.y1), ("x0", i.x0), ("y0", i.y0)] {
        for (k, v) in [
            ("ise", a.ise),
            ("itse", a.itse),
            ("iae", a.iae),
            ("itae", a.itae),
        ] {
            let got = f(&run["indices"][axis][k]);
            assert_eq!(
                got.to_bits(),
                v.to_bits(),
                "{axis}.{k}: stack {got:e} vs in-process {v:e}"
            );
        }
    }
    assert_eq!(f(&run["max_eta"]).to_bits(), i.max_eta.to_bits());
    assert_eq!(f(&run["final_error"]).to_bits(), i.final_error.to_bits());
}

#[test]
fn lockstep_sec43_tsmc_cbf_equals_the_in_process_loop() {
    let _serial = serial();
    let run = run_name("lock");
    let out = scratch("lock");
    let out_s = out.display().to_string();
    let r = slosh_run_json(
        &[
            &sec43(),
            "--mode",
            "lockstep",
            "--controller",
            "tsmc",
            "--cbf",
            "closed-form",
            "--run",
            &run,
            "--out",
            &out_s,
            "--plant-rows",
            "--json",
        ],
        Duration::from_secs(120),
    );
    let res = in_process(Law::Tsmc, Some(CbfForm::ClosedForm));
    assert_eq!(r["cycles"].as_u64(), Some(res.steps as u64));
    assert_eq!(r["deadline_misses"].as_u64(), Some(0));
    assert!(r["canary_us"].is_null(), "no canary in lockstep");

    // Every cycle's state and input, process by process, equal the
    // in-process loop bit for bit.
    let rows = plant_rows(&out);
    assert_eq!(rows.len(), res.rows.len());
    for (k, (a, b)) in rows.iter().zip(&res.rows).enumerate() {
        assert_eq!(f(&a["t"]).to_bits(), b.t.to_bits(), "t at cycle {k}");
        for i in 0..8 {
            assert_eq!(
                f(&a["x"][i]).to_bits(),
                b.x[i].to_bits(),
                "x[{i}] at cycle {k}: {} vs {}",
                a["x"][i],
                b.x[i]
            );
        }
        for i in 0..2 {
            assert_eq!(
                f(&a["u"][i]).to_bits(),
                b.u[i].to_bits(),
                "u[{i}] at cycle {k}: {} vs {}",
                a["u"][i],
                b.u[i]
            );
        }
    }
    assert_indices_equal(&r, &res.indices);
    assert_the_loop_allocates_nothing(&out);
    let plant: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("plant.json")).unwrap()).unwrap();
    for i in 0..8 {
        assert_eq!(f(&plant["x_final"][i]).to_bits(), res.x_final[i].to_bits());
    }
    assert_eq!(r["shm_leftovers"].as_array().map(Vec::len), Some(0));
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
}

/// Lockstep with scheduled swaps: each switch at exactly the cycle of its
/// plan time, the same result twice, and equal to the in-process gated loop
/// (`slosh sim --swap`) bit for bit.
#[test]
fn lockstep_swaps_are_deterministic_and_equal_the_in_process_loop() {
    let _serial = serial();
    let lockstep = |tag: &str| {
        let run = run_name(tag);
        let out = scratch(tag);
        let r = slosh_run_json(
            &[
                &sec43(),
                "--mode",
                "lockstep",
                "--cbf",
                "closed-form",
                "--swap",
                "lqr@3",
                "--swap",
                "smc@6",
                "--run",
                &run,
                "--out",
                &out.display().to_string(),
                "--plant-rows",
                "--json",
            ],
            Duration::from_secs(180),
        );
        let plant: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("plant.json")).unwrap())
                .unwrap();
        (r, plant["x_final"].clone(), out)
    };
    let (a, xa, out_a) = lockstep("lsw1");
    let (b, xb, _) = lockstep("lsw2");
    let cycles: Vec<(u64, &str, &str)> = a["swaps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["cycle"].as_u64().unwrap(),
                s["to"].as_str().unwrap(),
                s["outcome"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        cycles,
        [(3000, "lqr", "switched"), (6000, "smc", "switched")]
    );
    assert_eq!(xa, xb, "two lockstep runs differ");
    assert_eq!(a["indices"], b["indices"]);
    assert_eq!(a["swaps"], b["swaps"]);
    let s = Scenario::load(scenario("sec43")).unwrap();
    let plan = slosh_plan::plan_scenario(&s).unwrap();
    let g = slosh_control::gated::run(
        &s,
        &*plan.trajectory,
        Law::Tsmc,
        Some(CbfForm::ClosedForm),
        s.disturbance.seed,
        &[
            slosh_control::gated::LoopEvent::Swap {
                law: Law::Lqr,
                at: 3.0,
            },
            slosh_control::gated::LoopEvent::Swap {
                law: Law::Smc,
                at: 6.0,
            },
        ],
    )
    .unwrap();
    for i in 0..8 {
        assert_eq!(
            f(&xa[i]).to_bits(),
            g.x_final[i].to_bits(),
            "x_final[{i}] stack vs in-process"
        );
    }
    assert_indices_equal(&a, &g.indices);
    // Every cycle's input, through both switches.
    let rows = plant_rows(&out_a);
    assert_eq!(rows.len(), g.u.len());
    for (k, (a, b)) in rows.iter().zip(&g.u).enumerate() {
        for i in 0..2 {
            assert_eq!(
                f(&a["u"][i]).to_bits(),
                b[i].to_bits(),
                "u[{i}] at cycle {k}"
            );
        }
    }
    assert!(g.indices.final_error <= 2e-3, "{}", g.indices.final_error);
}

/// sec44 rides over η̄max on purpose (its plan peaks at 10.66 mm): the
/// filter in the stack keeps the true η̄ under the limit, in lockstep
/// (equal to the in-process loop; the default filter's lockstep run is in
/// tests/matrix.rs) and in realtime, and without it the same law breaks it.
#[test]
fn sec44_the_filter_in_the_stack_holds_eta_max_and_without_it_the_law_breaks_it() {
    let _serial = serial();
    let sec44 = scenario("sec44").display().to_string();
    let run = |tag: &str, extra: &[&str], allowed: &[&str]| {
        let name = run_name(tag);
        let out = scratch(tag).display().to_string();
        let mut args = vec![
            sec44.as_str(),
            "--controller",
            "tsmc",
            "--run",
            &name,
            "--out",
            &out,
            "--json",
        ];
        args.extend_from_slice(extra);
        let o = wait_output(spawn_slosh_run(&args), Duration::from_secs(180), tag);
        finished(&o, allowed).unwrap_or_else(|| panic!("{tag}: no JSON"))
    };
    let eta_max = 0.01;
    // Lockstep without a filter: over the limit, and equal to the in-process loop.
    let bare = run(
        "s44none",
        &["--mode", "lockstep", "--cbf", "none"],
        &["eta"],
    );
    let s = Scenario::load(scenario("sec44")).unwrap();
    let plan = slosh_plan::plan_scenario(&s).unwrap();
    let res = sim::run(&s, &*plan.trajectory, Law::Tsmc, None, s.disturbance.seed).unwrap();
    assert_indices_equal(&bare, &res.indices);
    assert!(
        res.indices.max_eta > 1.05 * eta_max,
        "η̄ {}",
        res.indices.max_eta
    );
    // Realtime, with the default filter and without.
    let rt = run("s44rt", &[], &[]);
    assert_eq!(rt["cbf"], "closed-form");
    assert!(f(&rt["max_eta"]) <= eta_max, "filtered η̄ {}", rt["max_eta"]);
    assert!(
        f(&rt["modified_cycles"]) > 100.0,
        "the filter acted: {}",
        rt["modified_cycles"]
    );
    assert!(
        f(&rt["final_error"]) <= 0.02,
        "final error {}",
        rt["final_error"]
    );
    let rt_bare = run("s44rtnone", &["--cbf", "none"], &["eta"]);
    assert!(
        f(&rt_bare["max_eta"]) > 1.05 * eta_max,
        "unfiltered η̄ {}",
        rt_bare["max_eta"]
    );
    assert_eq!(rt_bare["modified_cycles"].as_u64(), Some(0));
}

/// Seeded random sequences of live swaps (any law, any order) and lost
/// commands of the first controller, through the five processes in
/// lockstep: each equals the in-process gated loop with the same events
/// bit for bit, and ends on target.
#[test]
fn random_swap_and_loss_sequences_in_lockstep_equal_the_in_process_loop() {
    use rand::{Rng, SeedableRng};
    let _serial = serial();
    let s = Scenario::load(scenario("sec43")).unwrap();
    let plan = slosh_plan::plan_scenario(&s).unwrap();
    let laws = [Law::Tsmc, Law::Smc, Law::Lqr, Law::Lmpc];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(20261223);
    for case in 0..6 {
        let first = laws[rng.random_range(0..4)];
        let mut events = Vec::new();
        let mut args: Vec<String> = vec!["--controller".into(), first.to_string()];
        // Lost commands of the first controller, before any swap.
        let lost_at = rng.random_range(500..2500u64);
        let lost = rng.random_range(1..=3u64);
        events.push(slosh_control::gated::LoopEvent::Silent {
            at: lost_at as f64 / 1000.0,
            cycles: lost,
        });
        args.extend(["--inject".into(), format!("silent@{lost_at}+{lost}")]);
        let mut t = 3.0;
        for _ in 0..rng.random_range(1..=3) {
            let law = laws[rng.random_range(0..4)];
            events.push(slosh_control::gated::LoopEvent::Swap { law, at: t });
            args.extend(["--swap".into(), format!("{law}@{t}")]);
            // Whole tenths, at least the warm-up apart.
            t += rng.random_range(4..=25) as f64 / 10.0;
        }
        let tag = format!("rnd{case}");
        let (run, out) = (run_name(&tag), scratch(&tag).display().to_string());
        let mut all = vec![sec43(), "--mode".into(), "lockstep".into()];
        all.extend(args.iter().cloned());
        all.extend(["--run".into(), run, "--out".into(), out, "--json".into()]);
        let all: Vec<&str> = all.iter().map(String::as_str).collect();
        let r = slosh_run_json(&all, Duration::from_secs(180));
        let g = slosh_control::gated::run(
            &s,
            &*plan.trajectory,
            first,
            Some(CbfForm::ClosedForm),
            s.disturbance.seed,
            &events,
        )
        .unwrap();
        let what = format!("case {case}: {args:?}");
        for i in 0..8 {
            assert_eq!(
                f(&r["x_final"][i]).to_bits(),
                g.x_final[i].to_bits(),
                "{what}: x_final[{i}]"
            );
        }
        assert_indices_equal(&r, &g.indices);
        assert_eq!(
            r["fallback_cycles"].as_u64(),
            Some(g.fallback_cycles),
            "{what}"
        );
        let switched = |n: usize| n == events.len() - 1;
        assert!(
            switched(r["swaps"].as_array().unwrap().len()),
            "{what}: swaps {}",
            r["swaps"]
        );
        assert!(
            g.indices.final_error <= 2e-3,
            "{what}: {}",
            g.indices.final_error
        );
    }
}

#[test]
fn realtime_run_completes_with_statistics() {
    let _serial = serial();
    let run = run_name("rt");
    let out = scratch("rt");
    let out_s = out.display().to_string();
    let r = slosh_run_json(
        &[
            &sec43(),
            "--controller",
            "tsmc",
            "--cbf",
            "closed-form",
            "--duration",
            "2",
            "--run",
            &run,
            "--out",
            &out_s,
            "--json",
        ],
        Duration::from_secs(90),
    );
    assert_eq!(r["run"].as_str(), Some(run.as_str()));
    assert_eq!(r["mode"].as_str(), Some("realtime"));
    // 2 s at the scenario's 1 kHz.
    assert_eq!(r["cycles"].as_u64(), Some(2000));
    let procs = r["processes"].as_array().expect("processes");
    let names: Vec<&str> = procs.iter().filter_map(|p| p["name"].as_str()).collect();
    for n in ["planner", "plant", "eso", "controller", "safety"] {
        assert!(names.contains(&n), "{n} missing from {names:?}");
    }
    // Misses split into the stack's and the machine's, and every cycle is
    // either actuated in time (has an end-to-end sample) or a miss.
    let misses = r["deadline_misses"].as_u64().unwrap();
    assert_eq!(
        r["misses_stack"].as_u64().unwrap() + r["misses_machine"].as_u64().unwrap(),
        misses
    );
    assert_eq!(r["latency_us"]["count"].as_u64().unwrap() + misses, 2000);
    for k in ["p50", "p99", "p999", "p9999", "max"] {
        let v = f(&r["latency_us"][k]);
        assert!(v > 0.0, "latency_us.{k} = {v}");
        assert!(f(&r["canary_us"][k]) >= 0.0);
    }
    // Percentiles are ordered (no timing is asserted: that is bench/'s job).
    assert!(f(&r["latency_us"]["p50"]) <= f(&r["latency_us"]["p99"]));
    assert!(f(&r["latency_us"]["p99"]) <= f(&r["latency_us"]["max"]));
    for hop in [
        "plant_to_eso",
        "eso_to_controller",
        "controller_to_safety",
        "safety_to_plant",
    ] {
        assert!(f(&r["hops_us"][hop]["p50"]) > 0.0, "hop {hop}");
        assert!(
            out.join(format!("hop_{hop}.hgrm")).is_file(),
            "hop_{hop}.hgrm"
        );
    }
    for file in [
        "e2e.hgrm",
        "canary.hgrm",
        "plant.json",
        "eso.json",
        "safety.json",
        "run.json",
    ] {
        assert!(out.join(file).is_file(), "{file} not written");
    }
    let hgrm = std::fs::read_to_string(out.join("e2e.hgrm")).unwrap();
    assert!(hgrm.contains("Percentile") && hgrm.contains("Total count"));
    assert!(r["vetoes"].as_u64().is_some());
    assert!(f(&r["max_eta"]) >= 0.0 && f(&r["eta_max"]) > 0.0);
    assert!(r["indices"]["x0"]["ise"].is_number());
    assert_memory_reported(&r, None);
    assert_the_loop_allocates_nothing(&out);
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
}

fn sec42() -> String {
    scenario("sec42").display().to_string()
}

/// `slosh sim sec42 --controller lqr --json`: the binary's own result.
fn slosh_sim_sec42_lqr() -> Value {
    let o = Command::new(bin("slosh"))
        .args(["sim", &sec42(), "--controller", "lqr", "--json"])
        .output()
        .expect("slosh sim runs");
    finished(&o, &[]).expect("slosh sim printed JSON")
}

/// §4.2's two moves (0 -> 0.8 m, 0.5 s at rest, 0.8 -> 0 m) in lockstep:
/// the planner publishes the second phase's plan as a scheduled plan, every
/// stage hands over at its t0, and the run equals `slosh sim` bit for bit:
/// every cycle's state and input, the final state and each phase's error.
#[test]
fn lockstep_sec42_lqr_follows_the_moves_and_equals_slosh_sim() {
    let _serial = serial();
    let run = run_name("lock42");
    let out = scratch("lock42");
    let out_s = out.display().to_string();
    let r = slosh_run_json(
        &[
            &sec42(),
            "--mode",
            "lockstep",
            "--controller",
            "lqr",
            "--run",
            &run,
            "--out",
            &out_s,
            "--plant-rows",
            "--json",
        ],
        Duration::from_secs(120),
    );
    let sim_json = slosh_sim_sec42_lqr();
    // The same JSON fields as `slosh sim`, the same values to the bit (the
    // JSON round-trips f64 exactly).
    assert_eq!(r["phase_errors"], sim_json["phase_errors"]);
    assert_eq!(r["x_final"], sim_json["x_final"]);
    assert_eq!(r["cycles"], sim_json["steps"]);
    assert_eq!(r["max_eta"], sim_json["max_eta"]);
    assert_eq!(r["final_error"], sim_json["final_error"]);
    assert_eq!(r["violations"], serde_json::json!([]));

    // The in-process loop over the moves' schedule, cycle by cycle.
    let s = Scenario::load(scenario("sec42")).unwrap();
    let phases = slosh_plan::moves::plan_phases(&s).unwrap();
    let sch = slosh_plan::moves::schedule(&phases).unwrap();
    let res = sim::run(
        &s,
        &sch,
        Law::Lqr,
        Some(CbfForm::ClosedForm),
        s.disturbance.seed,
    )
    .unwrap();
    // The run ends loop.settle_s after the last phase's arrival (2.5 s).
    assert_eq!(res.steps, 4500);
    assert_eq!(r["cycles"].as_u64(), Some(4500));
    assert_eq!(f(&r["t_f"]), 2.5);
    let rows = plant_rows(&out);
    assert_eq!(rows.len(), res.rows.len());
    for (k, (a, b)) in rows.iter().zip(&res.rows).enumerate() {
        for i in 0..8 {
            assert_eq!(f(&a["x"][i]), b.x[i], "x[{i}] at cycle {k}");
        }
        for i in 0..2 {
            assert_eq!(f(&a["u"][i]), b.u[i], "u[{i}] at cycle {k}");
        }
    }
    for i in 0..8 {
        assert_eq!(f(&r["x_final"][i]), res.x_final[i], "x_final[{i}]");
    }
    let ends: Vec<sim::PhaseEnd> = phases
        .iter()
        .map(|p| sim::PhaseEnd {
            goal: p.goal,
            t0: p.t0,
            t_end: p.t_end(),
            t_eval: p.t_eval,
        })
        .collect();
    let pe = sim::phase_errors(&res, &ends);
    let got: Vec<sim::PhaseError> = serde_json::from_value(r["phase_errors"].clone()).unwrap();
    assert_eq!(got, pe);
    let judged: Vec<(f64, f64)> = got.iter().map(|p| (p.t_end, p.t_eval)).collect();
    assert_eq!(judged, [(1.0, 1.5), (2.5, 4.5)]);
    // Every stage took the second phase as a scheduled plan, none late.
    for p in ["plant.json", "safety.json", "controller-1.json"] {
        let st: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join(p)).unwrap()).unwrap();
        assert_eq!(st["plans"]["replans"], 1, "{p}: {}", st["plans"]);
        assert_eq!(st["plans"]["late"], 0, "{p}");
    }
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
}

/// The same moves in realtime: each phase ends within 2 mm of its goal,
/// the sloshing under limits.eta_max in both; a live `slosh retarget`
/// meanwhile is refused (the run follows its moves) and changes nothing,
/// and a scheduled `--retarget` is refused before anything starts.
#[test]
fn realtime_sec42_lqr_ends_each_phase_within_2_mm_under_eta_max() {
    let _serial = serial();
    let out = scratch("rt42x");
    let o = wait_output(
        spawn_slosh_run(&[
            &sec42(),
            "--retarget",
            "0.4,0@1",
            "--run",
            &run_name("rt42x"),
            "--out",
            &out.display().to_string(),
        ]),
        Duration::from_secs(30),
        "slosh run --retarget",
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--retarget: not with") && err.contains("moves"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(!out.join("planner.json").exists(), "a process ran");

    let run = run_name("rt42");
    let out = scratch("rt42");
    let child = spawn_slosh_run(&[
        &sec42(),
        "--controller",
        "lqr",
        "--run",
        &run,
        "--out",
        &out.display().to_string(),
        "--json",
    ]);
    // Sent at the launch: the tool waits for the run to take requests.
    let asked = Command::new(bin("slosh"))
        .args(["retarget", "--run", &run, "--goal", "0.4,0", "--json"])
        .output()
        .unwrap();
    assert_eq!(asked.status.code(), Some(3), "{asked:?}");
    let v: Value = serde_json::from_slice(&asked.stdout).unwrap();
    assert_eq!(v["accepted"], false);
    let reason = v["reason"].as_str().unwrap();
    assert!(reason.contains("moves"), "{reason}");

    let o = wait_output(child, Duration::from_secs(90), "slosh run");
    let r = finished(&o, &[]).expect("json");
    assert_eq!(r["mode"].as_str(), Some("realtime"));
    assert_eq!(r["cycles"].as_u64(), Some(4500));
    let s = Scenario::load(scenario("sec42")).unwrap();
    let pe: Vec<sim::PhaseError> = serde_json::from_value(r["phase_errors"].clone()).unwrap();
    let goals: Vec<[f64; 2]> = pe.iter().map(|p| p.goal).collect();
    assert_eq!(goals, [[0.8, 0.0], [0.0, 0.0]]);
    for (i, p) in pe.iter().enumerate() {
        assert!(p.error <= 2e-3, "phase {}: {p:?}", i + 1);
        assert!(p.max_eta <= s.limits.eta_max, "phase {}: {p:?}", i + 1);
    }
    assert!(f(&r["max_eta"]) <= s.limits.eta_max);
    // The refused request is recorded; the plan went on.
    let rp = r["replans"].as_array().unwrap();
    assert_eq!(rp.len(), 1, "{rp:?}");
    assert_eq!(rp[0]["accepted"], false);
    eprintln!(
        "realtime sec42 lqr: phase errors {:.4} / {:.4} mm, peak eta {:.2} mm, {} deadline misses",
        pe[0].error * 1e3,
        pe[1].error * 1e3,
        f(&r["max_eta"]) * 1e3,
        r["deadline_misses"]
    );
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
}

/// Every real-time process says whether it locked its memory, and why not
/// when it did not (`why`: the reason every one of them must give).
fn assert_memory_reported(r: &Value, why: Option<&str>) {
    for p in ["plant", "eso", "controller-1", "safety"] {
        let m = &r["memory"][p];
        let locked = m["memory_locked"].as_bool();
        assert!(locked.is_some(), "memory.{p}: {m}");
        match why {
            Some(w) => {
                assert_eq!(locked, Some(false), "memory.{p}: {m}");
                let e = m["memory_lock_error"].as_str().unwrap_or("");
                assert!(e.contains(w), "memory.{p}: {m}");
            }
            None if locked == Some(false) => {
                assert!(m["memory_lock_error"].is_string(), "memory.{p}: {m}")
            }
            None => assert!(m["memory_lock_error"].is_null(), "memory.{p}: {m}"),
        }
    }
}

#[test]
fn a_launch_profile_places_the_processes_and_a_process_that_does_not_lock_says_why() {
    let _serial = serial();
    let run = run_name("nolock");
    let out = scratch("nolock");
    let out_s = out.display().to_string();
    // Everything on CPU 0 (not the default's 1), no memory lock.
    let profile = out.join("profile.toml");
    std::fs::write(
        &profile,
        "fifo = 0\nmlockall = false\nrecorder = true\n[placement]\nplant = 0\neso = 0\ncontroller = 0\nsafety = 0\nplanner = 0\n[bridge]\nkind = \"sim\"\n",
    )
    .unwrap();
    let profile_s = profile.display().to_string();
    let r = slosh_run_json(
        &[
            &sec43(),
            "--mode",
            "lockstep",
            "--duration",
            "0.5",
            "--profile",
            &profile_s,
            "--run",
            &run,
            "--out",
            &out_s,
            "--json",
        ],
        Duration::from_secs(90),
    );
    assert_memory_reported(&r, Some(slosh_node::clock::NO_LOCK_ENV));
    // `[bridge] kind = "sim"`: the simulation ran, was disabled at the end
    // and latched no fault.
    assert_eq!(
        r["bridge"],
        serde_json::json!({"kind": "sim", "phase": "disabled", "fault": null, "liquid": "simulated"})
    );
    // `recorder = true`: the flight log in the run's directory, every
    // measurement of the 500 cycles in it.
    assert_eq!(
        r["recorder"]["file"],
        out.join("flight.slog").display().to_string()
    );
    assert_eq!(
        r["recorder"]["kept"]["measurement"], 500,
        "{}",
        r["recorder"]
    );
    assert!(out.join("flight.slog").is_file());
    for p in ["plant", "eso", "controller-1", "safety"] {
        assert_eq!(r["placement"][p]["cpu"], 0, "{p}: {}", r["placement"][p]);
        assert!(
            r["placement"][p]["fifo"].is_null(),
            "{p}: {}",
            r["placement"][p]
        );
    }
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
}

#[test]
fn every_stage_is_its_own_process_talking_through_iceoryx2() {
    let _serial = serial();
    let run = run_name("procs");
    let out = scratch("procs");
    let out_s = out.display().to_string();
    let child = spawn_slosh_run(&[
        &sec43(),
        "--duration",
        "6",
        "--run",
        &run,
        "--out",
        &out_s,
        "--json",
        "--no-probe",
    ]);
    let launcher = child.id();
    let shm = format!("/dev/shm/slosh_{run}_");
    // Wait until the five children run and have mapped the run's segments.
    let want = [
        "slosh-planner",
        "slosh-plant",
        "slosh-eso",
        "slosh-controller",
        "slosh-safety",
    ];
    let t0 = std::time::Instant::now();
    let kids = loop {
        let kids = children_of(launcher);
        let mapped = kids.iter().all(|p| {
            std::fs::read_to_string(format!("/proc/{p}/maps"))
                .map(|m| m.contains(&shm))
                .unwrap_or(false)
        });
        let named: Vec<String> = kids.iter().filter_map(|p| exe_name(*p)).collect();
        if mapped && want.iter().all(|w| named.iter().any(|n| n == w)) {
            break kids;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "children: {named:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let ip = ip_socket_inodes();
    let mut seen = Vec::new();
    for pid in &kids {
        let name = exe_name(*pid).unwrap();
        seen.push(name.clone());
        // One OS process per stage, single-threaded: no threads standing in.
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
        assert!(
            status
                .lines()
                .any(|l| l.split_whitespace().collect::<Vec<_>>() == ["Threads:", "1"]),
            "{name} is not single-threaded"
        );
        // Its data goes through the run's shared memory...
        let maps = std::fs::read_to_string(format!("/proc/{pid}/maps")).unwrap();
        assert!(maps.contains(&shm), "{name} maps no segment of the run");
        // ...and no IP socket is open (iceoryx2's events are unix sockets).
        for s in socket_inodes(*pid) {
            assert!(!ip.contains(&s), "{name} has an IP socket");
        }
    }
    seen.sort();
    seen.dedup();
    assert_eq!(seen.len(), 5, "{seen:?}");
    let o = wait_output(child, Duration::from_secs(60), "slosh run");
    let r = finished(&o, &[]).expect("json");
    // The pids the launcher reports are the ones /proc showed.
    for p in r["processes"].as_array().unwrap() {
        assert!(kids.contains(&(p["pid"].as_u64().unwrap() as u32)));
    }
    // Every cycle of the chain crossed all four processes: the hops count
    // equals the actuated cycles, but for the cycles the safety filter
    // decided without the controller's command (one that came too late on
    // a hiccup of the VM: the fallback's actuation carries no hop stamps).
    let n = r["latency_us"]["count"].as_u64().unwrap();
    let fallback = r["fallback_cycles"].as_u64().unwrap();
    assert!(n > 0);
    assert!(fallback * 100 <= n, "fallback in {fallback} of {n} cycles");
    for hop in [
        "plant_to_eso",
        "eso_to_controller",
        "controller_to_safety",
        "safety_to_plant",
    ] {
        let c = r["hops_us"][hop]["count"].as_u64().unwrap();
        assert!(
            c <= n && c + fallback >= n,
            "{hop}: {c} of {n} (fallback {fallback})"
        );
    }
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
}

#[test]
fn two_stacks_side_by_side_do_not_cross_talk() {
    let _serial = serial();
    // Two stacks at once with different run names and different laws; each
    // must reproduce its own in-process loop exactly.
    let (ra, rb) = (run_name("sideA"), run_name("sideB"));
    let (oa, ob) = (scratch("sideA"), scratch("sideB"));
    let (oa_s, ob_s) = (oa.display().to_string(), ob.display().to_string());
    let s = sec43();
    let a = spawn_slosh_run(&[
        &s,
        "--mode",
        "lockstep",
        "--controller",
        "tsmc",
        "--cbf",
        "closed-form",
        "--run",
        &ra,
        "--out",
        &oa_s,
        "--json",
    ]);
    let b = spawn_slosh_run(&[
        &s,
        "--mode",
        "lockstep",
        "--controller",
        "smc",
        "--cbf",
        "none",
        "--run",
        &rb,
        "--out",
        &ob_s,
        "--json",
    ]);
    let oa = wait_output(a, Duration::from_secs(120), "stack A");
    let ob = wait_output(b, Duration::from_secs(120), "stack B");
    let ja = finished(&oa, &[]).expect("json");
    let jb = finished(&ob, &[]).expect("json");
    assert_indices_equal(
        &ja,
        &in_process(Law::Tsmc, Some(CbfForm::ClosedForm)).indices,
    );
    assert_indices_equal(&jb, &in_process(Law::Smc, None).indices);
    // And the two runs really differ (so equality above is not trivial).
    assert_ne!(ja["indices"]["x0"]["ise"], jb["indices"]["x0"]["ise"]);
    assert!(shm_files(&ra).is_empty() && shm_files(&rb).is_empty());
}

#[test]
fn a_process_with_another_layout_tag_is_refused() {
    let _serial = serial();
    let run = run_name("tag");
    let out = scratch("tag");
    let rn = slosh_wire::RunName::new(&run).unwrap();
    {
        // A stack built from these sources holds the services...
        let stack = slosh_wire::Stack::join(&rn, "test").expect("join");
        let _services = stack.open_all().expect("open");
        // ...and an ESO built "from other sources" (hidden test hook) asks to join.
        let o = Command::new(bin("slosh-eso"))
            .args([
                "--run",
                &run,
                "--scenario",
                &sec43(),
                "--out",
                &out.display().to_string(),
            ])
            .env(slosh_wire::tag::TAG_OVERRIDE_ENV, "00000000deadbeef")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn slosh-eso");
        let o = wait_output(o, Duration::from_secs(30), "slosh-eso");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "stderr: {err}");
        let ours = format!("{:016x}", slosh_wire::LAYOUT_TAG);
        assert!(err.contains("wire layout tag mismatch"), "stderr: {err}");
        assert!(
            err.contains("00000000deadbeef") && err.contains(&ours),
            "stderr: {err}"
        );
        assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    }
    assert!(slosh_wire::release_run(&rn).unwrap());
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
}

#[test]
fn bad_options_exit_2_with_one_line() {
    let _serial = serial();
    let dir = scratch("badopts");
    let gains = dir.join("gains.toml");
    std::fs::write(&gains, "[tsmc]\nk1 = -1.0\n").unwrap();
    let gains_s = gains.display().to_string();
    let empty_bins = dir.join("no-binaries");
    std::fs::create_dir_all(&empty_bins).unwrap();
    let empty_s = empty_bins.display().to_string();
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let missing_s = dir.join("missing-profile.toml").display().to_string();
    let bad_cpu_s = write("bad-cpu.toml", "[placement]\nplant = 99\n");
    let bad_fifo_s = write("bad-fifo.toml", "fifo = 120\n");
    let bad_key_s = write("bad-key.toml", "nice = 5\n");
    let bad_bridge_s = write("bad-bridge.toml", "[bridge]\nkind = \"ethercat\"\n");
    let bad_counts_s = write(
        "bad-counts.toml",
        "[bridge]\nkind = \"ethercat\"\n[bridge.ethercat]\ninterface = \"eth9\"\n\
         pulses_per_rev = 0\ntravel_per_rev = 0.1\nsoft_limits = [0.0, 1.0]\n",
    );
    // A log whose directory would have to be inside a regular file.
    let under_a_file_s = dir.join("gains.toml/x.slog").display().to_string();
    for (i, (args, needle)) in [
        (vec!["--affinity", "plant=99"], "--affinity"),
        (vec!["--affinity", "pump=0"], "unknown process 'pump'"),
        (vec!["--fifo", "120"], "--fifo"),
        (vec!["--duration", "0"], "--duration"),
        (
            vec!["--hold", "--mode", "lockstep"],
            "--hold: only in realtime mode",
        ),
        (
            vec!["--hold", "--duration", "5"],
            "--hold: runs until stopped",
        ),
        (
            vec!["--record", &under_a_file_s],
            "gains.toml: not a directory",
        ),
        (vec!["--run", "bad/name"], "--run"),
        (vec!["--inject", "boom@10"], "--inject"),
        (vec!["--inject-swap", "nan@"], "--inject"),
        (vec!["--gains", &gains_s], "gains.toml"),
        (vec!["--bin-dir", &empty_s], "slosh-plant"),
        (vec!["--profile", &missing_s], "missing-profile.toml"),
        (
            vec!["--profile", &bad_cpu_s],
            "placement: CPU 99 of plant does not exist",
        ),
        (
            vec!["--profile", &bad_fifo_s],
            "fifo: must be 0 (off) or 1..=99",
        ),
        (vec!["--profile", &bad_key_s], "bad-key.toml: nice"),
        (
            vec!["--profile", &bad_bridge_s],
            "bad-bridge.toml: bridge.ethercat: kind = \"ethercat\" needs a [bridge.ethercat] table",
        ),
        (
            vec!["--profile", &bad_counts_s],
            "bad-counts.toml: bridge.ethercat.pulses_per_rev: must be in (0, 1e9], got 0",
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let run = run_name(&format!("bad{i}"));
        let out = dir.join(format!("out{i}"));
        let out_s = out.display().to_string();
        let mut all = vec![sec43(), "--out".into(), out_s];
        if !args.contains(&"--run") {
            all.extend(["--run".into(), run.clone()]);
        }
        all.extend(args.iter().map(|s| s.to_string()));
        let refs: Vec<&str> = all.iter().map(String::as_str).collect();
        let o = wait_output(spawn_slosh_run(&refs), Duration::from_secs(30), "slosh run");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        // Refused before any process of the run started: none wrote its
        // statistics and the run has no iceoryx2 files.
        assert!(
            !out.join("planner.json").exists(),
            "{args:?}: a process ran"
        );
        assert!(
            shm_files(&run).is_empty(),
            "{args:?}: {:?}",
            shm_files(&run)
        );
    }
}

/// Ctrl-C mid-move: exit 130, and both the summary's last line and the
/// error line say where the run stopped and that its figures are of the
/// part that ran (before: exit 0 and "final error 9202.27 mm", the
/// interruption only in the JSON). The JSON still says `interrupted`.
#[test]
fn ctrl_c_mid_move_exits_130_and_the_verdict_says_interrupted() {
    let _serial = serial();
    for json in [false, true] {
        let tag = if json { "intj" } else { "inth" };
        let run = run_name(tag);
        let out = scratch(tag).display().to_string();
        let log = format!("{out}/flight.slog");
        let mut args = vec![sec43(), "--run".into(), run, "--out".into(), out];
        if json {
            args.push("--json".into());
        } else {
            // The summary says where the log is and what it lost.
            args.extend(["--record".into(), log.clone()]);
        }
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let child = spawn_slosh_run(&args);
        // Start-up takes ~1 s; sec43's move 10.15 s.
        std::thread::sleep(Duration::from_secs(5));
        // SAFETY: plain kill(2) of our own child.
        assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
        let o = wait_output(child, Duration::from_secs(60), "slosh run, Ctrl-C");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(130), "{err}");
        let last_err = err.lines().last().unwrap_or_default();
        assert!(
            last_err.starts_with("slosh: interrupted at cycle ")
                && last_err.contains("the move did not finish"),
            "{err}"
        );
        let stdout = String::from_utf8_lossy(&o.stdout);
        if json {
            let v: Value = serde_json::from_str(&stdout).expect("one JSON object");
            assert_eq!(v["interrupted"], true);
            let cycles = v["cycles"].as_u64().unwrap();
            assert!(
                cycles > 0 && (cycles as f64) < f(&v["t_f"]) * 1000.0,
                "{cycles} cycles"
            );
        } else {
            let last = stdout.lines().last().unwrap_or_default();
            assert!(
                last.starts_with("verdict: INTERRUPTED at cycle "),
                "{stdout}"
            );
            let recorded = stdout
                .lines()
                .find(|l| l.starts_with(&format!("recorded {log}: ")))
                .unwrap_or_else(|| panic!("no 'recorded {log}' line: {stdout}"));
            assert!(
                recorded.contains(" records, ") && recorded.contains(" MB; lost "),
                "{recorded}"
            );
        }
    }
    // The moment its first child exists (the launcher is still starting):
    // exit 130 with its line and nothing of the run left. Before, iceoryx2's
    // handler was not yet installed and SIGINT killed the launcher outright.
    let run = run_name("int-start");
    let out = scratch("int-start").display().to_string();
    let child = spawn_slosh_run(&[&sec43(), "--run", &run, "--out", &out]);
    let t0 = std::time::Instant::now();
    while children_of(child.id()).is_empty() {
        assert!(t0.elapsed() < Duration::from_secs(30), "no child started");
        std::thread::sleep(Duration::from_millis(1));
    }
    // SAFETY: plain kill(2) of our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let o = wait_output(child, Duration::from_secs(60), "slosh run, early Ctrl-C");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{err}");
    let last_err = err.lines().last().unwrap_or_default();
    assert!(last_err.starts_with("slosh: interrupted "), "{err}");
    assert!(shm_files(&run).is_empty(), "{:?}", shm_files(&run));
}

/// `slosh run --set`: every process reads the overridden scenario (the
/// container ends at the new goal, not at sec43's (10, 2)), the run
/// directory keeps it as scenario.toml and the JSON echoes the override.
#[test]
fn a_run_with_set_drives_the_overridden_scenario() {
    let _serial = serial();
    let run = run_name("set");
    let out = scratch("set");
    let out_s = out.display().to_string();
    let r = slosh_run_json(
        &[
            &sec43(),
            "--mode",
            "lockstep",
            "--set",
            "goal={x = 0.5, y = 0.1}",
            "--set",
            "controller.law=lqr",
            "--run",
            &run,
            "--out",
            &out_s,
            "--json",
        ],
        Duration::from_secs(120),
    );
    // Without --controller the run takes the scenario's law.
    assert_eq!(r["controller"], "lqr");
    let (x, y) = (f(&r["x_final"][2]), f(&r["x_final"][3]));
    assert!(
        (x - 0.5).abs() < 1e-3 && (y - 0.1).abs() < 1e-3,
        "ended at ({x}, {y})"
    );
    assert_eq!(
        r["set"],
        serde_json::json!(["goal={ x = 0.5, y = 0.1 }", "controller.law=\"lqr\""])
    );
    let kept = Scenario::load(out.join("scenario.toml")).unwrap();
    assert_eq!((kept.goal.x, kept.goal.y), (0.5, 0.1));
    // A later run without --set in the same directory leaves no stale copy.
    let r = slosh_run_json(
        &[
            &sec43(),
            "--mode",
            "lockstep",
            "--duration",
            "0.5",
            "--run",
            &run,
            "--out",
            &out_s,
            "--json",
        ],
        Duration::from_secs(120),
    );
    assert_eq!(r["set"], serde_json::json!([]));
    assert_eq!(r["controller"], "tsmc");
    assert!(!out.join("scenario.toml").exists());
    let _ = std::fs::remove_dir_all(&out);
}
