//! The loop contract over real iceoryx2 shared memory, in one process
//! (several nodes): delivery and wake-up, the tag check, the single
//! Actuation publisher, history for late joiners, clean release.

use std::time::Duration;

use slosh_wire::*;

fn run(tag: &str) -> RunName {
    RunName::new(&format!("w{}-{tag}", std::process::id())).unwrap()
}

fn files_of(run: &RunName) -> Vec<String> {
    let p = run.prefix();
    let mut v = Vec::new();
    for d in ["/dev/shm", "/tmp/iceoryx2/services", "/tmp/iceoryx2/nodes"] {
        if let Ok(rd) = std::fs::read_dir(d) {
            v.extend(
                rd.flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| n.starts_with(&p)),
            );
        }
    }
    v
}

#[test]
fn run_names_are_validated() {
    assert!(RunName::new("sec43-1_a").is_ok());
    for bad in ["", "a/b", "a b", &"x".repeat(49)] {
        let e = RunName::new(bad).unwrap_err().to_string();
        assert!(e.starts_with("run name"), "{e}");
    }
    let s = RunName::sanitize("Sec 4.3 / demo", "123");
    assert_eq!(s.as_str(), "Sec-4-3---demo-123");
    assert_eq!(
        s.service(Topic::Actuation),
        "slosh/Sec-4-3---demo-123/actuation"
    );
}

#[test]
fn a_sample_is_delivered_and_wakes_the_listener() {
    let r = run("deliver");
    {
        let a = Stack::join(&r, "a").unwrap();
        let b = Stack::join(&r, "b").unwrap();
        let sub = b.subscriber::<Measurement>().unwrap();
        let publ = a.publisher::<Measurement>().unwrap();
        let m = Measurement {
            seq: 7,
            t: 0.007,
            q: [1.0, -2.0, 3.5, 4.25],
            u_applied: [0.1, -0.2],
            deadline_ns: 42,
            chain: Chain {
                m_pub: 99,
                ..Default::default()
            },
        };
        publ.send(m).unwrap();
        // iceoryx2's own wait, over the doorbell: the sample's notification
        // ends it (a lost ring would block the full 5 s and find nothing).
        let mut woke = 0;
        let t0 = std::time::Instant::now();
        sub.listener()
            .unwrap()
            .timed_wait(|_| woke += 1, Duration::from_secs(5))
            .unwrap();
        assert!(t0.elapsed() < Duration::from_secs(4), "the ring was lost");
        let woke = woke > 0;
        assert!(woke, "the listener was not notified");
        sub.clear_events();
        assert_eq!(sub.next(), Some(m));
        assert_eq!(sub.next(), None);
    }
    assert!(release_run(&r).unwrap());
    assert!(files_of(&r).is_empty(), "{:?}", files_of(&r));
}

#[test]
fn a_stack_with_another_tag_is_refused_with_both_tags_named() {
    let r = run("tag");
    {
        let a = Stack::join_with_tag(&r, "a", "aaaa").unwrap();
        let _p = a.publisher::<Estimate>().unwrap();
        let b = Stack::join_with_tag(&r, "b", "bbbb").unwrap();
        match b.subscriber::<Estimate>() {
            Err(WireError::TagMismatch {
                service,
                ours,
                theirs,
            }) => {
                assert_eq!(service, r.service(Topic::Estimate));
                assert_eq!((ours.as_str(), theirs.as_str()), ("bbbb", "aaaa"));
            }
            Err(e) => panic!("wrong error: {e}"),
            Ok(_) => panic!("a mismatched tag was accepted"),
        }
        // The same tag is accepted.
        let c = Stack::join_with_tag(&r, "c", "aaaa").unwrap();
        assert!(c.subscriber::<Estimate>().is_ok());
    }
    assert!(release_run(&r).unwrap());
}

#[test]
fn actuation_has_exactly_one_publisher() {
    let r = run("one");
    {
        let a = Stack::join(&r, "safety").unwrap();
        let _first = a.publisher::<Actuation>().unwrap();
        let b = Stack::join(&r, "rogue").unwrap();
        let e = b
            .publisher::<Actuation>()
            .err()
            .expect("second publisher refused");
        assert!(e.to_string().contains("cannot create publisher"), "{e}");
        // Commands may have several (active + shadow controllers).
        let _c1 = a.publisher::<Command>().unwrap();
        let _c2 = b.publisher::<Command>().unwrap();
    }
    assert!(release_run(&r).unwrap());
}

#[test]
fn a_late_subscriber_gets_the_trajectory_from_history() {
    let r = run("hist");
    {
        let a = Stack::join(&r, "planner").unwrap();
        let publ = a.publisher::<TrajectorySample>().unwrap();
        let mut traj = Trajectory::boxed_zeroed();
        traj.t_f = 3.25;
        publ.send_trajectory(1, 0, 0, &traj).unwrap();
        // Subscribes after the only send: the publisher hands over its
        // history when it next updates its connections.
        let b = Stack::join(&r, "late-controller").unwrap();
        let sub = b.subscriber_quiet::<TrajectorySample>().unwrap();
        assert!(sub.next_in_place().is_none());
        publ.update_connections();
        let s = sub.next_in_place().expect("history delivered");
        assert_eq!(s.payload().seq, 1);
        assert_eq!(s.payload().trajectory.t_f, 3.25);
        // Status keeps no history: a late subscriber sees nothing old.
        let st = a.publisher::<Status>().unwrap();
        st.send(Status::default()).unwrap();
        let late = b.subscriber::<Status>().unwrap();
        st.update_connections();
        assert_eq!(late.next(), None);
    }
    assert!(release_run(&r).unwrap());
}

#[test]
fn release_refuses_while_a_node_is_alive() {
    let r = run("alive");
    let a = Stack::join(&r, "a").unwrap();
    assert!(!release_run(&r).unwrap());
    drop(a);
    assert!(release_run(&r).unwrap());
    assert!(files_of(&r).is_empty(), "{:?}", files_of(&r));
}
