"""``flightsamp fly`` and ``flightsamp sitl`` (edge module: argument parsing and printing).

``flightsamp fly PLAN.json [--connect URL] [--mode position|attitude] [--mocap SOURCE] [--log LOG.mcap]``: without
``--connect`` it starts the SIL vehicle itself (embedded, on loopback). ``flightsamp sitl [--port N]`` runs the SIL
vehicle alone for MAVSDK or QGroundControl (it sends to UDP 14540 like PX4 SITL's API link).
Exit codes: 0 flown, 1 not flown or stopped by a fault, 2 bad input.
"""

from __future__ import annotations

import json
import math
import sys
import time

EXIT_OK, EXIT_NO_RESULT, EXIT_BAD_INPUT = 0, 1, 2


def add_bridge_parsers(subparsers) -> None:
    f = subparsers.add_parser("fly", help="fly a plan on PX4 (or the embedded SIL vehicle) over MAVLink")
    f.add_argument("plan", help="plan file (JSON, flightsamp plan -o)")
    f.add_argument("--connect", metavar="URL", help="udp://:14540, udpout://HOST:PORT, tcp://HOST:PORT, serial:///dev/ttyACM0:921600 "
                   "(default: start the SIL vehicle)")
    f.add_argument("--mode", choices=("position", "attitude"), default="position")
    f.add_argument("--rate", type=float, default=None, help="setpoint rate, Hz (default 100 position, 250 attitude)")
    f.add_argument("--mocap", default=None, help="sil (embedded vehicle's stream), mock, vicon:HOST[/BODY], optitrack:HOST, "
                   "qualisys:HOST, vrpn:HOST, replay:LOG.mcap, none")
    f.add_argument("--vision-message", choices=("odometry", "vision"), default="odometry")
    f.add_argument("--log", metavar="LOG.mcap", help="MCAP flight log")
    f.add_argument("--end", choices=("land", "hold"), default="land", help="after the plan")
    f.add_argument("--safe-action", choices=("hold", "land"), default="hold", help="on a monitor fault")
    f.add_argument("--tube-k", type=float, default=3.0, help="tracking fault beyond k x tube radius (+5 cm)")
    f.add_argument("--stale-ms", type=float, default=60.0, metavar="MS",
                   help="link and mocap staleness fault thresholds, ms (default 60, for a real vehicle; the demo's "
                        "embedded SIL flight on a shared machine uses 250)")
    f.add_argument("--late-ms", type=float, default=100.0, metavar="MS",
                   help="attitude mode (the bridge closes the loop on the state): fault when a state sample arrives this "
                        "much later than the fastest one did (its vehicle stamp against our clock), ms (default 100; the "
                        "demo's embedded SIL flight uses 250)")
    f.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key (64 hex digits or 32 bytes)")
    f.add_argument("--sysid", type=int, default=255, help="our system id")
    f.add_argument("--speed", type=float, default=1.0, help="embedded SIL only: clock speed (> 1 faster than real time)")
    f.add_argument("--json", metavar="OUT", help="write the flight summary as JSON")
    f.add_argument("--rt-priority", type=int, default=0, metavar="PRIO",
                   help="stream under SCHED_FIFO at this priority (needs CAP_SYS_NICE; 0: normal scheduling)")
    s = subparsers.add_parser("sitl", help="run the SIL vehicle (MAVLink 2 over UDP, like PX4 SITL)")
    s.add_argument("--port", type=int, default=18570, help="UDP port it listens on (0: any)")
    s.add_argument("--remote", default="127.0.0.1:14540", help="HOST:PORT it sends to before anyone speaks (PX4 SITL: 14540); '' none")
    s.add_argument("--speed", type=float, default=1.0)
    s.add_argument("--mocap-to", metavar="HOST:PORT", help="send the simulated mocap stream there")
    s.add_argument("--signing-key", metavar="FILE")
    s.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)")
    s.add_argument("--start", default="0,0,0", help="start position x,y,z (ENU, m)")
    s.add_argument("--plan", metavar="PLAN.json", help="take the nominal parameters, gains and input limits from a plan file")
    s.add_argument("--com-of-loss-t", type=float, default=None, help="COM_OF_LOSS_T, s")
    s.add_argument("--com-obl-rc-act", type=int, default=None, help="COM_OBL_RC_ACT")
    s.add_argument("--rt-priority", type=int, default=0, metavar="PRIO",
                   help="run under SCHED_FIFO at this priority (needs CAP_SYS_NICE; refused: a warning, normal scheduling)")


def _addr(text: str):
    host, _, port = text.rpartition(":")
    return (host or "127.0.0.1", int(port))


def run_bridge_command(args) -> int | None:
    if args.command == "fly":
        return _fly(args)
    if args.command == "sitl":
        return _sitl(args)
    return None


