"""Finds `labrun serve --sila` by DNS-SD with an independent SiLA 2 client's own discovery,
connects to what it found, and prints what it saw as JSON for tests/sila.rs to check.

    discover.py sila2|unitelabs UUID [insecure]

It searches for DISCOVERY_TIMEOUT_S seconds (20 unless set).

Without `insecure`, the client trusts the certificate the announcement carries (its `ca`
TXT records), as a client meeting a self-signed server does.
"""
import asyncio
import json
import os
import sys

# How long to search, in seconds.
TIMEOUT_S = float(os.environ.get("DISCOVERY_TIMEOUT_S", "20"))


def with_sila2(uuid, insecure):
    from sila2.discovery import SilaDiscoveryBrowser

    browser = SilaDiscoveryBrowser(insecure=insecure)
    client = browser.find_server(server_uuid=uuid, timeout=TIMEOUT_S)
    return {"uuid": client.SiLAService.ServerUUID.get(), "name": client.SiLAService.ServerName.get(),
            "address": client.address, "port": client.port}


async def with_unitelabs(uuid, insecure):
    from sila.client import Client, Discovery

    async with Discovery() as d:
        info = await d.wait_for(uuid=uuid, timeout=TIMEOUT_S * 1000)
    async with Client(info.config) as c:
        return {"uuid": await c.SiLAService.ServerUUID.read(), "name": info.name,
                "version": info.version, "tls": info.certificate is not None,
                "address": next(iter(info.addresses)), "port": info.port}


def main():
    kind, uuid = sys.argv[1:3]
    insecure = "insecure" in sys.argv[3:]
    if kind == "sila2":
        out = with_sila2(uuid, insecure)
    else:
        out = asyncio.run(with_unitelabs(uuid, insecure))
    out["client"] = kind
    print(json.dumps(out))


if __name__ == "__main__":
    main()
