"""Runs protocols on `labrun serve --sila`'s simulated bench with an independent SiLA 2
client, and prints what it saw as JSON for tests/sila.rs to check.

    runs.py sila2|unitelabs HOST PORT ROOT

ROOT is the repository (for protocols/minimal.proto). The scenarios, each on the bench in
turn: minimal.proto run by its text, followed through its execution info and intermediate
responses to its result; balance_demo.proto run by its name on the bench, each operator
prompt answered with AnswerOperator; a run cancelled after its first step; a run paused
after its first step and resumed; an invalid protocol; and calls on the cancelled run.
"""
import asyncio
import json
import pathlib
import sys
import time

from shared import error_of, plain

INVALID = 'protocol "broken" {\n  tube a 1 mL at rack.A1\n  step "s" { load b into bucket 1 }\n}\n'


def sila2_scenarios(host, port, root):
    from sila2.client import SilaClient

    c = SilaClient(host, port, insecure=True)
    run = c.ProtocolRunner
    out = {}

    # 1. minimal.proto by its text.
    text = (root / "protocols" / "minimal.proto").read_text(encoding="utf-8")
    ex = run.RunProtocol(ProtocolText=text, ProtocolName="", Format="proto")
    progress = [plain(r.Progress) for r in ex.subscribe_to_intermediate_responses()]
    while not ex.done:
        time.sleep(0.05)
    seen = {"status": str(ex.status), "progress": ex.progress, "remaining": str(ex.estimated_remaining_time)}
    r = ex.get_responses()
    out["minimal"] = {"progress": progress, "final": seen, "RunId": r.RunId, "Ledger": plain(r.Ledger)}

    # 2. balance_demo.proto by its name, every prompt answered.
    ex = run.RunProtocol(ProtocolText="", ProtocolName="balance_demo.proto", Format="proto")
    answered, states = [], []
    for resp in ex.subscribe_to_intermediate_responses():
        p = resp.Progress
        if p.Kind == "prompt":
            state = run.BenchState.get()
            states.append(plain(state))
            run.AnswerOperator(RunId=state.RunId)
            answered.append(p.Prompt)
    while not ex.done:
        time.sleep(0.05)
    r = ex.get_responses()
    out["operator"] = {"answered": answered, "states": states, "RunId": r.RunId, "Ledger": plain(r.Ledger)}

    # 3. A run cancelled once its first step has finished.
    ex = run.RunProtocol(ProtocolText=text, ProtocolName="", Format="proto")
    for resp in ex.subscribe_to_intermediate_responses():
        c.CancelController.CancelCommand(CommandExecutionUUID=str(ex.execution_uuid))
        break
    while not ex.done:
        time.sleep(0.05)
    cancelled = {"status": str(ex.status)}
    try:
        ex.get_responses()
        cancelled["result"] = None
    except Exception as e:  # noqa: BLE001
        cancelled["result"] = error_of(e)
    cancelled["bench"] = plain(run.BenchState.get())
    for name, call in [
        ("cancel_again", lambda: c.CancelController.CancelCommand(CommandExecutionUUID=str(ex.execution_uuid))),
        ("pause_cancelled", lambda: c.PauseController.Pause(CommandExecutionUUID=str(ex.execution_uuid))),
        ("answer_nobody", lambda: run.AnswerOperator(RunId="no-such-run")),
    ]:
        try:
            call()
            cancelled[name] = None
        except Exception as e:  # noqa: BLE001
            cancelled[name] = error_of(e)
    out["cancel"] = cancelled

    # 4. Paused after its first step, held, then resumed to its end.
    ex = run.RunProtocol(ProtocolText=text, ProtocolName="", Format="proto")
    uuid = str(ex.execution_uuid)
    sub = ex.subscribe_to_intermediate_responses()
    first = next(iter(sub))
    c.PauseController.Pause(CommandExecutionUUID=uuid)
    # The step under way ends first: on a busy machine that can take a while.
    time.sleep(1.5)
    held = [plain(run.BenchState.get())["StepNumber"]]
    time.sleep(1.0)
    held.append(plain(run.BenchState.get())["StepNumber"])
    try:
        c.PauseController.Pause(CommandExecutionUUID=uuid)
        again = None
    except Exception as e:  # noqa: BLE001
        again = error_of(e)
    c.PauseController.Resume(CommandExecutionUUID=uuid)
    while not ex.done:
        time.sleep(0.05)
    out["pause"] = {"first": plain(first.Progress), "held": held, "pause_again": again, "status": str(ex.status),
                    "RunId": ex.get_responses().RunId}

    # 5. An invalid protocol.
    ex = run.RunProtocol(ProtocolText=INVALID, ProtocolName="", Format="proto")
    while not ex.done:
        time.sleep(0.05)
    try:
        ex.get_responses()
        out["invalid"] = None
    except Exception as e:  # noqa: BLE001
        out["invalid"] = error_of(e)
    return out


