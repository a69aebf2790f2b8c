import os
import tempfile

# Kernels compiled by the tests go to a cache shared by the test processes of one machine.
os.environ.setdefault("FLIGHTSAMP_CACHE_DIR", os.path.join(tempfile.gettempdir(), "flightsamp-test-kernels"))
