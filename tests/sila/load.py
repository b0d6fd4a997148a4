"""Load and hostile requests on `labrun serve --sila` while a run goes on, with raw gRPC
(grpcio, no SiLA client library, which would refuse most of them before sending). Prints
what it saw as JSON for tests/sila.rs to check.

    load.py HOST PORT ROOT

While dna_extraction.proto runs on the bench (started with RunProtocol by its name):
- 50 clients each subscribe to the BenchState property and count what they receive;
- 1,000 hostile requests go to the server, each recorded with its gRPC status and, where
  it carries one, its SiLA error: malformed protobuf, unknown execution UUIDs, oversized
  protocol texts, every file of protocols/hostile/ as RunProtocol text (its result asked
  for too), and calls on a cancelled execution.
Then the run's result is read.
"""
import base64
import json
import pathlib
import random
import sys
import threading
import time

import grpc
from sila2.framework.pb2 import SiLAFramework_pb2 as fw

RUNNER = "/sila2.org.labrun.protocol.protocolrunner.v1.ProtocolRunner/"
CANCEL = "/sila2.org.silastandard.core.commands.cancelcontroller.v1.CancelController/"
PAUSE = "/sila2.org.silastandard.core.commands.pausecontroller.v1.PauseController/"


def varint(n):
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        out.append(b | (0x80 if n else 0))
        if not n:
            return bytes(out)


def field(number, payload):
    return varint(number << 3 | 2) + varint(len(payload)) + payload


def sila_string(number, text):
    return field(number, field(1, text.encode("utf-8") if isinstance(text, str) else text))


def run_params(text="", name="", fmt="proto"):
    return sila_string(1, text) + sila_string(2, name) + sila_string(3, fmt)


def outcome(channel, method, body, stream=False):
    """The status a call ends with, and the kind of SiLA error it carries."""
    try:
        if stream:
            call = channel.unary_stream(method, request_serializer=None, response_deserializer=None)
            for _ in call(body, timeout=30):
                pass
        else:
            call = channel.unary_unary(method, request_serializer=None, response_deserializer=None)
            reply = call(body, timeout=30)
            return {"code": "OK", "reply": reply}
        return {"code": "OK"}
    except grpc.RpcError as e:
        out = {"code": e.code().name}
        if e.code() == grpc.StatusCode.ABORTED:
            err = fw.SiLAError()
            err.ParseFromString(base64.b64decode(e.details()))
            kind = err.WhichOneof("error")
            out["sila"] = kind
            detail = getattr(err, kind)
            out["id"] = getattr(detail, "errorIdentifier", None) or getattr(detail, "parameter", None)
        return out


def confirmation_uuid(reply):
    c = fw.CommandConfirmation()
    c.ParseFromString(reply)
    return c.commandExecutionUUID.value


def uuid_message(uuid):
    return field(1, uuid.encode("ascii"))


