"""ULog files built in the test from the documented file format (PX4 ``docs/en/dev_log/ulog_file_format.md``): a 16-byte
header (magic ``ULog`` 0x01 0x12 0x35, version, start timestamp µs), then messages ``uint16 size, uint8 type, payload``:
``B`` flag bits, ``F`` formats, ``I`` info, ``P`` parameters, ``A`` add_logged (subscription), ``D`` data, ``L`` logged
text. Written independently of pyulog, which reads them in the tests.
"""

from __future__ import annotations

import struct

import numpy as np

_TYPES = {"uint64_t": "Q", "int64_t": "q", "uint32_t": "I", "int32_t": "i", "uint16_t": "H", "int16_t": "h", "uint8_t": "B",
          "int8_t": "b", "float": "f", "double": "d", "bool": "?", "char": "c"}


def _msg(kind: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), kind[0]) + payload


def _field_count(ftype: str) -> tuple[str, int]:
    if "[" in ftype:
        base, n = ftype[:-1].split("[")
        return base, int(n)
    return ftype, 1


def write_ulog(path, topics: dict, *, messages=(), params: dict | None = None, info: dict | None = None, start_us: int = 0) -> None:
    """Write a ULog file.

    ``topics``: {name: (fields, rows)} with ``fields`` a list of (C type, field name) after the implicit leading
    ``uint64_t timestamp``, e.g. ``[("float[3]", "position"), ("uint8_t", "nav_state")]``, and ``rows`` a list of
    ``(timestamp_us, {field name: value or sequence})`` (a missing field is 0). ``messages``: (timestamp µs, level
    char '0'..'7', text) logged strings. ``params``: {name: int or float}. Data messages are written in time order.
    """
    out = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", start_us))
    out += _msg(b"B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0))   # flag bits: nothing incompatible
    for name, (fields, _) in topics.items():
        fmt = f"{name}:uint64_t timestamp;" + "".join(f"{t} {n};" for t, n in fields)
        out += _msg(b"F", fmt.encode())
    for key, value in {"sys_name": "PX4", "ver_hw": "TEST_ULOG", **(info or {})}.items():
        k = f"char[{len(value)}] {key}".encode()
        out += _msg(b"I", bytes([len(k)]) + k + value.encode())
    for key, value in (params or {}).items():
        k = (f"int32_t {key}" if isinstance(value, int) else f"float {key}").encode()
        out += _msg(b"P", bytes([len(k)]) + k + (struct.pack("<i", value) if isinstance(value, int) else struct.pack("<f", value)))
    data = []
    for msg_id, (name, (fields, rows)) in enumerate(topics.items()):
        out += _msg(b"A", struct.pack("<BH", 0, msg_id) + name.encode())
        for t_us, values in rows:
            body = struct.pack("<Q", int(t_us))
            for ftype, fname in fields:
                base, n = _field_count(ftype)
                v = values.get(fname, [0] * n if n > 1 else 0)
                vals = list(np.ravel(v)) if n > 1 else [v]
                assert len(vals) == n, (name, fname, vals)
                body += struct.pack("<" + _TYPES[base] * n, *[(float(x) if base in ("float", "double") else x) for x in vals])
            data.append((int(t_us), 1, _msg(b"D", struct.pack("<H", msg_id) + body)))
    for t_us, level, text in messages:
        data.append((int(t_us), 0, _msg(b"L", level.encode() + struct.pack("<Q", int(t_us)) + text.encode())))
    for _, _, m in sorted(data, key=lambda x: (x[0], x[1])):
        out += m
    with open(path, "wb") as f:
        f.write(bytes(out))


# the PX4 v1.15 fields the importer reads (a subset of each uORB message, in PX4's names)
LOCAL_POSITION = [("float", "x"), ("float", "y"), ("float", "z"), ("float", "vx"), ("float", "vy"), ("float", "vz")]
ATTITUDE = [("float[4]", "q")]
ANGULAR_VELOCITY = [("float[3]", "xyz")]
TRAJECTORY_SETPOINT = [("float[3]", "position"), ("float[3]", "velocity"), ("float[3]", "acceleration"), ("float", "yaw"),
                       ("float", "yawspeed")]
ODOMETRY = [("uint8_t", "pose_frame"), ("float[3]", "position"), ("float[4]", "q"), ("uint8_t", "velocity_frame"),
            ("float[3]", "velocity"), ("float[3]", "angular_velocity")]
STATUS = [("uint8_t", "arming_state"), ("uint8_t", "nav_state")]
MOTORS = [("float[12]", "control")]
