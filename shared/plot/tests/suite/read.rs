//! Reading runs: a log and its CSV export give the same series; replans
//! take over the reference; missing inputs are named.

use crate::common;

use common::*;
use slosh_model::Reference;
use slosh_plot::{PlotError, Scene, Series, X0, X1, Y1};

#[test]
fn the_csv_export_reads_back_to_the_same_series_as_the_log() {
    let tmp = tempfile::tempdir().unwrap();
    let run = Run::new("tsmc", 0.03);
    let log = write_log(tmp.path(), &run);
    let from_log = Series::from_log(&log).unwrap();
    let csv = tmp.path().join("csv");
    slosh_record::export_csv(slosh_record::Reader::open(&log).unwrap(), &csv).unwrap();
    let mut from_csv = Series::from_csv_dir(&csv, &scenario()).unwrap();
    assert_eq!(from_csv.label, "csv");
    assert!(from_csv.q_ref[0].is_empty(), "the CSVs carry no plan");
    from_csv.label = from_log.label.clone();
    from_csv.set_reference(&*run.plans[0]);
    assert_eq!(from_csv, from_log);

    // What the log holds, column by column.
    let s = &from_log;
    assert_eq!(s.len(), CYCLES as usize);
    assert_eq!(s.t[7], 7.0 * DT);
    let p = slosh_model::Params::from_config(&scenario().model).unwrap();
    let eta = slosh_model::height::eta_bar(&p, s.q[X1][9], s.q[Y1][9]);
    assert_eq!(s.eta[9], eta);
    assert!((s.q_err[X0][3] - 1e-4 * 3f64.cos()).abs() < 1e-12);
    assert_eq!(s.q_ref[0][100], run.plans[0].at(1.0).q[2]);
    // The actuation, not the shadow's command (u = 9).
    let r = run.plans[0].at(s.t[50]);
    assert_eq!(s.u[0][50], r.u[0] + 0.1 * (3.0 * s.t[50]).sin());
    assert_eq!(s.flags.iter().filter(|f| **f != 0).count(), 5);
    assert!((s.tracking_error()[1][10] + 0.03).abs() < 1e-12);
}

#[test]
fn a_replay_says_in_its_label_that_its_states_are_the_recorded_ones() {
    let tmp = tempfile::tempdir().unwrap();
    let recorded = Series::from_log(&write_log(tmp.path(), &Run::new("tsmc", 0.0))).unwrap();
    assert_eq!(recorded.label, "tsmc + CBF closed-form");
    let replay_dir = tmp.path().join("replay");
    std::fs::create_dir(&replay_dir).unwrap();
    let mut run = Run::new("lqr", 0.0);
    run.replay = true;
    let replay = Series::from_log(&write_log(&replay_dir, &run)).unwrap();
    assert_eq!(
        replay.label,
        "lqr + CBF closed-form (replay: recorded states)"
    );
}

#[test]
fn a_replan_is_the_reference_from_its_t0_on() {
    let tmp = tempfile::tempdir().unwrap();
    let mut run = Run::new("lqr", 0.0);
    let first = plan([0.0, 3.0], [10.0, 5.0], 4.0, 0.0);
    let second = plan(
        first.at(2.0).q.fixed_rows::<2>(2).into(),
        [6.0, 6.0],
        2.5,
        2.0,
    );
    // A third, later plan the second replaces (planned before it arrived).
    let stale = plan([0.0, 0.0], [1.0, 1.0], 1.0, 3.0);
    run.plans = vec![first.clone(), stale, second.clone()];
    let s = Series::from_log(&write_log(tmp.path(), &run)).unwrap();
    for k in [0, 150, 199, 200, 320, 499] {
        let t = s.t[k];
        let want = if t < 2.0 { first.at(t) } else { second.at(t) };
        assert_eq!(
            [s.q_ref[0][k], s.q_ref[1][k]],
            [want.q[2], want.q[3]],
            "t {t}"
        );
        assert_eq!(s.dq_ref[0][k], want.dq[2], "t {t}");
    }
}

#[test]
fn missing_and_malformed_inputs_are_named_in_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("none.slog");
    let e = Series::from_log(&missing).unwrap_err();
    assert!(matches!(e, PlotError::Read { .. }));
    assert!(
        e.to_string().starts_with(&missing.display().to_string()),
        "{e}"
    );
    assert!(Scene::from_log(&missing).is_err());

    let not_log = tmp.path().join("x.slog");
    std::fs::write(&not_log, "hello").unwrap();
    let e = Series::from_log(&not_log).unwrap_err().to_string();
    assert!(e.contains("x.slog") && e.contains("not a slosh log"), "{e}");

    let e = Series::from_csv_dir(tmp.path(), &scenario())
        .unwrap_err()
        .to_string();
    assert!(e.contains("measurement.csv: no such file"), "{e}");
    let csv = tmp.path().join("measurement.csv");
    std::fs::write(&csv, "seq,t_s,x1_m,y1_m,x0_m,y0_m\n0,0,0,0,zero,0\n").unwrap();
    let e = Series::from_csv_dir(tmp.path(), &scenario())
        .unwrap_err()
        .to_string();
    assert!(e.contains("measurement.csv: row 2: x0_m: \"zero\""), "{e}");
    assert_eq!(e.lines().count(), 1);
}
