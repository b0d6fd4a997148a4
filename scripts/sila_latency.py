#!/usr/bin/env python3
"""Measures labrun's SiLA 2 server against the issue's targets, on loopback:
- unobservable calls: a property read (ServerName) and CheckProtocol, p50/p95 of each;
- how long after the journal records a step the BenchState subscription shows it: from
  the `wall_ms` of the page's Server-Sent Event for the step (published right after the
  journal wrote its record) to the sila2 client's callback with that step number.

    target/sila-venv/bin/python scripts/sila_latency.py [LABRUN]

LABRUN is the binary (target/release/labrun unless given); it is started as
`labrun serve --sila` on free ports, with --realtime so that steps come apart in time.
Prints one JSON object. An evaluation command, not a test: the figures go in the notes.
"""
import json
import pathlib
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request

from sila2.client import SilaClient


def quantiles(v):
    v = sorted(v)
    return {"n": len(v), "p50_ms": round(v[len(v) // 2], 3), "p95_ms": round(v[int(0.95 * (len(v) - 1))], 3),
            "max_ms": round(v[-1], 3)}


def main():
    root = pathlib.Path(__file__).resolve().parent.parent
    labrun = sys.argv[1] if len(sys.argv) > 1 else str(root / "target" / "release" / "labrun")
    runs = tempfile.mkdtemp(prefix="sila-latency-")
    serve = subprocess.Popen(
        [labrun, "serve", "--listen", "127.0.0.1:0", "--sila", "127.0.0.1:0", "--insecure", "--no-discovery",
         "--realtime", "--runs", runs],
        cwd=root, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    web = port = None
    for line in serve.stdout:
        if m := re.match(r"labrun serve: (http://\S+)/$", line.strip()):
            web = m.group(1)
        if m := re.match(r"labrun serve: SiLA 2 server on \S+:(\d+) ", line):
            port = int(m.group(1))
            break
    try:
        c = SilaClient("127.0.0.1", port, insecure=True)
        text = (root / "protocols" / "minimal.proto").read_text(encoding="utf-8")
        for _ in range(20):  # warm
            c.SiLAService.ServerName.get()
        reads = []
        for _ in range(500):
            t = time.perf_counter()
            c.SiLAService.ServerName.get()
            reads.append((time.perf_counter() - t) * 1000)
        checks = []
        for _ in range(100):
            t = time.perf_counter()
            c.ProtocolRunner.CheckProtocol(ProtocolText=text, Format="proto")
            checks.append((time.perf_counter() - t) * 1000)

        # The page's events, with the wall clock each was published at.
        published = {}

        def sse():
            with urllib.request.urlopen(web + "/api/events") as r:
                kind = None
                for raw in r:
                    line = raw.decode("utf-8").rstrip("\n")
                    if line.startswith("event: "):
                        kind = line[7:]
                    elif line.startswith("data: ") and kind == "step":
                        d = json.loads(line[6:])
                        published.setdefault(d["n"], d["wall_ms"])

        threading.Thread(target=sse, daemon=True).start()
        seen = {}

        def on_state(state):
            now = time.time() * 1000
            if state.StepNumber and state.StepNumber not in seen:
                seen[state.StepNumber] = now

        sub = c.ProtocolRunner.BenchState.subscribe()
        sub.add_callback(on_state)
        time.sleep(0.5)
        ex = c.ProtocolRunner.RunProtocol(ProtocolText="", ProtocolName="minimal.proto", Format="proto")
        while not ex.done:
            time.sleep(0.1)
        time.sleep(0.5)
        sub.cancel()
        lags = [seen[n] - published[n] for n in sorted(published) if n in seen]
        print(json.dumps({
            "property_read": quantiles(reads),
            "check_protocol": quantiles(checks),
            "bench_state_after_journal": quantiles(lags) if lags else None,
            "steps_matched": len(lags),
            "steps": len(published),
        }))
    finally:
        serve.terminate()
        serve.wait(timeout=30)


if __name__ == "__main__":
    main()
