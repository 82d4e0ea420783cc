//! Stepping the supervisor through events: what it decides. Swaps,
//! silences and restarts here; the start-up, the budget and every child's
//! exit in [`lifecycle`].

use super::*;

mod lifecycle;

const MS: u64 = 1_000_000;

fn policy(on_silent: SilencePolicy) -> Policy {
    Policy {
        on_silent,
        grace_ns: 200 * MS,
        gains: None,
        max_attempts: 3,
        period_ns: MS,
        startup_ns: 300_000 * MS,
    }
}

/// The processes of a run without a recorder, in start order.
const CHAIN: [(ProcessKind, u32); 5] = [
    (ProcessKind::Planner, 0),
    (ProcessKind::Plant, 0),
    (ProcessKind::Eso, 0),
    (ProcessKind::Controller, 1),
    (ProcessKind::Safety, 0),
];

fn ready(kind: ProcessKind, id: u32, compute_p99_ns: u64) -> Event {
    Event::Ready {
        kind,
        id,
        compute_p99_ns,
    }
}

fn observer_ready() -> Event {
    ready(ProcessKind::Eso, 0, 0)
}

/// A supervisor past its start-up: every process ready, each stage with
/// 50 µs of compute.
fn sup(on_silent: SilencePolicy) -> Supervisor {
    let mut s = Supervisor::new(Law::Tsmc, policy(on_silent));
    for (kind, id) in CHAIN {
        s.expect(0, kind, id);
    }
    for (kind, id) in CHAIN {
        s.step(0, ready(kind, id, 50_000));
    }
    assert_eq!(s.step(0, Event::Tick), [], "past the start-up");
    s
}

/// (kind, id, role) of a `Place`.
fn place_of(a: &Action) -> Option<(ProcessKind, u32, Role)> {
    match a {
        Action::Place { kind, id, role, .. } => Some((*kind, *id, *role)),
        _ => None,
    }
}

fn placed(kind: ProcessKind, id: u32, role: Role) -> Action {
    Action::Place {
        kind,
        id,
        at: "ready",
        role,
        why: "restarted observer, warmed up: chain stage".into(),
    }
}

fn req(law: Law, seq: u64) -> Event {
    Event::Request {
        law,
        gains: None,
        origin: Origin::Cli(seq),
    }
}

#[test]
fn a_swap_spawns_shadows_then_promotes_and_retires() {
    let mut s = sup(SilencePolicy::Restart);
    let a = s.step(0, req(Law::Lmpc, 7));
    assert_eq!(
        a,
        [
            Action::Spawn {
                id: 2,
                law: Law::Lmpc,
                gains: None
            },
            Action::Reply { seq: 7, id: 2 }
        ]
    );
    // Nothing reaches the filter before the process is prepared.
    assert!(s.step(MS, Event::Tick).is_empty());
    let a = s.step(
        2 * MS,
        Event::Ready {
            kind: ProcessKind::Controller,
            id: 2,
            compute_p99_ns: 300_000,
        },
    );
    assert_eq!(a, [Action::Shadow { id: 2 }]);
    let a = s.step(
        3 * MS,
        Event::Switched {
            from: 1,
            to: 2,
            cycle: 4000,
        },
    );
    assert_eq!(
        place_of(&a[0]),
        Some((ProcessKind::Controller, 2, Role::Chain))
    );
    assert_eq!(a[1], Action::Retire { id: 1 });
    assert_eq!((s.active(), s.swapping()), (2, None));
    // The retired one's exit is expected: no policy.
    let a = s.step(
        4 * MS,
        Event::Exited {
            kind: ProcessKind::Controller,
            id: 1,
            code: Some(0),
            cycle: 4010,
        },
    );
    assert!(a.is_empty(), "{a:?}");
}

#[test]
fn a_refused_swap_retires_the_shadow_and_keeps_the_active() {
    let mut s = sup(SilencePolicy::Restart);
    s.step(0, req(Law::Smc, 1));
    s.step(
        MS,
        Event::Ready {
            kind: ProcessKind::Controller,
            id: 2,
            compute_p99_ns: 0,
        },
    );
    let a = s.step(2 * MS, Event::Refused { to: 2, cycle: 3100 });
    assert_eq!(a[0], Action::Retire { id: 2 });
    assert!(matches!(&a[1], Action::Alarm { cycle: 3100, text } if text.contains("refused")));
    assert_eq!((s.active(), s.swapping()), (1, None));
    assert!(s
        .step(
            3 * MS,
            Event::Exited {
                kind: ProcessKind::Controller,
                id: 2,
                code: Some(0),
                cycle: 3101
            }
        )
        .is_empty());
}

