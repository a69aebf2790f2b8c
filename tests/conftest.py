import os
import tempfile

# Kernels compiled by the tests go to a cache shared by the test processes of one machine.
os.environ.setdefault("FLIGHTSAMP_CACHE_DIR", os.path.join(tempfile.gettempdir(), "flightsamp-test-kernels"))

from hypothesis import settings  # noqa: E402

# Property tests are reproducible: the same examples on every run (CI must not flake), and have no deadline (the
# time of an example depends on the machine and its load, never a test's verdict).
settings.register_profile("flightsamp", derandomize=True, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "flightsamp"))


# The fresh-venv tests (a venv created, the project pip-installed, a demo run in it) are the longest of the suite by far.
# ``make test`` runs ``-n 2 --dist loadgroup``: xdist hands the tests out one at a time in collection order (each
# test its own work unit, no test here is in an xdist group), so with these two first each of the two workers starts
# with one of them and the rest of the suite fills in beside and after them. Under ``--dist load`` (consecutive chunks
# of the collection) both could land on one worker, one after the other.
FRESH_VENV_MARKERS = ("quickstart", "wheel")


def pytest_collection_modifyitems(config, items):
    """Move the tests marked ``quickstart`` or ``wheel`` to the front, keeping the order of the others."""
    first = [item for item in items if any(item.get_closest_marker(m) for m in FRESH_VENV_MARKERS)]
    if first:
        moved = set(map(id, first))
        items[:] = first + [item for item in items if id(item) not in moved]
