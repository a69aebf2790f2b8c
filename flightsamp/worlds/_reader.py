"""Typed, path-aware reading of a parsed TOML document, raising :class:`MissionError` on bad input.

Each :class:`Table` remembers its dotted path (``world.obstacles[2]``) and the keys it has read, so
:meth:`Table.done` can reject unknown keys, and every problem is reported as *file: key: problem*.

Every number read is finite and at most :data:`MAX_MAGNITUDE` in absolute value, every length (unit ``m``) at most
:data:`MAX_COORD_M`, every integer a signed 64-bit one; an integer too large for a float is refused, not an
OverflowError.
"""

from __future__ import annotations

import math
import re

import numpy as np

#: Bound on every length of a mission (positions, bounds, sizes, radii), m: the MAVLink local position setpoints are
#: float32, whose resolution at 10 km is 1 mm, and no arena of ours is larger.
MAX_COORD_M = 1e4
#: Bound on every other number of a mission (SI units): far above any physical parameter, limit or gain of a quadrotor
#: or a ground robot (u_max of a 3000 rad/s motor is 9e6 (rad/s)²), low enough that squares and products stay finite.
MAX_MAGNITUDE = 1e9
#: Integers (version, seed, planner options) are signed 64-bit.
INT_MIN, INT_MAX = -(2**63), 2**63 - 1

#: Unit suffixes recognised when an unknown key looks like a known key in another unit.
_UNIT_SUFFIX = re.compile(r"_(m|cm|mm|km|rad|deg|s|ms|kg|g|m_s|m_s2|rad_s|deg_s|hz|percent|pct)$")


class MissionError(ValueError):
    """A mission file is malformed: which file, which key, what is wrong.

    ``str(err)`` is the one-line message ``"FILE: KEY: PROBLEM"``.
    """

    def __init__(self, file: str, key: str, problem: str):
        self.file = str(file)
        self.key = key
        self.problem = " ".join(str(problem).split())
        super().__init__(f"{self.file}: {self.key}: {self.problem}")


def _stem(key: str) -> str:
    return _UNIT_SUFFIX.sub("", key)


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _describe(v) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, str):
        return f"the string {v[:40]!r}"
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return f"an array of {len(v)}"
    if isinstance(v, int) and abs(v) >= 10**15:
        return f"a {len(str(abs(v)))}-digit integer"
    return f"{type(v).__name__} {v!r}"[:60]


def as_float(v) -> float | None:
    """``float(v)`` of a TOML number, None when it does not fit a float (an integer of more than 308 digits)."""
    try:
        return float(v)
    except OverflowError:
        return None