#[test]
fn a_crash_during_warm_up_aborts_and_a_lost_controller_is_retried() {
    let mut s = sup(SilencePolicy::Restart);
    // The active dies: restart.
    let a = s.step(
        0,
        Event::Exited {
            kind: ProcessKind::Controller,
            id: 1,
            code: None,
            cycle: 3000,
        },
    );
    assert_eq!(
        a[0],
        Action::Faulted {
            kind: ProcessKind::Controller,
            id: 1
        }
    );
    assert!(matches!(&a[1], Action::Alarm { text, .. } if text.contains("killed")));
    assert_eq!(
        a[2],
        Action::Spawn {
            id: 2,
            law: Law::Tsmc,
            gains: None
        }
    );
    s.step(
        MS,
        Event::Ready {
            kind: ProcessKind::Controller,
            id: 2,
            compute_p99_ns: 0,
        },
    );
    // The replacement crashes during its warm-up: abort, try again.
    let a = s.step(
        2 * MS,
        Event::Exited {
            kind: ProcessKind::Controller,
            id: 2,
            code: Some(101),
            cycle: 3050,
        },
    );
    assert_eq!(a[1], Action::AbortSwap { id: 2 });
    assert_eq!(
        a[3],
        Action::Spawn {
            id: 3,
            law: Law::Tsmc,
            gains: None
        }
    );
    s.step(
        3 * MS,
        Event::Ready {
            kind: ProcessKind::Controller,
            id: 3,
            compute_p99_ns: 0,
        },
    );
    let a = s.step(
        4 * MS,
        Event::Switched {
            from: 1,
            to: 3,
            cycle: 3200,
        },
    );
    assert_eq!(
        place_of(&a[0]),
        Some((ProcessKind::Controller, 3, Role::Chain))
    );
    assert_eq!(a[1..], [Action::Retire { id: 1 }]);
    assert_eq!(s.active(), 3);
}

#[test]
fn silent_controller_gets_its_grace_then_is_restarted_and_recovers() {
    let mut s = sup(SilencePolicy::Restart);
    assert!(s.step(0, Event::Silent { id: 1, cycle: 2505 }).is_empty());
    // Within the grace: nothing.
    assert!(s.step(150 * MS, Event::Tick).is_empty());
    let a = s.step(201 * MS, Event::Tick);
    assert_eq!(a.len(), 2, "{a:?}");
    assert_eq!(
        a[1],
        Action::Spawn {
            id: 2,
            law: Law::Tsmc,
            gains: None
        }
    );
    // The policy acts once, not every tick.
    assert!(s.step(400 * MS, Event::Tick).is_empty());
    s.step(
        410 * MS,
        Event::Ready {
            kind: ProcessKind::Controller,
            id: 2,
            compute_p99_ns: 0,
        },
    );
    let a = s.step(
        460 * MS,
        Event::Switched {
            from: 1,
            to: 2,
            cycle: 3000,
        },
    );
    assert_eq!(
        place_of(&a[0]),
        Some((ProcessKind::Controller, 2, Role::Chain))
    );
    assert_eq!(a[1], Action::Retire { id: 1 });
}

#[test]
fn a_hiccup_shorter_than_the_grace_does_nothing() {
    let mut s = sup(SilencePolicy::Restart);
    s.step(0, Event::Silent { id: 1, cycle: 10 });
    s.step(50 * MS, Event::Recovered { id: 1 });
    assert!(s.step(500 * MS, Event::Tick).is_empty());
}

#[test]
fn two_requests_at_once_run_one_after_the_other() {
    let mut s = sup(SilencePolicy::Restart);
    s.step(0, req(Law::Lmpc, 1));
    // The second waits: no spawn, no reply yet.
    assert!(s.step(0, req(Law::Smc, 2)).is_empty());
    s.step(
        MS,
        Event::Ready {
            kind: ProcessKind::Controller,
            id: 2,
            compute_p99_ns: 0,
        },
    );
    let a = s.step(
        2 * MS,
        Event::Switched {
            from: 1,
            to: 2,
            cycle: 3000,
        },
    );
    assert_eq!(
        place_of(&a[0]),
        Some((ProcessKind::Controller, 2, Role::Chain))
    );
    assert_eq!(
        a[1..],
        [
            Action::Retire { id: 1 },
            Action::Spawn {
                id: 3,
                law: Law::Smc,
                gains: None
            },
            Action::Reply { seq: 2, id: 3 }
        ]
    );
    s.step(
        3 * MS,
        Event::Ready {
            kind: ProcessKind::Controller,
            id: 3,
            compute_p99_ns: 0,
        },
    );
    let a = s.step(
        4 * MS,
        Event::Switched {
            from: 2,
            to: 3,
            cycle: 3100,
        },
    );
    assert_eq!(
        place_of(&a[0]),
        Some((ProcessKind::Controller, 3, Role::Chain))
    );
    assert_eq!(a[1..], [Action::Retire { id: 2 }]);
}

