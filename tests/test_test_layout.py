"""The test tree itself: pytest's default import mode needs unique test-module basenames across folders."""

from collections import Counter
from pathlib import Path


def test_test_module_basenames_are_unique():
    names = Counter(p.name for p in Path(__file__).parent.rglob("test_*.py"))
    dupes = sorted(n for n, c in names.items() if c > 1)
    assert not dupes, f"rename these test modules (same basename in two folders): {dupes}"