def main():
    host, port, root = sys.argv[1], sys.argv[2], pathlib.Path(sys.argv[3])
    opts = [("grpc.max_send_message_length", 16 << 20), ("grpc.max_receive_message_length", 16 << 20)]
    channel = grpc.insecure_channel(f"{host}:{port}", options=opts)
    rng = random.Random(15)

    # A cancelled execution, for the calls on one: queued behind nothing, cancelled at once.
    minimal = (root / "protocols" / "minimal.proto").read_text(encoding="utf-8")
    r = outcome(channel, RUNNER + "RunProtocol", run_params(text=minimal))
    cancelled = confirmation_uuid(r["reply"])
    outcome(channel, CANCEL + "CancelCommand", sila_string(1, cancelled))
    outcome(channel, RUNNER + "RunProtocol_Intermediate", uuid_message(cancelled), stream=True)

    # The run that must go on untouched, driven by the reference client: its operator
    # prompts answered as they come.
    from sila2.client import SilaClient

    client = SilaClient(host, int(port), insecure=True)
    ex = client.ProtocolRunner.RunProtocol(ProtocolText="", ProtocolName="dna_extraction.proto", Format="proto")
    main_out = {}
    started = time.monotonic()

    def drive():
        prompts = steps = 0
        for r in ex.subscribe_to_intermediate_responses():
            if r.Progress.Kind == "prompt":
                client.ProtocolRunner.AnswerOperator(RunId=client.ProtocolRunner.BenchState.get().RunId)
                prompts += 1
            elif r.Progress.Kind == "step":
                steps += 1
        while not ex.done:
            time.sleep(0.05)
        main_out.update(status=str(ex.status), prompts=prompts, steps=steps, ended_s=time.monotonic() - started)
        try:
            r = ex.get_responses()
            main_out.update(run=r.RunId, ledger={t.Tube: t.Location for t in r.Ledger})
        except Exception as e:  # noqa: BLE001 - recorded for the test to judge
            main_out["error"] = str(e)

    driver = threading.Thread(target=drive)
    driver.start()

    # 50 subscribers to the bench's state, each on its own channel.
    counts = [0] * 50
    last = [None] * 50
    subscribers_done = threading.Event()

    def subscribe(i):
        ch = grpc.insecure_channel(f"{host}:{port}", options=opts)
        call = ch.unary_stream(RUNNER + "Subscribe_BenchState", request_serializer=None, response_deserializer=None)
        stream = call(b"")
        try:
            for msg in stream:
                counts[i] += 1
                last[i] = msg
                if subscribers_done.is_set():
                    break
        except grpc.RpcError:
            pass
        finally:
            stream.cancel()
            ch.close()

    subs = [threading.Thread(target=subscribe, args=(i,), daemon=True) for i in range(50)]
    for s in subs:
        s.start()

    results = []

    def hostile(name, method, body, stream=False):
        r = outcome(channel, method, body, stream)
        r.pop("reply", None)
        r["case"] = name
        results.append(r)

    # Every hostile protocol as RunProtocol text, and its result.
    corpus = sorted((root / "protocols" / "hostile").iterdir())
    for f in corpus:
        text = f.read_bytes().decode("utf-8", errors="replace")
        fmt = "yaml" if f.suffix in (".yaml", ".yml") else "proto"
        r = outcome(channel, RUNNER + "RunProtocol", run_params(text=text, fmt=fmt))
        if r["code"] == "OK":
            uuid = confirmation_uuid(r["reply"])
            results.append({"case": "corpus_run", "code": "OK", "file": f.name})
            hostile("corpus_result", RUNNER + "RunProtocol_Result", uuid_message(uuid))
            results[-1]["file"] = f.name
        else:
            r.pop("reply", None)
            results.append(r | {"case": "corpus_run", "file": f.name})
            hostile("corpus_result_refused", RUNNER + "RunProtocol_Result", uuid_message("0" * 8 + "-0000-4000-8000-" + "0" * 12))
    n_corpus = len(results)
    # Malformed protobuf to every method that takes parameters.
    methods = [RUNNER + m for m in ("CheckProtocol", "RunProtocol", "AnswerOperator", "RunProtocol_Result")]
    methods += [CANCEL + "CancelCommand", PAUSE + "Pause", PAUSE + "Resume"]
    for i in range(300 - 10):
        body = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))
        hostile("malformed", methods[i % len(methods)], body)
    for i in range(10):
        # A length that runs past the end of the message.
        hostile("truncated", RUNNER + "RunProtocol", b"\x0a\xff\xff\xff\x7f" + b"x" * i)
    # Unknown execution UUIDs, well formed and not.
    for i in range(300):
        uuid = "%08x-%04x-4%03x-8%03x-%012x" % (rng.getrandbits(32), rng.getrandbits(16), rng.getrandbits(12), rng.getrandbits(12), rng.getrandbits(48))
        if i % 5 == 4:
            uuid = uuid.upper()[:20]
        kind = i % 6
        if kind == 0:
            hostile("unknown_info", RUNNER + "RunProtocol_Info", uuid_message(uuid), stream=True)
        elif kind == 1:
            hostile("unknown_intermediate", RUNNER + "RunProtocol_Intermediate", uuid_message(uuid), stream=True)
        elif kind == 2:
            hostile("unknown_result", RUNNER + "RunProtocol_Result", uuid_message(uuid))
        elif kind == 3:
            hostile("unknown_cancel", CANCEL + "CancelCommand", sila_string(1, uuid))
        elif kind == 4:
            hostile("unknown_pause", PAUSE + "Pause", field(1, sila_string(1, uuid)))
        else:
            hostile("unknown_resume", PAUSE + "Resume", field(1, sila_string(1, uuid)))
    # Oversized texts.
    for i in range(10):
        hostile("oversized", RUNNER + "RunProtocol", run_params(text="#" * ((1 << 20) + 1 + i)))
    # Calls on the cancelled execution, until a thousand requests in all.
    i = 0
    while len(results) < 1000:
        kind = i % 4
        if kind == 0:
            hostile("cancelled_cancel", CANCEL + "CancelCommand", sila_string(1, cancelled))
        elif kind == 1:
            hostile("cancelled_pause", PAUSE + "Pause", field(1, sila_string(1, cancelled)))
        elif kind == 2:
            hostile("cancelled_result", RUNNER + "RunProtocol_Result", uuid_message(cancelled))
        else:
            hostile("cancelled_answer", RUNNER + "AnswerOperator", sila_string(1, "not-a-run"))
        i += 1

    hostile_s = time.monotonic() - started
    driver.join(timeout=300)
    time.sleep(0.5)
    subscribers_done.set()
    time.sleep(0.5)
    print(json.dumps({
        "results": results,
        "corpus": n_corpus,
        "main": main_out,
        "subscribers": counts,
        "last_states": [base64.b64encode(m).decode() if m else None for m in last],
        "hostile_s": round(hostile_s, 2),
    }))


if __name__ == "__main__":
    main()
