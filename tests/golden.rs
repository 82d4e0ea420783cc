//! Golden outputs: the planner, the in-process loop and the gated loop give
//! bit for bit what they gave when the files in tests/golden/ were recorded
//! (before the stage/runner redesign, commit d68e2d7). Lockstep and replay
//! are held equal to these loops by tests/stack and replay.rs, so a refactor
//! that keeps this test green changes no output anywhere.
//!
//! Each file holds the number of cycles, a 64-bit digest of every 100
//! cycles' values (`to_bits`, so −0.0 ≠ 0.0 and every NaN payload counts)
//! and the final state; a mismatch names the first block that differs.
//! A deliberate change of the numbers is recorded again with
//! `SLOSH_BLESS=1 cargo test --release -p slosh-integration --test golden`,
//! and the commit says why.

use std::fmt::Write as _;
use std::path::PathBuf;

use slosh_control::gated::{self, LoopEvent};
use slosh_control::{sim, CbfForm, Law};
use slosh_integration::{repo_root, scenario};
use slosh_model::Reference;
use slosh_plan::moves;
use slosh_plan::replan::{plan_retargets, Retarget};
use slosh_reference::{Schedule, Trajectory};
use slosh_scenario::Scenario;

/// Cycles per digest line.
const BLOCK: usize = 100;

/// FNV-1a over the bits of the values, one block at a time.
struct Digest {
    lines: String,
    hash: u64,
    n: usize,
}

impl Digest {
    fn new() -> Self {
        Self {
            lines: String::new(),
            hash: 0xcbf2_9ce4_8422_2325,
            n: 0,
        }
    }

    fn value(&mut self, v: f64) {
        for b in v.to_bits().to_le_bytes() {
            self.hash = (self.hash ^ b as u64).wrapping_mul(0x0100_0000_01b3);
        }
    }

    fn values(&mut self, vs: impl IntoIterator<Item = f64>) {
        for v in vs {
            self.value(v);
        }
    }

    /// One cycle's values are in: close a block every BLOCK cycles.
    fn cycle(&mut self) {
        self.n += 1;
        if self.n.is_multiple_of(BLOCK) {
            self.close();
        }
    }

    fn close(&mut self) {
        let _ = writeln!(self.lines, "{:>7} {:016x}", self.n, self.hash);
        self.hash = 0xcbf2_9ce4_8422_2325;
    }

    fn finish(mut self, last: &[f64]) -> String {
        if !self.n.is_multiple_of(BLOCK) {
            self.close();
        }
        let bits: Vec<String> = last
            .iter()
            .map(|v| format!("{:016x}", v.to_bits()))
            .collect();
        format!(
            "cycles {}\n{}final {}\n",
            self.n,
            self.lines,
            bits.join(" ")
        )
    }
}

