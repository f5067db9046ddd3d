"""One JSON line per result: printed, and appended to a file when one is given (the benchmarks' output)."""

from __future__ import annotations

import json
from pathlib import Path


def emit(record: dict, output: Path | None) -> dict:
    """Print ``record`` as one JSON line and append it to ``output`` (if not None); returns it."""
    line = json.dumps(record)
    print(line, flush=True)
    if output:
        with Path(output).open("a") as fh:
            fh.write(line + "\n")
    return record
