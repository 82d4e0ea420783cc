//! The EtherCAT bridge against the simulated R88D-KN04H-ECT on ethercrab's
//! in-process link: start-up, the power sequence, a move in counts, and the
//! faults it latches.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use slosh_bridge::ethercat::{cia402, Drive, EthercatBridge, EthercatConfig, Link, Setup};
use slosh_bridge::{Bridge, FaultKind};
use slosh_drive_sim::link::{Clock, InProcess};
use slosh_drive_sim::{od, DriveSim, Event, Identity, Inject, Mechanics, Power};
use slosh_model::params::ModelConfig;
use slosh_model::{Input, Params};

const DT: f64 = 1e-3;

/// The tests run one at a time: each drive answers within the exchange's
/// deadline only if it is not waiting behind eight others for a core.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static ONE: Mutex<()> = Mutex::new(());
    ONE.lock().unwrap_or_else(|e| e.into_inner())
}

/// The Section 4.2 container: R = 60 mm, filled to 160 mm.
fn params() -> Params {
    Params::from_config(&ModelConfig {
        radius: 0.06,
        fill_height: 0.16,
        zeta_override: None,
        ..ModelConfig::default()
    })
    .unwrap()
}

fn config(direction: i32) -> EthercatConfig {
    toml::from_str(&format!(
        r#"
        interface = "in-process"
        pulses_per_rev = 1048576
        travel_per_rev = 0.1
        direction = {direction}
        soft_limits = [-0.05, 0.85]
        lost_cycles = 5
        exchange_timeout_us = 5000
        "#
    ))
    .unwrap()
}

struct Rig {
    bridge: Bridge,
    sim: Arc<Mutex<DriveSim>>,
    clock: Clock,
}

fn rig(id: Identity, cfg: EthercatConfig, tweak: impl FnOnce(&mut DriveSim)) -> Rig {
    let mech = Mechanics {
        counts_per_m: cfg.pulses_per_rev / cfg.travel_per_rev,
        direction: cfg.direction as f64,
        ..Mechanics::default()
    };
    let mut sim = DriveSim::new(id, mech, params());
    tweak(&mut sim);
    let sim = Arc::new(Mutex::new(sim));
    let clock = Clock::start();
    rig_on(cfg, sim, clock)
}

/// A new main device (a new session) on the same simulated drive.
fn in_process(sim: &Arc<Mutex<DriveSim>>, clock: Clock) -> Link {
    let s = sim.clone();
    Link::InProcess(Box::new(move |tx, rx| {
        Box::new(InProcess::start(tx, rx, s, clock))
    }))
}

fn rig_on(cfg: EthercatConfig, sim: Arc<Mutex<DriveSim>>, clock: Clock) -> Rig {
    let link = in_process(&sim, clock);
    let setup = Setup {
        params: params(),
        start: [0.0, 0.0],
        dt: DT,
        substeps: 4,
        u_bound: 10.0,
        moves_y: false,
    };
    Rig {
        bridge: Bridge::new(Box::new(EthercatBridge::new(cfg, setup, link))),
        sim,
        clock,
    }
}

/// Prepared and enabled.
fn enabled(mut r: Rig) -> Rig {
    r.bridge.prepare().expect("prepare");
    r.bridge.enable().expect("enable");
    r
}

/// Run `n` cycles at 1 kHz on absolute deadlines with input `u(k, x0, ẋ0)`
/// from the bridge's measured x0 and its velocity; `each(k, rig)` runs
/// before the cycle (a sleep there makes it late). Like the plant, a cycle
/// that starts more than a period late re-phases the schedule: the lost
/// periods are skipped, not run back to back, so the drive holds its
/// set-point longer than the model's period. The measured x0 of each cycle.
fn cycles(
    r: &mut Rig,
    n: u64,
    u: impl Fn(u64, f64, f64) -> f64,
    each: impl FnMut(u64, &mut Rig),
) -> Vec<f64> {
    paced(r, n, u, each).x0
}

