//! slosh-verdict: what a finished `slosh run`, `slosh sim`, `slosh plan`
//! or `slosh replay` broke: the limits a result is judged by (exit code 3
//! and `"violations"` in the JSON), defined once.
#![warn(missing_docs)]

use serde::Serialize;
use slosh_scenario::Scenario;

/// One broken limit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Violation {
    /// `eta`, `final_error`, `phase_error`, `safe_stop`, `bridge_fault`, `deadline_misses`,
    /// `plan`, `replan`, `swap_refused`, `replay_differs` or
    /// `recording_incomplete`.
    pub kind: &'static str,
    /// One line for people.
    pub text: String,
}

/// What the limits are checked on.
#[derive(Debug, Clone, Copy)]
pub struct RunEnd {
    /// Peak sloshing height (m).
    pub max_eta: f64,
    /// Final container position error (m); None when the run stopped
    /// before the end of the move (`--duration`, Ctrl-C).
    pub final_error: Option<f64>,
    /// Cycle at which the plant latched its safe stop.
    pub safe_stop_from: Option<u64>,
    /// Stack-attributed deadline misses (realtime runs only).
    pub misses_stack: Option<u64>,
}

/// The limits of `s` that `o` broke, in a fixed order.
pub fn violations(s: &Scenario, o: &RunEnd) -> Vec<Violation> {
    let mut v = Vec::new();
    // NaN (a diverged run) breaks every limit it is compared with.
    if o.max_eta.is_nan() || o.max_eta > s.limits.eta_max {
        v.push(Violation {
            kind: "eta",
            text: format!(
                "peak sloshing {:.2} mm > limits.eta_max {:.2} mm",
                o.max_eta * 1e3,
                s.limits.eta_max * 1e3
            ),
        });
    }
    if let Some(e) = o
        .final_error
        .filter(|e| e.is_nan() || *e > s.loop_.goal_tolerance_m)
    {
        v.push(Violation {
            kind: "final_error",
            text: format!(
                "final error {:.1} mm > loop.goal_tolerance_m {:.1} mm",
                e * 1e3,
                s.loop_.goal_tolerance_m * 1e3
            ),
        });
    }
    if let Some(k) = o.safe_stop_from {
        v.push(Violation {
            kind: "safe_stop",
            text: format!("the plant latched its safe stop at cycle {k}"),
        });
    }
    if let Some(n) = o.misses_stack.filter(|&n| n > s.loop_.max_stack_misses) {
        v.push(Violation {
            kind: "deadline_misses",
            text: format!(
                "{n} stack-attributed deadline misses > loop.max_stack_misses {}",
                s.loop_.max_stack_misses
            ),
        });
    }
    v
}

/// The servo bridge latched a fault (a drive fault with its code, lost
/// process data, a soft limit, the following error): the move did not
/// finish as planned, whatever the error at the end.
pub fn bridge_fault(f: &slosh_bridge::Fault) -> Violation {
    let what = match f.kind {
        slosh_bridge::FaultKind::Drive => format!("a drive fault (error code {:#06x})", f.code),
        slosh_bridge::FaultKind::ProcessData => "lost process data".to_string(),
        slosh_bridge::FaultKind::TravelLimit => "the container at a soft travel limit".to_string(),
        slosh_bridge::FaultKind::Following => "the following error over its limit".to_string(),
    };
    Violation {
        kind: "bridge_fault",
        text: format!("the servo bridge latched {what} at cycle {}", f.cycle),
    }
}

/// How the flight recorder of a run that asked for a log ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecorderEnd {
    /// The cycle it exited at during the run (a full disk, a kill).
    pub stopped_at: Option<u64>,
    /// Its exit code at the end (None: a signal, or never reaped).
    pub exit_code: Option<i32>,
    /// Samples the stages published that the log does not hold.
    pub lost: u64,
}