async def until_done(ex):
    """Waits for an execution's end: new subscriptions to its intermediate responses and to
    its execution info each end with it (at once, if it has ended), the last info being
    its final status."""
    async for _ in await ex.subscribe_intermediate_responses():
        pass
    async for _ in await ex.subscribe_status():
        pass


async def unitelabs_scenarios(host, port, root):
    from sila.client import Client, ClientConfig

    out = {}
    async with Client(ClientConfig(hostname=host, port=port, tls=False)) as c:
        run = c.ProtocolRunner
        text = (root / "protocols" / "minimal.proto").read_text(encoding="utf-8")

        ex = await run.RunProtocol(ProtocolText=text, ProtocolName="", Format="proto")
        progress = [plain(r.Progress) async for r in await ex.subscribe_intermediate_responses()]
        await until_done(ex)
        r = await ex.get_responses()
        out["minimal"] = {"progress": progress, "final": {"status": str(ex.status), "progress": str(ex.progress)},
                          "RunId": r.RunId, "Ledger": plain(r.Ledger)}

        ex = await run.RunProtocol(ProtocolText="", ProtocolName="balance_demo.proto", Format="proto")
        answered, states = [], []
        async for resp in await ex.subscribe_intermediate_responses():
            p = plain(resp.Progress)
            if p["Kind"] == "prompt":
                state = plain(await run.BenchState.read())
                states.append(state)
                await run.AnswerOperator(RunId=state["RunId"])
                answered.append(p["Prompt"])
        r = await ex.get_responses()
        out["operator"] = {"answered": answered, "states": states, "RunId": r.RunId, "Ledger": plain(r.Ledger)}

        ex = await run.RunProtocol(ProtocolText=text, ProtocolName="", Format="proto")
        uuid = str(ex.command_execution_uuid) if hasattr(ex, "command_execution_uuid") else str(ex.identifier)
        async for _ in await ex.subscribe_intermediate_responses():
            await c.CancelController.CancelCommand(CommandExecutionUUID=uuid)
            break
        await until_done(ex)
        cancelled = {}
        try:
            await ex.get_responses()
            cancelled["result"] = None
        except Exception as e:  # noqa: BLE001
            cancelled["result"] = error_of(e)
        cancelled["status"] = str(ex.status)
        cancelled["bench"] = plain(await run.BenchState.read())
        for name, make in [
            ("cancel_again", lambda: c.CancelController.CancelCommand(CommandExecutionUUID=uuid)),
            ("pause_cancelled", lambda: c.PauseController.Pause(CommandExecutionUUID=uuid)),
            ("answer_nobody", lambda: run.AnswerOperator(RunId="no-such-run")),
        ]:
            try:
                await make()
                cancelled[name] = None
            except Exception as e:  # noqa: BLE001
                cancelled[name] = error_of(e)
        out["cancel"] = cancelled

        ex = await run.RunProtocol(ProtocolText=text, ProtocolName="", Format="proto")
        uuid = str(ex.command_execution_uuid) if hasattr(ex, "command_execution_uuid") else str(ex.identifier)
        stream = await ex.subscribe_intermediate_responses()
        first = None
        async for resp in stream:
            first = plain(resp.Progress)
            await c.PauseController.Pause(CommandExecutionUUID=uuid)
            break
        await asyncio.sleep(1.5)
        held = [plain(await run.BenchState.read())["StepNumber"]]
        await asyncio.sleep(1.0)
        held.append(plain(await run.BenchState.read())["StepNumber"])
        try:
            await c.PauseController.Pause(CommandExecutionUUID=uuid)
            again = None
        except Exception as e:  # noqa: BLE001
            again = error_of(e)
        await c.PauseController.Resume(CommandExecutionUUID=uuid)
        await until_done(ex)
        r = await ex.get_responses()
        out["pause"] = {"first": first, "held": held, "pause_again": again, "status": str(ex.status), "RunId": r.RunId}

        ex = await run.RunProtocol(ProtocolText=INVALID, ProtocolName="", Format="proto")
        await until_done(ex)
        try:
            await ex.get_responses()
            out["invalid"] = None
        except Exception as e:  # noqa: BLE001
            out["invalid"] = error_of(e)
    return out


def main():
    kind, host, port, root = sys.argv[1:5]
    root = pathlib.Path(root)
    if kind == "sila2":
        out = sila2_scenarios(host, int(port), root)
    elif kind == "unitelabs":
        out = asyncio.run(unitelabs_scenarios(host, int(port), root))
    else:
        raise SystemExit(f"runs.py: unknown client {kind}")
    out["client"] = kind
    print(json.dumps(out))


if __name__ == "__main__":
    main()
