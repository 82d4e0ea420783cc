//! Lockstep runs equal the in-process loop cycle for cycle, with swaps,
//! losses and the filter.

use super::*;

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