/// The log does not hold the whole run: the recorder stopped early, did
/// not end cleanly, or lost samples. A recording the user asked for is
/// part of the result, so this is exit 3, not only an alarm.
pub fn recording_incomplete(r: &RecorderEnd) -> Option<Violation> {
    let text = match (r.stopped_at, r.exit_code) {
        (Some(k), _) => format!("the flight recorder stopped at cycle {k}: the log ends there"),
        (None, Some(0)) if r.lost == 0 => return None,
        (None, Some(0)) => format!("the flight recorder lost {} samples", r.lost),
        (None, Some(c)) => {
            format!("the flight recorder exited with code {c}: the log's tail may be lost")
        }
        (None, None) => {
            "the flight recorder was killed at the end: the log's tail may be lost".into()
        }
    };
    Some(Violation {
        kind: "recording_incomplete",
        text,
    })
}

/// The plan broke a limit and the scenario does not accept that
/// (`planner.allow_infeasible`); `slosh sim` and `slosh plan` go on and say so.
pub fn plan_violation(s: &Scenario, p: &slosh_plan::Plan) -> Option<Violation> {
    (!p.feasible && !s.planner.allow_infeasible).then(|| Violation {
        kind: "plan",
        text: format!("plan infeasible: {}", p.infeasible_because.join("; ")),
    })
}

/// A run of a scenario's moves: each phase's plan as [`plan_violation`]
/// judges one, and each phase but the last (the final error judges that)
/// ending further from its goal than loop.goal_tolerance_m.
pub fn phase_violations(
    s: &Scenario,
    phases: &[slosh_plan::moves::Phase],
    ends: &[slosh_control::sim::PhaseError],
) -> Vec<Violation> {
    let mut v: Vec<Violation> = phases
        .iter()
        .enumerate()
        .filter_map(|(i, p)| {
            plan_violation(s, &p.plan).map(|x| Violation {
                text: format!("phase {}: {}", i + 1, x.text),
                ..x
            })
        })
        .collect();
    let judged = ends.len().min(phases.len());
    v.extend(phase_end_violations(s, &ends[..judged], judged));
    v
}

/// Each of the first `reached` phases of a run of moves, but never the
/// last (the final error judges that), ending further from its goal than
/// loop.goal_tolerance_m.
pub fn phase_end_violations(
    s: &Scenario,
    ends: &[slosh_control::sim::PhaseError],
    reached: usize,
) -> Vec<Violation> {
    let mut v = Vec::new();
    let judged = reached.min(ends.len().saturating_sub(1));
    for (i, e) in ends[..judged].iter().enumerate() {
        if e.error.is_nan() || e.error > s.loop_.goal_tolerance_m {
            v.push(Violation {
                kind: "phase_error",
                text: format!(
                    "phase {} ends {:.1} mm from its goal ({}, {}) at {:.3} s > loop.goal_tolerance_m {:.1} mm",
                    i + 1,
                    e.error * 1e3,
                    e.goal[0],
                    e.goal[1],
                    e.t_eval,
                    s.loop_.goal_tolerance_m * 1e3
                ),
            });
        }
    }
    v
}

/// Each replan request that was not taken (the old plan went on).
pub fn replan_violations(outcomes: &[slosh_plan::replan::ReplanOutcome]) -> Vec<Violation> {
    outcomes
        .iter()
        .filter(|o| !o.accepted)
        .map(|o| replan_refused(o.goal, o.requested_at, &o.reason))
        .collect()
}

/// A replan request the planner did not take.
pub fn replan_refused(goal: [f64; 2], requested_at: f64, reason: &str) -> Violation {
    Violation {
        kind: "replan",
        text: format!(
            "replan to ({}, {}) at {requested_at:.3} s refused: {reason}",
            goal[0], goal[1]
        ),
    }
}

/// `verdict: PASS` or `verdict: LIMITS BROKEN: <reasons>`.
pub fn verdict_line(v: &[Violation]) -> String {
    if v.is_empty() {
        return "verdict: PASS".into();
    }
    format!("verdict: LIMITS BROKEN: {}", reasons(v))
}

