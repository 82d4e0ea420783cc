//! `slosh export LOG --csv DIR`: one CSV per topic, SI units, a header row
//! naming each column with its unit. Floats are written in Rust's shortest
//! round-trip form, so a CSV parses back to the recorded values exactly.
//! Codes are written as their names (`law` = `lqr`, `state` =
//! `switched`, ...; a code without one as its number), and "none" as an
//! empty cell (`applied_seq` of a command that used no actuation).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use slosh_outfile::Partial;
use slosh_wire::{control_kind, replan_kind, status_state, Law, ProcessKind, NO_ACTUATION};

use crate::frame::{End, Reader, RecordError};
use crate::sample::Sample;

/// The CSV files an export can write, in order, with their columns.
pub const CSV_FILES: &[(&str, &[&str])] = &[
    (
        "measurement",
        &[
            "recv_ns",
            "seq",
            "t_s",
            "x1_m",
            "y1_m",
            "x0_m",
            "y0_m",
            "u_applied_x_mps2",
            "u_applied_y_mps2",
            "deadline_ns",
            "m_pub_ns",
        ],
    ),
    (
        "estimate",
        &[
            "recv_ns",
            "seq",
            "t_s",
            "x1_m",
            "y1_m",
            "x0_m",
            "y0_m",
            "dx1_mps",
            "dy1_mps",
            "dx0_mps",
            "dy0_mps",
            "q3_x1_mps2",
            "q3_y1_mps2",
            "q3_x0_mps2",
            "q3_y0_mps2",
            "e_recv_ns",
            "e_pub_ns",
        ],
    ),
    (
        "command",
        &[
            "recv_ns",
            "seq",
            "t_s",
            "controller_id",
            "law",
            "u_x_mps2",
            "u_y_mps2",
            "u_law_x_mps2",
            "u_law_y_mps2",
            "applied_seq",
            "c_recv_ns",
            "c_pub_ns",
        ],
    ),
    (
        "actuation",
        &[
            "recv_ns",
            "seq",
            "t_s",
            "u_x_mps2",
            "u_y_mps2",
            "u_nominal_x_mps2",
            "u_nominal_y_mps2",
            "h_m2",
            "flags",
            "active_controller",
            "m_pub_ns",
            "e_recv_ns",
            "e_pub_ns",
            "c_recv_ns",
            "c_pub_ns",
            "a_recv_ns",
            "a_pub_ns",
        ],
    ),
    (
        "status",
        &[
            "recv_ns",
            "seq",
            "stamp_ns",
            "process",
            "pid",
            "state",
            "id",
            "cycles",
            "last_seq",
            "prev_id",
            "memory_locked",
            "du_mps2",
            "compute_p99_ns",
        ],
    ),
    (
        "control",
        &[
            "recv_ns", "seq", "stamp_ns", "kind", "target", "arg", "arg_ns", "arg_f64",
        ],
    ),
    (
        "plan",
        &[
            "recv_ns",
            "seq",
            "published_ns",
            "switch_cycle",
            "request",
            "t0_s",
            "t_end_s",
            "bytes",
        ],
    ),
    (
        "replan",
        &[
            "recv_ns",
            "seq",
            "stamp_ns",
            "request",
            "kind",
            "goal_x_m",
            "goal_y_m",
            "obstacles",
            "lead_s",
            "t_s",
            "t_end_s",
            "solve_ms",
            "switch_cycle",
            "reason",
        ],
    ),
];

