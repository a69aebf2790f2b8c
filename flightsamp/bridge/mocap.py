"""Motion-capture sources and their forwarding to PX4 as VISION_POSITION_ESTIMATE or ODOMETRY.

Sources (:class:`MocapSource`: ``next_frame(timeout_s) -> MocapFrame | None``, ``close()``; a frame is always a pose,
finite with a unit quaternion in world ENU / body FLU: a drop-out is None, never a frame):

- :class:`MotionCaptureSource`: libmotioncapture (``motioncapture``: vicon, optitrack, qualisys, vrpn, mock) in a worker
  process, with a connect timeout;
- :class:`SilMocapSource`: the SIL vehicle's simulated mocap stream (UDP datagrams, :data:`SIL_MOCAP`; capture time =
  the vehicle's CLOCK_MONOTONIC stamp);
- :class:`ReplaySource`: the mocap poses of a recorded flight (read by the caller, e.g. with
  :func:`flightsamp.logs.flight.read_flight`: MCAP logs and the thesis's Genom3 flights once imported), replayed at
  their own pace.

Frames arrive in world ENU / body FLU (the mocap frame is assumed aligned with ENU: the thesis's OptiTrack arena is
Z-up); :class:`VisionForwarder` converts them to NED/FRD and sends them with ``time_usec`` in the companion's clock —
PX4 maps it into its own clock with its TIMESYNC estimate, so the companion must answer PX4's TIMESYNC requests
(:class:`TimeSync`, pymavlink does not by itself).
"""

from __future__ import annotations

import collections
import logging
import math
import socket
import struct
import threading
import time
from dataclasses import dataclass

import numpy as np

from flightsamp.bridge import frames, px4
from flightsamp.control.rotations import pose_is_valid

log = logging.getLogger(__name__)

#: SIL mocap datagram: magic, sequence, capture time in the vehicle's clock (s), wall send time (CLOCK_MONOTONIC s),
#: position (3, m, world ENU), quaternion (4, scalar-first body FLU → ENU).
SIL_MOCAP = struct.Struct("<4sIdd3d4d")
SIL_MOCAP_MAGIC = b"FSMC"
#: frames whose forwarding latency :class:`VisionForwarder` keeps for its percentiles (100 s of mocap at 100 Hz)
LATENCY_WINDOW = 10_000


def monotonic_us() -> int:
    """The companion's clock for time_usec: CLOCK_MONOTONIC, µs."""
    return time.monotonic_ns() // 1000


@dataclass(frozen=True)
class MocapFrame:
    """One rigid-body pose: ``t_us`` capture time in the companion's clock (µs), ``pos`` (3, m, ENU), ``quat`` (4, FLU → ENU),
    ``seq``, ``source_time_s`` (the source's own stamp, when it has one)."""

    t_us: int
    pos: np.ndarray
    quat: np.ndarray
    seq: int = 0
    source_time_s: float = float("nan")


class MocapError(RuntimeError):
    """A mocap source that cannot deliver poses (no answer within the connect timeout, the server refused, the
    worker stopped); the message is one line."""


#: How long the mocap worker may take to start Python and import libmotioncapture before the connect clock runs, s.
WORKER_START_S = 60.0