/// The violations' texts on one line.
pub fn reasons(v: &[Violation]) -> String {
    let texts: Vec<&str> = v.iter().map(|x| x.text.as_str()).collect();
    texts.join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario() -> Scenario {
        Scenario::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../deploy/scenarios/sec43.toml"
        ))
        .unwrap()
    }

    #[test]
    fn a_phase_ending_off_its_goal_or_planned_over_a_limit_is_named() {
        let mut s = Scenario::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../deploy/scenarios/sec42.toml"
        ))
        .unwrap();
        let ph = slosh_plan::moves::plan_phases(&s).unwrap();
        let end = |error: f64| slosh_control::sim::PhaseError {
            goal: [0.8, 0.0],
            t_end: 1.0,
            t_eval: 1.5,
            error,
            max_eta: 0.0,
            residual_eta: 0.0,
        };
        // The last phase is the final error's to judge.
        assert!(phase_violations(&s, &ph, &[end(1e-3), end(1.0)]).is_empty());
        for bad in [0.03, f64::NAN] {
            let v = phase_violations(&s, &ph, &[end(bad), end(0.0)]);
            let kinds: Vec<_> = v.iter().map(|x| x.kind).collect();
            assert_eq!(kinds, ["phase_error"]);
            assert!(v[0].text.starts_with("phase 1 ends "), "{}", v[0].text);
            // A run stopped before phase 1 ended does not judge it.
            assert!(phase_end_violations(&s, &[end(bad), end(0.0)], 0).is_empty());
            assert_eq!(phase_end_violations(&s, &[end(bad), end(0.0)], 1), v);
        }
        // Both moves planned over a lower eta_max: each phase's plan is named.
        s.limits.eta_max = 0.03;
        let ph = slosh_plan::moves::plan_phases(&s).unwrap();
        let v = phase_violations(&s, &ph, &[]);
        let texts: Vec<_> = v.iter().map(|x| (x.kind, &x.text[..8])).collect();
        assert_eq!(texts, [("plan", "phase 1:"), ("plan", "phase 2:")]);
    }

    #[test]
    fn each_limit_is_named_and_a_clean_result_passes() {
        let s = scenario();
        let ok = RunEnd {
            max_eta: 0.5 * s.limits.eta_max,
            final_error: Some(1e-5),
            safe_stop_from: None,
            misses_stack: Some(0),
        };
        assert!(violations(&s, &ok).is_empty());
        assert_eq!(verdict_line(&[]), "verdict: PASS");
        let bad = RunEnd {
            max_eta: 2.0 * s.limits.eta_max,
            final_error: Some(f64::NAN),
            safe_stop_from: Some(1234),
            misses_stack: Some(s.loop_.max_stack_misses + 1),
        };
        let v = violations(&s, &bad);
        let kinds: Vec<_> = v.iter().map(|x| x.kind).collect();
        assert_eq!(
            kinds,
            ["eta", "final_error", "safe_stop", "deadline_misses"]
        );
        let line = reasons(&v);
        assert!(
            !line.contains('\n') && line.contains("cycle 1234"),
            "{line}"
        );
    }

    #[test]
    fn a_recording_is_incomplete_when_the_recorder_stopped_was_killed_or_lost_samples() {
        let end = |stopped_at, exit_code, lost| RecorderEnd {
            stopped_at,
            exit_code,
            lost,
        };
        assert_eq!(recording_incomplete(&end(None, Some(0), 0)), None);
        for (e, says) in [
            (end(Some(1699), Some(1), 0), "stopped at cycle 1699"),
            (end(None, Some(0), 7), "lost 7 samples"),
            (end(None, Some(1), 0), "exited with code 1"),
            (end(None, None, 0), "killed at the end"),
        ] {
            let v = recording_incomplete(&e).expect("a violation");
            assert_eq!(v.kind, "recording_incomplete");
            assert!(v.text.contains(says), "{}", v.text);
        }
    }
}
