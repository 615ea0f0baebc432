"""What several omni-hil commands share: the output directory they create."""

from __future__ import annotations

import sys
from datetime import datetime
from pathlib import Path


def out_dir(given: str | None, command: str) -> Path | None:
    """--out, or out/COMMAND-<time>, created; None (said on stderr) if it cannot be."""
    out = Path(given) if given else Path("out") / datetime.now().strftime(f"{command}-%Y%m%d-%H%M%S")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"omni-hil {command}: cannot create output directory {out}: {exc.strerror}", file=sys.stderr)
        return None
    return out