def _worker_main(kind: str, options_json: str) -> None:
    """The worker process of :class:`MotionCaptureSource` (``python -m flightsamp.bridge.mocap KIND OPTIONS_JSON``):
    connects with libmotioncapture and writes every frame to stdout, one JSON line each.

    libmotioncapture's ``connect`` and ``waitForNextFrame`` block inside C++ without releasing the GIL (an unreachable
    OptiTrack or Vicon server blocks them forever), so they run here, in their own process, which the bridge can
    stop. Ctrl-C is the bridge's to handle (it stops this process): SIGINT is ignored here, so an interrupt does not
    surface as libmotioncapture's ``RuntimeError('receive_from: Interrupted system call')``, and on Linux the process
    is killed with its parent (PR_SET_PDEATHSIG). Lines: ``["started"]``, ``["connected"]``, ``["frame", t_us,
    source_time_s, {name: [pos, quat_wxyz]}]`` with ``t_us`` the capture time in CLOCK_MONOTONIC µs (one clock for
    every process of the machine) and ``source_time_s`` null when the system gives no stamp, ``["error", text]``.
    """
    import json
    import os
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGKILL)   # PR_SET_PDEATHSIG: no orphan left blocking in connect
    except (OSError, AttributeError):
        pass
    # the protocol keeps its own copy of stdout; fd 1 goes to stderr, so that what the SDKs print (VRPN, Vicon) cannot
    # break a line
    out = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)

    def send(*msg) -> None:
        out.write(json.dumps(msg, allow_nan=False) + "\n")
        out.flush()

    send("started")
    try:
        import motioncapture

        mc = motioncapture.connect(kind, json.loads(options_json))
    except Exception as e:   # libmotioncapture raises RuntimeError with the SDK's text
        send("error", " ".join(str(e).split()) or type(e).__name__)
        return
    send("connected")
    while True:
        try:
            mc.waitForNextFrame()
            t_us, source_time_s = _frame_times(mc, monotonic_us())
            bodies = {}
            for name, rb in mc.rigidBodies.items():
                pose = [float(c) for c in rb.position] + [float(rb.rotation.w), float(rb.rotation.x),
                                                          float(rb.rotation.y), float(rb.rotation.z)]
                if all(math.isfinite(c) for c in pose):   # an occluded body (NaN pose) is left out of the frame
                    bodies[name] = [pose[:3], pose[3:]]
            line = ("frame", t_us, source_time_s if math.isfinite(source_time_s) else None, bodies)
        except Exception as e:
            send("error", " ".join(str(e).split()) or type(e).__name__)
            return
        try:
            send(*line)
        except (BrokenPipeError, OSError):   # the bridge closed the source
            return


def _frame_times(mc, received_us: int) -> tuple[int, float]:
    """(capture time, CLOCK_MONOTONIC µs; the mocap system's own stamp, s or NaN) of the frame just received.

    Where the binding exposes them (libmotioncapture's C++ API has ``timeStamp()``, µs in the mocap system's clock,
    and ``latency()``, the system's own latency estimates in s), the stamp is kept as ``source_time_s`` and the
    capture time is the receipt time minus the reported latency; the ``motioncapture`` 1.1 Python binding exposes
    neither, so there the capture time is the receipt time in this worker (before the pipe to the bridge).
    """
    stamp = getattr(mc, "timeStamp", None)
    source_time_s = float("nan")
    if stamp is not None:
        v = stamp() if callable(stamp) else stamp
        if isinstance(v, (int, float)) and math.isfinite(v) and v > 0:
            source_time_s = float(v) * 1e-6
    latency = getattr(mc, "latency", None)
    t_us = received_us
    if latency is not None:
        items = latency() if callable(latency) else latency
        try:
            total = float(sum(float(getattr(x, "value", x)) for x in items))
        except (TypeError, ValueError):
            total = float("nan")
        if math.isfinite(total) and 0.0 <= total < 1.0:
            t_us = received_us - int(round(total * 1e6))
    return t_us, source_time_s


