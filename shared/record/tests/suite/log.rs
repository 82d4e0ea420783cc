//! The log format: what is written is read back exactly; a truncated or
//! damaged log reads up to its last whole record and says where it stopped;
//! the CSV export parses back to the recorded values.

use std::io::Write;
use std::path::Path;

use slosh_record::*;
use slosh_wire::{Actuation, Chain, Command, Control, Estimate, Measurement, Status};

pub(crate) fn header() -> Header {
    Header {
        format: FORMAT_VERSION,
        slosh_version: "0.1.0".into(),
        git_rev: "abc".into(),
        layout_tag: "tag".into(),
        run: "t".into(),
        mode: "lockstep".into(),
        scenario_path: "s.toml".into(),
        scenario_text: "name = \"s\"\n".into(),
        controller: "tsmc".into(),
        cbf: "closed-form".into(),
        created_unix_ms: 1,
        created_monotonic_ns: 0,
    }
}

/// Awkward floats on purpose: they must survive bincode and the CSV.
pub(crate) fn records(n: u64) -> Vec<Record> {
    let mut v = Vec::new();
    for k in 0..n {
        let t = k as f64 * 1e-3;
        let x = (k as f64 * 0.7).sin() / 3.0 + 1e-300;
        let chain = Chain {
            m_pub: 1000 + k,
            e_recv: 2000 + k,
            ..Default::default()
        };
        v.push(Record {
            recv_ns: 10 * k,
            sample: Sample::Measurement(Measurement {
                seq: k,
                t,
                q: [x, -x, 0.1 + x, f64::MIN_POSITIVE],
                u_applied: [1.0 / 3.0, -2.0 / 7.0],
                deadline_ns: 5 * k,
                chain,
            }),
        });
        v.push(Record {
            recv_ns: 10 * k + 1,
            sample: Sample::Estimate(Estimate {
                seq: k,
                t,
                q1: [x; 4],
                q2: [-x; 4],
                q3: [x * 1e7; 4],
                chain,
            }),
        });
        v.push(Record {
            recv_ns: 10 * k + 2,
            sample: Sample::Command(Command {
                seq: k,
                t,
                controller_id: 1 + (k % 2) as u32,
                law: 3,
                u: [x, 2.0 * x],
                u_law: [x, 3.0 * x],
                applied_seq: k.wrapping_sub(1),
                chain,
            }),
        });
        v.push(Record {
            recv_ns: 10 * k + 3,
            sample: Sample::Actuation(Actuation {
                seq: k,
                t,
                u: [x, -x],
                u_nominal: [x * 0.5, x],
                h: 1e-4 - x * 1e-9,
                flags: (k % 3) as u32,
                active_controller: 1,
                chain,
                basis: slosh_wire::Basis::single(k, 1, k),
            }),
        });
        if k % 100 == 0 {
            v.push(Record {
                recv_ns: 10 * k + 4,
                sample: Sample::Status(Status {
                    seq: k / 100,
                    process: slosh_wire::ProcessKind::Safety as u32,
                    state: slosh_wire::status_state::SWITCHED,
                    cycles: k,
                    du: x,
                    ..Default::default()
                }),
            });
            v.push(Record {
                recv_ns: 10 * k + 5,
                sample: Sample::Control(Control {
                    seq: k,
                    kind: slosh_wire::control_kind::STOP,
                    arg_f64: -x,
                    ..Default::default()
                }),
            });
        }
    }
    v.push(Record {
        recv_ns: 7,
        sample: Sample::Replan(ReplanMessage {
            seq: 1,
            stamp_ns: 2,
            request: 3,
            kind: 2,
            goal: [9.0, 4.0],
            obstacles: vec![[1.0, 6.0, 6.2, -1.5, 0.5]],
            lead_s: 1.0,
            t_s: 3.0,
            t_end: 11.5,
            solve_ms: 250.5,
            switch_cycle: 3000,
            reason: "late, by \"1.2 s\", sorry".into(),
        }),
    });
    v
}

pub(crate) fn write(path: &Path, recs: &[Record]) -> u64 {
    let mut w = Writer::create(path, &header()).unwrap();
    for r in recs {
        w.push(r).unwrap();
    }
    w.finish().unwrap().1
}

fn read_all(path: &Path) -> (Vec<Record>, End) {
    let mut r = Reader::open(path).unwrap();
    assert_eq!(r.header(), &header());
    let v: Vec<Record> = r.by_ref().collect();
    (v, r.end().cloned().unwrap())
}

#[test]
fn what_is_written_is_read_back_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.slog");
    let recs = records(3000);
    let bytes = write(&p, &recs);
    assert_eq!(bytes, std::fs::metadata(&p).unwrap().len());
    // More than one chunk: the writer flushed along the way.
    assert!(bytes as usize > 3 * CHUNK_BYTES);
    let (back, end) = read_all(&p);
    assert_eq!(end, End::Complete);
    assert_eq!(back, recs);
}

