"""Hostile requests to `labrun serve --sila`, sent as raw gRPC with grpcio, no SiLA client
library (which would refuse most of them before sending). Prints, as JSON, the gRPC status
of each and the SiLA error its message carries, for tests/sila.rs to check.

    raw.py HOST PORT
"""
import base64
import json
import sys

import grpc
from sila2.framework.pb2 import SiLAFramework_pb2 as fw

RUNNER = "/sila2.org.labrun.protocol.protocolrunner.v1.ProtocolRunner/"
SERVICE = "/sila2.org.silastandard.core.silaservice.v1.SiLAService/"


def varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        out.append(b | (0x80 if n else 0))
        if not n:
            return bytes(out)


def field(number: int, payload: bytes) -> bytes:
    """A length-delimited field."""
    return varint(number << 3 | 2) + varint(len(payload)) + payload


def sila_string(number: int, text: str) -> bytes:
    """Field `number` holding a SiLAFramework String."""
    return field(number, field(1, text.encode("utf-8")))


def call(channel, method: str, body: bytes) -> dict:
    rpc = channel.unary_unary(method, request_serializer=None, response_deserializer=None)
    try:
        reply = rpc(body, timeout=30)
        return {"code": "OK", "reply_bytes": len(reply)}
    except grpc.RpcError as e:
        out = {"code": e.code().name}
        if e.code() == grpc.StatusCode.ABORTED:
            err = fw.SiLAError()
            err.ParseFromString(base64.b64decode(e.details()))
            kind = err.WhichOneof("error")
            out["sila"] = kind
            detail = getattr(err, kind)
            out["parameter"] = getattr(detail, "parameter", None)
            out["errorIdentifier"] = getattr(detail, "errorIdentifier", None)
            out["message"] = detail.message
        else:
            out["details"] = (e.details() or "")[:200]
        return out


def main():
    host, port = sys.argv[1], sys.argv[2]
    channel = grpc.insecure_channel(
        f"{host}:{port}",
        options=[("grpc.max_send_message_length", 16 << 20), ("grpc.max_receive_message_length", 16 << 20)],
    )
    minimal = sys.stdin.read()
    cases = {
        "check_missing_parameters": (RUNNER + "CheckProtocol", b""),
        "check_missing_format": (RUNNER + "CheckProtocol", sila_string(1, minimal)),
        "check_unknown_format": (RUNNER + "CheckProtocol", sila_string(1, minimal) + sila_string(2, "json")),
        "check_too_long": (RUNNER + "CheckProtocol", sila_string(1, "#" * ((1 << 20) + 1)) + sila_string(2, "proto")),
        "check_far_too_long": (RUNNER + "CheckProtocol", sila_string(1, "é" * (3 << 20)) + sila_string(2, "proto")),
        "check_malformed_protobuf": (RUNNER + "CheckProtocol", b"\x0a\xff\xff\xff\xff\x0f\x01"),
        "check_not_utf8": (RUNNER + "CheckProtocol", field(1, field(1, b"\xff\xfe")) + sila_string(2, "proto")),
        "name_too_long": (SERVICE + "SetServerName", sila_string(1, "n" * 256)),
        "name_missing": (SERVICE + "SetServerName", b""),
        "definition_not_an_identifier": (SERVICE + "GetFeatureDefinition", sila_string(1, "SiLAService")),
        "definition_unimplemented": (SERVICE + "GetFeatureDefinition", sila_string(1, "org.example/none/Nothing/v1")),
        "unknown_method": (RUNNER + "RunEverything", b""),
        "check_after_all_that": (RUNNER + "CheckProtocol", sila_string(1, minimal) + sila_string(2, "proto")),
    }
    print(json.dumps({name: call(channel, m, body) for name, (m, body) in cases.items()}))


if __name__ == "__main__":
    main()
