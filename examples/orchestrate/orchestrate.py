#!/usr/bin/env python3
"""A lab's orchestrator in a page: it finds labrun benches on the network by SiLA 2
discovery, runs a protocol on each of them at once, answers their operator prompts, and
collects every bench's final ledger. It uses only the `sila2` package, the reference SiLA 2
client: it would drive any SiLA 2 server the same way, and knows nothing of labrun but the
feature it offers.

    orchestrate.py PROTOCOL [--benches N] [--uuid UUID ...] [--timeout S]

PROTOCOL is a protocol's file name on the benches (e.g. minimal.proto). It waits until N
benches are found (2 unless given), or the benches of the given UUIDs, and prints one JSON
object: each bench's UUID, name, run id and ledger.
"""
import argparse
import json
import sys
import threading
import time

from sila2.discovery import SilaDiscoveryBrowser


def find_benches(count, uuids, timeout):
    """SiLA 2 servers of type LabrunBench, found by discovery; they are trusted by the
    certificate each announces."""
    browser = SilaDiscoveryBrowser()
    deadline = time.monotonic() + timeout
    while True:
        benches = {}
        for client in browser.clients:
            try:
                if client.SiLAService.ServerType.get() != "LabrunBench":
                    continue
                uuid = client.SiLAService.ServerUUID.get()
            except Exception:  # noqa: BLE001 - a server that went away is no bench
                continue
            if not uuids or uuid in uuids:
                benches[uuid] = client
        wanted = len(uuids) if uuids else count
        if len(benches) >= wanted:
            return dict(list(benches.items())[:wanted])
        if time.monotonic() > deadline:
            raise SystemExit(f"orchestrate: found {len(benches)} of {wanted} benches in {timeout} s")
        time.sleep(0.2)


def run_on(client, protocol, results, uuid):
    """Runs `protocol` on one bench, answering its operator prompts, and keeps its ledger."""
    runner = client.ProtocolRunner
    ex = runner.RunProtocol(ProtocolText="", ProtocolName=protocol, Format="proto")
    for response in ex.subscribe_to_intermediate_responses():
        if response.Progress.Kind == "prompt":
            # A real orchestrator would hand this to a person or a robot arm.
            runner.AnswerOperator(RunId=runner.BenchState.get().RunId)
    while not ex.done:
        time.sleep(0.05)
    r = ex.get_responses()
    results[uuid] = {
        "name": client.SiLAService.ServerName.get(),
        "run": r.RunId,
        "ledger": {t.Tube: t.Location for t in r.Ledger},
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("protocol")
    ap.add_argument("--benches", type=int, default=2)
    ap.add_argument("--uuid", action="append", default=[])
    ap.add_argument("--timeout", type=float, default=30)
    a = ap.parse_args()
    benches = find_benches(a.benches, set(a.uuid), a.timeout)
    results = {}
    threads = [threading.Thread(target=run_on, args=(c, a.protocol, results, u)) for u, c in benches.items()]
    start = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    print(json.dumps({"benches": results, "wall_s": round(time.monotonic() - start, 2)}))
    return 0 if len(results) == len(benches) else 1


if __name__ == "__main__":
    sys.exit(main())
