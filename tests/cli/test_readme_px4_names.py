"""Every PX4 name in README.md and docs/*.md exists: a PX4 parameter (tools/docs/px4_names.py, with its source, or
the SIL vehicle's table), a MAVLink command or enum entry, or a MAVLink message (pymavlink's common dialect)."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools" / "docs"))
from flightsamp.sim.sitl.params import PX4_PARAMS  # noqa: E402
from px4_names import DOCUMENTED_PX4_PARAMS  # noqa: E402

#: Prefixes of PX4 parameter groups (and of MAVLink's MAV_* enums): a token starting with one is a PX4/MAVLink name.
PREFIXES = ("COM", "EKF2", "MPC", "MC", "MAV", "NAV", "SYS", "CBRK", "GF", "RC", "SER", "SDLOG", "BAT", "SENS", "IMU",
            "CA", "LNDMC", "MIS", "RTL", "UXRCE", "ATT", "LPE")
TOKEN = re.compile(r"\b(?:" + "|".join(PREFIXES) + r")_[A-Za-z0-9_]*[A-Za-z0-9]\b")


def _docs() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def classify(name: str) -> str | None:
    """What ``name`` is in PX4/MAVLink ('parameter', 'command', 'enum', 'message'), None if nothing."""
    enum_names = {e.name for en in mavlink.enums.values() for e in en.values()}
    if name in DOCUMENTED_PX4_PARAMS or name in PX4_PARAMS:
        return "parameter"
    if name in mavlink.enums["MAV_CMD"] or "MAV_CMD_" + name in enum_names:
        return "command"
    if name in enum_names:
        return "enum"
    if name in {c.msgname for c in mavlink.mavlink_map.values()}:
        return "message"
    return None


def test_every_px4_name_in_the_docs_exists():
    unknown = []
    for path in _docs():
        for n, line in enumerate(path.read_text().splitlines(), 1):
            for name in TOKEN.findall(line):
                if classify(name) is None:
                    unknown.append(f"{path.relative_to(ROOT)}:{n}: {name}")
    assert not unknown, "names PX4/MAVLink do not have (add a real one, with its source, to tools/docs/px4_names.py):\n" + "\n".join(unknown)


def test_the_classifier_refuses_what_px4_lacks():
    assert classify("MAV_CMD_SETUP_SIGNING") is None     # SETUP_SIGNING is a message, not a command
    assert classify("MAV_x_SIGN") is None
    assert classify("SETUP_SIGNING") is None or "SETUP_SIGNING" in {c.msgname for c in mavlink.mavlink_map.values()}
    assert classify("MAV_SIGN_CFG") == "parameter" and classify("SYS_STATUS") == "message"
    assert classify("MAV_FRAME_LOCAL_NED") == "enum" and classify("NAV_LAND") == "command"


def test_com_rcl_except_offboard_is_bit_2_value_4():
    for path in _docs():
        for line in path.read_text().splitlines():
            if "COM_RCL_EXCEPT" in line:
                assert re.search(r"bit 2\b.*value 4|value 4.*bit 2\b", line), f"{path.name}: {line.strip()}"