/// What a paced run measured: x0 of each cycle, and the cycles that began
/// more than a period late (the schedule re-phased there).
struct Paced {
    x0: Vec<f64>,
    rephased: Vec<u64>,
}

fn paced(
    r: &mut Rig,
    n: u64,
    u: impl Fn(u64, f64, f64) -> f64,
    mut each: impl FnMut(u64, &mut Rig),
) -> Paced {
    let period = Duration::from_micros(1000);
    let mut t0 = Instant::now();
    let mut x0 = Vec::with_capacity(n as usize);
    let mut rephased = Vec::new();
    for k in 0..n {
        each(k, r);
        let mut t_k = t0 + period * k as u32;
        let mut late = Instant::now().saturating_duration_since(t_k);
        if late > period {
            let skip = (late.as_nanos() / period.as_nanos()) as u32;
            t0 += period * skip;
            t_k += period * skip;
            late -= period * skip;
            rephased.push(k);
        }
        let x = r.bridge.measure(Some(late))[2];
        let v = r.bridge.container_velocity()[0];
        x0.push(x);
        r.bridge.apply(k, Input::new(u(k, x, v), 0.0));
        if let Some(d) = (t_k + period).checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    Paced { x0, rephased }
}

/// A run in which the only late starts near `window` (from 50 cycles
/// before it, as long as the bridge's correction takes to settle) are the
/// test's own stalls (`planned`): the open-loop shape checks hold for the
/// events the test makes, and a stall of the machine's on top of them would
/// be a second event. Up to three attempts; if the machine stalls each one,
/// the test fails saying where.
fn with_only_planned_stalls(
    planned: &[u64],
    window: std::ops::Range<u64>,
    mut run: impl FnMut() -> (Rig, Paced),
) -> (Rig, Paced) {
    let near = window.start.saturating_sub(50)..window.end;
    let mut seen = Vec::new();
    for _ in 0..3 {
        let (r, p) = run();
        let unplanned: Vec<u64> = p
            .rephased
            .iter()
            .copied()
            .filter(|k| near.contains(k) && !planned.contains(k))
            .collect();
        if unplanned.is_empty() {
            return (r, p);
        }
        seen.push(unplanned);
    }
    panic!(
        "the machine stalled the test thread near cycles {near:?} in every attempt, at {seen:?}"
    );
}

/// 0 → 0.8 m in 1 s: +3.2 m/s² for 0.5 s, then −3.2 m/s², open loop.
fn bang_bang(k: u64, _x0: f64, _v0: f64) -> f64 {
    match k {
        0..500 => 3.2,
        500..1000 => -3.2,
        _ => 0.0,
    }
}

/// The bang-bang with its path x(t), v(t) tracked (ω = 20 rad/s, critically
/// damped). On wall-clock pacing a stalled test thread makes the drive hold
/// a set-point for longer than a period (one 12 ms stall at 1.6 m/s is
/// 19 mm); the feedback takes that out, so a move that ends off 0.8 m is
/// the bridge's error (scale, direction), not the machine's load.
fn tracked(k: u64, x0: f64, v0: f64) -> f64 {
    let t = k as f64 * DT;
    let (x, v) = match k {
        0..500 => (1.6 * t * t, 3.2 * t),
        500..1000 => (0.8 - 1.6 * (1.0 - t).powi(2), 3.2 * (1.0 - t)),
        _ => (0.8, 0.0),
    };
    const W: f64 = 20.0;
    bang_bang(k, x0, v0) + W * W * (x - x0) + 2.0 * W * (v - v0)
}

fn rest(_k: u64, _x0: f64, _v0: f64) -> f64 {
    0.0
}

/// A drive fault with `code`, now.
fn drive_fault(r: &Rig, code: u16) {
    let now = r.clock.now();
    r.sim.lock().unwrap().inject(Inject::DriveFault(code), now);
}

fn controlwords(events: &[Event]) -> Vec<u16> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::Controlword { value } => Some(*value),
            _ => None,
        })
        .collect()
}