#[test]
fn policy_stop_and_swap_to() {
    let mut s = sup(SilencePolicy::Stop);
    let a = s.step(
        0,
        Event::Exited {
            kind: ProcessKind::Controller,
            id: 1,
            code: None,
            cycle: 5,
        },
    );
    assert_eq!(a[2..], [Action::Brake, Action::Retire { id: 1 }]);
    let mut s = sup(SilencePolicy::SwapTo("lqr".into()));
    s.step(0, Event::Silent { id: 1, cycle: 5 });
    let a = s.step(300 * MS, Event::Tick);
    assert_eq!(
        a[1],
        Action::Spawn {
            id: 2,
            law: Law::Lqr,
            gains: None
        }
    );
}

#[test]
fn replacement_attempts_are_bounded() {
    let mut s = sup(SilencePolicy::Restart);
    s.step(
        0,
        Event::Exited {
            kind: ProcessKind::Controller,
            id: 1,
            code: None,
            cycle: 1,
        },
    );
    for id in 2..=4 {
        let a = s.step(
            id as u64 * MS,
            Event::Exited {
                kind: ProcessKind::Controller,
                id,
                code: Some(1),
                cycle: 2,
            },
        );
        let spawned = a.iter().any(|x| matches!(x, Action::Spawn { .. }));
        assert_eq!(spawned, id < 4, "{id}: {a:?}");
    }
}

#[test]
fn a_lost_observer_is_restarted_and_the_starved_controller_is_not() {
    let mut s = sup(SilencePolicy::Restart);
    // The filter reports the controller silent before the launcher sees
    // the observer's exit: the silence becomes starvation.
    s.step(0, Event::Silent { id: 1, cycle: 2005 });
    let a = s.step(
        10 * MS,
        Event::Exited {
            kind: ProcessKind::Eso,
            id: 0,
            code: None,
            cycle: 2000,
        },
    );
    assert!(matches!(&a[1], Action::Alarm { text, .. } if text.contains("restarting")));
    assert_eq!(a[2], Action::SpawnObserver);
    // Far past the grace: still no controller restart.
    assert!(s.step(500 * MS, Event::Tick).is_empty());
    assert_eq!(
        s.step(510 * MS, observer_ready()),
        [placed(ProcessKind::Eso, 0, Role::Chain)]
    );
    // Estimates flow again; the controller answers again too.
    let a = s.step(520 * MS, Event::ObserverRecovered { cycle: 2500 });
    assert!(matches!(&a[..], [Action::Alarm { .. }]), "{a:?}");
    assert!(s.step(521 * MS, Event::Recovered { id: 1 }).is_empty());
    assert!(s.step(900 * MS, Event::Tick).is_empty());
    assert_eq!(s.active(), 1);
}

#[test]
fn a_controller_still_silent_once_the_observer_is_back_is_restarted() {
    let mut s = sup(SilencePolicy::Restart);
    s.step(
        0,
        Event::Exited {
            kind: ProcessKind::Eso,
            id: 0,
            code: None,
            cycle: 1,
        },
    );
    s.step(MS, Event::Silent { id: 1, cycle: 6 });
    s.step(300 * MS, Event::ObserverRecovered { cycle: 300 });
    // Its grace starts now, not at the silence report.
    assert!(s.step(400 * MS, Event::Tick).is_empty());
    let a = s.step(501 * MS, Event::Tick);
    assert!(
        a.iter().any(|x| matches!(x, Action::Spawn { id: 2, .. })),
        "{a:?}"
    );
}

#[test]
fn observer_restarts_are_bounded() {
    let mut s = sup(SilencePolicy::Restart);
    for i in 0..4u64 {
        let a = s.step(
            i * MS,
            Event::Exited {
                kind: ProcessKind::Eso,
                id: 0,
                code: None,
                cycle: i,
            },
        );
        assert_eq!(a.contains(&Action::SpawnObserver), i < 3, "{i}: {a:?}");
    }
}

#[test]
fn a_silent_observer_starves_the_controller_and_nothing_is_restarted() {
    // The observer stalls (alive, no estimates): the filter reports the
    // controller silent first in one order and second in the other.
    for controller_first in [true, false] {
        let mut s = sup(SilencePolicy::Restart);
        let silent = Event::Silent { id: 1, cycle: 2005 };
        let observer = Event::ObserverSilent { cycle: 2003 };
        let (a, b) = if controller_first {
            (silent, observer)
        } else {
            (observer, silent)
        };
        assert!(s.step(0, a).is_empty());
        assert!(s.step(MS, b).is_empty());
        // Far past the grace: nothing to restart, the observer is alive.
        assert!(s.step(900 * MS, Event::Tick).is_empty());
        // Estimates again, but the controller stays silent: its own grace
        // starts now and then it is restarted.
        assert!(s
            .step(1000 * MS, Event::ObserverRecovered { cycle: 3000 })
            .is_empty());
        assert!(s.step(1100 * MS, Event::Tick).is_empty());
        let a = s.step(1201 * MS, Event::Tick);
        assert!(
            a.iter().any(|x| matches!(x, Action::Spawn { id: 2, .. })),
            "controller first {controller_first}: {a:?}"
        );
    }
}
