"""A GenoM flight folder copied with its mocap log edited: the drop-out fixtures of tests/calibration and tests/logs."""

from __future__ import annotations

import lzma
import shutil
from pathlib import Path


def copy_with_pom_meas(src: Path, folder: Path, edit) -> Path:
    """Copy the flight folder ``src`` to ``folder`` and replace its ``pom_meas.log.xz`` by a plain ``pom_meas.log``
    whose lines are ``edit(lines, cols, mocap_rows)``: the file's lines, its header's column names and the indices
    of its mocap rows (first field 1); ``folder``."""
    shutil.copytree(src, folder)
    meas = folder / "pom_meas.log.xz"
    lines = lzma.open(meas, "rt").read().splitlines()
    meas.unlink()
    head = next(i for i, line in enumerate(lines) if line and not line.startswith("#"))
    cols = lines[head].split()
    rows = [i for i in range(head + 1, len(lines)) if lines[i].split()[:1] == ["1"]]
    (folder / "pom_meas.log").write_text("\n".join(edit(lines, cols, rows)) + "\n")
    return folder
