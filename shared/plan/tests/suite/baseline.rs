//! Baselines (2-1-2, ZV, ZVD) and the Section 4.1 comparison.

use crate::common;

use slosh_plan::baseline::{shaper_impulses, Baseline, Profile212, Shaper};
use slosh_plan::compare::section41;

#[test]
fn profile_212_covers_the_distance_in_the_time() {
    for (d, t, a, tj) in [
        (10.0, 3.5, 10.0, 0.0),
        (5.0, 6.0, 0.625, 0.0),
        (10.0, 3.5, 8.0, 0.1),
        (1.0, 2.0, 0.1, 0.0),
    ] {
        let p = Profile212::new(d, t, a, tj).unwrap();
        let end = p.accel.eval(t);
        assert!((end[0] - d).abs() < 1e-12 * d.max(1.0), "{end:?}");
        assert!(end[1].abs() < 1e-12 && end[2].abs() < 1e-12);
        // Peak acceleration is the requested one, or the smallest possible 4d/(T−t_j)².
        let a_min = 4.0 * d / (t - tj).powi(2);
        assert!((p.a - a.max(a_min)).abs() < 1e-12);
        let mut vmax = 0.0f64;
        for i in 0..=1000 {
            let e = p.accel.eval(t * i as f64 / 1000.0);
            assert!(e[2].abs() <= p.a * (1.0 + 1e-12));
            vmax = vmax.max(e[1]);
        }
        assert!((vmax - p.v).abs() < 1e-9 * p.v.max(1.0));
    }
}

#[test]
fn shapers_cancel_the_linear_oscillator_residual() {
    // Residual amplitude of the damped oscillator after impulses A_i at t_i is
    // |Σ A_i e^{ζω t_i} e^{j ω_d t_i}| (up to a common factor): zero for ZV and
    // ZVD, and for ZVD its derivative with respect to ω too.
    let p = common::params();
    let (w, z) = (p.omega1, p.zeta1);
    let wd = w * (1.0 - z * z).sqrt();
    for s in [Shaper::Zv, Shaper::Zvd] {
        let imp = shaper_impulses(s, w, z);
        assert!((imp.iter().map(|i| i.0).sum::<f64>() - 1.0).abs() < 1e-15);
        let res = |wd: f64| {
            let (mut re, mut im) = (0.0, 0.0);
            for &(a, t) in &imp {
                let e = (z * w * t).exp();
                re += a * e * (wd * t).cos();
                im += a * e * (wd * t).sin();
            }
            re.hypot(im)
        };
        assert!(res(wd) < 1e-14, "{s:?}: {}", res(wd));
        if s == Shaper::Zvd {
            let h = 1e-4 * wd;
            assert!((res(wd + h) - res(wd - h)).abs() / (2.0 * h) < 1e-6);
        } else {
            assert!(res(1.05 * wd) > 1e-3, "ZV is not robust to detuning");
        }
    }
}

#[test]
fn shaped_baseline_ends_at_the_goal_at_t_f() {
    let p = common::params();
    for s in [None, Some(Shaper::Zv), Some(Shaper::Zvd)] {
        let b =
            Baseline::shaped([0.0, 0.0], [8.0, 6.0], 3.5, 10.0, 0.0, s, p.omega1, p.zeta1).unwrap();
        let e = b.position(3.5);
        assert!(
            (e[0] - 8.0).abs() < 1e-9 && (e[1] - 6.0).abs() < 1e-9,
            "{s:?}: {e:?}"
        );
        assert!(b.u(3.5 + 1e-9).norm() < 1e-12);
        assert!(
            b.line(3.5 - 1e-3)[1] > 0.0,
            "still moving just before T: uses all of it"
        );
    }
}

#[test]
fn section_4_1_ordering_holds() {
    let s = common::scenario("sec41.toml");
    let c = section41(&s, 2.0).unwrap();
    assert_eq!(c.t_f, 3.5);
    let row = |k: &str| c.rows.iter().find(|r| r.key == k).unwrap().clone();
    println!("method  max η̄ (mm)  residual (mm)");
    for r in &c.rows {
        println!(
            "{:<6} {:>10.4} {:>12.5}",
            r.key,
            r.max_eta * 1e3,
            r.residual_eta * 1e3
        );
    }
    let (p212, zv, zvd, r2r, to) = (row("212"), row("zv"), row("zvd"), row("r2r"), row("to"));
    // Flatness-based R2R and TO leave far less residual sloshing than 2-1-2 ...
    assert!(r2r.residual_eta < 0.01 * p212.residual_eta);
    assert!(to.residual_eta < 0.01 * p212.residual_eta);
    // ... the shaped inputs do not beat R2R's residual ...
    assert!(zv.residual_eta > r2r.residual_eta && zvd.residual_eta > r2r.residual_eta);
    // ... and TO has the smallest peak during the move (it minimises it).
    for r in [&p212, &zv, &zvd, &r2r] {
        assert!(to.max_eta < r.max_eta, "{}", r.key);
    }
}