#[test]
fn start_up_assigns_the_pdos_in_pre_op_and_powers_the_drive_06_07_0f() {
    let _one = one_at_a_time();
    let mut r = enabled(rig(Identity::R88D_KN04H_ECT, config(1), |_| {}));
    cycles(&mut r, 20, rest, |_, _| {});
    r.bridge.disable();
    let sim = r.sim.lock().unwrap();
    let ev = &sim.device.events;
    let safe_op = ev
        .iter()
        .position(|e| matches!(e, Event::Al { to: 4, code: 0, .. }))
        .expect("SAFE-OP reached");
    let writes: Vec<(u16, u8, u32)> = ev[..safe_op]
        .iter()
        .filter_map(|e| match e {
            Event::SdoWrite {
                index,
                sub,
                value,
                abort: 0,
            } => Some((*index, *sub, *value)),
            _ => None,
        })
        .collect();
    assert_eq!(
        writes,
        [
            (0x1C12, 0, 0),
            (0x1C12, 1, 0x1702),
            (0x1C12, 0, 1),
            (0x1C13, 0, 0),
            (0x1C13, 1, 0x1B04),
            (0x1C13, 0, 1),
            (0x6060, 0, 9),
        ],
        "PRE-OP writes of a revision 2 drive"
    );
    // Powered one step at a time, then down 0x07 → 0x06 → 0x00.
    assert_eq!(
        controlwords(ev),
        [0x00, 0x06, 0x07, 0x0F, 0x07, 0x06, 0x00],
        "{ev:?}"
    );
    let powers: Vec<Power> = ev
        .iter()
        .filter_map(|e| match e {
            Event::Power { state } => Some(*state),
            _ => None,
        })
        .collect();
    assert_eq!(
        &powers[..3],
        [
            Power::ReadyToSwitchOn,
            Power::SwitchedOn,
            Power::OperationEnabled
        ]
    );
    assert_eq!(sim.al_state(), 1, "back in INIT after disable");
}

#[test]
fn a_move_of_0_8_m_is_0_8_m_of_counts_in_the_configured_direction() {
    let _one = one_at_a_time();
    for direction in [1, -1] {
        let cfg = config(direction);
        let cpm = cfg.pulses_per_rev / cfg.travel_per_rev;
        let mut r = rig(Identity::R88D_KN04H_ECT, cfg, |_| {});
        r.bridge.prepare().expect("prepare");
        r.bridge.enable().expect("enable");
        let c0 = r.sim.lock().unwrap().device.drive.position_counts();
        // The move, then 0.5 s at rest: the bridge's x0 comes to the
        // encoder with ENCODER_TAU (50 ms).
        cycles(&mut r, 1500, tracked, |_, _| {});
        let q = r.bridge.measure(None);
        r.bridge.disable();
        let sim = r.sim.lock().unwrap();
        let x_true = sim.device.drive.state()[2];
        let counts = (sim.device.drive.position_counts() - c0) as f64;
        assert!(r.bridge.fault().is_none(), "{:?}", r.bridge.fault());
        // Tracked: within 1 mm of 0.8 m.
        assert!(
            (x_true - 0.8).abs() < 1e-3,
            "direction {direction}: container at {x_true} m"
        );
        assert!(
            (counts - direction as f64 * x_true * cpm).abs() < 2.0,
            "direction {direction}: {counts} counts for {x_true} m"
        );
        assert!(
            (q[2] - x_true).abs() < 1e-5,
            "bridge reads {} m, the drive is at {x_true}",
            q[2]
        );
        // The liquid the model predicts sloshes, as the real one does.
        let eta_true = sim.device.drive.eta_peak();
        assert!(eta_true > 1e-3, "peak η̄ {eta_true}");
    }
}

