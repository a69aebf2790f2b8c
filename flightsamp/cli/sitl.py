"""``flightsamp sitl`` (and ``python -m flightsamp.sim.sitl``): the SIL vehicle alone for MAVSDK or QGroundControl
(it sends to UDP 14540 like PX4 SITL's API link). Edge module: argument parsing and printing.
Exit codes: 0 stopped, 2 bad input (every option checked by :mod:`flightsamp.cli.args` when the command line is parsed).
"""

from __future__ import annotations

import sys
import time

from flightsamp.cli import args as A
from flightsamp.cli.exit_codes import EXIT_BAD_INPUT, EXIT_OK
from flightsamp.cli.fly import SPEED

#: SIL start position, ENU, m
START_ENU_M = A.float_vector(3, 1e4, "m")


def add_parser(subparsers) -> None:
    s = subparsers.add_parser("sitl", help="run the SIL vehicle (MAVLink 2 over UDP, like PX4 SITL)")
    s.add_argument("--port", type=A.port, default=14580, help="UDP port it listens on, 0-65535 (0: any; 14580: PX4 SITL's onboard link)")
    s.add_argument("--remote", type=A.host_port_or_none, default="127.0.0.1:14540",
                   help="HOST:PORT it sends to before anyone speaks (PX4 SITL: 14540); '' none")
    s.add_argument("--speed", type=SPEED, default=1.0, help="clock speed, 0 < X <= 100 (> 1 faster than real time)")
    s.add_argument("--mocap-to", metavar="HOST:PORT", type=A.host_port, help="send the simulated mocap stream there")
    s.add_argument("--signing-key", metavar="FILE", type=A.input_file, help="MAVLink 2 signing key (64 hex digits or 32 bytes)")
    s.add_argument("--duration", type=A.positive_float, default=None, help="stop after this many seconds (default: Ctrl-C)")
    s.add_argument("--start", type=START_ENU_M, default="0,0,0", help="start position x,y,z (ENU, m; finite, within ±10 km)")
    s.add_argument("--plan", metavar="PLAN.json", type=A.input_file, help="take the nominal parameters, gains and input limits from a plan file")
    s.add_argument("--com-of-loss-t", type=float, default=None,
                   help="COM_OF_LOSS_T, s (PX4's metadata: 0 to 60, default 1; checked by flightsamp.sim.sitl.params)")
    s.add_argument("--com-obl-rc-act", type=A.int_range(0, 7), default=None,
                   help="COM_OBL_RC_ACT, 0-7 (PX4: 0 position, 1 altitude, 2 manual, 3 return, 4 land, 5 hold, 6 terminate, 7 disarm)")
    s.add_argument("--partners", type=A.int_range(1, 16), default=1, metavar="N",
                   help="how many senders of valid frames it latches and sends telemetry to, 1-16 (PX4: 1, the first)")
    s.add_argument("--rt-priority", type=A.rt_priority, default=0, metavar="PRIO",
                   help="run under SCHED_FIFO at this priority, 0-99 (needs CAP_SYS_NICE; refused: a warning, normal scheduling)")
    s.set_defaults(func=_sitl)


def _sitl(args) -> int:
    from flightsamp.bridge.link import LinkError, load_signing_key
    from flightsamp.sim.sitl import params as px4_params
    from flightsamp.sim.sitl.vehicle import SitlVehicle
    from flightsamp.sim.sitl.vehicle_config import PX4_EKF_HEIGHT_ERROR_M, PX4_LOCAL_ORIGIN_NED_M, VehicleConfig

    model = None
    try:   # --start, --remote, --mocap-to, --port, --partners: parsed and range-checked by flightsamp.cli.args
        overrides = {name: (px4_params.check(name, value), px4_params.spec(name).type)
                     for name, value in (("COM_OF_LOSS_T", args.com_of_loss_t), ("COM_OBL_RC_ACT", args.com_obl_rc_act))
                     if value is not None}
        key = load_signing_key(args.signing_key) if args.signing_key else None
        remotes = (args.remote,) if args.remote else ()
        cfg = VehicleConfig(bind=("127.0.0.1" if args.port == 0 else "0.0.0.0", args.port), remotes=remotes, speed=args.speed,
                            mocap_target=args.mocap_to, signing_key=key, start_pos_enu=args.start, max_partners=args.partners,
                            local_origin_ned_m=PX4_LOCAL_ORIGIN_NED_M, ekf_height_error_m=PX4_EKF_HEIGHT_ERROR_M)
        if args.mocap_to:   # the lab's PX4: EKF2 fuses the mocap as vision (position and height; height reference vision)
            cfg.params.update({"EKF2_EV_CTRL": (15, px4_params.spec("EKF2_EV_CTRL").type),
                               "EKF2_HGT_REF": (3, px4_params.spec("EKF2_HGT_REF").type)})
        cfg.params.update(overrides)
        if args.plan:
            from flightsamp.bridge.reference import load_flight_plan
            from flightsamp.sim.sitl.plant import VehicleModel

            plan = load_flight_plan(args.plan)
            model = VehicleModel(nominal=plan.params, gains=plan.gains, u_max=float(max(plan.u_max)))
    except (LinkError, ValueError, TypeError, KeyError, OSError) as e:   # PlanFileError is a ValueError
        print(f"flightsamp sitl: {' '.join(str(e).split())}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.rt_priority > 0:
        import os

        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))   # the vehicle thread inherits it
        except (OSError, AttributeError) as e:
            print(f"flightsamp sitl: SCHED_FIFO priority {args.rt_priority} refused ({e}); normal scheduling", file=sys.stderr)
    v = SitlVehicle(model, config=cfg)
    remote = f"{args.remote[0]}:{args.remote[1]}" if args.remote else "peers"
    print(f"SIL vehicle on UDP {v.port} (sysid {cfg.sysid}), sending to {remote}", flush=True)
    v.start()
    try:
        t0 = time.monotonic()
        while args.duration is None or time.monotonic() - t0 < args.duration:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        v.stop()
    return EXIT_OK
