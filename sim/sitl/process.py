"""The SIL vehicle as a child process (``python -m flightsamp.sim.sitl``): no GIL shared with the bridge, like PX4 SITL."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time


class SitlProcess:
    """Start ``python -m flightsamp.sim.sitl`` on a free UDP port and read the port it bound; ``stop()`` ends it.

    ``args``: extra ``flightsamp sitl`` arguments (``--speed``, ``--start``, ``--mocap-to``, ``--plan``…).
    """

    def __init__(self, *args: str, timeout_s: float = 30.0):
        cmd = [sys.executable, "-u", "-m", "flightsamp.sim.sitl", "--port", "0", "--remote", "", *args]
        env = dict(os.environ)
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        deadline = time.monotonic() + timeout_s
        self.port = None
        lines = []
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                if self.proc.poll() is not None:
                    break
                continue
            lines.append(line)
            m = re.search(r"on UDP (\d+)", line)
            if m:
                self.port = int(m.group(1))
                break
        if self.port is None:
            self.stop()
            raise RuntimeError("the SIL vehicle did not start: " + "".join(lines)[-2000:])

    def stop(self, timeout_s: float = 5.0) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout_s)
        if self.proc.stdout:
            self.proc.stdout.close()

    def __enter__(self) -> SitlProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
