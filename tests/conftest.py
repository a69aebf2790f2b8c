import os
import tempfile

# Kernels compiled by the tests go to a cache shared by the test processes of one machine.
os.environ.setdefault("FLIGHTSAMP_CACHE_DIR", os.path.join(tempfile.gettempdir(), "flightsamp-test-kernels"))

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

# Property tests are reproducible: the same examples on every run (CI must not flake), and have no deadline (the
# time of an example depends on the machine and its load, never a test's verdict).
settings.register_profile("flightsamp", derandomize=True, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "flightsamp"))


# The fresh-venv tests (a venv created, the project pip-installed, a demo run in it) are the longest of the suite by far.
# ``make test`` runs ``-n 2 --dist loadgroup --no-loadscope-reorder``: xdist hands out the work units (a test, or every
# test of an xdist group) one at a time in collection order, so with these two first each of the two workers starts
# with one of them and the rest of the suite fills in beside and after them. Under ``--dist load`` (consecutive chunks
# of the collection) both could land on one worker, one after the other.
FRESH_VENV_MARKERS = ("quickstart", "wheel")


def _module_group(item) -> str | None:
    """The test's module, where the test uses a module- or package-scoped fixture (a planned problem, a recorded
    flight): one work unit, so that the fixture is set up on one worker only."""
    defs = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {})
    if any(d.scope in ("module", "package") for fixturedefs in defs.values() for d in fixturedefs):
        return item.nodeid.split("::", 1)[0]
    return None


@pytest.hookimpl(tryfirst=True)  # before xdist's own hook, which reads the xdist_group marks
def pytest_collection_modifyitems(config, items):
    """Move the tests marked ``quickstart`` or ``wheel`` to the front, keeping the order of the others; group each
    module whose tests share a module-scoped fixture (``xdist_group``, used by ``--dist loadgroup`` only)."""
    items.sort(key=lambda item: not any(item.get_closest_marker(m) for m in FRESH_VENV_MARKERS))  # stable
    for item in items:
        group = _module_group(item)
        if group and not item.get_closest_marker("xdist_group"):
            item.add_marker(pytest.mark.xdist_group(group))
