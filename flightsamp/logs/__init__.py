"""Logs and review: MCAP flight logs, the Genom3 importer, rerun review, tube conformance.

- :mod:`~flightsamp.logs.schemas`: the log layout (topics, schemas, metadata; ``docs/logs.md``).
- :mod:`~flightsamp.logs.mcap_writer`: the crash-safe :class:`~flightsamp.logs.mcap_writer.LogWriter` and its encoders.
- :mod:`~flightsamp.logs.mcap_reader`: reading complete or damaged logs (messages, metadata, ``info``, integrity).
- :mod:`~flightsamp.logs.mcap_recover`: ``log recover``, a damaged or unfinished log rewritten as a complete file.
- :mod:`~flightsamp.logs.flight`: :class:`~flightsamp.logs.flight.Flight`, a flight as arrays, to and from MCAP.
- :mod:`~flightsamp.logs.genom`: the thesis's Genom3 flight folders as a :class:`Flight`.
- :mod:`~flightsamp.logs.conformance`: share of measured samples inside the tubes.
- :mod:`~flightsamp.logs.review`: a rerun recording (.rrd) with a blueprint.

This is an edge package: mcap, protobuf and rerun are imported only inside the modules that need them.
"""

import logging

logging.getLogger(__name__).addHandler(logging.NullHandler())
