import os
import tempfile

# Kernels compiled by the tests go to a cache shared by the test processes of one machine.
os.environ.setdefault("FLIGHTSAMP_CACHE_DIR", os.path.join(tempfile.gettempdir(), "flightsamp-test-kernels"))

from hypothesis import settings  # noqa: E402

# Property tests are reproducible: the same examples on every run (CI must not flake), and have no deadline (the
# time of an example depends on the machine and its load, never a test's verdict).
settings.register_profile("flightsamp", derandomize=True, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "flightsamp"))
