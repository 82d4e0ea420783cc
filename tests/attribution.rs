//! Deadline-miss attribution, forced both ways on a running realtime stack
//! (docs/runtime.md, "Deadline misses: the stack's or the machine's"):
//! a stage that stops (SIGSTOP of the safety filter, the last stage, for
//! 5 ms) makes misses the canary did not share: the stack's; a thread of
//! higher priority than the chain taking the chain's core delays the
//! canary as much as the chain: the machine's.
//!
//! A takeover that falls while the plant sleeps delays the plant too, so it
//! re-phases over the lost periods and nothing misses. To hit the chain at
//! work the takeover is bursts with short gaps: in a gap the late plant
//! publishes and the chain starts its period, and the next burst takes the
//! core back before the chain is through. Gaps of several lengths, so a
//! quicker machine's chain is caught too (one unbroken 5 ms takeover, ten
//! times, gave 6-8 machine misses here and none on CI's machine).

use std::process::Child;
use std::time::{Duration, Instant};

use slosh_integration::*;

/// Stops per run; a 5 ms stop of the last stage leaves at least 3 of the
/// 4-5 periods it spans without their Actuation.
const STOPS: u64 = 3;
const MIN_PER_STOP: u64 = 3;
/// Core takeovers per run.
const TAKEOVERS: u64 = 10;
/// Each takeover: bursts of spinning, with gaps in which the chain starts.
const BURST: Duration = Duration::from_millis(2);
const GAPS_US: [u64; 4] = [5, 20, 50, 100];
/// Misses of the other kind this VM produces by itself in a 7 s run (it
/// stalls for 10-250 ms now and then; measured 0-4 stack misses per run
/// in bench/scripts/swap_kill.py).
const NOISE_MISSES: u64 = 4;

fn start(tag: &str) -> (Child, u32) {
    let run = run_name(tag);
    let out = scratch(tag).display().to_string();
    let sec43 = scenario("sec43").display().to_string();
    let child = spawn_slosh_run(&[
        &sec43,
        "--duration",
        "7",
        "--run",
        &run,
        "--out",
        &out,
        "--no-probe",
        "--json",
    ]);
    let safety = child_named(child.id(), "slosh-safety", Duration::from_secs(60));
    // Planning, READY, placement and START take about a second here.
    std::thread::sleep(Duration::from_millis(2500));
    (child, safety)
}

/// (stack misses, machine misses, plant's re-phased periods).
fn misses(child: Child) -> (u64, u64, u64) {
    let o = wait_output(child, Duration::from_secs(120), "slosh run");
    let r = finished(&o, &[]).expect("run JSON");
    let n = |k: &str| r[k].as_u64().unwrap();
    let m = (
        n("misses_stack"),
        n("misses_machine"),
        n("plant_rephased_periods"),
    );
    eprintln!("misses: stack {} machine {}, rephased {}", m.0, m.1, m.2);
    m
}

/// Runs of the stop test at most: a run in which the plant itself re-phased
/// (the VM stalled the whole machine, 8 machine misses and 10 re-phased
/// periods seen once) cannot tell the classifier's error from the
/// machine's, and is run again.
const STOP_RUNS: usize = 3;

#[test]
fn a_stopped_stage_is_the_stacks_miss() {
    let _serial = serial();
    let mut seen = Vec::new();
    for _ in 0..STOP_RUNS {
        let (child, safety) = start("attr-stop");
        for _ in 0..STOPS {
            // SAFETY: plain signals to a child process of this test's run.
            assert_eq!(
                unsafe { libc::kill(safety as i32, libc::SIGSTOP) },
                0,
                "SIGSTOP"
            );
            std::thread::sleep(Duration::from_millis(5));
            // SAFETY: as above.
            assert_eq!(
                unsafe { libc::kill(safety as i32, libc::SIGCONT) },
                0,
                "SIGCONT"
            );
            std::thread::sleep(Duration::from_millis(500));
        }
        let (stack, machine, rephased) = misses(child);
        assert!(
            stack >= STOPS * MIN_PER_STOP,
            "a 5 ms stop of the safety filter, {STOPS} times: {stack} stack misses"
        );
        if machine > NOISE_MISSES && rephased > 0 {
            seen.push((machine, rephased));
            continue;
        }
        // A classifier that calls every miss the machine's fails here; one
        // that calls every miss the stack's fails the takeover test below.
        assert!(
            machine <= NOISE_MISSES,
            "{machine} machine misses while only a stage stopped"
        );
        return;
    }
    panic!("the machine stalled in every run: (machine misses, re-phased periods) {seen:?}");
}

#[test]
fn a_core_taken_by_a_higher_priority_thread_is_the_machines_miss() {
    let _serial = serial();
    let (child, _safety) = start("attr-hog");
    for _ in 0..TAKEOVERS {
        let hog = std::thread::spawn(|| {
            // The chain's core (default placement) at a priority above the
            // chain's (50): nothing of the stack and not the canary runs.
            // SAFETY: cpu_set_t is plain data; the calls only place this thread.
            let placed = unsafe {
                let mut set: libc::cpu_set_t = core::mem::zeroed();
                libc::CPU_SET(1, &mut set);
                let p = libc::sched_param { sched_priority: 99 };
                libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set) == 0
                    && libc::sched_setscheduler(0, libc::SCHED_FIFO, &p) == 0
            };
            let spin = || {
                let t0 = Instant::now();
                while t0.elapsed() < BURST {
                    core::hint::spin_loop();
                }
            };
            spin();
            for gap in GAPS_US {
                // The hog sleeps: the late plant publishes, the chain starts.
                std::thread::sleep(Duration::from_micros(gap));
                spin();
            }
            placed
        });
        let placed = hog.join().unwrap();
        if !placed {
            let _ = misses(child);
            panic!("could not take CPU 1 at SCHED_FIFO 99: this test needs root (CI runs as root)");
        }
        std::thread::sleep(Duration::from_millis(300));
    }
    let (stack, machine, rephased) = misses(child);
    assert!(
        machine >= 1 && rephased >= TAKEOVERS * 3,
        "the chain's core taken {TAKEOVERS} times ({} bursts of {BURST:?}): \
         {machine} machine misses, {rephased} re-phased periods",
        GAPS_US.len() + 1
    );
    assert!(
        stack <= NOISE_MISSES,
        "{stack} stack misses while the machine took the core"
    );
}
