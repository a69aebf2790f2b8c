"""Convert torch tube checkpoints (``.pt``) to the torch-free ``.npz`` weights that flightsamp loads by default.

    python tools/export_weights.py                 # the shipped models (flightsamp/learning/models/*.pt)
    python tools/export_weights.py MODEL.pt [...]  # others: MODEL.npz beside each

Needs torch (``pip install "flightsamp[learn]"``). Each ``.npz``
(:class:`~flightsamp.learning.weights.TubeWeights`) holds the checkpoint's float32 parameters and metadata and
names its source (file name and sha256); the bytes are reproducible, so converting the same checkpoint twice gives
the same file. For a model with a card beside it (``NAME.card.json``) the card's ``weights`` entry (file, bytes,
sha256, source) is updated. ``tests/learning/test_weights.py`` checks that the shipped ``.npz`` give the same
inference, bit for bit, as their ``.pt``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flightsamp.learning.backend import MODELS_DIR, file_sha256  # noqa: E402
from flightsamp.learning.weights import WEIGHTS_FORMAT, require_torch  # noqa: E402


def export(pt: Path) -> Path:
    """Write ``pt`` with the suffix ``.npz`` from the checkpoint ``pt``; update its card when there is one."""
    require_torch("tools/export_weights.py")
    from flightsamp.learning.train import Checkpoint

    out = pt.with_suffix(".npz")
    Checkpoint.load(pt).save_npz(out, source={"file": pt.name, "sha256": file_sha256(pt)})
    card = pt.with_name(pt.stem + ".card.json")
    if card.exists():
        d = json.loads(card.read_text())
        d["weights"] = {"file": out.name, "format": WEIGHTS_FORMAT, "bytes": out.stat().st_size, "sha256": file_sha256(out),
                        "converted_from": pt.name, "converted_by": "tools/export_weights.py"}
        card.write_text(json.dumps(d, indent=2) + "\n")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoints", nargs="*", type=Path, help="default: the shipped models")
    a = ap.parse_args(argv)
    for pt in a.checkpoints or sorted(MODELS_DIR.glob("*.pt")):
        out = export(pt)
        print(f"{pt} -> {out} ({out.stat().st_size} bytes, sha256 {file_sha256(out)[:12]}…)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
