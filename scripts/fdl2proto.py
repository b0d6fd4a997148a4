#!/usr/bin/env python3
"""Writes each feature's .proto from its Feature Definition, with the SiLA standard's own
FDL-to-proto stylesheet (fdl2proto.xsl, as the `sila2` package ships it from sila_base).

    scripts/fdl2proto.py            write src/sila/proto/<Feature>.proto for every FDL
    scripts/fdl2proto.py --check    exit 1, naming the file, where a committed .proto
                                    differs from what the stylesheet makes

Run it with the Python of the SiLA test virtualenv that scripts/setup.sh makes
(target/sila-venv), which has `sila2` and `lxml`.
"""
import pathlib
import sys

from lxml import etree
import sila2.resources.xsl

ROOT = pathlib.Path(__file__).resolve().parent.parent
FEATURES = ROOT / "src" / "sila" / "features"
PROTO = ROOT / "src" / "sila" / "proto"


def main() -> int:
    check = "--check" in sys.argv[1:]
    xsl = pathlib.Path(sila2.resources.xsl.__file__).parent / "fdl2proto.xsl"
    transform = etree.XSLT(etree.parse(str(xsl)))
    stale = []
    for fdl in sorted(FEATURES.glob("*.sila.xml")):
        made = str(transform(etree.parse(str(fdl))))
        out = PROTO / (fdl.name[: -len(".sila.xml")] + ".proto")
        if check:
            if not out.exists() or out.read_text(encoding="utf-8") != made:
                stale.append(out.relative_to(ROOT))
        else:
            out.write_text(made, encoding="utf-8")
    for s in stale:
        print(f"fdl2proto: {s} is not what {xsl.name} makes of its feature definition; "
              "run scripts/fdl2proto.py", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
