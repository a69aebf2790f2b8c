"""The test tree itself: pytest's default import mode needs unique test-module basenames across folders, and every test
folder mirrors a package (``tests/bridge`` ↔ ``flightsamp/bridge``, ``tests/sim/sitl`` ↔ ``sim/sitl``) so that a module's
tests are found where the module is. Helpers shared by several folders (``sitl_harness.py``, ``jitter.py``, ``genom_edit.py``) live in
``tests/`` itself, which pytest puts on ``sys.path`` for ``tests/conftest.py``."""

from collections import Counter
from pathlib import Path

TESTS = Path(__file__).parent
ROOT = TESTS.parent
TOP_PACKAGES = ("flightsamp", "sim")   # tests/X mirrors flightsamp/X, else the top-level package X (sim)


def _test_folders() -> list[Path]:
    return sorted({p.parent for p in TESTS.rglob("test_*.py")} - {TESTS})


def _mirrored_package(folder: Path) -> Path | None:
    rel = folder.relative_to(TESTS)
    for base in (ROOT / "flightsamp", ROOT):
        pkg = base / rel
        if (pkg / "__init__.py").is_file() and (base != ROOT or rel.parts[0] in TOP_PACKAGES):
            return pkg
    return None


def test_test_module_basenames_are_unique():
    names = Counter(p.name for p in TESTS.rglob("test_*.py"))
    dupes = sorted(n for n, c in names.items() if c > 1)
    assert not dupes, f"rename these test modules (same basename in two folders): {dupes}"


def test_every_test_folder_mirrors_a_package():
    folders = _test_folders()
    assert TESTS / "bridge" in folders and TESTS / "sim" / "sitl" in folders
    orphans = [str(f.relative_to(TESTS)) for f in folders if _mirrored_package(f) is None]
    assert not orphans, f"these test folders mirror no package under flightsamp/ or sim/ (move their tests): {orphans}"


def test_the_mirror_rule_refuses_a_folder_without_a_package():
    assert _mirrored_package(TESTS / "sim" / "sitl") == ROOT / "sim" / "sitl"
    assert _mirrored_package(TESTS / "bridge") == ROOT / "flightsamp" / "bridge"
    assert _mirrored_package(TESTS / "no_such_package") is None
    assert _mirrored_package(TESTS / "docs") is None   # a top-level folder that is no mirrored package


def test_shared_helpers_are_not_inside_one_test_folder():
    """The lockstep harness and the jitter probe serve tests/bridge and tests/sim/sitl: they sit in tests/."""
    for name in ("sitl_harness.py", "jitter.py", "genom_edit.py"):
        assert [p.relative_to(TESTS) for p in TESTS.rglob(name)] == [Path(name)]
