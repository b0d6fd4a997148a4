#!/usr/bin/env python3
"""Writes every labrun diagnostic code into the ProtocolRunner feature definition as a
defined execution error of RunProtocol, so that an orchestrator can tell each cause of a
refused protocol or a stopped run apart by the error's identifier.

    scripts/sila_codes.py           rewrite src/sila/features/ProtocolRunner.sila.xml
    scripts/sila_codes.py --check   exit 1 if it is not what this would write

A code `labrun::stage::name` becomes the identifier `StageName` (sila::protocol::code_error
in Rust makes the same). The codes are every `labrun::x::y` in src/ (tests/sila.rs checks
the definition against the same search). Plain Python: it needs no package.
"""
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
FDL = ROOT / "src" / "sila" / "features" / "ProtocolRunner.sila.xml"
CODE = re.compile(r"labrun::[a-z_]+::[a-z_0-9]+")


def identifier(code: str) -> str:
    parts = code.split("::")[1:]
    return "".join(w[:1].upper() + w[1:] for p in parts for w in p.split("_"))


def codes() -> list:
    found = set()
    for f in sorted((ROOT / "src").rglob("*.rs")):
        found.update(CODE.findall(f.read_text(encoding="utf-8")))
    return sorted(found, key=identifier)


def block(text: str, name: str, body: str) -> str:
    begin, end = f"<!-- {name}: made by scripts/sila_codes.py -->", f"<!-- {name}: end -->"
    i, j = text.index(begin), text.index(end)
    line_start = text.rfind("\n", 0, i) + 1
    indent = text[line_start:i]
    return text[: i + len(begin)] + "\n" + body + indent + text[j:]


def main() -> int:
    all_codes = codes()
    text = FDL.read_text(encoding="utf-8")
    refs = "".join(f"      <Identifier>{identifier(c)}</Identifier>\n" for c in all_codes)
    errors = "".join(
        f"  <DefinedExecutionError>\n"
        f"    <Identifier>{identifier(c)}</Identifier>\n"
        f"    <DisplayName>{c}</DisplayName>\n"
        f"    <Description>The protocol was refused, or the run stopped, with the labrun diagnostic {c}; "
        f"the message says what and where, as `labrun check` or the run's journal does.</Description>\n"
        f"  </DefinedExecutionError>\n"
        for c in all_codes
    )
    made = block(block(text, "run errors", refs), "code errors", errors)
    if "--check" in sys.argv[1:]:
        if made != text:
            print("sila_codes: ProtocolRunner.sila.xml lacks labrun's current codes; run scripts/sila_codes.py",
                  file=sys.stderr)
            return 1
        return 0
    FDL.write_text(made, encoding="utf-8")
    print(f"sila_codes: {len(all_codes)} codes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
