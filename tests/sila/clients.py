"""Drives `labrun serve --sila` with an independent SiLA 2 client, and prints what it saw as
JSON for tests/sila.rs to check.

    clients.py sila2|unitelabs HOST PORT PROTOCOL INVALID [CA_CERT]

PROTOCOL is a valid protocol file and INVALID one with errors; both are checked through
`CheckProtocol`. With CA_CERT, the client connects over TLS trusting that certificate;
without it, over plain HTTP/2. Whatever the client library refuses or raises is recorded,
not hidden: a failure here is a failure of the test.
"""
import asyncio
import json
import pathlib
import sys

import grpc
from lxml import etree
import sila2.resources.xsd

from shared import error_of, plain

XSD = pathlib.Path(sila2.resources.xsd.__file__).parent / "FeatureDefinition.xsd"
NS = {"s": "http://www.sila-standard.org"}


def fdl_summary(xml: str) -> dict:
    """The definition parsed and checked against the standard's schema: its identifier and
    the identifiers of its properties, commands and errors."""
    schema = etree.XMLSchema(etree.parse(str(XSD)))
    doc = etree.fromstring(xml.encode("utf-8"))
    return {
        "schema_valid": schema.validate(doc),
        "schema_errors": [str(e) for e in schema.error_log][:5],
        "identifier": doc.findtext("s:Identifier", namespaces=NS),
        "originator": doc.get("Originator"),
        "properties": [p.findtext("s:Identifier", namespaces=NS) for p in doc.findall("s:Property", NS)],
        "commands": [p.findtext("s:Identifier", namespaces=NS) for p in doc.findall("s:Command", NS)],
        "errors": [p.findtext("s:Identifier", namespaces=NS) for p in doc.findall("s:DefinedExecutionError", NS)],
    }


def diagnostics(ds) -> list:
    out = []
    for d in ds:
        d = plain(d)
        out.append({k: d[k] for k in ("Code", "Severity", "Message", "Help", "Line", "Column", "Rendered")})
    return out


def run_sila2(host, port, valid_text, invalid_text, ca):
    from sila2.client import SilaClient

    if ca:
        c = SilaClient(host, port, root_certs=pathlib.Path(ca).read_bytes())
    else:
        c = SilaClient(host, port, insecure=True)
    out = {"features": {}, "calls": {}}
    for fid in c.SiLAService.ImplementedFeatures.get():
        fdl = fdl_summary(c.SiLAService.GetFeatureDefinition(FeatureIdentifier=fid).FeatureDefinition)
        feature = getattr(c, fdl["identifier"])
        fdl["values"] = {p: plain(getattr(feature, p).get()) for p in fdl["properties"]}
        out["features"][fid] = fdl
    r = c.ProtocolRunner.CheckProtocol(ProtocolText=valid_text, Format="proto")
    out["calls"]["check_valid"] = {"Valid": r.Valid, "StepCount": r.StepCount, "Diagnostics": diagnostics(r.Diagnostics)}
    r = c.ProtocolRunner.CheckProtocol(ProtocolText=invalid_text, Format="proto")
    out["calls"]["check_invalid"] = {"Valid": r.Valid, "StepCount": r.StepCount, "Diagnostics": diagnostics(r.Diagnostics)}
    for name, call in [
        ("unimplemented", lambda: c.SiLAService.GetFeatureDefinition(FeatureIdentifier="org.example/none/Nothing/v1")),
        ("real_mode", lambda: c.SimulationController.StartRealMode()),
    ]:
        try:
            call()
            out["calls"][name] = {"class": None}
        except Exception as e:  # noqa: BLE001 - recorded for the test to judge
            out["calls"][name] = error_of(e)
    c.SimulationController.StartSimulationMode()
    return out


async def run_unitelabs(host, port, valid_text, invalid_text, ca):
    from sila.client import Client, ClientConfig

    if ca:
        config = ClientConfig(hostname=host, port=port, tls=True, root_certificates=pathlib.Path(ca).read_bytes())
    else:
        config = ClientConfig(hostname=host, port=port, tls=False)
    out = {"features": {}, "calls": {}}
    async with Client(config) as c:
        for fid in await c.SiLAService.ImplementedFeatures.read():
            fdl = fdl_summary((await c.SiLAService.GetFeatureDefinition(FeatureIdentifier=fid)).FeatureDefinition)
            feature = getattr(c, fdl["identifier"])
            fdl["values"] = {p: plain(await getattr(feature, p).read()) for p in fdl["properties"]}
            out["features"][fid] = fdl
        r = await c.ProtocolRunner.CheckProtocol(ProtocolText=valid_text, Format="proto")
        out["calls"]["check_valid"] = {"Valid": r.Valid, "StepCount": r.StepCount, "Diagnostics": diagnostics(r.Diagnostics)}
        r = await c.ProtocolRunner.CheckProtocol(ProtocolText=invalid_text, Format="proto")
        out["calls"]["check_invalid"] = {"Valid": r.Valid, "StepCount": r.StepCount, "Diagnostics": diagnostics(r.Diagnostics)}
        for name, make in [
            ("unimplemented", lambda: c.SiLAService.GetFeatureDefinition(FeatureIdentifier="org.example/none/Nothing/v1")),
            ("real_mode", lambda: c.SimulationController.StartRealMode()),
        ]:
            try:
                await make()
                out["calls"][name] = {"class": None}
            except Exception as e:  # noqa: BLE001 - recorded for the test to judge
                out["calls"][name] = error_of(e)
        await c.SimulationController.StartSimulationMode()
    return out


def main():
    kind, host, port, valid, invalid = sys.argv[1:6]
    ca = sys.argv[6] if len(sys.argv) > 6 else None
    valid_text = pathlib.Path(valid).read_text(encoding="utf-8")
    invalid_text = pathlib.Path(invalid).read_text(encoding="utf-8")
    if kind == "sila2":
        out = run_sila2(host, int(port), valid_text, invalid_text, ca)
    elif kind == "unitelabs":
        out = asyncio.run(run_unitelabs(host, int(port), valid_text, invalid_text, ca))
    else:
        raise SystemExit(f"clients.py: unknown client {kind}")
    out["client"] = kind
    print(json.dumps(out))


if __name__ == "__main__":
    main()
