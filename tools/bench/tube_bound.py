"""Lower bound of the calibration's mean radius / RMS deviation: the smallest in-sample tube shared by the flights of
each experiment (``flightsamp.calibration.bound.free_tube_bound``).

For every candidate reference delay: the tube whose radius varies freely with time per experiment group and axis on
the group's common 0.05 s grid (``free``), and one constant radius per group and axis (``box``), each holding ≥ the
target of every flight's samples on all three axes, fitted on the very flights it is judged on; deviations measured
from the nominal closed loop (``nominal``: the calibration's default centre, the ring payload of the ``Perche`` flights
included) and from each flight's observed start (``start_observed``: ``observe_start``, its first 0.2 s not judged).
No tube model shared by the flights of one experiment — any sources, ranges, margin — has a smaller pooled mean radius
/ RMS deviation on these flights at that delay than ``ratio_lower``. Prints a table and writes JSON (``--json``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from flightsamp.calibration.bound import free_tube_bound  # noqa: E402
from flightsamp.calibration.flights import observe_start  # noqa: E402
from flightsamp.calibration.sources import source_model  # noqa: E402
from flightsamp.control.lee import LeeGains  # noqa: E402
from flightsamp.dynamics.params import QuadrotorParams  # noqa: E402
from tools.bench._report import write_json  # noqa: E402
from tools.bench.calibration import candidates, flight_arguments, read_flights  # noqa: E402


def parse_args(argv=None) -> argparse.Namespace:
    ap = flight_arguments(__doc__.split("\n")[0])
    ap.add_argument("--no-box", action="store_true", help="skip the constant box per group (the slower programme)")
    ap.add_argument("--time-limit", type=float, default=60.0, help="HiGHS time limit per group and programme, s")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    t0 = time.perf_counter()
    if (read := read_flights(args.flights)) is None:
        return 2
    flights, _ = read
    cands = candidates(flights, LeeGains(), QuadrotorParams(), args.delays, **source_model("shaped", "thesis", centre="fitted"))
    rows = []
    print(f"{len(flights)} flights under {args.flights}; in-sample tubes shared per experiment, >= {args.target:.0%} of "
          "every flight inside")
    print(f"{'delay ms':>8s} {'centre':>15s} {'radius':>6s} {'ratio':>7s} {'lower':>7s} {'optimal':>7s} {'mean r cm':>9s} "
          f"{'RMS cm':>7s}")
    for tau, fl in cands.items():
        for centre, sel in (("nominal", fl), ("start_observed", [observe_start(f).flight for f in fl])):
            for kind in ("free",) if args.no_box else ("free", "box"):
                b = free_tube_bound(sel, args.target, time_limit_s=args.time_limit, constant=kind == "box")
                rows.append({"reference_delay_s": tau, "centre": centre, "radius": kind, **b.as_dict()})
                print(f"{tau * 1e3:8.0f} {centre:>15s} {kind:>6s} {b.ratio:7.3f} {b.ratio_lower:7.3f} {str(b.optimal):>7s} "
                      f"{b.mean_radius_m * 100:9.2f} {b.rms_deviation_m * 100:7.2f}", flush=True)
    out = {"flights_dir": str(args.flights), "n_flights": len(flights), "target_coverage": args.target, "rows": rows}
    for centre in ("nominal", "start_observed"):
        for kind in ("free", "box"):
            sel = [r["ratio_lower"] for r in rows if r["centre"] == centre and r["radius"] == kind]
            if sel:
                out[f"ratio_lower_{kind}_{centre}"] = min(sel)
                print(f"ratio_lower_{kind}_{centre} (min over delays) {min(sel):.3f}")
    out["wall_s"] = time.perf_counter() - t0
    print(f"wall {out['wall_s']:.1f} s")
    write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
