"""Lower bound of the calibration's mean radius / RMS deviation: the smallest in-sample tube shared by the flights of
each experiment (``flightsamp.calibration.bound.free_tube_bound``).

For every candidate reference delay: the tube whose radius varies freely with time per experiment group and axis on
the group's common 0.05 s grid (``free``), and one constant radius per group and axis (``box``), each holding ≥ the
target of every flight's samples on all three axes, fitted on the very flights it is judged on; deviations measured
from the nominal closed loop (``nominal``: the calibration's default centre, the ring payload of the ``Perche`` flights
included) and from each flight's observed start (``start_observed``: ``observe_start``, its first 0.2 s not judged).
No tube model shared by the flights of one experiment — any sources, ranges, margin — has a smaller pooled mean radius
/ RMS deviation on these flights at that delay than ``ratio_lower``.

``--kinds`` adds narrower classes (``flightsamp.calibration.bound.tube_bound``): ``phase`` (one radius per axis and
reference-speed phase, per experiment), ``phase_time`` (per axis, phase and ``--time-bin`` bin of the time since the
flight's start), and the ``shared_*`` tubes, one for all the flights (a model that does not know the experiment it
flies in). ``--offset-search`` adds, for ``shared_box`` and ``shared_phase``, the best constant centre offset found by
search (``best_centre_offset``; a search, not a proof), its ratio from the tube's centre (RMS of d − c) and with the
RMS of the deviations as given. Prints a table and writes JSON (``--json``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from flightsamp.calibration.bound import best_centre_offset, tube_bound  # noqa: E402
from flightsamp.calibration.flights import observe_start  # noqa: E402
from flightsamp.calibration.sources import source_model  # noqa: E402
from flightsamp.control.lee import LeeGains  # noqa: E402
from flightsamp.dynamics.params import QuadrotorParams  # noqa: E402
from tools.bench._report import write_json  # noqa: E402
from tools.bench.calibration import candidates, flight_arguments, read_flights  # noqa: E402


def parse_args(argv=None) -> argparse.Namespace:
    ap = flight_arguments(__doc__.split("\n")[0])
    ap.add_argument("--no-box", action="store_true", help="skip the constant box per group (drop box from --kinds)")
    ap.add_argument("--time-limit", type=float, default=60.0, help="HiGHS time limit per group and programme, s")
    ap.add_argument("--kinds", type=_kinds, default=("free", "box"), metavar="K,K,…",
                    help=f"tube classes to bound, comma-separated, of {','.join(KINDS)} (default free,box)")
    ap.add_argument("--time-bin", type=float, default=1.0, help="time bin of the phase_time tubes, s (default 1)")
    ap.add_argument("--offset-search", action="store_true",
                    help="search the best shared centre offset of the shared_box and shared_phase tubes")
    return ap.parse_args(argv)


KINDS = ("free", "box", "phase", "phase_time", "shared_box", "shared_phase", "shared_phase_time")


def _kinds(text: str) -> tuple[str, ...]:
    kinds = tuple(k.strip() for k in text.split(","))
    bad = [k for k in kinds if k not in KINDS]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown tube kind(s) {', '.join(bad)}; choose from {', '.join(KINDS)}")
    return kinds


def main(argv=None) -> int:
    args = parse_args(argv)
    t0 = time.perf_counter()
    if (read := read_flights(args.flights)) is None:
        return 2
    flights = read.flights
    cands = candidates(flights, LeeGains(), QuadrotorParams(), args.delays, **source_model("shaped", "thesis", centre="fitted"))
    rows = []
    print(f"{len(flights)} flights under {args.flights}; in-sample tubes shared per experiment, >= {args.target:.0%} of "
          "every flight inside")
    kinds = tuple(k for k in args.kinds if not (args.no_box and k == "box"))
    print(f"{'delay ms':>8s} {'centre':>15s} {'radius':>17s} {'ratio':>7s} {'lower':>7s} {'optimal':>7s} {'mean r cm':>9s} "
          f"{'RMS cm':>7s} {'s':>6s}")
    searches = []
    for tau, fl in cands.items():
        for centre, sel in (("nominal", fl), ("start_observed", [observe_start(f).flight for f in fl])):
            for kind in kinds:
                shared = kind.startswith("shared_")
                radius = kind.removeprefix("shared_")
                t1 = time.perf_counter()
                b = tube_bound(sel, args.target, radius, shared, time_bin_s=args.time_bin, time_limit_s=args.time_limit)
                rows.append({"reference_delay_s": tau, "centre": centre, **b.as_dict()})
                print(f"{tau * 1e3:8.0f} {centre:>15s} {kind:>17s} {b.ratio:7.3f} {b.ratio_lower:7.3f} {str(b.optimal):>7s} "
                      f"{b.mean_radius_m * 100:9.2f} {b.rms_deviation_m * 100:7.2f} {time.perf_counter() - t1:6.1f}",
                      flush=True)
                if kind != "free":
                    print("   per experiment ratio (proven): " + "; ".join(
                        f"{g} {v['mean_radius_over_rms_dev']:.2f}"
                        + ("" if v["mean_radius_lower_m"] is None else f" ({v['mean_radius_lower_m'] / v['rms_deviation_m']:.2f})")
                        for g, v in b.groups.items()))
                if b.radius_m:
                    print("   shared radius cm (x, y, z): " + "; ".join(
                        f"{p} {' / '.join(f'{v * 100:.1f}' for v in r)}" for p, r in b.radius_m.items()))
                if args.offset_search and kind in ("shared_box", "shared_phase"):
                    for den in ("centre", "given"):
                        o = best_centre_offset(sel, args.target, radius, True, span_m=0.03, grid=5, tol_m=2e-3,
                                               sweeps=1, time_limit_s=args.time_limit, denominator=den)
                        d = o.as_dict()
                        d["bound"] = {k: v for k, v in d["bound"].items() if k not in ("coverage", "groups")}
                        searches.append({"reference_delay_s": tau, "centre": centre, "radius": kind, **d})
                        print(f"   offset search ({den} RMS): offset cm {' / '.join(f'{v * 100:.2f}' for v in o.offset_m)}"
                              f" ratio {o.ratio:.3f} (at zero {o.ratio_at_zero:.3f}, proven at that offset "
                              f"{o.ratio_lower:.3f}; {o.evaluations} programmes{'; at the span edge' if o.at_edge else ''})",
                              flush=True)
    out = {"flights_dir": str(args.flights), "n_flights": len(flights), "target_coverage": args.target, "rows": rows}
    if searches:
        out["offset_search"] = searches
    for centre in ("nominal", "start_observed"):
        for kind in KINDS:
            shared = kind.startswith("shared_")
            sel = [r["ratio_lower"] for r in rows if r["centre"] == centre and r["shared"] == shared
                   and r["radius"] == kind.removeprefix("shared_")]
            if sel:
                out[f"ratio_lower_{kind}_{centre}"] = min(sel)
                print(f"ratio_lower_{kind}_{centre} (min over delays) {min(sel):.3f}")
    out["wall_s"] = time.perf_counter() - t0
    print(f"wall {out['wall_s']:.1f} s")
    write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
