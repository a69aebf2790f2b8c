"""``python -m flightsamp.cli``: the ``flightsamp`` command."""

from flightsamp.cli import main

raise SystemExit(main())
