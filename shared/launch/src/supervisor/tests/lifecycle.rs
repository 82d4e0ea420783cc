//! The start-up, the CPU budget and what each child's exit means.

use super::*;

#[test]
fn start_up_places_every_process_once_all_are_ready_then_proceeds() {
    let mut s = Supervisor::new(Law::Tsmc, policy(SilencePolicy::Restart));
    let scheduled = s.reserve(Law::Lqr);
    let all: Vec<(ProcessKind, u32)> = CHAIN
        .into_iter()
        .chain([
            (ProcessKind::Recorder, 0),
            (ProcessKind::Controller, scheduled),
        ])
        .collect();
    for (kind, id) in &all {
        s.expect(0, *kind, *id);
    }
    // READY in any order; nothing is placed while one is missing.
    for (kind, id) in all[1..].iter().rev() {
        assert_eq!(s.step(MS, ready(*kind, *id, 0)), [], "{kind:?} {id}");
    }
    // A heartbeat before the last READY changes nothing.
    assert_eq!(s.step(MS, Event::Tick), []);
    let a = s.step(2 * MS, ready(ProcessKind::Planner, 0, 0));
    let places: Vec<_> = a.iter().filter_map(place_of).collect();
    assert_eq!(
        places,
        [
            (ProcessKind::Plant, 0, Role::Chain),
            (ProcessKind::Eso, 0, Role::Chain),
            (ProcessKind::Controller, 1, Role::Chain),
            (ProcessKind::Safety, 0, Role::Chain),
            // Shadows beside the chain until its switch; planner and
            // recorder stay where they were started.
            (ProcessKind::Controller, scheduled, Role::Beside),
        ]
    );
    assert_eq!(a.last(), Some(&Action::Proceed));
    assert_eq!(a.len(), places.len() + 1);
    // Past the start-up a READY is a swap's or a restart's, not the run's.
    assert_eq!(s.step(3 * MS, ready(ProcessKind::Plant, 0, 0)), []);
}

#[test]
fn a_process_that_exits_during_start_up_fails_it_by_name() {
    for (kind, code) in [
        (ProcessKind::Planner, Some(3)),
        (ProcessKind::Controller, Some(2)),
        (ProcessKind::Safety, None),
    ] {
        let mut s = Supervisor::new(Law::Tsmc, policy(SilencePolicy::Restart));
        for (k, id) in CHAIN {
            s.expect(0, k, id);
        }
        s.step(MS, ready(ProcessKind::Plant, 0, 0));
        let id = u32::from(kind == ProcessKind::Controller);
        let a = s.step(
            2 * MS,
            Event::Exited {
                kind,
                id,
                code,
                cycle: 0,
            },
        );
        let f = Failure::StartupExit { kind, id, code };
        assert_eq!(a, [Action::Fail(f.clone())]);
        let text = f.to_string();
        assert!(text.starts_with(kind.name()), "{text}");
        assert!(text.contains(&how(code)), "{text}");
    }
}

#[test]
fn start_up_times_out_naming_who_is_not_ready() {
    let mut s = Supervisor::new(Law::Tsmc, policy(SilencePolicy::Restart));
    for (k, id) in CHAIN {
        s.expect(0, k, id);
    }
    for (k, id) in CHAIN.into_iter().filter(|c| c.0 != ProcessKind::Safety) {
        s.step(MS, ready(k, id, 0));
    }
    assert_eq!(s.step(300_000 * MS, Event::Tick), []);
    let a = s.step(300_001 * MS, Event::Tick);
    assert_eq!(
        a,
        [Action::Fail(Failure::NotReady {
            missing: vec![ProcessKind::Safety],
            after_s: 300
        })]
    );
    assert_eq!(
        Failure::NotReady {
            missing: vec![ProcessKind::Safety, ProcessKind::Eso],
            after_s: 300
        }
        .to_string(),
        "not ready after 300 s: safety, eso"
    );
}

#[test]
fn a_law_too_slow_for_the_period_is_refused_when_it_is_ready() {
    let mut s = sup(SilencePolicy::Restart);
    s.step(0, req(Law::Lmpc, 4));
    // 950 µs of a 1 ms period: over the 90 % a law may take at all.
    let a = s.step(MS, ready(ProcessKind::Controller, 2, 950_000));
    assert!(
        matches!(&a[0], Action::Alarm { text, .. } if text.contains("950 µs exceeds 900 µs")),
        "{a:?}"
    );
    assert_eq!(
        a[1..3],
        [Action::AnnounceRefusal { id: 2 }, Action::Retire { id: 2 }]
    );
    assert!(
        !a.iter().any(|x| matches!(x, Action::Shadow { .. })),
        "{a:?}"
    );
    assert_eq!((s.active(), s.swapping()), (1, None));
    // Its exit after the retirement is expected.
    let exit = Event::Exited {
        kind: ProcessKind::Controller,
        id: 2,
        code: Some(0),
        cycle: 9,
    };
    assert_eq!(s.step(2 * MS, exit), []);
}