/// The drive reads its encoder when the frame arrives, later than t_k by
/// the wake-up and part of the round trip. Reads 0.4 ms late at about 1
/// m/s (0.4 mm further on), answers held back 0.6 ms (the read's instant
/// unknown within 0.3 ms) and a 15 ms stall at the peak speed of 1.6 m/s
/// (24 mm) must neither jolt x0 nor latch the following error (10 mm).
#[test]
fn late_reads_and_a_stall_neither_jolt_x0_nor_latch_a_following_error() {
    let _one = one_at_a_time();
    // The late reads and the slow answers, where x0's shape is checked.
    const SHAPE: std::ops::Range<u64> = 295..340;
    let (r, Paced { x0, .. }) = with_only_planned_stalls(&[500], SHAPE, || {
        let mut r = enabled(rig(Identity::R88D_KN04H_ECT, config(1), |_| {}));
        let p = paced(&mut r, 1500, bang_bang, |k, r| match k {
            300..310 => std::thread::sleep(Duration::from_micros(400)),
            320 => {
                let now = r.clock.now();
                let slow = Inject::SlowAnswersUntil {
                    until: now + 0.01,
                    by: 6e-4,
                };
                r.sim.lock().unwrap().inject(slow, now);
            }
            500 => std::thread::sleep(Duration::from_millis(15)),
            _ => {}
        });
        (r, p)
    });
    assert!(r.bridge.fault().is_none(), "{:?}", r.bridge.fault());
    let peak = r.bridge.status().drive.unwrap().following_peak_m;
    assert!(peak < 5e-3, "following error peak {peak} m");
    // x0's acceleration against the input's 3.2 m/s²: a late read taken
    // as x0 at t_k would show as 0.4 mm/τ² = 0.16 m/s² at each read.
    let jolt = SHAPE
        .map(|k| k as usize)
        .map(|k| ((x0[k + 1] - 2.0 * x0[k] + x0[k - 1]) / (DT * DT) - 3.2).abs())
        .fold(0.0, f64::max);
    assert!(jolt < 1.0, "x0's acceleration off the input by {jolt} m/s²");
    // After the move and 0.5 s at rest, x0 is the drive's.
    let x_true = r.sim.lock().unwrap().device.drive.state()[2];
    assert!((x0[1499] - x_true).abs() < 1e-4, "{} vs {x_true}", x0[1499]);
}

/// A stall the plant re-phases after: the drive held its set-point two
/// periods longer than the model, 1.6 mm at 0.8 m/s. That difference must
/// enter x0 as a small acceleration, ω²·1.6 mm = 0.64 m/s² decaying (the
/// ESO reads x0's acceleration beyond the input as a disturbance; the
/// first-order pull made it a one-cycle spike of 32 m/s², and the LQR then
/// swung to u_hard).
#[test]
fn a_stall_that_skips_periods_moves_x0_by_a_small_smooth_acceleration() {
    let _one = one_at_a_time();
    const SHAPE: std::ops::Range<u64> = 240..400;
    let (r, Paced { x0, .. }) = with_only_planned_stalls(&[250], SHAPE, || {
        let mut r = enabled(rig(Identity::R88D_KN04H_ECT, config(1), |_| {}));
        let p = paced(&mut r, 1500, bang_bang, |k, _| {
            if k == 250 {
                std::thread::sleep(Duration::from_micros(2500));
            }
        });
        (r, p)
    });
    assert!(r.bridge.fault().is_none(), "{:?}", r.bridge.fault());
    let off = SHAPE
        .map(|k| k as usize)
        .map(|k| ((x0[k + 1] - 2.0 * x0[k] + x0[k - 1]) / (DT * DT) - 3.2).abs())
        .fold(0.0, f64::max);
    assert!(off < 1.0, "x0's acceleration off the input by {off} m/s²");
    let x_true = r.sim.lock().unwrap().device.drive.state()[2];
    assert!((x0[1499] - x_true).abs() < 1e-4, "{} vs {x_true}", x0[1499]);
}

