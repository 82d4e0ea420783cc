//! The live view of a running stack: a WebSocket client offering the
//! `foxglove.websocket.v1` subprotocol (and `foxglove.sdk.v1`, the name the
//! foxglove crate's server speaks for the same protocol) connects to
//! `slosh run --live`, reads the advertised channels and their schemas,
//! subscribes, and receives the run's samples at the decimated rate; the
//! run still completes its move.

use std::net::{TcpListener, TcpStream};
use std::time::{Duration, Instant};

use serde_json::Value;
use slosh_integration::*;
use tungstenite::client::IntoClientRequest;
use tungstenite::http::HeaderValue;
use tungstenite::Message;

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

type Ws = tungstenite::WebSocket<TcpStream>;

/// Connect (the server starts with the recorder: retry for a while).
fn connect(port: u16) -> (Ws, String) {
    let t0 = Instant::now();
    loop {
        let mut req = format!("ws://127.0.0.1:{port}")
            .into_client_request()
            .unwrap();
        req.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            HeaderValue::from_static("foxglove.websocket.v1, foxglove.sdk.v1"),
        );
        if let Ok(tcp) = TcpStream::connect(("127.0.0.1", port)) {
            tcp.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
            if let Ok((ws, resp)) = tungstenite::client(req, tcp) {
                let proto = resp
                    .headers()
                    .get("sec-websocket-protocol")
                    .map(|v| v.to_str().unwrap().to_string())
                    .unwrap_or_default();
                return (ws, proto);
            }
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no live view on {port}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn text(ws: &mut Ws) -> Value {
    loop {
        match ws.read().expect("read") {
            Message::Text(t) => return serde_json::from_str(&t).unwrap(),
            Message::Ping(_) | Message::Pong(_) => continue,
            m => panic!("expected a text message, got {m:?}"),
        }
    }
}

#[test]
fn a_foxglove_client_watches_a_running_move() {
    let _serial = serial();
    let port = free_port();
    let run = run_name("live");
    let out_dir = scratch("live");
    let out = out_dir.display().to_string();
    let log = out_dir.join("live.slog").display().to_string();
    let sec43 = scenario("sec43").display().to_string();
    let addr = format!("127.0.0.1:{port}");
    let child = spawn_slosh_run(&[
        &sec43,
        "--run",
        &run,
        "--out",
        &out,
        "--live",
        &addr,
        "--record",
        &log,
        "--no-probe",
        "--json",
    ]);
    let (mut ws, proto) = connect(port);
    assert!(proto.starts_with("foxglove."), "subprotocol {proto}");
    let info = text(&mut ws);
    assert_eq!(info["op"], "serverInfo", "{info}");
    assert_eq!(info["name"], "slosh");
    let mut channels: Vec<Value> = Vec::new();
    while channels.len() < 5 {
        let m = text(&mut ws);
        assert_eq!(m["op"], "advertise", "{m}");
        channels.extend(m["channels"].as_array().unwrap().iter().cloned());
    }
    let find = |topic: &str| {
        channels
            .iter()
            .find(|c| c["topic"] == topic)
            .unwrap_or_else(|| panic!("{topic} not advertised: {channels:?}"))
            .clone()
    };
    for topic in ["/container", "/sloshing", "/input", "/safety", "/latency"] {
        let c = find(topic);
        assert_eq!(c["encoding"], "json");
        assert_eq!(c["schemaEncoding"], "jsonschema");
        let schema: Value = serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
        assert!(schema["properties"]["t"].is_object(), "{topic}: {schema}");
    }
    let (slosh_id, input_id) = (
        find("/sloshing")["id"].clone(),
        find("/input")["id"].clone(),
    );
    let sub = serde_json::json!({"op": "subscribe", "subscriptions": [
        {"id": 1, "channelId": slosh_id}, {"id": 2, "channelId": input_id}]});
    ws.send(Message::text(sub.to_string())).unwrap();
    // A client naming 300 channels that do not exist is told so; the
    // run's log does not get a line for each (it got one per id).
    let bogus: Vec<Value> = (0..300)
        .map(|i| serde_json::json!({"id": 100 + i, "channelId": 900_000 + i}))
        .collect();
    let sub = serde_json::json!({"op": "subscribe", "subscriptions": bogus});
    ws.send(Message::text(sub.to_string())).unwrap();

    // Two seconds of messages from the first one (the loop starts after
    // planning and start-up; the server is up before): η̄ under its limit,
    // |u| within the actuator bound, times increasing at the decimated
    // 50 Hz; each compared with the recording once the run is over.
    let s = slosh_scenario::Scenario::load(scenario("sec43")).unwrap();
    let u_hard = s.limits.u_hard();
    let (mut eta_t, mut n_u) = (Vec::new(), 0);
    let mut received: Vec<(u32, Value)> = Vec::new();
    let mut t0: Option<Instant> = None;
    let started = Instant::now();
    while t0.is_none_or(|t| t.elapsed() < Duration::from_secs(2)) {
        assert!(started.elapsed() < Duration::from_secs(60), "no messages");
        let Message::Binary(b) = ws.read().unwrap() else {
            continue;
        };
        assert_eq!(b[0], 0x01, "messageData opcode");
        t0.get_or_insert_with(Instant::now);
        let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
        // Log time in Unix time, as an exported recording's: within a
        // second of the wall clock when it arrives.
        let log_time = u64::from_le_bytes(b[5..13].try_into().unwrap());
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64;
        assert!(
            now.abs_diff(log_time) < 1_000_000_000,
            "log time {log_time} ns, wall clock {now} ns"
        );
        let v: Value = serde_json::from_slice(&b[13..]).unwrap();
        match sub {
            1 => {
                let (eta, max) = (
                    v["eta_bar"].as_f64().unwrap(),
                    v["eta_max"].as_f64().unwrap(),
                );
                assert!((0.0..=max).contains(&eta), "{v}");
                eta_t.push(v["t"].as_f64().unwrap());
            }
            2 => {
                for k in ["ux", "uy"] {
                    assert!(v[k].as_f64().unwrap().abs() <= u_hard, "{v}");
                }
                n_u += 1;
            }
            s => panic!("subscription {s}"),
        }
        received.push((sub, v));
    }
    assert!(
        eta_t.len() >= 50 && n_u >= 50,
        "{} η̄, {n_u} u messages in 2 s",
        eta_t.len()
    );
    assert!(
        eta_t.windows(2).all(|w| w[1] > w[0]),
        "times not increasing"
    );
    // Every 20th cycle: each gap a whole number of 20-cycle steps. Logging
    // never blocks the loop, so a client that falls behind may lose one
    // (CI once saw 1 of 100 lost); nearly all gaps are exactly one step.
    let steps: Vec<f64> = eta_t.windows(2).map(|w| (w[1] - w[0]) / 0.02).collect();
    assert!(
        steps
            .iter()
            .all(|s| (s - s.round()).abs() < 1e-6 && s.round() >= 1.0),
        "not on the 20-cycle grid: {steps:?}"
    );
    let single = steps.iter().filter(|s| s.round() == 1.0).count();
    assert!(
        single * 10 >= steps.len() * 9,
        "{single} of {} gaps are one 20-cycle step",
        steps.len()
    );
    ws.close(None).ok();
    drop(ws);

    // The move completed as without a viewer.
    let o = wait_output(child, Duration::from_secs(120), "slosh run --live");
    let r = finished(&o, &[]).expect("run JSON");
    let stderr = String::from_utf8_lossy(&o.stderr);
    let flood = stderr
        .lines()
        .filter(|l| l.contains("unknown channel"))
        .count();
    assert_eq!(
        flood, 0,
        "{flood} log lines about the client's unknown channels"
    );
    assert!(
        r["final_error"].as_f64().unwrap() < 0.02,
        "{}",
        r["final_error"]
    );
    assert!(
        r["recorder"]["live_published"].as_u64().unwrap() > 0,
        "{}",
        r["recorder"]
    );

    // Every message received carries exactly what the recording holds for
    // its cycle: the measured sloshing, its η̄, the applied input.
    let params = slosh_model::Params::from_config(&s.model).unwrap();
    let mut meas = std::collections::BTreeMap::new();
    let mut act = std::collections::BTreeMap::new();
    for rec in slosh_record::Reader::open(std::path::Path::new(&log)).unwrap() {
        match rec.sample {
            slosh_record::Sample::Measurement(m) => {
                meas.insert(m.seq, m);
            }
            slosh_record::Sample::Actuation(a) => {
                act.insert(a.seq, a);
            }
            _ => {}
        }
    }
    // JSON has no NaN: the server sends null for it.
    let bits = |v: &Value, k: &str| v[k].as_f64().map(f64::to_bits);
    let want = |x: f64| x.is_finite().then(|| x.to_bits());
    for (sub, v) in &received {
        let k = (v["t"].as_f64().unwrap() * s.loop_.rate_hz).round() as u64;
        let m = meas
            .get(&k)
            .unwrap_or_else(|| panic!("cycle {k} not recorded"));
        assert_eq!(bits(v, "t"), want(m.t), "cycle {k}");
        if *sub == 1 {
            assert_eq!(bits(v, "x1"), want(m.q[0]), "x1 at {k}");
            assert_eq!(bits(v, "y1"), want(m.q[1]), "y1 at {k}");
            let eta = slosh_model::height::eta_bar(&params, m.q[0], m.q[1]);
            assert_eq!(bits(v, "eta_bar"), want(eta), "η̄ at {k}");
        } else {
            let a = act
                .get(&k)
                .unwrap_or_else(|| panic!("actuation {k} not recorded"));
            assert_eq!(bits(v, "ux"), want(a.u[0]), "ux at {k}");
            assert_eq!(bits(v, "uy"), want(a.u[1]), "uy at {k}");
            assert_eq!(
                bits(v, "ux_nominal"),
                want(a.u_nominal[0]),
                "ux_nominal at {k}"
            );
        }
    }
}

#[test]
fn a_live_client_that_never_reads_does_not_fail_a_lockstep_run() {
    // Before: the recorder waited for that client's sends at the end and
    // was killed ("recorder did not stop"): exit 1, no JSON.
    let _serial = serial();
    let port = free_port();
    let run = run_name("liveslow");
    let out_dir = scratch("liveslow");
    let out = out_dir.display().to_string();
    let sec43 = scenario("sec43").display().to_string();
    let addr = format!("127.0.0.1:{port}");
    let child = spawn_slosh_run(&[
        &sec43,
        "--mode",
        "lockstep",
        "--duration",
        "120",
        "--run",
        &run,
        "--out",
        &out,
        "--live",
        &addr,
        "--no-probe",
        "--json",
    ]);
    let (mut ws, _) = connect(port);
    // A small receive buffer, so the server's sends back up at once.
    let fd = std::os::fd::AsRawFd::as_raw_fd(ws.get_ref());
    let small: libc::c_int = 4096;
    // SAFETY: setsockopt(2) on our own socket with an int of its size.
    let rc = unsafe {
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&small as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    assert_eq!(rc, 0, "SO_RCVBUF");
    assert_eq!(text(&mut ws)["op"], "serverInfo");
    let mut ids: Vec<Value> = Vec::new();
    while ids.len() < 5 {
        let m = text(&mut ws);
        assert_eq!(m["op"], "advertise", "{m}");
        ids.extend(
            m["channels"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| c["id"].clone()),
        );
    }
    let subs: Vec<Value> = ids
        .iter()
        .enumerate()
        .map(|(i, id)| serde_json::json!({"id": i + 1, "channelId": id}))
        .collect();
    let sub = serde_json::json!({"op": "subscribe", "subscriptions": subs});
    ws.send(Message::text(sub.to_string())).unwrap();
    // From here on the client never reads.
    let o = wait_output(child, Duration::from_secs(180), "slosh run");
    let r = finished(&o, &[]).expect("the run's JSON");
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(r["cycles"], 120_000, "the whole run");
    let rec = &r["recorder"];
    // 120 s at 50 Hz on five channels, published whether or not read.
    assert_eq!(rec["live_published"], 30_000, "{rec}");
    assert!(rec["live_clients_cut"].is_u64(), "{rec}");
    assert!(out_dir.join("run.json").exists(), "run.json written");
    drop(ws);
}

#[test]
fn the_live_view_stays_open_for_its_grace_after_the_run() {
    let _serial = serial();
    let port = free_port();
    let run = run_name("livegrace");
    let out_dir = scratch("livegrace");
    let out = out_dir.display().to_string();
    let sec43 = scenario("sec43").display().to_string();
    let addr = format!("127.0.0.1:{port}");
    let grace = 4.0;
    let child = spawn_slosh_run(&[
        &sec43,
        "--mode",
        "lockstep",
        "--duration",
        "0.5",
        "--run",
        &run,
        "--out",
        &out,
        "--live",
        &addr,
        "--live-grace",
        &grace.to_string(),
        "--no-probe",
        "--json",
    ]);
    // The plant writes its report when the run is over.
    let t0 = Instant::now();
    while !out_dir.join("plant.json").is_file() {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "the run never ended"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let ended = Instant::now();
    // After the run a client still connects and is served.
    let (mut ws, _) = connect(port);
    assert_eq!(text(&mut ws)["op"], "serverInfo");
    assert!(
        ended.elapsed() < Duration::from_secs_f64(grace),
        "connected only {:?} after the run",
        ended.elapsed()
    );
    drop(ws);
    let o = wait_output(child, Duration::from_secs(60), "slosh run");
    let open = ended.elapsed();
    let r = finished(&o, &[]).expect("the run's JSON");
    assert_eq!(o.status.code(), Some(0), "{r}");
    assert_eq!(r["cycles"], 500, "{r}");
    // Open for the grace, and closed soon after it.
    assert!(
        open >= Duration::from_secs_f64(grace - 0.5) && open < Duration::from_secs_f64(grace + 5.0),
        "the run ended {open:?} after its loop"
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("stays open 4 s after the run"), "{err}");
    let _ = std::fs::remove_dir_all(&out_dir);
}
