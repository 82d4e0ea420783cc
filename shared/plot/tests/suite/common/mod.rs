//! A small synthetic run written as a flight-recorder log, and checks of
//! the files a figure leaves behind.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use slosh_model::{Params, Reference};
use slosh_record::{Header, PlanRecord, Record, Sample, Writer, FORMAT_VERSION};
use slosh_reference::{FlatModel, Trajectory};
use slosh_scenario::Scenario;
use slosh_wire::{actuation_flags, Actuation, Command, Estimate, Measurement};

pub const SCENARIO: &str = r#"
name = "plot-test"
start = { x = 0.0, y = 3.0 }
goal = { x = 10.0, y = 5.0 }

[limits]
eta_max = 0.01
workspace = { x_min = -1.0, x_max = 11.0, y_min = -1.0, y_max = 9.0 }

[[obstacles]]
kind = "rect"
x_min = 4.0
x_max = 6.0
y_min = 6.0
y_max = 8.0

[[obstacles]]
kind = "circle"
cx = 8.0
cy = 1.5
r = 0.5
"#;

pub fn scenario() -> Scenario {
    Scenario::from_toml(SCENARIO, "plot-test.toml").unwrap()
}

/// Rest-to-rest (2.58) from `start` to `goal` in `t_f`, starting at `t0`.
pub fn plan(start: [f64; 2], goal: [f64; 2], t_f: f64, t0: f64) -> Box<Trajectory> {
    let p = Params::from_config(&scenario().model).unwrap();
    let alpha = [126.0, -420.0, 540.0, -315.0, 70.0];
    let mut tr = Trajectory::r2r(
        &FlatModel::from_params(&p),
        start,
        goal,
        t_f,
        3,
        &alpha,
        None,
    )
    .unwrap();
    tr.t0 = t0;
    tr
}

/// What a synthetic run puts in its log.
pub struct Run {
    pub controller: &'static str,
    /// Tracking offset (m), to tell runs apart.
    pub offset: f64,
    pub estimates: bool,
    pub plans: Vec<Box<Trajectory>>,
    /// Written as `slosh replay --out` writes a replay of the run.
    pub replay: bool,
}

impl Run {
    pub fn new(controller: &'static str, offset: f64) -> Self {
        Self {
            controller,
            offset,
            estimates: true,
            plans: vec![plan([0.0, 3.0], [10.0, 5.0], 4.0, 0.0)],
            replay: false,
        }
    }
}

pub const DT: f64 = 0.01;
pub const CYCLES: u64 = 500;

/// Write `run` to `<dir>/<controller>.slog`: per cycle a measurement
/// following the plan with an offset and a slosh wobble, an estimate, a
/// command and the actuation (vetoed every 97th cycle).
pub fn write_log(dir: &Path, run: &Run) -> PathBuf {
    let path = dir.join(format!("{}.slog", run.controller));
    let header = Header {
        format: FORMAT_VERSION,
        slosh_version: "test".into(),
        git_rev: "test".into(),
        layout_tag: slosh_wire::wire_tag(),
        run: "plot-test".into(),
        mode: "sim".into(),
        scenario_path: "plot-test.toml".into(),
        scenario_text: SCENARIO.into(),
        controller: run.controller.into(),
        cbf: "closed-form".into(),
        created_unix_ms: 0,
        created_monotonic_ns: 0,
    };
    let header = if run.replay {
        header.replayed(run.controller, "closed-form")
    } else {
        header
    };
    let mut w = Writer::create(&path, &header).unwrap();
    let push = |w: &mut Writer, t: f64, sample| {
        w.push(&Record {
            recv_ns: (t * 1e9) as u64,
            sample,
        })
        .unwrap()
    };
    for (i, p) in run.plans.iter().enumerate() {
        let rec = PlanRecord::from_trajectory(i as u64 + 1, 0, (p.t0 / DT) as u64, 0, p);
        push(&mut w, p.t0, Sample::Plan(rec));
    }
    let at = |t: f64| {
        let i = run.plans.partition_point(|p| p.t0 <= t).saturating_sub(1);
        run.plans[i].at(t)
    };
    for k in 0..CYCLES {
        let t = k as f64 * DT;
        let r = at(t);
        let wobble = 0.002 * (7.0 * t).sin();
        let q = [
            wobble,
            -wobble,
            r.q[2] + run.offset * t.sin(),
            r.q[3] - run.offset,
        ];
        push(
            &mut w,
            t,
            Sample::Measurement(Measurement {
                seq: k,
                t,
                q,
                ..Default::default()
            }),
        );
        if run.estimates {
            push(
                &mut w,
                t,
                Sample::Estimate(Estimate {
                    seq: k,
                    t,
                    q1: q.map(|x| x + 1e-4 * (k as f64).cos()),
                    q2: [r.dq[0], r.dq[1], r.dq[2], r.dq[3]],
                    ..Default::default()
                }),
            );
        }
        let u = [r.u[0] + 0.1 * (3.0 * t).sin(), r.u[1]];
        // A shadow controller's command: not what the plant got.
        push(
            &mut w,
            t,
            Sample::Command(Command {
                seq: k,
                t,
                controller_id: 2,
                u: [9.0, 9.0],
                ..Default::default()
            }),
        );
        let veto = k % 97 == 50;
        push(
            &mut w,
            t,
            Sample::Actuation(Actuation {
                seq: k,
                t,
                u,
                u_nominal: if k % 40 < 5 { [u[0] + 0.2, u[1]] } else { u },
                flags: if veto { actuation_flags::VETO } else { 0 },
                active_controller: 1,
                ..Default::default()
            }),
        );
    }
    w.finish().unwrap();
    path
}