def _sitl(args) -> int:
    from flightsamp.bridge.link import LinkError, load_signing_key
    from sim.sitl.vehicle import SitlVehicle, VehicleConfig

    try:
        key = load_signing_key(args.signing_key) if args.signing_key else None
        start = tuple(float(v) for v in args.start.split(","))
        remotes = (_addr(args.remote),) if args.remote else ()
        cfg = VehicleConfig(bind=("127.0.0.1" if args.port == 0 else "0.0.0.0", args.port), remotes=remotes, speed=args.speed,
                            mocap_target=_addr(args.mocap_to) if args.mocap_to else None, signing_key=key, start_pos_enu=start)
    except (LinkError, ValueError, OSError) as e:
        print(f"flightsamp sitl: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    model = None
    if args.plan:
        from flightsamp.bridge.reference import load_flight_plan
        from sim.sitl.plant import VehicleModel

        plan = load_flight_plan(args.plan)
        model = VehicleModel(nominal=plan.params, gains=plan.gains, u_max=float(max(plan.u_max)))
    if args.com_of_loss_t is not None:
        cfg.params["COM_OF_LOSS_T"] = (args.com_of_loss_t, 9)
    if args.com_obl_rc_act is not None:
        cfg.params["COM_OBL_RC_ACT"] = (args.com_obl_rc_act, 6)
    if args.rt_priority > 0:
        import os

        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))   # the vehicle thread inherits it
        except (OSError, AttributeError) as e:
            print(f"flightsamp sitl: SCHED_FIFO priority {args.rt_priority} refused ({e}); normal scheduling", file=sys.stderr)
    v = SitlVehicle(model, config=cfg)
    print(f"SIL vehicle on UDP {v.port} (sysid {cfg.sysid}), sending to {args.remote or 'peers'}", flush=True)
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


def _fly(args) -> int:
    from flightsamp.bridge.clock import WallClock
    from flightsamp.bridge.fly import FlyConfig, fly
    from flightsamp.bridge.link import Link, LinkError, load_signing_key
    from flightsamp.bridge.monitors import MonitorConfig
    from flightsamp.bridge.reference import load_flight_plan
    from flightsamp.planning.plan_file import PlanFileError

    try:
        plan = load_flight_plan(args.plan)
        key = load_signing_key(args.signing_key) if args.signing_key else None
        if not (math.isfinite(args.stale_ms) and args.stale_ms > 0):
            raise ValueError(f"--stale-ms must be a positive number of ms, got {args.stale_ms}")
        if not (math.isfinite(args.late_ms) and args.late_ms > 0):
            raise ValueError(f"--late-ms must be a positive number of ms, got {args.late_ms}")
        stale_s = args.stale_ms / 1000.0
        cfg = FlyConfig(mode=args.mode, rate_hz=args.rate, end_action=args.end, rt_priority=args.rt_priority,
                        monitors=MonitorConfig(safe_action=args.safe_action, tracking_k=args.tube_k,
                                               link_stale_s=stale_s, mocap_stale_s=stale_s,
                                               state_delay_s=args.late_ms / 1000.0))
    except (PlanFileError, LinkError, ValueError, OSError) as e:
        print(f"flightsamp fly: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    vehicle = mocap = writer = None
    try:
        if args.mocap and args.mocap != "sil":
            from flightsamp.bridge.mocap import open_source

            mocap = open_source(args.mocap)
        if args.connect is None:
            from flightsamp.bridge.mocap import SilMocapSource
            from sim.sitl.process import SitlProcess

            if args.mocap == "sil":
                mocap = SilMocapSource()
            d0 = plan.desired.samples[0]
            extra = ["--speed", str(args.speed), f"--start={d0[0]},{d0[1]},0", "--plan", args.plan]
            if args.mocap == "sil":
                extra += ["--mocap-to", f"127.0.0.1:{mocap.port}"]
            if args.signing_key:
                extra += ["--signing-key", args.signing_key]
            vehicle = SitlProcess(*extra)
            url = f"udpout://127.0.0.1:{vehicle.port}"
        else:
            if args.mocap == "sil":
                raise ValueError("--mocap sil needs the embedded SIL vehicle (no --connect)")
            url = args.connect
        link = Link.open(url, sysid=args.sysid, compid=191, signing_key=key)
        if args.log:
            from flightsamp.logs.mcap_log import LogWriter

            writer = LogWriter(args.log, source="fly" if args.connect else "sitl", metadata={"plan_hash": plan.hash(), "mission": plan.name,
                                                                                               "connect": url, "mode": args.mode})
        res = fly(plan, link, cfg, clock=WallClock(args.speed if args.connect is None else 1.0), log=writer, mocap=mocap,
                  vision_message=args.vision_message)
    except (LinkError, ValueError, OSError) as e:
        print(f"flightsamp fly: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        if writer is not None:
            writer.close()
        if vehicle is not None:
            vehicle.stop()
        if mocap is not None:
            mocap.close()
    import numpy as np

    periods = np.diff(res.send_times_s) if len(res.send_times_s) > 2 else np.zeros(1)
    summary = {"status": res.status.name, "message": res.message or res.status.value, "fault": res.fault,
               "setpoints_sent": res.setpoints_sent, "setpoints_invalid": res.setpoints_invalid, "vision_sent": res.vision_sent,
               "worst_tracking_over_allowed": res.worst_tube_ratio, "period_mean_ms": 1e3 * float(periods.mean()),
               "ticks_skipped": res.ticks_skipped, "tilt_limited": res.tilt_limited,
               "state_delay_max_ms": 1e3 * res.state_delay_max_s, "telemetry_rejected": res.telemetry_rejected,
               "fault_monitor": res.fault_monitor, "vehicle_answer_max_ms": 1e3 * res.vehicle_answer_max_s,
               "takeoff_worst_m": res.takeoff_worst_m, "link": res.link_stats}
    print(f"flightsamp fly: {summary['status']}: {summary['message']}; {res.setpoints_sent} setpoints "
          f"({res.setpoints_invalid} invalid not sent), {res.vision_sent} vision messages, worst tracking {res.worst_tube_ratio:.2f} of allowed"
          + (f"; log {args.log}" if args.log else ""))
    if args.json:
        from pathlib import Path

        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=2))
    return EXIT_OK if res.ok else EXIT_NO_RESULT
