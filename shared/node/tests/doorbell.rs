//! The loops' wait over the futex doorbells (slosh_wire::doorbell): a ring
//! ends the wait and names its source, a ring before the wait is not lost,
//! and with no ring the wait ends on its deadline.

use std::time::{Duration, Instant};

use slosh_node::clock::now_ns;
use slosh_node::wait::Wait;
use slosh_wire::*;

#[test]
fn a_ring_ends_the_wait_names_its_source_and_is_not_lost_when_early() {
    let r = RunName::new(&format!("w{}-bell", std::process::id())).unwrap();
    {
        let a = Stack::join(&r, "a").unwrap();
        let b = Stack::join(&r, "b").unwrap();
        let meas = b.subscriber::<Measurement>().unwrap();
        let est = b.subscriber::<Estimate>().unwrap();
        let mut wait = Wait::new().unwrap();
        let on_meas = wait.on(&meas).unwrap();
        let on_est = wait.on(&est).unwrap();

        // Nothing rang: the wait ends on its deadline, not before.
        let at = now_ns() + 20_000_000;
        let woke = wait.until(Some(at)).unwrap();
        assert!(woke.timed_out(), "woke with no ring");
        assert!(now_ns() >= at, "ended before its deadline");

        // A ring from another thread while the wait sleeps.
        let t0 = Instant::now();
        let (done, until_done) = std::sync::mpsc::channel::<()>();
        let r2 = r.clone();
        let ringer = std::thread::spawn(move || {
            // Its own node: a stack's ports stay on the thread that made them.
            let c = Stack::join(&r2, "c").unwrap();
            let p = c.publisher::<Estimate>().unwrap();
            p.warm();
            std::thread::sleep(Duration::from_millis(30));
            p.send(Estimate {
                seq: 5,
                ..Default::default()
            })
            .unwrap();
            let _ = until_done.recv();
        });
        let woke = wait.until(Some(now_ns() + 5_000_000_000)).unwrap();
        let slept = t0.elapsed();
        assert!(woke.has(on_est), "the estimate's ring was not seen");
        assert!(!woke.has(on_meas), "the measurement never rang");
        assert!(slept >= Duration::from_millis(20), "woke early: {slept:?}");
        assert!(
            slept < Duration::from_secs(2),
            "the ring was lost: {slept:?}"
        );
        est.clear_events();
        assert_eq!(est.next().map(|e| e.seq), Some(5));
        done.send(()).unwrap();
        ringer.join().unwrap();

        // A ring before the wait: the wait returns at once.
        let p_meas = a.publisher::<Measurement>().unwrap();
        p_meas.warm();
        p_meas
            .send(Measurement {
                seq: 9,
                ..Default::default()
            })
            .unwrap();
        let t0 = Instant::now();
        let woke = wait.until(Some(now_ns() + 5_000_000_000)).unwrap();
        assert!(woke.has(on_meas) && !woke.has(on_est));
        assert!(
            t0.elapsed() < Duration::from_secs(2),
            "an early ring was lost"
        );
        meas.clear_events();
        assert_eq!(meas.next().map(|m| m.seq), Some(9));

        // Taken: the next wait sleeps until its deadline again.
        let woke = wait.until(Some(now_ns() + 10_000_000)).unwrap();
        assert!(woke.timed_out(), "a taken ring woke the wait again");
        drop((p_meas, a));
    }
    assert!(release_run(&r).unwrap(), "a node of the run is still alive");
}