/// Byte offsets where each record's frame starts (after magic + header).
fn frame_starts(path: &Path, n: usize) -> Vec<u64> {
    let bytes = std::fs::read(path).unwrap();
    let mut at = 8usize;
    let mut starts = Vec::new();
    // Header frame, then n records.
    for i in 0..=n {
        if i > 0 {
            starts.push(at as u64);
        }
        let len = u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
        at += 8 + len;
    }
    // Then the end marker, an empty frame.
    assert_eq!(&bytes[at..], &[0u8; 8][..], "the end marker");
    starts
}

#[test]
fn a_truncated_log_reads_up_to_its_last_whole_record() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.slog");
    let recs = records(200);
    write(&p, &recs);
    let starts = frame_starts(&p, recs.len());
    let full = std::fs::read(&p).unwrap();
    // Cut inside the length word, inside the checksum, inside the payload.
    for (i, cut) in [(150usize, 2u64), (151, 6), (120, 11)] {
        let at = starts[i] + cut;
        let q = dir.path().join(format!("cut{i}.slog"));
        std::fs::write(&q, &full[..at as usize]).unwrap();
        let (back, end) = read_all(&q);
        assert_eq!(back, recs[..i], "cut in record {i}");
        assert_eq!(end, End::Truncated { offset: starts[i] });
        assert!(end
            .describe(i as u64)
            .contains(&format!("byte {}", starts[i])));
    }
    // Cut exactly between records (a writer stopped between chunks): every
    // record up to there, and the log says it was cut (format 3 called
    // this complete).
    let q = dir.path().join("between.slog");
    std::fs::write(&q, &full[..starts[100] as usize]).unwrap();
    let (back, end) = read_all(&q);
    assert_eq!(back, recs[..100]);
    assert_eq!(
        end,
        End::Cut {
            offset: starts[100]
        }
    );
    assert!(
        end.describe(100).contains("without its end marker"),
        "{}",
        end.describe(100)
    );
    // Anything after the end marker is not a log's.
    let q = dir.path().join("after.slog");
    let mut more = full.clone();
    more.extend_from_slice(&full[starts[0] as usize..starts[1] as usize]);
    std::fs::write(&q, &more).unwrap();
    let (back, end) = read_all(&q);
    assert_eq!(back, recs);
    assert!(
        matches!(end, End::Corrupt { ref reason, .. } if reason.contains("after the end marker")),
        "{end:?}"
    );
}

#[test]
fn a_flipped_byte_stops_reading_at_the_damaged_record() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.slog");
    let recs = records(200);
    write(&p, &recs);
    let starts = frame_starts(&p, recs.len());
    let mut bytes = std::fs::read(&p).unwrap();
    // A payload byte of record 77.
    bytes[starts[77] as usize + 8 + 3] ^= 0x10;
    let q = dir.path().join("flip.slog");
    std::fs::write(&q, &bytes).unwrap();
    let (back, end) = read_all(&q);
    assert_eq!(back, recs[..77]);
    match end {
        End::Corrupt { offset, reason } => {
            assert_eq!(offset, starts[77]);
            assert!(reason.contains("checksum"), "{reason}");
        }
        e => panic!("{e:?}"),
    }
    // A flipped length makes the frame run past the end or fail its sum.
    let mut bytes = std::fs::read(&p).unwrap();
    bytes[starts[10] as usize + 1] ^= 0x01;
    std::fs::write(&q, &bytes).unwrap();
    let (back, end) = read_all(&q);
    assert_eq!(back, recs[..10]);
    assert!(!matches!(end, End::Complete), "{end:?}");
}

#[test]
fn not_a_log_is_refused_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.slog");
    std::fs::File::create(&p)
        .unwrap()
        .write_all(b"name = \"sec43\"\n")
        .unwrap();
    let e = Reader::open(&p).err().unwrap().to_string();
    assert!(e.contains("x.slog") && e.contains("not a slosh log"), "{e}");
    assert_eq!(e.lines().count(), 1);
}

fn parse_f(s: &str) -> f64 {
    s.parse().unwrap_or_else(|_| panic!("not a float: {s}"))
}