/// The PNG's width and height, after checking its signature and IHDR;
/// where python3 is at hand, zlib (an independent inflater) also checks
/// every chunk's CRC and that the pixel data inflates to h rows of w RGB.
pub fn png_size(path: &Path) -> (u32, u32) {
    const CHECK: &str = r#"
import struct, sys, zlib
b = open(sys.argv[1], 'rb').read(); i = 8; idat = b''
while i < len(b):
    n, = struct.unpack('>I', b[i:i+4]); kind = b[i+4:i+8]; d = b[i+8:i+8+n]
    assert zlib.crc32(kind + d) == struct.unpack('>I', b[i+8+n:i+12+n])[0], kind
    if kind == b'IHDR': w, h = struct.unpack('>II', d[:8])
    if kind == b'IDAT': idat += d
    i += 12 + n
assert len(zlib.decompress(idat)) == h * (1 + 3 * w)
"#;
    if let Ok(out) = std::process::Command::new("python3")
        .args(["-c", CHECK])
        .arg(path)
        .output()
    {
        assert!(
            out.status.success(),
            "{}: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    assert_eq!(&b[8..16], b"\0\0\0\x0dIHDR", "{}", path.display());
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    assert_eq!(&b[b.len() - 8..b.len() - 4], b"IEND", "{}", path.display());
    (be(16), be(20))
}

/// Check that `text` is well-formed XML (tags nest, attributes quoted)
/// with an `<svg>` root; returns the text outside the tags.
pub fn svg_text(path: &Path) -> String {
    let s = std::fs::read_to_string(path).unwrap();
    let mut stack: Vec<String> = Vec::new();
    let mut roots = 0;
    let mut text = String::new();
    let mut rest = s.as_str();
    while let Some(open) = rest.find('<') {
        text.push_str(&rest[..open]);
        let close = rest[open..].find('>').expect("unclosed tag") + open;
        let tag = &rest[open + 1..close];
        rest = &rest[close + 1..];
        if tag.starts_with('?') || tag.starts_with('!') {
            continue;
        }
        assert_eq!(
            tag.matches('"').count() % 2,
            0,
            "unbalanced quotes in <{tag}>"
        );
        if let Some(name) = tag.strip_prefix('/') {
            assert_eq!(
                stack.pop().as_deref(),
                Some(name.trim()),
                "{}",
                path.display()
            );
            continue;
        }
        let name = tag
            .split_whitespace()
            .next()
            .unwrap_or("")
            .trim_end_matches('/');
        if stack.is_empty() {
            roots += 1;
            assert_eq!(name, "svg", "{}: root", path.display());
        }
        if !tag.ends_with('/') {
            stack.push(name.to_string());
        }
    }
    text.push_str(rest);
    assert!(stack.is_empty(), "{}: unclosed {stack:?}", path.display());
    assert_eq!(roots, 1, "{}", path.display());
    text
}
