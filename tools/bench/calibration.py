"""Calibration of tubes on the thesis's real flights (issue: tubes that bound real flights).

Prints a table and writes JSON: ``parametric_only_coverage`` (min over flights, the thesis's model),
``calibrated_coverage_min`` (fitted on all flights), ``loo_coverage_min`` (fit on all flights but one,
coverage on the one left out; target ≥ 0.95), ``mean_radius_over_rms_dev`` (target ≤ 1.5; per-axis mean
radius over per-axis RMS deviation), the calibrated ranges, the identified gains with their residuals,
and the wall time.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

# tools/bench/logging.py would shadow the standard library's logging: drop this folder from the path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from flightsamp.calibration.gains import identify_gains  # noqa: E402
from flightsamp.calibration.ranges import fit_ranges, flight_sensitivity, leave_one_out  # noqa: E402
from flightsamp.control.lee import LeeGains  # noqa: E402
from flightsamp.dynamics.params import QuadrotorParams  # noqa: E402
from flightsamp.logs.genom import read_genom_flight  # noqa: E402

FLIGHTS = ROOT / "data" / "camp-flights"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--flights", type=Path, default=FLIGHTS)
    ap.add_argument("--target", type=float, default=0.95)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    flights = [read_genom_flight(d) for d in sorted(args.flights.glob("*/*/Traj_*"))]
    ident = identify_gains(flights)
    out: dict = {"flights": [f.name for f in flights]}
    for label, gains, nominal in (("thesis_gains", LeeGains(), QuadrotorParams()),
                                  ("identified_gains", ident.gains, QuadrotorParams(m=ident.mass_feedforward_kg))):
        sens = [flight_sensitivity(f, gains, nominal) for f in flights]
        fit = fit_ranges(sens, args.target)
        loo = leave_one_out(sens, args.target)
        out[label] = {
            "parametric_only_coverage": min(fit.parametric_coverage.values()),
            "calibrated_coverage_min": min(fit.coverage.values()),
            "loo_coverage_min": min(v["coverage"] for v in loo.values()),
            "loo_coverage": {k: v["coverage"] for k, v in loo.items()},
            "mean_radius_over_rms_dev": fit.mean_radius_m / fit.rms_deviation_m,
            "ranges": fit.ranges,
        }
    out.update({k: out["thesis_gains"][k] for k in ("parametric_only_coverage", "loo_coverage_min", "mean_radius_over_rms_dev")})
    out["identified_gains"] = {**out["identified_gains"], **ident.as_dict()}
    out["wall_s"] = time.perf_counter() - t0
    print(f"{'metric':40s} {'thesis gains':>14s} {'identified':>12s}  target")
    for key, tgt in (("parametric_only_coverage", ""), ("calibrated_coverage_min", ""), ("loo_coverage_min", ">= 0.95"),
                     ("mean_radius_over_rms_dev", "<= 1.5")):
        print(f"{key:40s} {out['thesis_gains'][key]:14.3f} {out['identified_gains'][key]:12.3f}  {tgt}")
    print("identified k_x", [round(x, 2) for x in ident.gains.k_x], "k_v", [round(x, 2) for x in ident.gains.k_v],
          "k_R", [round(x, 3) for x in ident.gains.k_R], "k_w", [round(x, 3) for x in ident.gains.k_omega],
          f"m_c {ident.mass_feedforward_kg:.3f} kg, thrust R² {ident.force_r2:.3f}, torque R² {[round(x, 3) for x in ident.torque_r2]}")
    print(f"wall {out['wall_s']:.1f} s")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