class MotionCaptureSource:
    """libmotioncapture (``motioncapture.connect(kind, options)``) in a worker process; ``body`` names the rigid body
    (default: the first of each frame).

    The constructor returns once the first frame with the body arrived, and raises :class:`MocapError` (one line)
    when the server gives none within ``connect_timeout_s`` (counted once the worker runs), or refuses. Frames come
    with their capture time in CLOCK_MONOTONIC µs (see :func:`_frame_times`); :meth:`next_frame` returns the newest
    one and counts the older ones it skipped (``skipped``). A worker that stops mid-flight (server lost) makes
    :meth:`next_frame` return None from then on, with the reason in ``error``, so the mocap staleness monitor acts.
    On Linux the worker dies with the thread that opened the source (PR_SET_PDEATHSIG): open it in a thread that
    outlives the flight (the CLI opens it in the main thread).
    """

    def __init__(self, kind: str, options: dict | None = None, body: str | None = None, connect_timeout_s: float = 5.0):
        import json
        import os
        import subprocess
        import sys
        from pathlib import Path

        if not (connect_timeout_s > 0 and math.isfinite(connect_timeout_s)):
            raise ValueError(f"connect timeout must be a finite number of seconds > 0, got {connect_timeout_s!r}")
        self.kind, self.body = kind, body
        self.options = {k: str(v) for k, v in (options or {}).items()}
        self.where = f"{kind} {self.options['hostname']}" if "hostname" in self.options else kind
        self.skipped = 0
        self.error: str | None = None
        self._seq = 0
        self._pending: MocapFrame | None = None
        self._buf = b""
        env = dict(os.environ)   # the worker runs this flightsamp, wherever it was imported from
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self._proc = subprocess.Popen([sys.executable, "-m", "flightsamp.bridge.mocap", kind, json.dumps(self.options)],
                                      stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env)
        try:
            self._await_first_frame(connect_timeout_s)
        except BaseException:   # the timeout, a refusal, Ctrl-C while waiting: no worker left behind
            self.close()
            raise

    def _recv(self, timeout_s: float):
        """The worker's next message within ``timeout_s`` (None: none); a worker gone is an ``error`` message."""
        import json
        import os
        import select

        deadline = time.monotonic() + max(timeout_s, 0.0)
        fd = self._proc.stdout.fileno()
        while b"\n" not in self._buf:
            ready, _, _ = select.select([fd], [], [], max(deadline - time.monotonic(), 0.0))
            if not ready:
                return None
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                code = self._proc.poll()
                return ["error", "the mocap worker stopped" + (f" (exit {code})" if code is not None else "")]
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        try:
            return json.loads(line)
        except ValueError:
            return ["error", "the mocap worker sent an unreadable line"]

    def _await_first_frame(self, timeout_s: float) -> None:
        msg = self._recv(WORKER_START_S)
        if msg is None or msg[0] != "started":   # e.g. this Python cannot import flightsamp
            raise MocapError(f"mocap {self.where}: the worker process did not start")
        deadline = time.monotonic() + timeout_s
        connected, seen = False, set()
        while (left := deadline - time.monotonic()) > 0:
            msg = self._recv(left)
            if msg is None:
                break
            if msg[0] == "error":
                raise MocapError(f"mocap {self.where}: {msg[1]}")
            if msg[0] == "connected":
                connected = True
            elif msg[0] == "frame":
                connected = True
                seen.update(msg[3])
                f = self._frame(msg)
                if f is not None:
                    self._pending = f
                    return
        if not connected:
            raise MocapError(f"mocap {self.where}: no answer from the server within {timeout_s:g} s "
                             "(is it running and reachable, and streaming to this machine?)")
        if not seen:
            raise MocapError(f"mocap {self.where}: connected, but no rigid body within {timeout_s:g} s")
        if self.body is None or self.body in seen:   # streamed, but every frame a drop-out (the body reported lost)
            which = "rigid body" if self.body is None else f"rigid body {self.body!r}"
            raise MocapError(f"mocap {self.where}: {which} streamed but lost (no valid pose) for {timeout_s:g} s "
                             f"(seen: {', '.join(sorted(seen))})")
        raise MocapError(f"mocap {self.where}: no rigid body {self.body!r} within {timeout_s:g} s (seen: {', '.join(sorted(seen))})")

    def _frame(self, msg) -> MocapFrame | None:
        _, t_us, source_time_s, bodies = msg
        if not bodies:
            return None
        rb = bodies.get(self.body) if self.body else next(iter(bodies.values()))
        if rb is None or not pose_is_valid(rb[0], rb[1]):   # a lost body (zero quaternion) is no pose
            return None
        self._seq += 1
        stamp = float("nan") if source_time_s is None else float(source_time_s)
        return MocapFrame(int(t_us), np.array(rb[0], dtype=float), np.array(rb[1], dtype=float), self._seq, stamp)

    def next_frame(self, timeout_s: float = 0.1) -> MocapFrame | None:
        """The newest frame waiting or arriving within ``timeout_s`` (None: none, or the worker stopped: ``error``)."""
        newest, self._pending = self._pending, None
        if self.error is not None or self._proc is None:
            return newest
        wait = 0.0 if newest is not None else timeout_s
        while (msg := self._recv(wait)) is not None:
            wait = 0.0
            if msg[0] == "error":
                self.error = msg[1]
                log.warning("mocap %s: %s (no more frames)", self.where, msg[1])
                break
            if msg[0] == "frame" and (f := self._frame(msg)) is not None:
                if newest is not None:
                    self.skipped += 1
                newest = f
        return newest

    def close(self) -> None:
        """Stops the worker (SIGTERM, then SIGKILL after 1 s)."""
        import subprocess

        proc, self._proc = getattr(self, "_proc", None), None
        if proc is None:
            return
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(1.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(1.0)
        proc.stdout.close()


class SilMocapSource:
    """Listens for the SIL vehicle's mocap datagrams on ``bind`` (port 0: any; see ``.port``)."""

    def __init__(self, bind=("127.0.0.1", 0)):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(bind)
        self.port = self.sock.getsockname()[1]
        self.bad = 0
        self.skipped = 0

    def next_frame(self, timeout_s: float = 0.1) -> MocapFrame | None:
        """The newest frame waiting or arriving within ``timeout_s`` (0: only one already waiting; None: none)."""
        self.sock.settimeout(timeout_s if timeout_s > 0 else 0.0)
        try:
            data = self.sock.recv(256)
        except (TimeoutError, OSError):
            return None
        # only the newest frame matters: a backlog (frames queued before the forwarder started, or while it was held
        # up) would reach PX4 late; skip it and count what was skipped
        self.sock.setblocking(False)
        try:
            while True:
                data = self.sock.recv(256)
                self.skipped += 1
        except (BlockingIOError, InterruptedError, OSError):
            pass
        t = monotonic_us()
        if len(data) != SIL_MOCAP.size or not data.startswith(SIL_MOCAP_MAGIC):
            self.bad += 1
            return None
        _, seq, t_src, wall_s, *v = SIL_MOCAP.unpack(data)
        a = np.array(v, dtype=float)
        if not pose_is_valid(a[0:3], a[3:7]):   # a drop-out (zero quaternion) or a NaN: counted, no pose
            self.bad += 1
            return None
        # the capture time is the vehicle's CLOCK_MONOTONIC stamp (one clock for every process on this machine), so
        # time_usec and the forwarding latency count from the capture, not from our receipt; a stamp from the future
        # or older than 1 s (another machine) falls back to the receipt time
        cap = int(wall_s * 1e6) if math.isfinite(wall_s) and 0 <= t - wall_s * 1e6 < 1e6 else t
        return MocapFrame(cap, a[0:3], a[3:7], seq, t_src)

    def close(self) -> None:
        self.sock.close()


class ReplaySource:
    """Poses of a recorded flight replayed in real time × ``speed``.

    ``flight``: anything with a ``mocap`` series (``time_s`` s, ``["pos"]`` (n, 3) world ENU m, ``["quat"]`` (n, 4)
    w x y z), such as :class:`flightsamp.logs.flight.Flight`; reading a log file is the caller's (:func:`open_source`
    takes the reader). A recorded drop-out (:func:`~flightsamp.control.rotations.pose_is_valid` false) is no frame:
    :meth:`next_frame` returns None at its time and counts it in ``dropouts``.
    """

    def __init__(self, flight, speed: float = 1.0, loop: bool = False):
        s = flight.mocap
        if s is None or not len(s):
            raise ValueError("the flight has no mocap poses to replay")
        self.t = s.time_s - s.time_s[0]
        self.pos, self.quat = np.asarray(s["pos"], float), np.asarray(s["quat"], float)
        self.speed, self.loop = float(speed), loop
        self.i = 0
        self.dropouts = 0   # recorded poses that are not poses (drop-outs, NaN), skipped
        self._t0 = time.perf_counter()

    def next_frame(self, timeout_s: float = 0.1) -> MocapFrame | None:
        if self.i >= len(self.t):
            if not self.loop:
                time.sleep(timeout_s)
                return None
            self.i = 0
            self._t0 = time.perf_counter()
        wait = self._t0 + self.t[self.i] / self.speed - time.perf_counter()
        if wait > timeout_s:
            time.sleep(timeout_s)
            return None
        if wait > 0:
            time.sleep(wait)
        i = self.i
        self.i += 1
        if not pose_is_valid(self.pos[i], self.quat[i]):   # a drop-out of the recording: no pose at its time
            self.dropouts += 1
            return None
        return self.frame_at(i)

    def frame_at(self, i: int, t_us: int | None = None) -> MocapFrame:
        """Pose ``i`` as a frame captured at ``t_us`` (companion clock, µs; None: now), for replays that keep their own
        schedule (:mod:`flightsamp.bridge.replay`)."""
        return MocapFrame(monotonic_us() if t_us is None else int(t_us), self.pos[i], self.quat[i], i + 1, float(self.t[i]))

    def close(self) -> None:
        pass


def open_source(spec: str | None, connect_timeout_s: float = 5.0, read_log=None, **kw):
    """A source from a CLI spec: ``sil`` (needs the vehicle's stream), ``mock``/``vicon:HOST``/``optitrack:HOST``/
    ``qualisys:HOST``/``vrpn:HOST`` (libmotioncapture; :class:`MocapError` when no pose arrives within
    ``connect_timeout_s``), ``replay:LOG.mcap`` (``read_log(path)`` reads the log into a flight for
    :class:`ReplaySource`, e.g. :func:`flightsamp.logs.flight.read_flight`; the bridge reads no log files itself)."""
    if spec is None or spec == "none":
        return None
    kind, _, arg = spec.partition(":")
    if kind == "sil":
        return SilMocapSource(**kw)
    if kind == "replay":
        if read_log is None:
            raise ValueError(f"mocap source {spec!r}: no log reader given (open_source(..., read_log=read_flight))")
        return ReplaySource(read_log(arg))
    if kind == "mock":
        opts = {"rigid_bodies": arg or "vehicle(0,0,0,1,0,0,0)", "frequency": "100"}
        return MotionCaptureSource("mock", opts, connect_timeout_s=connect_timeout_s)
    if kind in ("vicon", "optitrack", "qualisys", "vrpn", "nokov", "motionanalysis"):
        host, _, body = arg.partition("/")
        return MotionCaptureSource(kind, {"hostname": host or "localhost"}, body or None, connect_timeout_s=connect_timeout_s)
    raise ValueError(f"unknown mocap source {spec!r} (sil, mock, vicon:HOST[/BODY], optitrack:…, qualisys:…, vrpn:…, replay:LOG.mcap)")


# ------------------------------------------------------------------------------------------ timesync
class TimeSync:
    """Both halves of MAVLink TIMESYNC.

    - :meth:`handle` answers a peer's request (``tc1 == 0``) with ``tc1 = our time ns``, ``ts1`` echoed (PX4 needs
      this to map our ``time_usec``), and uses answers to our own requests to estimate the offset.
    - ``offset_ns`` is (peer clock − our clock), the mean over round trips shorter than ``max_rtt_ns``.
    """

    def __init__(self, now_ns=time.monotonic_ns, max_rtt_ns: int = 10_000_000):
        self.now_ns = now_ns
        self.max_rtt_ns = max_rtt_ns
        self.offset_ns: float | None = None
        self.answered = 0
        self.samples = 0
        self.last_rtt_ns: int | None = None

    def request(self):
        from flightsamp.bridge.link import mavlink

        return mavlink.MAVLink_timesync_message(0, self.now_ns())

    def handle(self, msg):
        """A TIMESYNC message received; returns the answer to send, or None."""
        from flightsamp.bridge.link import mavlink

        now = self.now_ns()
        if msg.tc1 == 0:
            self.answered += 1
            return mavlink.MAVLink_timesync_message(now, msg.ts1)
        rtt = now - msg.ts1
        if 0 <= rtt < self.max_rtt_ns:
            off = msg.tc1 - (msg.ts1 + now) / 2
            self.samples += 1
            self.last_rtt_ns = rtt
            a = 1.0 / min(self.samples, 20)
            self.offset_ns = off if self.offset_ns is None else (1 - a) * self.offset_ns + a * off
        return None


class VisionForwarder:
    """Sends mocap frames to the vehicle as VISION_POSITION_ESTIMATE (102) or ODOMETRY (331, frame LOCAL_FRD/NED,
    estimator VISION), ``time_usec`` in the companion's clock; velocities in ODOMETRY by finite difference (NaN for
    the first frame: "unknown" to PX4). ``monotonic_us``: the companion's clock (µs, the frames' ``t_us`` clock) for the
    forwarding latency; ``time_ns``: the log's clock (Unix epoch ns) for ``/vision``.

    Forwarding latency (µs, from a frame's capture to its send): ``latencies_us`` holds the last ``latency_window``
    sent frames' latencies (a flight of any length keeps at most that many), ``latency_max_us`` and ``latency_sum_us``
    run over every sent frame (``sent`` of them); :meth:`latency_stats` reports them."""

    def __init__(self, link, message: str = "odometry", frame: int = px4.MAV_FRAME_LOCAL_NED, log_writer=None,
                 monotonic_us=monotonic_us, time_ns=time.time_ns, latency_window: int = LATENCY_WINDOW):
        if latency_window < 1:
            raise ValueError(f"latency_window must be at least 1 frame, got {latency_window}")
        if message not in ("vision", "odometry"):
            raise ValueError(f"vision message must be 'vision' or 'odometry', got {message!r}")
        self.link, self.kind, self.frame = link, message, frame
        self.log = log_writer
        self._prev: MocapFrame | None = None
        self.sent = 0
        self.latencies_us: collections.deque[int] = collections.deque(maxlen=int(latency_window))
        self.latency_max_us: int | None = None
        self.latency_sum_us = 0
        self._lock = threading.Lock()
        self._monotonic_us, self._time_ns = monotonic_us, time_ns

    def send(self, f: MocapFrame) -> None:
        from flightsamp.bridge.link import mavlink

        # plain floats: this runs at the mocap rate, in a thread that shares the interpreter with the streaming loop
        e, n, u = (float(c) for c in f.pos)
        qf = [float(c) for c in f.quat]
        if not all(math.isfinite(c) for c in (e, n, u, *qf)):
            return
        try:
            q = frames.quat_frame_swap(*qf)
        except ValueError:
            return
        p = (n, e, -u)                                       # ENU → NED
        if self.kind == "vision":
            roll, pitch, yaw = _euler_zyx(q)
            msg = mavlink.MAVLink_vision_position_estimate_message(f.t_us, p[0], p[1], p[2], roll, pitch, yaw)
        else:
            nan = float("nan")
            v = (nan, nan, nan)
            if self._prev is not None and f.t_us > self._prev.t_us:
                dt = (f.t_us - self._prev.t_us) * 1e-6
                pe, pn, pu = (float(c) for c in self._prev.pos)
                v = ((n - pn) / dt, (e - pe) / dt, -(u - pu) / dt)
            nan21 = [nan] * 21
            # child_frame_id = the pose's frame: the velocity is a world-frame finite difference (PX4 reads
            # child_frame_id BODY_FRD (12) as body-frame velocity, LOCAL_NED/LOCAL_FRD as world-frame)
            msg = mavlink.MAVLink_odometry_message(f.t_us, self.frame, self.frame, p[0], p[1], p[2], list(q),
                                                   v[0], v[1], v[2], nan, nan, nan,
                                                   nan21, nan21, 0, px4.MAV_ESTIMATOR_TYPE_VISION, 100)
        self.link.send(msg)
        done = self._monotonic_us()
        with self._lock:
            self.sent += 1
            lat = done - f.t_us
            self.latencies_us.append(lat)
            self.latency_sum_us += lat
            self.latency_max_us = lat if self.latency_max_us is None else max(self.latency_max_us, lat)
        self._prev = f
        if self.log is not None:
            self.log.write("/vision", {"pos": f.pos.tolist(), "quat": f.quat.tolist(), "message": self.kind}, self._time_ns())


    def latency_stats(self) -> LatencyStats:
        """The forwarding latency so far (see the class docstring)."""
        with self._lock:
            window = np.asarray(self.latencies_us, dtype=float)
            n, total, mx = self.sent, self.latency_sum_us, self.latency_max_us
        if n == 0:
            return LatencyStats(0, 0, math.nan, math.nan, math.nan, math.nan)
        return LatencyStats(n, len(window), total / n, float(mx), float(np.percentile(window, 50)),
                            float(np.percentile(window, 99)))


@dataclass(frozen=True)
class LatencyStats:
    """Mocap-to-vision forwarding latency (µs): ``count`` sent frames; ``mean_us`` and ``max_us`` over all of them;
    ``p50_us`` and ``p99_us`` over the last ``window`` of them (all of them when ``count`` ≤ the forwarder's
    ``latency_window``); NaN before the first frame."""

    count: int
    window: int
    mean_us: float
    max_us: float
    p50_us: float
    p99_us: float


def _euler_zyx(q) -> tuple[float, float, float]:
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(min(1.0, max(-1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


if __name__ == "__main__":   # the worker of MotionCaptureSource
    import sys

    _worker_main(sys.argv[1], sys.argv[2])
