#!/usr/bin/env python3
"""The flight recorder's and the live view's cost to the loop: realtime runs
of sec43 with recording off, on (`--record`), and on with the live view
(`--record --live`, a Foxglove WebSocket viewer subscribed to every
channel), in rotation so all three see the same minutes of noise
(docs/results.md, "Recording on and off").

Usage (after `cargo build --workspace --release`):
    python3 bench/scripts/record_overhead.py [--rounds 3] [--secs 20] [--hog]

Reports per run: end-to-end p50/p99/p99.9/p99.99/max, stack and machine
misses, the recorder's kept and lost samples, live messages received; then
the median over runs of each percentile per arm and the ratios to "off".
"""
import base64
import json
import os
import socket
import statistics
import struct
import subprocess
import sys
import threading
import time

SLOSH = "target/release/slosh"
SCN = "deploy/scenarios/sec43.toml"
ARMS = ("off", "record", "live")


def ws_viewer(port, stop, got):
    """A minimal WebSocket client (stdlib): subscribe to every advertised
    channel, count the binary messageData frames until `stop` is set."""
    t0 = time.time()
    while not stop.is_set():
        try:
            s = socket.create_connection(("127.0.0.1", port), timeout=1)
            break
        except OSError:
            if time.time() - t0 > 30:
                return
            time.sleep(0.1)
    else:
        return
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
               f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
               "Sec-WebSocket-Protocol: foxglove.websocket.v1, foxglove.sdk.v1\r\n\r\n").encode())
    buf = b""
    while b"\r\n\r\n" not in buf:
        buf += s.recv(4096)
    buf = buf.split(b"\r\n\r\n", 1)[1]
    s.settimeout(0.5)

    def frame():
        nonlocal buf
        while True:
            if len(buf) >= 2:
                n, off = buf[1] & 0x7F, 2
                if n == 126:
                    n, off = struct.unpack(">H", buf[2:4])[0], 4
                elif n == 127:
                    n, off = struct.unpack(">Q", buf[2:10])[0], 10
                if len(buf) >= off + n:
                    op, data, buf = buf[0] & 0x0F, buf[off:off + n], buf[off + n:]
                    return op, data
            chunk = s.recv(65536)
            if not chunk:
                raise ConnectionError("closed")
            buf += chunk

    def send_text(text):
        data, mask = text.encode(), os.urandom(4)
        head = bytes([0x81]) + (bytes([0x80 | len(data)]) if len(data) < 126
                                else bytes([0x80 | 126]) + struct.pack(">H", len(data)))
        s.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    subscribed = False
    while not stop.is_set():
        try:
            op, data = frame()
        except socket.timeout:
            continue
        except OSError:
            break
        if op == 1 and not subscribed:
            m = json.loads(data)
            if m.get("op") == "advertise":
                subs = [{"id": i + 1, "channelId": c["id"]} for i, c in enumerate(m["channels"])]
                send_text(json.dumps({"op": "subscribe", "subscriptions": subs}))
                subscribed = True
        elif op == 2:
            got[0] += 1
    s.close()


def one(arm, i, secs, hog):
    run = f"recov{os.getpid()}-{i}-{arm}"
    out = f"runs/{run}"
    args = [SLOSH, "run", SCN, "--cbf", "closed-form", "--duration", str(secs), "--run", run,
            "--out", out, "--json", "--no-probe"]
    port = 18765 + i
    if arm != "off":
        args += ["--record", f"{out}.slog"]
    if arm == "live":
        args += ["--live", f"127.0.0.1:{port}"]
    h = subprocess.Popen(["taskset", "-c", "0", "sh", "-c", "while :; do :; done"]) if hog else None
    stop, got = threading.Event(), [0]
    viewer = None
    try:
        if arm == "live":
            viewer = threading.Thread(target=ws_viewer, args=(port, stop, got))
            viewer.start()
        p = subprocess.run(args, capture_output=True, text=True)
    finally:
        stop.set()
        if viewer:
            viewer.join()
        if h:
            h.kill()
    r = json.loads(p.stdout)
    if arm != "off":
        os.remove(f"{out}.slog")
    rec = r.get("recorder") or {}
    lat = r["latency_us"]
    return {
        "arm": arm,
        "p50": lat["p50"], "p99": lat["p99"], "p999": lat["p999"], "p9999": lat["p9999"],
        "max": lat["max"], "stack": r["misses_stack"], "machine": r["misses_machine"],
        "kept": sum((rec.get("kept") or {}).values()) if rec else None,
        "lost": sum((rec.get("lost") or {}).values()) if rec else None,
        "live_msgs": got[0] if arm == "live" else None,
    }


def main():
    a = sys.argv[1:]
    rounds = int(a[a.index("--rounds") + 1]) if "--rounds" in a else 3
    secs = float(a[a.index("--secs") + 1]) if "--secs" in a else 20.0
    hog = "--hog" in a
    runs = []
    for i in range(rounds):
        for arm in ARMS:
            runs.append(one(arm, i, secs, hog))
            x = runs[-1]
            print(f"{arm:6}  p50 {x['p50']:7.1f}  p99 {x['p99']:7.1f}  p99.9 {x['p999']:7.1f}  "
                  f"p99.99 {x['p9999']:7.1f}  max {x['max']:8.1f}  misses {x['stack']}/{x['machine']}  "
                  f"kept {x['kept']} lost {x['lost']} live msgs {x['live_msgs']}", flush=True)
    for q in ("p50", "p99", "p999", "p9999", "max"):
        med = {arm: statistics.median(r[q] for r in runs if r["arm"] == arm) for arm in ARMS}
        print(f"median {q:5}: off {med['off']:8.1f}  record {med['record']:8.1f}  "
              f"live {med['live']:8.1f}  record/off {med['record'] / med['off']:.2f}  "
              f"live/off {med['live'] / med['off']:.2f}")


if __name__ == "__main__":
    main()
