"""Where the shared real flights are, and the numbers their README and flight_metrics.json give."""

from __future__ import annotations

import json
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: A log start time (ns since the Unix epoch, 2023-11-14) the MCAP tests write from.
T0 = 1_700_000_000_000_000_000
CAMP = Path(os.environ.get("FLIGHTSAMP_CAMP_FLIGHTS", ROOT / "data" / "camp-flights"))
FLIGHTS = (
    "window/RRTstar/Traj_0", "window/RRTstar/Traj_1", "window/SARRTstar/Traj_0", "window/SARRTstar/Traj_1",
    "rings2/Opti/Traj_0", "rings2/Opti/Traj_1", "rings2/No_opti/Traj_0", "rings2/No_opti/Traj_1",
)
#: README §5 "Per-flight record counts": man, nhfc, pom, rc.
README_ROWS = {
    "window/RRTstar/Traj_0": (1375, 1431, 1438, 1427),
    "window/RRTstar/Traj_1": (1375, 1441, 1444, 1397),
    "window/SARRTstar/Traj_0": (836, 863, 867, 862),
    "window/SARRTstar/Traj_1": (837, 873, 878, 872),
    "rings2/Opti/Traj_0": (2604, 2628, 2656, 2627),
    "rings2/Opti/Traj_1": (2830, 2859, 2864, 2856),
    "rings2/No_opti/Traj_0": (2499, 2563, 2571, 2560),
    "rings2/No_opti/Traj_1": (2404, 2439, 2445, 2438),
}


def metrics() -> dict:
    return json.loads((CAMP / "flight_metrics.json").read_text())