#[test]
fn a_drive_fault_mid_move_is_latched_with_its_code_and_never_reset() {
    let _one = one_at_a_time();
    let mut r = enabled(rig(Identity::R88D_KN04H_ECT, config(1), |_| {}));
    let mut latched_at = None;
    cycles(&mut r, 1500, bang_bang, |k, r| {
        if k == 300 {
            drive_fault(r, 0x7305);
        }
        if latched_at.is_none() && r.bridge.fault().is_some() {
            latched_at = Some(k);
        }
    });
    let f = r.bridge.fault().expect("latched");
    assert_eq!((f.kind, f.code), (FaultKind::Drive, 0x7305));
    assert!(
        latched_at.unwrap() <= 302,
        "latched at cycle {latched_at:?}"
    );
    r.bridge.disable();
    let sim = r.sim.lock().unwrap();
    let v = sim.device.drive.state()[6];
    assert!(v.abs() < 1e-9, "the axis is at rest: {v} m/s");
    assert!(
        controlwords(&sim.device.events)
            .iter()
            .all(|cw| cw & 0x80 == 0),
        "no fault reset was sent"
    );
    assert_eq!(sim.device.drive.power_state(), Power::Fault);
}

#[test]
fn a_latched_drive_fault_stays_until_the_operators_reset_and_then_the_drive_moves_again() {
    let _one = one_at_a_time();
    let mut r = enabled(rig(Identity::R88D_KN04H_ECT, config(1), |_| {}));
    cycles(&mut r, 600, bang_bang, |k, r| {
        if k == 300 {
            drive_fault(r, 0x7305);
        }
    });
    assert!(r.bridge.fault().is_some());
    r.bridge.disable();
    let (sim, clock) = (r.sim.clone(), r.clock);
    drop(r);

    // A later run refuses the drive while it is in fault, naming the code.
    let mut again = rig_on(config(1), sim.clone(), clock);
    again.bridge.prepare().expect("prepare");
    let e = again.bridge.enable().unwrap_err().to_string();
    assert!(
        e.contains("0x603F = 0x7305") && e.contains("slosh drive reset"),
        "{e}"
    );
    drop(again);
    assert_eq!(sim.lock().unwrap().device.drive.power_state(), Power::Fault);

    // The operator's reset: 0x00, then the rising edge of bit 7.
    let before = sim.lock().unwrap().device.events.len();
    let mut d = Drive::new(config(1), in_process(&sim, clock));
    d.open().expect("open");
    assert_eq!(
        d.identity().map(|i| (i.vendor, i.product)),
        Some((0x83, 0x07))
    );
    d.into_op().expect("OP");
    let i = d.read().unwrap();
    assert_eq!(
        (cia402::State::of(i.status), i.error_code),
        (cia402::State::Fault, 0x7305)
    );
    assert_eq!(d.reset_fault().expect("reset"), Some(0x7305));
    let i = d.read().unwrap();
    assert_eq!(cia402::State::of(i.status), cia402::State::SwitchOnDisabled);
    assert_eq!(d.reset_fault().expect("nothing to reset"), None);
    d.close();
    // The log has each change of the controlword: 0x80 comes after 0x00,
    // once, and only in this session.
    let words = controlwords(&sim.lock().unwrap().device.events);
    let resets: Vec<usize> = (0..words.len()).filter(|&i| words[i] & 0x80 != 0).collect();
    assert_eq!(resets.len(), 1, "{words:x?}");
    assert_eq!(words[resets[0] - 1], 0, "{words:x?}");
    let in_session = controlwords(&sim.lock().unwrap().device.events[before..]);
    assert!(in_session.contains(&0x80), "{in_session:x?}");

    // The next run powers the drive and moves it.
    let mut r = rig_on(config(1), sim.clone(), clock);
    r.bridge.prepare().expect("prepare");
    r.bridge.enable().expect("enable after the reset");
    let x_start = sim.lock().unwrap().device.drive.state()[2];
    cycles(&mut r, 1200, tracked, |_, _| {});
    assert!(r.bridge.fault().is_none(), "{:?}", r.bridge.fault());
    r.bridge.disable();
    let moved = sim.lock().unwrap().device.drive.state()[2] - x_start;
    // Tracked, as the move above: within 1 mm.
    assert!((moved - 0.8).abs() < 1e-3, "moved {moved} m");
}

