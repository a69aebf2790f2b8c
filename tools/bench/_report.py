"""What every benchmark script ends with: its results as indented JSON at ``--json`` (the folder made if need be) and,
for the scripts whose table is the JSON itself, the same text on stdout. The leading underscore keeps this helper out
of ``flightsamp bench``'s list of benchmarks."""

from __future__ import annotations

import json
from pathlib import Path


def write_json(path, out: dict, *, echo: bool = False, **dumps_kw) -> None:
    """Write ``out`` as JSON (indent 2, a final newline) to ``path``, making its folder; ``echo`` prints it too."""
    text = json.dumps(out, indent=2, **dumps_kw)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text + "\n")
    if echo:
        print(text)
