//! The wake-up probe: the cost of one doorbell wake-up on the chain's
//! core, measured in the same run (just before START), for the latency
//! floor "four wake-ups plus the stages' compute time".
//!
//! Two threads, both pinned to the chain's core, each with its own node: A
//! stamps and notifies, B sleeps in the stages' wait, wakes, records now − stamp.
//! A pauses `gap` between pings so B really sleeps (as the stages do).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use iceoryx2::prelude::*;
use slosh_node::clock::{now_ns, set_affinity, set_fifo};
use slosh_node::stats::Latency;
use slosh_wire::RunName;

fn event(
    node: &Node<slosh_wire::Slosh>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<slosh_wire::Slosh>, String> {
    let n =
        ServiceName::new(name).map_err(|e| format!("probe name: {}", slosh_wire::explain(&e)))?;
    node.service_builder(&n)
        .event()
        .event_id_max_value(slosh_wire::services::EVENT_ID_MAX)
        .open_or_create()
        .map_err(|e| format!("probe event: {}", slosh_wire::explain(&e)))
}

/// Measure `n` one-way wake-ups; None if the probe could not run.
pub fn wake_probe(
    run: &RunName,
    cpu: Option<usize>,
    fifo: Option<i32>,
    n: usize,
    gap: Duration,
) -> Result<Latency, String> {
    let config = run.config().map_err(|e| e.to_string())?;
    let name = format!("slosh/{}/probe", run.as_str());
    let stamp = Arc::new(AtomicU64::new(0));
    let ready = Arc::new(AtomicU64::new(0));
    let (cfg_b, name_b, stamp_b, ready_b) =
        (config.clone(), name.clone(), stamp.clone(), ready.clone());
    let pin = move || {
        if let Some(c) = cpu {
            let _ = set_affinity(0, c);
        }
        if let Some(p) = fifo {
            let _ = set_fifo(0, p);
        }
    };
    let b = std::thread::spawn(move || -> Result<Latency, String> {
        pin();
        let node = NodeBuilder::new()
            .config(&cfg_b)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<slosh_wire::Slosh>()
            .map_err(|e| format!("probe node: {}", slosh_wire::explain(&e)))?;
        let ev = event(&node, &name_b)?;
        let listener = ev
            .listener_builder()
            .create()
            .map_err(|e| format!("probe listener: {}", slosh_wire::explain(&e)))?;
        let mut wait = slosh_node::wait::Wait::new().map_err(|e| format!("probe: {e}"))?;
        let g = wait
            .listener(&listener)
            .map_err(|e| format!("probe: {e}"))?;
        let mut lat = Latency::new();
        ready_b.store(1, Ordering::SeqCst);
        while lat.len() < n as u64 {
            match wait.within(Duration::from_secs(1)) {
                Ok(w) if w.has(g) => {
                    let woke = now_ns();
                    let _ = listener.try_wait(|_| {});
                    lat.record_span(stamp_b.load(Ordering::SeqCst), woke);
                }
                Ok(w) if w.stop => break,
                Ok(_) => {}
                Err(_) => break,
            }
            if ready_b.load(Ordering::SeqCst) == 2 {
                break;
            }
        }
        Ok(lat)
    });
    let a = std::thread::spawn(move || -> Result<(), String> {
        pin();
        let node = NodeBuilder::new()
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<slosh_wire::Slosh>()
            .map_err(|e| format!("probe node: {}", slosh_wire::explain(&e)))?;
        let ev = event(&node, &name)?;
        let notifier = ev
            .notifier_builder()
            .create()
            .map_err(|e| format!("probe notifier: {}", slosh_wire::explain(&e)))?;
        let t0 = std::time::Instant::now();
        while ready.load(Ordering::SeqCst) == 0 && t0.elapsed() < Duration::from_secs(2) {
            std::thread::sleep(Duration::from_millis(1));
        }
        for _ in 0..n {
            std::thread::sleep(gap);
            stamp.store(now_ns(), Ordering::SeqCst);
            let _ = notifier.notify();
        }
        std::thread::sleep(gap);
        ready.store(2, Ordering::SeqCst);
        let _ = notifier.notify();
        Ok(())
    });
    let ra = a.join().map_err(|_| "probe thread panicked".to_string());
    let lat = b
        .join()
        .map_err(|_| "probe thread panicked".to_string())??;
    ra??;
    Ok(lat)
}