#[test]
fn a_fault_whose_cause_stays_is_not_cleared_and_says_so() {
    let _one = one_at_a_time();
    let mut r = enabled(rig(Identity::R88D_KN04H_ECT, config(1), |_| {}));
    cycles(&mut r, 50, rest, |_, _| {});
    r.bridge.disable();
    let (sim, clock) = (r.sim.clone(), r.clock);
    drop(r);
    let mut d = Drive::new(config(1), in_process(&sim, clock));
    d.open().expect("open");
    d.into_op().expect("OP");
    // The cause persists: the drive faults again as soon as it is reset.
    sim.lock()
        .unwrap()
        .device
        .drive
        .set_persistent_fault(Some(0x4500));
    let e = d.reset_fault().unwrap_err().to_string();
    assert!(
        e.contains("0x4500") && e.contains("cause is still present"),
        "{e}"
    );
}

#[test]
fn dropped_frames_latch_lost_process_data_within_the_configured_cycles() {
    let _one = one_at_a_time();
    let mut r = enabled(rig(Identity::R88D_KN04H_ECT, config(1), |_| {}));
    let mut from = None;
    let mut latched = None;
    cycles(&mut r, 400, rest, |k, r| {
        if k == 100 {
            let now = r.clock.now();
            r.sim
                .lock()
                .unwrap()
                .inject(Inject::DropUntil(now + 0.05), now);
            from = Some(k);
        }
        if latched.is_none() && r.bridge.fault().is_some() {
            latched = Some(k);
        }
    });
    let f = r.bridge.fault().expect("latched");
    assert_eq!(f.kind, FaultKind::ProcessData);
    // 5 lost exchanges, the sixth cycle sees it.
    let after = latched.unwrap() - from.unwrap();
    assert!(
        (5..=7).contains(&after),
        "latched {after} cycles after the loss began"
    );
}

#[test]
fn a_device_that_is_not_the_drive_is_refused_naming_both_identities() {
    let _one = one_at_a_time();
    let other = Identity {
        vendor: 0x2,
        product: 0x1234_5678,
        ..Identity::R88D_KN04H_ECT
    };
    let mut r = rig(other, config(1), |_| {});
    let e = r.bridge.prepare().unwrap_err().to_string();
    assert!(e.contains("vendor 0x2 product 0x12345678"), "{e}");
    assert!(e.contains("expected vendor 0x83 product 0x7"), "{e}");
}

#[test]
fn a_refused_sdo_write_names_the_object_and_the_abort_code() {
    let _one = one_at_a_time();
    // The SII says revision 2, the dictionary has no 0x1702.
    let old = Identity {
        revision: 0x0001_0000,
        ..Identity::R88D_KN04H_ECT
    };
    let mut r = rig(Identity::R88D_KN04H_ECT, config(1), |s| {
        s.device.od = od::Dictionary::drive(old)
    });
    let e = r.bridge.prepare().unwrap_err().to_string();
    assert!(e.contains("SDO write 0x1c12:01 = 0x1702"), "{e}");
    assert!(
        e.contains("ValueRange") || e.contains("0x06090030") || e.contains("range"),
        "{e}"
    );
}

#[test]
fn revision_1_gets_the_variable_mapping_and_moves() {
    let _one = one_at_a_time();
    let old = Identity {
        revision: 0x0001_0000,
        ..Identity::R88D_KN04H_ECT
    };
    let mut r = enabled(rig(old, config(1), |_| {}));
    cycles(&mut r, 1200, tracked, |_, _| {});
    r.bridge.disable();
    let sim = r.sim.lock().unwrap();
    let wrote_1600 = sim.device.events.iter().any(|e| {
        matches!(
            e,
            Event::SdoWrite {
                index: 0x1600,
                sub: 3,
                value: 0x60FF_0020,
                abort: 0
            }
        )
    });
    assert!(wrote_1600, "{:?}", sim.device.events);
    let x = sim.device.drive.state()[2];
    assert!((x - 0.8).abs() < 1e-3, "container at {x} m");
}