class Table:
    """A TOML table being read. ``file`` is for messages, ``path`` the dotted key of this table."""

    def __init__(self, data, path: str, file: str):
        if not isinstance(data, dict):
            raise MissionError(file, path or "(top level)", f"expected a table, got {_describe(data)}")
        self.data = data
        self.path = path
        self.file = file
        self._known: set[str] = set()

    # -------------------------------------------------------------------- helpers
    def key(self, k: str) -> str:
        return f"{self.path}.{k}" if self.path else k

    def error(self, k: str, problem: str) -> MissionError:
        return MissionError(self.file, self.key(k), problem)

    def has(self, k: str) -> bool:
        self._known.add(k)
        return k in self.data

    def _get(self, k: str, required: bool):
        self._known.add(k)
        if k not in self.data:
            if required:
                for other in self.data:
                    if other != k and _stem(other) == _stem(k):
                        raise self.error(other, f"wrong unit or spelling: this key is {k!r} (SI units in the key name)")
                raise self.error(k, "missing required key")
            return None
        return self.data[k]

    # -------------------------------------------------------------------- scalars
    def number(self, k, *, required=True, default=None, unit="", positive=False, nonneg=False, lo=None, hi=None):
        v = self._get(k, required and default is None)
        if v is None:
            return default
        if not _is_number(v):
            raise self.error(k, f"expected a number{' in ' + unit if unit else ''}, got {_describe(v)}")
        return self._check_number(k, self._float(k, v), unit, positive, nonneg, lo, hi)

    def _float(self, k, v) -> float:
        x = as_float(v)
        if x is None:
            raise self.error(k, f"number out of range ({_describe(v)})")
        return x

    def _check_number(self, k, v, unit, positive, nonneg, lo, hi):
        u = f" {unit}" if unit else ""
        if not math.isfinite(v):
            raise self.error(k, f"must be finite, got {v}")
        bound = MAX_COORD_M if unit == "m" else MAX_MAGNITUDE
        if abs(v) > bound:
            raise self.error(k, f"must be within ±{bound:g}{u}, got {v:g}")
        if positive and v <= 0:
            raise self.error(k, f"must be > 0{u}, got {v:g}")
        if nonneg and v < 0:
            raise self.error(k, f"must be >= 0{u}, got {v:g}")
        if lo is not None and v < lo:
            raise self.error(k, f"must be >= {lo:g}{u}, got {v:g}")
        if hi is not None and v > hi:
            raise self.error(k, f"must be <= {hi:g}{u}, got {v:g}")
        return v

    def integer(self, k, *, required=True, default=None, nonneg=False):
        v = self._get(k, required and default is None)
        if v is None:
            return default
        if not isinstance(v, int) or isinstance(v, bool):
            raise self.error(k, f"expected an integer, got {_describe(v)}")
        if not INT_MIN <= v <= INT_MAX:
            raise self.error(k, f"must be a 64-bit integer, got {_describe(v)}")
        if nonneg and v < 0:
            raise self.error(k, f"must be >= 0, got {v}")
        return int(v)

    def string(self, k, *, required=True, default=None, choices=None):
        v = self._get(k, required and default is None)
        if v is None:
            return default
        if not isinstance(v, str):
            raise self.error(k, f"expected a string, got {_describe(v)}")
        if choices is not None and v not in choices:
            raise self.error(k, f"must be one of {', '.join(repr(c) for c in choices)}, got {v!r}")
        return v

    def boolean(self, k, *, default=None):
        v = self._get(k, default is None)
        if v is None:
            return default
        if not isinstance(v, bool):
            raise self.error(k, f"expected true or false, got {_describe(v)}")
        return v

    # -------------------------------------------------------------------- arrays
    def vector(self, k, n, *, required=True, default=None, unit="", positive=False, nonneg=False, broadcast=False):
        """A list of ``n`` numbers (``n`` an int or a tuple of allowed lengths), as a float ndarray."""
        v = self._get(k, required and default is None)
        if v is None:
            return None if default is None else np.array(default, dtype=float)
        lengths = (n,) if isinstance(n, int) else tuple(n)
        if broadcast and _is_number(v):
            v = [v] * lengths[0]
        if not isinstance(v, list):
            want = " or ".join(str(x) for x in lengths)
            raise self.error(k, f"expected an array of {want} numbers{' in ' + unit if unit else ''}, got {_describe(v)}")
        if len(v) not in lengths:
            want = " or ".join(str(x) for x in lengths)
            raise self.error(k, f"expected {want} numbers, got {len(v)}")
        out = []
        for i, x in enumerate(v):
            if not _is_number(x):
                raise self.error(f"{k}[{i}]", f"expected a number{' in ' + unit if unit else ''}, got {_describe(x)}")
            out.append(self._check_number(f"{k}[{i}]", self._float(f"{k}[{i}]", x), unit, positive, nonneg, None, None))
        return np.array(out, dtype=float)

    def strings(self, k, *, required=True, default=None):
        v = self._get(k, required and default is None)
        if v is None:
            return default
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise self.error(k, f"expected an array of strings, got {_describe(v)}")
        return list(v)

    # -------------------------------------------------------------------- nesting
    def table(self, k, *, required=True) -> Table | None:
        v = self._get(k, required)
        if v is None:
            return None
        if not isinstance(v, dict):
            raise self.error(k, f"expected a table, got {_describe(v)}")
        return Table(v, self.key(k), self.file)

    def tables(self, k, *, required=False) -> list[Table]:
        v = self._get(k, required)
        if v is None:
            return []
        if not isinstance(v, list):
            raise self.error(k, f"expected an array of tables ([[{self.key(k)}]]), got {_describe(v)}")
        out = []
        for i, item in enumerate(v):
            if not isinstance(item, dict):
                raise self.error(f"{k}[{i}]", f"expected a table, got {_describe(item)}")
            out.append(Table(item, f"{self.key(k)}[{i}]", self.file))
        return out

    def raw(self, k):
        """The raw value of ``k`` (marked as known), or None."""
        self._known.add(k)
        return self.data.get(k)

    def done(self) -> None:
        """Reject keys that were never read."""
        for k in self.data:
            if k in self._known:
                continue
            near = [kk for kk in sorted(self._known) if _stem(kk) == _stem(k) and kk != k]
            if near:
                raise self.error(k, f"wrong unit or spelling: this key is {near[0]!r} (SI units in the key name)")
            known = ", ".join(sorted(self._known)) or "none"
            raise self.error(k, f"unknown key (known here: {known})")
