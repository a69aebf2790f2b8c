"""How far PX4's own position controller lags a plan in position mode, against the tracking monitor's allowance.

    python tools/bench/px4_lag.py PLAN.json [--json OUT.json]

Flies PLAN in lockstep (:func:`flightsamp.sim.sitl.lockstep.fly_embedded`, position mode, the SIL vehicle below the plan's start
with its PX4-like local frame) twice: with the SIL vehicle's onboard Lee controller (the controller the tubes were
computed for) and with the PX4-like cascade (:mod:`flightsamp.sim.sitl.px4_control`, PX4 v1.15's default gains). The tracking
monitor is widened (k = 100) so that neither flight is stopped; for each it prints the worst error per axis against
the plan's nominal q_n (m), the worst ratio error / (k r + margin) and error / (k r + margin + position_lag_m) at
the monitor's defaults (the second is what position mode allows), and the time shift
(s) that best aligns the flown path with the nominal one (the lag). Prints a table and writes JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

# run against the repository's packages, not an installed flightsamp
sys.path[0] = str(Path(__file__).resolve().parents[2])


def measure(plan, controller: str) -> dict:
    from flightsamp.sim.sitl.lockstep import fly_embedded, plan_vehicle

    from flightsamp.bridge.flight_config import FlyConfig
    from flightsamp.bridge.monitors import MonitorConfig

    model, _ = plan_vehicle(plan)
    model = dataclasses.replace(model, position_controller=controller)
    res = fly_embedded(plan, FlyConfig(mode="position", hold_after_s=0.5, monitors=MonitorConfig(tracking_k=100.0)), model=model)
    T, P = np.array(res.flown_t), np.array(res.flown_pos)
    ts = plan.desired.time_s
    qn = np.stack([np.interp(T, ts, plan.q_n[:, i]) for i in range(3)], 1)
    rq = np.stack([np.interp(T, ts, plan.r_q[:, i]) for i in range(3)], 1)
    d = MonitorConfig()
    err = np.abs(P - qn)
    shifts = np.arange(0.0, 0.6, 0.005)
    rms = [float(np.sqrt(np.mean((P - np.stack([np.interp(T - s, ts, plan.q_n[:, i]) for i in range(3)], 1)) ** 2))) for s in shifts]
    return {"controller": controller, "status": res.status.name, "samples": len(T),
            "worst_error_m": err.max(axis=0).round(4).tolist(),
            "worst_ratio_tube": float(np.max(err / (d.tracking_k * rq + d.tracking_margin_m))),
            "worst_ratio_position_defaults": float(np.max(err / (d.tracking_k * rq + d.tracking_margin_m + d.position_lag_m))),
            "worst_excess_m": float(np.max(err - d.tracking_k * rq)),
            "lag_s": float(shifts[int(np.argmin(rms))]), "tube_radius_min_m": float(plan.r_q.min())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    from flightsamp.bridge.reference import load_flight_plan

    plan = load_flight_plan(args.plan)
    rows = [measure(plan, c) for c in ("lee", "px4")]
    print(f"{'controller':10} {'status':10} {'worst |e| x,y,z (m)':28} {'/(k r + margin)':>15} {'/(... + position_lag_m)':>24} "
          f"{'excess over k r (m)':>20} {'lag (s)':>8}")
    for r in rows:
        print(f"{r['controller']:10} {r['status']:10} {str(r['worst_error_m']):28} {r['worst_ratio_tube']:15.2f} "
              f"{r['worst_ratio_position_defaults']:24.2f} {r['worst_excess_m']:20.3f} {r['lag_s']:8.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"plan": args.plan, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