fn load(name: &str) -> Scenario {
    Scenario::load(scenario(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

type Plans = Schedule<Box<Trajectory>>;

/// The schedule `slosh sim` runs: the scenario's moves one plan per phase,
/// else its one plan followed by the replans of `retargets`.
fn planned(s: &Scenario, name: &str, retargets: &[Retarget]) -> Plans {
    if !s.moves.is_empty() {
        let phases = moves::plan_phases(s).unwrap_or_else(|e| panic!("{name} plans: {e}"));
        return moves::schedule(&phases).expect("moves schedule");
    }
    let plan = slosh_plan::plan_scenario(s).unwrap_or_else(|e| panic!("{name} plans: {e}"));
    let dt = 1.0 / s.loop_.rate_hz;
    let (replans, outcomes) = plan_retargets(s, &plan.trajectory, dt, retargets);
    assert_eq!(replans.len(), retargets.len(), "{name}: {outcomes:?}");
    let mut schedule = Schedule::new(plan.trajectory);
    for p in replans {
        schedule.offer(p.trajectory, 0.0).expect("replan scheduled");
    }
    schedule
}

/// The plan sampled at every cycle of the run it drives.
fn plan_digest(name: &str) -> String {
    let s = load(name);
    let traj = planned(&s, name, &[]);
    let n = sim::run_steps(&s, traj.duration());
    let dt = 1.0 / s.loop_.rate_hz;
    let mut d = Digest::new();
    for k in 0..n {
        let r = traj.at(k as f64 * dt);
        d.values([r.t]);
        d.values(r.q.iter().chain(r.dq.iter()).chain(r.ddq.iter()).copied());
        d.cycle();
    }
    let end = traj.at(traj.duration());
    d.finish(end.q.as_slice())
}

/// Every cycle of `slosh sim`'s loop: state, estimate, inputs, CBF values.
fn sim_digest(
    name: &str,
    law: Option<Law>,
    cbf: Option<CbfForm>,
    retargets: &[Retarget],
) -> String {
    let s = load(name);
    let traj = planned(&s, name, retargets);
    let law = law.unwrap_or(s.controller.law);
    let res = sim::run(&s, &traj, law, cbf, s.disturbance.seed).expect("sim runs");
    let mut d = Digest::new();
    for r in &res.rows {
        d.values([r.t, r.h, r.eta]);
        d.values(r.x.iter().copied());
        d.values(r.est.q1.iter().chain(&r.est.q2).chain(&r.est.q3).copied());
        d.values(r.u_nom.iter().chain(r.u.iter()).copied());
        d.values([r.modified as u8 as f64, r.refused as u8 as f64]);
        d.cycle();
    }
    d.finish(res.x_final.as_slice())
}

/// Every applied input of the gated loop (`slosh sim --swap/--kill`).
fn gated_digest(name: &str, law: Law, events: &[LoopEvent]) -> String {
    let s = load(name);
    let traj = planned(&s, name, &[]);
    let res = gated::run(
        &s,
        &traj,
        law,
        Some(CbfForm::ClosedForm),
        s.disturbance.seed,
        events,
    )
    .expect("gated loop runs");
    let mut d = Digest::new();
    for u in &res.u {
        d.values(u.iter().copied());
        d.cycle();
    }
    let mut last: Vec<f64> = res.x_final.iter().copied().collect();
    last.push(res.fallback_cycles as f64);
    last.push(res.swaps.len() as f64);
    d.finish(&last)
}

fn golden_file(case: &str) -> PathBuf {
    repo_root().join("tests/golden").join(format!("{case}.txt"))
}

/// Compare with the recorded file (or record it under SLOSH_BLESS=1).
fn check(case: &str, got: String) {
    let path = golden_file(case);
    if std::env::var_os("SLOSH_BLESS").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &got).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (record it with SLOSH_BLESS=1, see tests/golden.rs)",
            path.display()
        )
    });
    if want == got {
        return;
    }
    let first = want
        .lines()
        .zip(got.lines())
        .find(|(a, b)| a != b)
        .map(|(a, b)| {
            format!("line `{a}` recorded, `{b}` now (a block line is: cycles so far, digest)")
        })
        .unwrap_or_else(|| "one output is longer".into());
    panic!("{case}: differs from {}: first at {first}", path.display());
}

#[test]
fn every_plan_is_what_it_was() {
    for name in [
        "sec41",
        "sec42",
        "sec42-h240",
        "sec42-out",
        "sec43",
        "sec44",
        "table41",
    ] {
        check(&format!("plan-{name}"), plan_digest(name));
    }
}

#[test]
fn every_law_on_sec43_is_what_it_was() {
    for law in [Law::Tsmc, Law::Smc, Law::Lqr, Law::Lmpc] {
        check(
            &format!("sim-sec43-{}", law.name()),
            sim_digest("sec43", Some(law), Some(CbfForm::ClosedForm), &[]),
        );
    }
    check(
        "sim-sec43-tsmc-qp",
        sim_digest("sec43", Some(Law::Tsmc), Some(CbfForm::Qp), &[]),
    );
    check(
        "sim-sec43-tsmc-nocbf",
        sim_digest("sec43", Some(Law::Tsmc), None, &[]),
    );
}

#[test]
fn every_scenario_under_its_own_law_is_what_it_was() {
    for name in ["sec41", "sec42", "sec44", "table41"] {
        check(
            &format!("sim-{name}"),
            sim_digest(name, None, Some(CbfForm::ClosedForm), &[]),
        );
    }
}

#[test]
fn a_replan_while_moving_is_what_it_was() {
    let retarget = Retarget {
        goal: [9.0, 4.0],
        obstacles: Vec::new(),
        at: 4.0,
    };
    check(
        "sim-sec43-retarget",
        sim_digest(
            "sec43",
            Some(Law::Tsmc),
            Some(CbfForm::ClosedForm),
            &[retarget],
        ),
    );
}

#[test]
fn swaps_and_kills_through_the_gate_are_what_they_were() {
    check(
        "gated-sec43-swaps",
        gated_digest(
            "sec43",
            Law::Tsmc,
            &[
                LoopEvent::Swap {
                    law: Law::Lqr,
                    at: 3.0,
                },
                LoopEvent::Swap {
                    law: Law::Lmpc,
                    at: 6.0,
                },
            ],
        ),
    );
    check(
        "gated-sec43-kill-silent",
        gated_digest(
            "sec43",
            Law::Lqr,
            &[
                LoopEvent::Silent {
                    at: 2.0,
                    cycles: 40,
                },
                LoopEvent::Kill { at: 5.0 },
            ],
        ),
    );
}