#[test]
fn the_csv_export_parses_back_to_the_recorded_values() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.slog");
    let recs = records(500);
    write(&p, &recs);
    let out = dir.path().join("csv");
    let done = export_csv(Reader::open(&p).unwrap(), &out).unwrap();
    assert_eq!(done.end, End::Complete);
    assert_eq!(done.records, recs.len() as u64);
    let rows = |name: &str| -> Vec<csv::StringRecord> {
        let mut r = csv::Reader::from_path(out.join(format!("{name}.csv"))).unwrap();
        let cols: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
        let want = CSV_FILES.iter().find(|(n, _)| *n == name).unwrap().1;
        assert_eq!(cols, want, "{name} header");
        r.records().map(|x| x.unwrap()).collect()
    };
    let (m, e, c, a) = (
        rows("measurement"),
        rows("estimate"),
        rows("command"),
        rows("actuation"),
    );
    assert_eq!((m.len(), e.len(), c.len(), a.len()), (500, 500, 500, 500));
    let (mut im, mut ie, mut ic, mut ia) = (0, 0, 0, 0);
    for r in &recs {
        match &r.sample {
            Sample::Measurement(x) => {
                let row = &m[im];
                im += 1;
                assert_eq!(row[0].parse::<u64>().unwrap(), r.recv_ns);
                assert_eq!(row[1].parse::<u64>().unwrap(), x.seq);
                assert_eq!(parse_f(&row[2]).to_bits(), x.t.to_bits());
                for i in 0..4 {
                    assert_eq!(parse_f(&row[3 + i]).to_bits(), x.q[i].to_bits());
                }
                for i in 0..2 {
                    assert_eq!(parse_f(&row[7 + i]).to_bits(), x.u_applied[i].to_bits());
                }
                assert_eq!(row[10].parse::<u64>().unwrap(), x.chain.m_pub);
            }
            Sample::Estimate(x) => {
                let row = &e[ie];
                ie += 1;
                for i in 0..4 {
                    assert_eq!(parse_f(&row[3 + i]).to_bits(), x.q1[i].to_bits());
                    assert_eq!(parse_f(&row[7 + i]).to_bits(), x.q2[i].to_bits());
                    assert_eq!(parse_f(&row[11 + i]).to_bits(), x.q3[i].to_bits());
                }
            }
            Sample::Command(x) => {
                let row = &c[ic];
                ic += 1;
                assert_eq!(row[3].parse::<u32>().unwrap(), x.controller_id);
                // Codes by name, "none" empty.
                assert_eq!(&row[4], "lqr");
                match x.applied_seq {
                    slosh_wire::NO_ACTUATION => assert_eq!(&row[9], ""),
                    k => assert_eq!(row[9].parse::<u64>().unwrap(), k),
                }
                for i in 0..2 {
                    assert_eq!(parse_f(&row[5 + i]).to_bits(), x.u[i].to_bits());
                    assert_eq!(parse_f(&row[7 + i]).to_bits(), x.u_law[i].to_bits());
                }
            }
            Sample::Actuation(x) => {
                let row = &a[ia];
                ia += 1;
                for i in 0..2 {
                    assert_eq!(parse_f(&row[3 + i]).to_bits(), x.u[i].to_bits());
                    assert_eq!(parse_f(&row[5 + i]).to_bits(), x.u_nominal[i].to_bits());
                }
                assert_eq!(parse_f(&row[7]).to_bits(), x.h.to_bits());
                assert_eq!(row[8].parse::<u32>().unwrap(), x.flags);
            }
            Sample::Replan(x) => {
                let row = &rows("replan")[0];
                assert_eq!(&row[4], "accepted");
                assert_eq!(&row[13], x.reason.as_str());
                assert_eq!(&row[7], "1:6:6.2:-1.5:0.5");
            }
            _ => {}
        }
    }
    let (status, control) = (rows("status"), rows("control"));
    assert_eq!((&status[0][3], &status[0][5]), ("safety", "switched"));
    assert_eq!((&control[0][3], &control[0][4]), ("stop", "all"));
    // Nothing half-written is left.
    for f in std::fs::read_dir(&out).unwrap() {
        let n = f.unwrap().file_name().to_string_lossy().into_owned();
        assert!(n.ends_with(".csv"), "{n}");
    }
}

/// A log of format 4 (before the header kept its monotonic start) is
/// refused naming its version, not as an unreadable header.
#[test]
fn a_log_of_another_format_version_is_refused_naming_it() {
    #[derive(serde::Serialize)]
    struct HeaderV4 {
        format: u32,
        slosh_version: String,
        git_rev: String,
        layout_tag: String,
        run: String,
        mode: String,
        scenario_path: String,
        scenario_text: String,
        controller: String,
        cbf: String,
        created_unix_ms: u64,
    }
    let h = header();
    let old = HeaderV4 {
        format: 4,
        slosh_version: h.slosh_version,
        git_rev: h.git_rev,
        layout_tag: h.layout_tag,
        run: h.run,
        mode: h.mode,
        scenario_path: h.scenario_path,
        scenario_text: h.scenario_text,
        controller: h.controller,
        cbf: h.cbf,
        created_unix_ms: h.created_unix_ms,
    };
    let payload = bincode::serde::encode_to_vec(&old, bincode::config::standard()).unwrap();
    let mut bytes = MAGIC.to_vec();
    bytes.extend((payload.len() as u32).to_le_bytes());
    bytes.extend(crc32fast::hash(&payload).to_le_bytes());
    bytes.extend(&payload);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("v4.slog");
    std::fs::write(&path, bytes).unwrap();
    let e = Reader::open(&path).err().expect("refused").to_string();
    assert!(e.contains("format version 4 (this build reads 5)"), "{e}");
}