/// The fields of one sample, as CSV cells in the order of [`CSV_FILES`].
pub(crate) fn cells(recv_ns: u64, s: &Sample) -> Vec<String> {
    let mut c = vec![recv_ns.to_string()];
    let f = |c: &mut Vec<String>, v: &[f64]| c.extend(v.iter().map(|x| x.to_string()));
    let u = |c: &mut Vec<String>, v: &[u64]| c.extend(v.iter().map(|x| x.to_string()));
    match s {
        Sample::Measurement(m) => {
            u(&mut c, &[m.seq]);
            f(&mut c, &[m.t]);
            f(&mut c, &m.q);
            f(&mut c, &m.u_applied);
            u(&mut c, &[m.deadline_ns, m.chain.m_pub]);
        }
        Sample::Estimate(e) => {
            u(&mut c, &[e.seq]);
            f(&mut c, &[e.t]);
            f(&mut c, &e.q1);
            f(&mut c, &e.q2);
            f(&mut c, &e.q3);
            u(&mut c, &[e.chain.e_recv, e.chain.e_pub]);
        }
        Sample::Command(m) => {
            u(&mut c, &[m.seq]);
            f(&mut c, &[m.t]);
            u(&mut c, &[m.controller_id as u64]);
            c.push(named(m.law, |v| Law::from_code(v).map(Law::name)));
            f(&mut c, &m.u);
            f(&mut c, &m.u_law);
            c.push(match m.applied_seq {
                NO_ACTUATION => String::new(),
                k => k.to_string(),
            });
            u(&mut c, &[m.chain.c_recv, m.chain.c_pub]);
        }
        Sample::Actuation(a) => {
            u(&mut c, &[a.seq]);
            f(&mut c, &[a.t]);
            f(&mut c, &a.u);
            f(&mut c, &a.u_nominal);
            f(&mut c, &[a.h]);
            u(&mut c, &[a.flags as u64, a.active_controller as u64]);
            let h = &a.chain;
            u(
                &mut c,
                &[
                    h.m_pub, h.e_recv, h.e_pub, h.c_recv, h.c_pub, h.a_recv, h.a_pub,
                ],
            );
        }
        Sample::Status(s) => {
            u(&mut c, &[s.seq, s.stamp_ns]);
            c.push(process_name(s.process));
            u(&mut c, &[s.pid as u64]);
            c.push(named(s.state, status_state::name));
            u(
                &mut c,
                &[
                    s.id as u64,
                    s.cycles,
                    s.last_seq,
                    s.prev_id as u64,
                    s.memory_locked as u64,
                ],
            );
            f(&mut c, &[s.du]);
            u(&mut c, &[s.compute_p99_ns]);
        }
        Sample::Control(k) => {
            u(&mut c, &[k.seq, k.stamp_ns]);
            c.push(named(k.kind, control_kind::name));
            // Target 0: every process.
            c.push(match k.target {
                0 => "all".into(),
                t => process_name(t),
            });
            u(&mut c, &[k.arg, k.arg_ns]);
            f(&mut c, &[k.arg_f64]);
        }
        Sample::Plan(p) => {
            u(&mut c, &[p.seq, p.published_ns, p.switch_cycle, p.request]);
            f(&mut c, &[p.t0, p.t_end]);
            u(&mut c, &[p.bytes.len() as u64]);
        }
        Sample::Replan(r) => {
            u(&mut c, &[r.seq, r.stamp_ns, r.request]);
            c.push(named(r.kind, replan_kind::name));
            f(&mut c, &r.goal);
            // Obstacles as `kind:a:b:c:d` joined by `;`.
            c.push(
                r.obstacles
                    .iter()
                    .map(|o| o.map(|x| x.to_string()).join(":"))
                    .collect::<Vec<_>>()
                    .join(";"),
            );
            f(&mut c, &[r.lead_s, r.t_s, r.t_end, r.solve_ms]);
            u(&mut c, &[r.switch_cycle]);
            c.push(r.reason.clone());
        }
    }
    c
}

/// A code's name, or the code itself when it has none.
fn named(code: u32, name: impl Fn(u32) -> Option<&'static str>) -> String {
    name(code).map_or_else(|| code.to_string(), String::from)
}

fn process_name(code: u32) -> String {
    named(code, |v| ProcessKind::from_u32(v).map(ProcessKind::name))
}

/// The columns of a topic.
pub(crate) fn columns(topic: &str) -> &'static [&'static str] {
    CSV_FILES
        .iter()
        .find(|(n, _)| *n == topic)
        .map_or(&[][..], |(_, c)| c)
}

/// What an export wrote.
#[derive(Debug, Clone)]
pub struct Exported {
    /// Files (CSV) or channels (MCAP) written and their rows or messages.
    pub files: Vec<(PathBuf, u64)>,
    /// How reading the log ended.
    pub end: End,
    /// Records read.
    pub records: u64,
}

/// Write every record of `reader` to `dir/<topic>.csv` (`dir` created
/// owner-only, or checked). Files are written beside their targets and
/// renamed when all are complete: a failed export leaves none.
pub fn export_csv(reader: Reader, dir: &Path) -> Result<Exported, RecordError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |e: std::io::Error| RecordError::Io { path, source: e }
    };
    slosh_outfile::prepare_dir(dir)?;
    let mut writers: BTreeMap<&'static str, (csv::Writer<std::fs::File>, Partial, u64)> =
        BTreeMap::new();
    let mut reader = reader;
    // On an error every partial file is dropped, and so removed.
    for r in reader.by_ref() {
        let topic = r.sample.topic();
        if !writers.contains_key(topic) {
            let partial = Partial::create(&dir.join(format!("{topic}.csv")))?;
            let file = partial.file().try_clone().map_err(io(partial.path()))?;
            let mut w = csv::Writer::from_writer(file);
            w.write_record(columns(topic))
                .map_err(|e| io(partial.path())(std::io::Error::other(e)))?;
            writers.insert(topic, (w, partial, 0));
        }
        if let Some((w, partial, n)) = writers.get_mut(topic) {
            w.write_record(cells(r.recv_ns, &r.sample))
                .map_err(|e| io(partial.path())(std::io::Error::other(e)))?;
            *n += 1;
        }
    }
    let mut whole = Vec::new();
    for (_, (mut w, partial, n)) in writers {
        w.flush().map_err(io(partial.path()))?;
        whole.push((partial, n));
    }
    let mut files = Vec::new();
    for (partial, n) in whole {
        let done = partial.path().to_path_buf();
        partial.commit()?;
        files.push((done, n));
    }
    Ok(Exported {
        files,
        end: reader.end().cloned().unwrap_or(End::Complete),
        records: reader.records(),
    })
}
