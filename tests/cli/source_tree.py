"""The files a clean clone of this checkout would have, copied elsewhere (the fresh-venv tests start from them)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path


def copy_tracked_files(root: Path, dest: Path) -> None:
    """Copy the tracked files and the untracked ones git does not ignore from ``root`` into ``dest`` (times kept);
    deleted-but-tracked files are skipped."""
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=root,
                           capture_output=True, check=True).stdout.split(b"\0")
    for name in filter(None, files):
        src = root / os.fsdecode(name)
        if src.is_file():
            target = dest / os.fsdecode(name)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, target)
