"""``flightsamp log info|recover|fetch``: a log's channels and metadata, recovery of an unfinished log, a PX4 log
(ULog) downloaded over MAVLink's log protocol.
"""

from __future__ import annotations

import json
import sys

from flightsamp.cli import args as A
from flightsamp.cli._logs_common import err, interrupt_is_no_result, one_line
from flightsamp.cli.exit_codes import EXIT_NO_RESULT, EXIT_OK

#: ``log fetch``'s default link: PX4's ground-station link sends to UDP 14550 (QGroundControl's port).
FETCH_DEFAULT_URL = "udp://:14550"


def add_parser(sub) -> None:
    p = sub.add_parser("log", help="MCAP flight logs: info, recover; fetch a PX4 log (ULog) over MAVLink")
    lsub = p.add_subparsers(dest="log_command", metavar="ACTION")
    i = lsub.add_parser("info", help="channels, message counts, time span and metadata of a log")
    i.add_argument("file", type=A.input_file)
    i.add_argument("--json", action="store_true", help="print JSON instead of the table")
    r = lsub.add_parser("recover", help="rewrite an unfinished log (writer killed) as a complete MCAP file")
    r.add_argument("file", type=A.input_file)
    r.add_argument("-o", "--output", required=True, metavar="FIXED.mcap", type=A.output_file)
    f = lsub.add_parser("fetch", help="list the vehicle's flight logs, or download one (ULog) over MAVLink's log protocol",
                        description="LOG_REQUEST_LIST / LOG_REQUEST_DATA: list the logs on the vehicle (--list) or download "
                                    "one (default: the last) to OUT.ulg, asking again for every range lost on the way.")
    f.add_argument("--connect", metavar="URL", type=A.link_url, default=FETCH_DEFAULT_URL,
                   help=f"the vehicle's MAVLink link (default {FETCH_DEFAULT_URL}: PX4's ground-station link; udpin://, "
                        "udpout://HOST:PORT, tcp://HOST:PORT, serial:///dev/ttyACM0:921600)")
    f.add_argument("-o", "--output", metavar="OUT.ulg", type=A.output_file, help="where to write the log")
    f.add_argument("--list", action="store_true", help="list the logs (id, size, date) and download nothing")
    f.add_argument("--id", type=A.int_range(0, 65535), help="the log to download (default: the last one listed)")
    f.add_argument("--timeout", type=A.float_range(0.1, 86400.0), default=600.0, metavar="S",
                   help="give up when the download takes longer, s (default 600)")
    f.add_argument("--sysid", type=A.sysid, default=255, help="our system id")
    p.set_defaults(func=interrupt_is_no_result(_cmd_log))


def _cmd_log(args) -> int:
    from flightsamp.logs.mcap_reader import LogError, format_info, log_info
    from flightsamp.logs.mcap_recover import recover_log

    if args.log_command is None:
        return err("log", "choose an action: info, recover or fetch")
    if args.log_command == "fetch":
        return _cmd_log_fetch(args)
    try:
        if args.log_command == "info":
            info = log_info(args.file)
            print(json.dumps(info, indent=2) if args.json else format_info(info))
            return EXIT_OK
        res = recover_log(args.file, args.output)
    except LogError as e:
        return err(f"log {args.log_command}", str(e))
    except OSError as e:
        return err(f"log {args.log_command}", f"{e.filename or args.file}: {e.strerror or e}")
    if res["messages"] == 0:
        print(f"flightsamp log recover: {args.file}: no complete message to recover", file=sys.stderr)
        return EXIT_NO_RESULT
    state = "complete" if res["input_complete"] else f"unfinished, read {res['bytes_readable']} of {res['bytes']} bytes"
    print(f"recovered {res['messages']} messages ({state}) into {res['output']}")
    if res["integrity"]["partial"]:
        print(f"flightsamp log recover: {args.file}: partial log: {res['integrity']['summary']}; damaged chunks dropped, "
              f"{res['output']} is marked partial (metadata flightsamp_recover)", file=sys.stderr)
    return EXIT_OK



def _cmd_log_fetch(args) -> int:
    from flightsamp.bridge.link import Link, LinkError
    from flightsamp.bridge.logfetch import LogFetchError, fetch_log, find_autopilot, list_logs

    if not args.list and not args.output:
        return err("log fetch", "give -o OUT.ulg to download a log, or --list to list them")
    try:
        link = Link.open(args.connect, sysid=args.sysid, compid=190)
    except (LinkError, ValueError, OSError) as e:
        return err("log fetch", f"{args.connect}: {one_line(e)}")
    try:
        target = find_autopilot(link)
        entries = list_logs(link, target)
        if args.list:
            import time as _time

            print(f"{len(entries)} logs on system {target[0]}")
            for e in entries:
                when = _time.strftime("%Y-%m-%d %H:%M:%S UTC", _time.gmtime(e.time_utc)) if e.time_utc else "time unknown"
                print(f"  {e.id:>5}  {e.size:>12} bytes  {when}")
            return EXIT_OK
        if not entries:
            print(f"flightsamp log fetch: system {target[0]} has no log", file=sys.stderr)
            return EXIT_NO_RESULT
        entry = entries[-1] if args.id is None else next((e for e in entries if e.id == args.id), None)
        if entry is None:
            return err("log fetch", f"no log {args.id} on system {target[0]} (ids {entries[0].id}..{entries[-1].id})")
        from flightsamp import progress

        with progress.bar(entry.size, f"log fetch {entry.id}", unit="B") as b:
            res = fetch_log(link, entry, args.output, target, timeout_s=args.timeout, on_bytes=lambda held, _size: b.update_to(held))
    except LogFetchError as e:
        print(f"flightsamp log fetch: {one_line(e)}", file=sys.stderr)
        return EXIT_NO_RESULT
    except OSError as e:
        return err("log fetch", f"{e.filename or args.output}: {e.strerror or e}")
    finally:
        link.close()
    print(f"log {entry.id}: {entry.size} bytes in {res.duration_s:.1f} s ({res.packets} packets, {res.rerequests} ranges asked again) "
          f"-> {res.path}")
    return EXIT_OK
