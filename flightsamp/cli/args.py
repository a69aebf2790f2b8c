"""Typed argparse validators shared by every ``flightsamp`` command (and ``python -m flightsamp.sim.sitl``).

Every option value is checked when the command line is parsed, before any work starts: a bad value is one line on
stderr and exit 2 (:class:`OneLineParser`), never a traceback and never a result lost at the end of a long run.

- numbers: :func:`finite_float`, :func:`positive_float` (finite, > 0), :func:`nonnegative_float` (finite, ≥ 0),
  :func:`float_range`, :func:`positive_int`, :func:`nonnegative_int`, :func:`int_range`, :func:`float_vector`
  (comma-separated, fixed length, finite), :func:`float_list` (comma-separated, any length, finite);
- the link: :func:`port` (0–65535, 0: any free port), :func:`sysid` (MAVLink system id 1–255),
  :func:`host_port` (``HOST:PORT``), :func:`link_url`, :func:`mocap_spec`, :func:`dask_address` and, at the very start
  of a command, :func:`check_reachable` (a short TCP connect to a scheduler);
- files: :func:`input_file`, :func:`input_dir`, :func:`input_path` (must exist), :func:`output_file`,
  :func:`output_dir` (writable; missing folders above them are created by the command, the nearest existing one must
  be a writable directory; an existing directory is refused as a file path and an existing file as a folder),
  :func:`plot_file` (an output file whose extension matplotlib can write); on a parsed command line,
  :func:`overwritten_input` finds an output that would overwrite an input (or another output) and
  :func:`make_output_folders` creates the missing folders above the output files;
- text: :func:`json_object`, :func:`key_value` (``KEY=JSON``, non-finite numbers refused), :func:`lee_gains_json`,
  :func:`delta_p`, :func:`speed_or_max`, :func:`torch_device`.

Each validator returns the parsed value (paths stay ``str``) or raises :class:`argparse.ArgumentTypeError` with a
message that names the expectation and the value given.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import socket
from pathlib import Path

from flightsamp.cli.exit_codes import EXIT_BAD_INPUT


class OneLineParser(argparse.ArgumentParser):
    """An :class:`argparse.ArgumentParser` whose usage errors are one line on stderr (``PROG: MESSAGE``), exit 2.

    Sub-parsers made by :meth:`add_subparsers` are of the same class, so every sub-command inherits it."""

    def error(self, message: str):
        text = " ".join(str(message).split())
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: {text} (see {self.prog} --help)\n")


def _fail(expected: str, text) -> argparse.ArgumentTypeError:
    return argparse.ArgumentTypeError(f"expected {expected}, got {str(text)!r}")


def _named(fn, name: str):
    fn.__name__ = name
    return fn


# ------------------------------------------------------------------------------------------- numbers
def finite_float(text) -> float:
    """A finite float (NaN and ±inf refused)."""
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise _fail("a number", text) from None
    if not math.isfinite(v):
        raise _fail("a finite number", text)
    return v


def float_range(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, hi_open: bool = False,
                unit: str = ""):
    """A validator of finite floats in [lo, hi] (``lo_open``/``hi_open``: that end excluded; None: unbounded)."""
    left = "" if lo is None else f"{'>' if lo_open else '>='} {lo:g}"
    right = "" if hi is None else f"{'<' if hi_open else '<='} {hi:g}"
    what = "a finite number" + (f" {left}" if left else "") + (" and" if left and right else "") + (f" {right}" if right else "")
    what += f" ({unit})" if unit else ""

    def check(text) -> float:
        try:
            v = float(text)
        except (TypeError, ValueError):
            raise _fail(what, text) from None
        if not math.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo)) or \
                (hi is not None and (v >= hi if hi_open else v > hi)):
            raise _fail(what, text)
        return v

    return _named(check, "float")


positive_float = _named(float_range(0.0, lo_open=True), "positive_float")
positive_float.__doc__ = "A finite float > 0."
nonnegative_float = _named(float_range(0.0), "nonnegative_float")
nonnegative_float.__doc__ = "A finite float >= 0."
#: a share or probability in [0, 1]
fraction = _named(float_range(0.0, 1.0), "fraction")


def int_range(lo: int | None = None, hi: int | None = None):
    """A validator of integers in [lo, hi] (None: unbounded)."""
    what = "an integer" + ("" if lo is None else f" >= {lo}") + (" and" if lo is not None and hi is not None else "") \
        + ("" if hi is None else f" <= {hi}")

    def check(text) -> int:
        try:
            v = int(str(text).strip())
        except (TypeError, ValueError):
            raise _fail(what, text) from None
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise _fail(what, text)
        return v

    return _named(check, "int")


positive_int = _named(int_range(1), "positive_int")
nonnegative_int = _named(int_range(0), "nonnegative_int")
#: a seed of ``np.random.default_rng`` (non-negative)
seed = _named(int_range(0), "seed")
#: a UDP/TCP port, 0 (any free port) to 65535
port = _named(int_range(0, 65535), "port")
#: a MAVLink system id, 1 to 255 (0 is the broadcast id)
sysid = _named(int_range(1, 255), "sysid")
#: a SCHED_FIFO priority, 0 (normal scheduling) to 99 (Linux's range)
rt_priority = _named(int_range(0, 99), "rt_priority")


def float_vector(n: int, bound: float | None = None, unit: str = ""):
    """A validator of ``a,b,c``: exactly ``n`` comma-separated finite numbers, each of magnitude ≤ ``bound``;
    returns a tuple of floats."""
    what = f"{n} comma-separated finite numbers" + ("" if bound is None else f" within ±{bound:g}") + (f" ({unit})" if unit else "")

    def check(text) -> tuple:
        parts = str(text).split(",")
        try:
            v = tuple(float(p) for p in parts)
        except ValueError:
            raise _fail(what, text) from None
        if len(v) != n or not all(math.isfinite(x) and (bound is None or abs(x) <= bound) for x in v):
            raise _fail(what, text)
        return v

    return _named(check, f"vector{n}")


def float_list(lo: float | None = None, unit: str = ""):
    """A validator of a non-empty comma-separated list of finite numbers, each ≥ ``lo``; returns a sorted tuple
    without repeats."""
    what = "comma-separated finite numbers" + ("" if lo is None else f" >= {lo:g}") + (f" ({unit})" if unit else "")

    def check(text) -> tuple:
        try:
            v = [float(p) for p in str(text).split(",") if p.strip()]
        except ValueError:
            raise _fail(what, text) from None
        if not v or not all(math.isfinite(x) and (lo is None or x >= lo) for x in v):
            raise _fail(what, text)
        return tuple(sorted(set(v)))

    return _named(check, "float_list")


def speed_or_max(text) -> float | None:
    """``max`` (None: as fast as possible) or a finite speed factor > 0."""
    if str(text).strip().lower() == "max":
        return None
    try:
        v = float(text)
    except ValueError:
        raise _fail("a finite number > 0 or max", text) from None
    if not (math.isfinite(v) and v > 0):
        raise _fail("a finite number > 0 or max", text)
    return v


# ------------------------------------------------------------------------------------------- the link
def host_port(text) -> tuple[str, int]:
    """``HOST:PORT`` (HOST may be empty: 127.0.0.1; PORT 1–65535) → (host, port)."""
    host, sep, p = str(text).rpartition(":")
    try:
        n = int(p)
    except ValueError:
        raise _fail("HOST:PORT with a port 1-65535", text) from None
    if not sep or not 1 <= n <= 65535 or any(c.isspace() for c in host):
        raise _fail("HOST:PORT with a port 1-65535", text)
    return (host or "127.0.0.1", n)


def host_port_or_none(text) -> tuple[str, int] | None:
    """``HOST:PORT`` as :func:`host_port`, or the empty string: None."""
    return None if str(text) == "" else host_port(text)


def link_url(text) -> str:
    """A MAVLink connection URL as :meth:`flightsamp.bridge.link.Link.parse_url` reads it (udp://, udpin://,
    udpout://, tcp://, serial://), checked without opening anything."""
    from flightsamp.bridge.link import Link, LinkError

    try:
        Link.parse_url(str(text))
    except LinkError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return str(text)


MOCAP_KINDS = ("sil", "none", "mock", "replay", "vicon", "optitrack", "qualisys", "vrpn", "nokov", "motionanalysis")


def mocap_spec(text) -> str:
    """A mocap source spec (``sil``, ``none``, ``mock``, ``vicon:HOST[/BODY]``…, ``replay:LOG.mcap`` with an existing
    log), checked without connecting."""
    kind, _, arg = str(text).partition(":")
    if kind not in MOCAP_KINDS:
        raise _fail("a mocap source: " + ", ".join(MOCAP_KINDS[:5]) + ":LOG.mcap, vicon:HOST[/BODY], optitrack:HOST, "
                    "qualisys:HOST, vrpn:HOST, nokov:HOST, motionanalysis:HOST", text)
    if kind == "replay":
        input_file(arg)
    return str(text)


_DASK_TCP = ("tcp", "tls", "ws", "wss")


def dask_address(text) -> str:
    """A Dask scheduler address: ``tcp://HOST:PORT`` (also tls, ws, wss), ``HOST:PORT`` (tcp), or ``inproc://…``/
    ``ucx://…`` (passed through); the port of a TCP address must be 1–65535."""
    t = str(text).strip()
    scheme, sep, rest = t.partition("://")
    if not sep:
        scheme, rest = "tcp", t
    if scheme in ("inproc", "ucx") and rest:
        return t
    if scheme not in _DASK_TCP:
        raise _fail("a Dask scheduler address tcp://HOST:PORT", text)
    host, _, p = rest.rpartition(":")
    try:
        n = int(p)
    except ValueError:
        raise _fail("a Dask scheduler address tcp://HOST:PORT", text) from None
    if not host or not 1 <= n <= 65535:
        raise _fail("a Dask scheduler address tcp://HOST:PORT", text)
    return t


def check_reachable(address: str, timeout_s: float = 3.0) -> str | None:
    """None when a TCP connection to the scheduler at ``address`` (as :func:`dask_address` reads it) opens within
    ``timeout_s``, else the reason as one line. Non-TCP addresses (inproc, ucx) are not probed."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme not in _DASK_TCP:
        return None
    host, _, p = rest.rpartition(":")
    host = host.strip("[]")
    try:
        with socket.create_connection((host, int(p)), timeout=timeout_s):
            return None
    except TimeoutError:
        return f"scheduler {address} not reachable: no answer within {timeout_s:g} s"
    except OSError as e:
        return f"scheduler {address} not reachable: {e.strerror or e}"


# ------------------------------------------------------------------------------------------- files
def _no_nul(text) -> None:
    if "\x00" in str(text):
        raise _fail("a path without NUL characters", text)


class InputPath(str):
    """The text of an input path checked by :func:`input_file`, :func:`input_dir` or :func:`input_path` (a ``str``);
    :func:`overwritten_input` compares the outputs of a command line with them."""


def input_file(text) -> str:
    """An existing regular file (or a named pipe / device one can read, e.g. /dev/stdin); returns an
    :class:`InputPath`."""
    _no_nul(text)
    p = Path(str(text))
    if str(text) == "":
        raise _fail("a file", text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a directory, expected a file")
    if not p.exists():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    if not os.access(p, os.R_OK):
        raise argparse.ArgumentTypeError(f"{text}: not readable")
    return InputPath(text)


def input_dir(text) -> str:
    """An existing directory."""
    _no_nul(text)
    p = Path(str(text))
    if str(text) == "" or not p.exists():
        raise argparse.ArgumentTypeError(f"{text}: no such directory")
    if not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: not a directory")
    return InputPath(text)


def input_path(text) -> str:
    """An existing file or directory (a log or a Genom3 flight folder)."""
    _no_nul(text)
    p = Path(str(text))
    if str(text) == "" or not p.exists():
        raise argparse.ArgumentTypeError(f"{text}: no such file or directory")
    if not os.access(p, os.R_OK):
        raise argparse.ArgumentTypeError(f"{text}: not readable")
    return InputPath(text)


def _writable_base(p: Path, text) -> None:
    """The nearest existing folder at or above ``p`` must be a writable directory (the command creates the rest)."""
    a = p
    while not (a.exists() or a.is_symlink()):
        if a.parent == a:
            break
        a = a.parent
    if not a.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: {a} is not a directory")
    if not os.access(a, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text}: {a} is not writable")


class OutputPath(str):
    """The text of an output file path checked by :func:`output_file` (a ``str``); :func:`make_output_folders` creates
    the missing folders above every such value of a parsed command line."""


def output_file(text) -> str:
    """A file the command may write: not an existing directory, writable if it exists, and the nearest existing
    folder above it a writable directory (the missing folders are created by :func:`make_output_folders` when the
    command starts). Returns an :class:`OutputPath`."""
    _no_nul(text)
    t = str(text)
    if t == "" or t.endswith(("/", os.sep)):
        raise _fail("a file path", text)
    p = Path(t).absolute()
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a directory, expected a file path")
    if p.exists() and not os.access(p, os.W_OK):
        raise argparse.ArgumentTypeError(f"{text}: not writable")
    _writable_base(p.parent, text)
    return OutputPath(t)


def _paths(args: argparse.Namespace, kind: type) -> list[tuple[str, str]]:
    """(option dest, value) of every ``kind`` path in ``args``."""
    out = []
    for k, v in vars(args).items():
        out += [(k, x) for x in (v if isinstance(v, list) else [v]) if isinstance(x, kind)]
    return out


def overwritten_input(args: argparse.Namespace) -> str | None:
    """Why the outputs of a parsed command line would destroy a file it reads or writes (an output that is one of
    its input files, or two outputs that are the same file), as one line; None when they do not."""
    outputs = _paths(args, OutputPath)
    seen: dict[Path, str] = {}
    for dest, out in outputs:
        target = Path(out).resolve()
        for idest, inp in _paths(args, InputPath):
            if Path(inp).is_file() and Path(inp).resolve() == target:
                return f"{out}: the output ({dest}) must differ from the input ({idest}): it would overwrite it"
        if target in seen:
            return f"{out}: {seen[target]} and {dest} name the same file"
        seen[target] = dest
    return None


def make_output_folders(args: argparse.Namespace) -> None:
    """Create the missing folders above every :class:`OutputPath` in ``args`` (call it before the work; OSError when
    one cannot be created)."""
    for v in vars(args).values():
        for x in v if isinstance(v, list) else [v]:
            if isinstance(x, OutputPath):
                Path(x).absolute().parent.mkdir(parents=True, exist_ok=True)


def output_dir(text) -> str:
    """A folder the command may write into: an existing writable directory, or a path whose nearest existing folder
    is a writable directory (created by the command); an existing file refused."""
    _no_nul(text)
    t = str(text)
    if t == "":
        raise _fail("a directory", text)
    p = Path(t).absolute()
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: exists and is not a directory")
    _writable_base(p, text)
    return t


def plot_file(text) -> str:
    """An :func:`output_file` whose extension matplotlib can write (png, pdf, svg…)."""
    t = output_file(text)
    ext = Path(t).suffix.lower().lstrip(".")
    try:
        from matplotlib.backend_bases import FigureCanvasBase

        formats = FigureCanvasBase.get_supported_filetypes()
    except ImportError:
        formats = {"png": "", "pdf": "", "svg": ""}
    if ext not in formats:
        raise _fail("a plot file ending in ." + ", .".join(sorted(formats)), text)
    return t


# ------------------------------------------------------------------------------------------- text
def _finite_json(v) -> bool:
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, dict):
        return all(_finite_json(x) for x in v.values())
    if isinstance(v, list):
        return all(_finite_json(x) for x in v)
    return True


def _loads(text):
    """JSON with integers of at most 30 digits and non-finite numbers refused (ValueError)."""
    def big_int(s: str):
        if len(s.lstrip("-")) > 30:
            raise ValueError(f"integer of {len(s)} digits")
        return int(s)

    v = json.loads(text, parse_int=big_int)
    if not _finite_json(v):
        raise ValueError("non-finite number")
    return v


def json_object(text) -> dict:
    """A JSON object (numbers finite)."""
    try:
        v = _loads(str(text))
    except (ValueError, RecursionError) as e:
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {str(text)!r} ({' '.join(str(e).split())})") from None
    if not isinstance(v, dict):
        raise _fail("a JSON object", text)
    return v


def key_value(text) -> tuple[str, object]:
    """``KEY=VALUE``: VALUE read as JSON when it is JSON (finite numbers only), else kept as a string."""
    key, sep, value = str(text).partition("=")
    if not sep or not key.strip():
        raise _fail("KEY=VALUE", text)
    try:
        v = json.loads(value)
    except (ValueError, RecursionError):
        return key, value
    if not _finite_json(v):
        raise _fail("KEY=VALUE with a finite value", text)
    return key, v


def lee_gains_json(text):
    """Lee gains as JSON ``{"k_x": [3], "k_v": [3], "k_R": [3], "k_omega": [3]}`` (positive, finite; missing keys take
    the thesis's values) → :class:`~flightsamp.control.lee.LeeGains`."""
    from flightsamp.control.lee import LeeGains

    d = json_object(text)
    unknown = sorted(set(d) - set(LeeGains.NAMES))
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown Lee gain(s) {', '.join(unknown)} (expected {', '.join(LeeGains.NAMES)})")
    try:
        return LeeGains(**{k: tuple(v) for k, v in d.items()})
    except (TypeError, ValueError) as e:
        raise argparse.ArgumentTypeError(" ".join(str(e).split())) from None


def delta_p(text) -> str:
    """A δp spec as :func:`flightsamp.logs.conformance.parse_delta_p` reads it (a preset or ``NAME=VALUE[%],…``), with
    finite non-negative ranges; returns the text."""
    import numpy as np

    from flightsamp.logs.conformance import parse_delta_p

    try:
        unc = parse_delta_p(str(text))
    except (ValueError, TypeError) as e:
        raise argparse.ArgumentTypeError(" ".join(str(e).split())) from None
    d = np.asarray(unc.delta, dtype=float)
    if not (np.all(np.isfinite(d)) and np.all(d >= 0)):
        raise _fail("finite non-negative δp ranges", text)
    return str(text)


def torch_device(text) -> str:
    """A torch device name: cpu, cuda, cuda:N or mps."""
    t = str(text).strip()
    if not re.fullmatch(r"cpu|mps|cuda(:\d+)?", t):
        raise _fail("a torch device: cpu, cuda, cuda:N or mps", text)
    return t
