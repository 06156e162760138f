"""The golden-vector generators' one command line: write the vectors file, or --check that it is current.

sys.exit(vectorfile.main(OUT, build, sys.argv[1:]))     # build() -> the JSON-able vectors
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main(out: Path, build, argv: list[str]) -> int:
    """Write build()'s vectors to `out` as indented JSON, or with --check compare and say if it is stale."""
    text = json.dumps(build(), indent=1) + "\n"
    if "--check" in argv:
        if not out.exists() or out.read_text() != text:
            print(f"{out} is stale: run python {Path(sys.argv[0]).as_posix()}", file=sys.stderr)
            return 1
        return 0
    out.write_text(text)
    print(f"wrote {out}")
    return 0
