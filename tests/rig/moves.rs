//! Moves over the virtual rig: 0.8 m, both phases of sec42, and stalls
//! of the plant mid-move.

use super::*;

#[test]
fn the_stack_moves_the_container_0_8_m_over_ethercat_on_a_virtual_rig() {
    let _g = serial();
    let (code, r, drive, n) = run_rig("ok", &[]);
    let _clean = Cleanup(&n);
    // Exit 0, or 3 for deadline misses only: this VM loses its CPUs now and
    // then (misses are measured in bench/, as in the other stack tests).
    assert!(
        code == Some(0) || code == Some(3) && kinds(&r) == [NOISE],
        "exit {code:?}: {:?}",
        r["violations"]
    );
    assert_eq!(r["bridge"]["kind"], "ethercat");
    assert!(r["bridge"]["fault"].is_null(), "{}", r["bridge"]);
    assert_eq!(r["bridge"]["liquid"], "model");
    let d = &r["bridge"]["drive"];
    assert_eq!(d["exchanges"], r["cycles"], "one exchange per cycle: {d}");
    // What the drive did, from its own log: the container's true position
    // and sloshing, and the encoder in counts with the configured direction.
    let x = f(&drive["x0"]);
    assert!((x - 0.8).abs() < 2e-3, "the container ended at {x} m");
    let eta = f(&drive["eta_peak"]);
    assert!(eta > 0.01 && eta <= 0.05, "true peak sloshing {eta} m");
    let counts = f(&drive["position_counts"]) - OFFSET;
    assert!(
        (counts - DIRECTION * 0.8 * COUNTS_PER_M).abs() < 2e-3 * COUNTS_PER_M,
        "{counts} counts for 0.8 m"
    );
    // A smooth command: with the encoder's lagging x0 fed back raw, every
    // law chattered at ±u_hard (32.4 m/s² here) on this rig; with reads
    // not dated to t_k, LQR spiked to 9.4-17.8; with a first-order pull a
    // stall of the VM spiked it to 8.7-25.9; 5.92-5.93 with the
    // second-order correction (the plan's own peak is about 6).
    let u = f(&plant_report("ok")["max_abs_u_applied"]);
    assert!(u <= 8.1, "largest |u| applied {u} m/s² (u_max 8.1)");
    let following = f(&d["following_peak_m"]);
    assert!(
        following > 0.0 && following < 5e-3,
        "following error peak {following} m (limit 10 mm)"
    );
    // The model-based liquid estimate followed the true liquid.
    assert!(
        (f(&r["max_eta"]) - eta).abs() < 2e-3,
        "estimated {} vs true {eta}",
        r["max_eta"]
    );
    // PRE-OP: the revision 2 PDOs and mode 9, before SAFE-OP.
    let ev = drive["events"].as_array().unwrap();
    let safe_op = ev
        .iter()
        .position(|e| e["event"] == "al" && e["to"] == 4)
        .expect("SAFE-OP");
    let writes: Vec<(u64, u64, u64)> = ev[..safe_op]
        .iter()
        .filter(|e| e["event"] == "sdo_write" && e["abort"] == 0)
        .map(|e| {
            (
                e["index"].as_u64().unwrap(),
                e["sub"].as_u64().unwrap(),
                e["value"].as_u64().unwrap(),
            )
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
            (0x6060, 0, 9)
        ]
    );
    assert_eq!(
        controlwords(&drive),
        [0x00, 0x06, 0x07, 0x0F, 0x07, 0x06, 0x00]
    );
    assert_eq!(drive["al_state"], 1, "the drive is back in INIT");
    assert!(leftovers(&n).is_empty(), "left behind: {:?}", leftovers(&n));
}

/// A real-time hog on the loop's core (SCHED_FIFO above the stack) stalls
/// the plant 2.5 ms every 100 ms: each stall re-phases the plant's schedule
/// while the drive holds its set-point, and the container really is ahead
/// of the model by up to 4 mm. The move still ends at 0.8 m and the input
/// stays within u_max: the bridge's correction enters as a small
/// acceleration (it was a one-cycle jolt, and LQR swung to u_hard, 32.4).
#[test]
fn stalls_of_the_plant_mid_move_neither_spike_u_nor_move_the_goal() {
    let _g = serial();
    let (code, r, drive, n) = run_rig_with("st", &[], &sec42_out(), |pid| {
        std::thread::spawn(move || hog(pid, 1, Duration::from_micros(2500)));
    });
    let _clean = Cleanup(&n);
    assert!(
        code == Some(0) || code == Some(3) && kinds(&r) == [NOISE],
        "exit {code:?}: {:?}",
        r["violations"]
    );
    assert!(r["bridge"]["fault"].is_null(), "{}", r["bridge"]);
    let plant = plant_report("st");
    assert!(
        f(&plant["rephased_periods"]) >= 10.0,
        "the hog stalled the plant: {} periods re-phased",
        plant["rephased_periods"]
    );
    let x = f(&drive["x0"]);
    assert!((x - 0.8).abs() < 2e-3, "the container ended at {x} m");
    let u = f(&plant["max_abs_u_applied"]);
    assert!(u <= 8.1, "largest |u| applied {u} m/s² (u_max 8.1)");
    assert!(leftovers(&n).is_empty(), "left behind: {:?}", leftovers(&n));
}

#[test]
fn sec42_both_phases_on_the_virtual_rig_end_within_2_mm_of_each_goal() {
    let _g = serial();
    let text = std::fs::read_to_string(scenario("sec42")).unwrap();
    let (code, r, drive, n) = run_rig_with("42", &[], &text, |_| {});
    let _clean = Cleanup(&n);
    assert!(
        code == Some(0) || code == Some(3) && kinds(&r) == [NOISE],
        "exit {code:?}: {:?}",
        r["violations"]
    );
    let phases = r["phase_errors"].as_array().expect("phase_errors");
    assert_eq!(phases.len(), 2, "{phases:?}");
    for (i, p) in phases.iter().enumerate() {
        let e = f(&p["error"]);
        assert!(e <= 2e-3, "phase {} ends {e} m off: {p}", i + 1);
    }
    assert!(f(&r["max_eta"]) <= 0.05, "peak {}", r["max_eta"]);
    // Back at 0 m, at rest, by the drive's own account.
    let x = f(&drive["x0"]);
    assert!(x.abs() < 2e-3, "the container ended at {x} m");
    let eta = f(&drive["eta_peak"]);
    assert!(eta > 0.01 && eta <= 0.05, "true peak sloshing {eta} m");
    assert!(leftovers(&n).is_empty(), "left behind: {:?}", leftovers(&n));
}