#[test]
fn an_active_law_that_does_not_fit_the_chain_budget_runs_beside_it() {
    for (own, plant, role) in [
        (300_000, 50_000, Role::Chain),
        (400_000, 50_000, Role::Beside),
        // A heartbeat raised the plant's compute since its READY.
        (300_000, 250_000, Role::Beside),
    ] {
        let mut s = sup(SilencePolicy::Restart);
        s.step(
            0,
            Event::Compute {
                kind: ProcessKind::Plant,
                id: 0,
                compute_p99_ns: plant,
            },
        );
        s.step(0, req(Law::Lmpc, 4));
        assert_eq!(
            s.step(MS, ready(ProcessKind::Controller, 2, own)),
            [Action::Shadow { id: 2 }]
        );
        let a = s.step(
            2 * MS,
            Event::Switched {
                from: 1,
                to: 2,
                cycle: 100,
            },
        );
        assert_eq!(place_of(&a[0]), Some((ProcessKind::Controller, 2, role)));
        let Action::Place { why, .. } = &a[0] else {
            unreachable!()
        };
        // The budget is half of the period: 500 µs.
        let others = (plant + 100_000) / 1000;
        let want = format!("{others} + {} µs", own / 1000);
        assert!(why.contains(&want) && why.contains("500 µs"), "{why}");
    }
}

#[test]
fn every_child_exit_has_its_policy() {
    let exit = |kind, id, code| Event::Exited {
        kind,
        id,
        code,
        cycle: 700,
    };
    let texts = |a: &[Action]| -> Vec<String> {
        a.iter()
            .filter_map(|x| match x {
                Action::Alarm { text, .. } => Some(text.clone()),
                _ => None,
            })
            .collect()
    };
    let mut s = sup(SilencePolicy::Restart);
    // The planner is started again for late joiners.
    let a = s.step(0, exit(ProcessKind::Planner, 0, Some(1)));
    assert_eq!(
        a[0],
        Action::Faulted {
            kind: ProcessKind::Planner,
            id: 0
        }
    );
    assert_eq!(a.last(), Some(&Action::SpawnPlanner));
    assert!(
        texts(&a)[0].starts_with("planner exited (exit code 1)"),
        "{a:?}"
    );
    // The safety filter's loss is the plant's to handle (its safe stop).
    let a = s.step(0, exit(ProcessKind::Safety, 0, None));
    assert_eq!(
        a[0],
        Action::Faulted {
            kind: ProcessKind::Safety,
            id: 0
        }
    );
    assert_eq!(
        texts(&a),
        ["safety filter exited (killed): the plant runs its safe stop"]
    );
    assert_eq!(a.len(), 2);
    // The recorder's log ends; the run goes on.
    let a = s.step(0, exit(ProcessKind::Recorder, 0, Some(1)));
    assert_eq!(
        a[0],
        Action::Faulted {
            kind: ProcessKind::Recorder,
            id: 0
        }
    );
    assert!(texts(&a)[0].starts_with("recorder exited"), "{a:?}");
    assert_eq!(a.len(), 2);
    // The observer is restarted.
    let a = s.step(0, exit(ProcessKind::Eso, 0, Some(1)));
    assert_eq!(
        a[0],
        Action::Faulted {
            kind: ProcessKind::Eso,
            id: 0
        }
    );
    assert_eq!(a.last(), Some(&Action::SpawnObserver));
    // The active controller is replaced.
    let a = s.step(0, exit(ProcessKind::Controller, 1, None));
    assert_eq!(
        a[0],
        Action::Faulted {
            kind: ProcessKind::Controller,
            id: 1
        }
    );
    assert!(
        a.iter().any(|x| matches!(x, Action::Spawn { id: 2, .. })),
        "{a:?}"
    );
    // The plant ends the run: done, or failed.
    assert_eq!(
        s.step(0, exit(ProcessKind::Plant, 0, Some(0))),
        [Action::Finish]
    );
    assert_eq!(
        s.step(0, exit(ProcessKind::Plant, 0, Some(1))),
        [Action::Fail(Failure::PlantStopped { code: Some(1) })]
    );
}
