"""Tracing the readable model into straight-line forward-mode code.

The model kernels (:mod:`flightsamp.dynamics`, :mod:`flightsamp.control`) are written over plain
scalars and a math namespace. Called with :class:`Var` objects and :data:`TRACE_MATH` they record a tape
of scalar operations. :func:`emit` turns the tape into Python source lines that compute each value and,
for every value that depends on the uncertain parameters (directly, or through the state whose tangents
are the sensitivity Π), its ``n_tan`` tangents: value + tangents per scalar, the forward mode of
differentiation, so the generated code evaluates the exact derivative of the same arithmetic.

Each node also knows whether it depends on time-varying inputs (state, desired state). Nodes that do
not (functions of p, p_n and the gains only, such as the inverse CoM inertia) are emitted separately so
the drivers hoist them out of the time loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

_Number = (int, float)


@dataclass
class Node:
    op: str
    args: tuple
    varying: bool
    has_tan: bool
    source: str = ""  # for inputs: value expression
    tan_source: tuple = ()  # for inputs with tangents: tangent expressions


@dataclass
class Tape:
    """The recorded operations; identical operations on identical operands are recorded once
    (hash-consing), so a rotation matrix used by both the controller and the plant costs one."""

    nodes: list[Node] = field(default_factory=list)
    _index: dict = field(default_factory=dict)

    def add(self, node: Node) -> Var:
        key = None if node.op == "in" else (node.op, node.args)
        if key is not None and key in self._index:
            return Var(self, self._index[key])
        self.nodes.append(node)
        if key is not None:
            self._index[key] = len(self.nodes) - 1
        return Var(self, len(self.nodes) - 1)

    def input(self, source: str, varying: bool, tan_source: tuple = ()) -> Var:
        """A leaf read from ``source``; ``tan_source`` gives its tangent expressions (empty: no tangent)."""
        return self.add(Node("in", (), varying, bool(tan_source), source, tuple(tan_source)))


class Var:
    """A traced scalar."""

    __slots__ = ("tape", "i")

    def __init__(self, tape: Tape, i: int):
        self.tape = tape
        self.i = i

    @property
    def node(self) -> Node:
        return self.tape.nodes[self.i]

    def _bin(self, op: str, a, b) -> Var | float:
        na = a.node if isinstance(a, Var) else None
        nb = b.node if isinstance(b, Var) else None
        varying = (na is not None and na.varying) or (nb is not None and nb.varying)
        has_tan = (na is not None and na.has_tan) or (nb is not None and nb.has_tan)
        ka = a.i if isinstance(a, Var) else float(a)
        kb = b.i if isinstance(b, Var) else float(b)
        return self.tape.add(Node(op, (ka, kb), varying, has_tan))

    # Constant folding keeps the tape free of the zeros of the model (allocation, planar heading, …).
    def __add__(self, o):
        if isinstance(o, _Number) and o == 0:
            return self
        return self._bin("add", self, o)

    def __radd__(self, o):
        if isinstance(o, _Number) and o == 0:
            return self
        return self._bin("add", o, self)

    def __sub__(self, o):
        if isinstance(o, _Number) and o == 0:
            return self
        return self._bin("sub", self, o)

    def __rsub__(self, o):
        if isinstance(o, _Number) and o == 0:
            return -self
        return self._bin("sub", o, self)

    def __mul__(self, o):
        if isinstance(o, _Number):
            if o == 0:
                return 0.0
            if o == 1:
                return self
        return self._bin("mul", self, o)

    def __rmul__(self, o):
        return self.__mul__(o)

    def __truediv__(self, o):
        if isinstance(o, _Number) and o == 1:
            return self
        return self._bin("div", self, o)

    def __rtruediv__(self, o):
        if isinstance(o, _Number) and o == 0:
            return 0.0
        return self._bin("div", o, self)

    def __neg__(self):
        n = self.node
        return self.tape.add(Node("neg", (self.i,), n.varying, n.has_tan))

    def __pos__(self):
        return self


def _unary(op: str, fallback):
    def f(x):
        if isinstance(x, Var):
            n = x.node
            return x.tape.add(Node(op, (x.i,), n.varying, n.has_tan))
        return fallback(x)

    return f


class _TraceMath:
    """The math namespace of the tracer: ``sqrt``, ``sin``, ``cos`` over :class:`Var` or floats."""

    sqrt = staticmethod(_unary("sqrt", math.sqrt))
    sin = staticmethod(_unary("sin", math.sin))
    cos = staticmethod(_unary("cos", math.cos))


TRACE_MATH = _TraceMath()


@dataclass
class Emitted:
    """Source lines of a traced function.

    ``static``: lines computing the loop-invariant nodes; ``body``: lines computing the rest and
    assigning the outputs.
    """

    static: list[str]
    body: list[str]


def reachable(tape: Tape, outputs) -> list[bool]:
    """Which nodes of ``tape`` the ``outputs`` (Vars or floats) depend on (dead code is not emitted)."""
    need = [False] * len(tape.nodes)
    stack = [v.i for v in outputs if isinstance(v, Var)]
    while stack:
        i = stack.pop()
        if need[i]:
            continue
        need[i] = True
        stack.extend(a for a in tape.nodes[i].args if isinstance(a, int))
    return need


def _val(a) -> str:
    return f"v{a}" if isinstance(a, int) else repr(float(a))


def _tan(nodes: list, a, j: int) -> str | None:
    """Name of the j-th tangent of argument ``a`` (a node index or a float), or None when it has none."""
    if isinstance(a, int) and nodes[a].has_tan:
        return f"d{a}_{j}"
    return None


def _emit_add_sub(nodes: list, i: int, n, n_tan: int, out: list[str]) -> None:
    """Value and tangents of ``a ± b``."""
    args = n.args
    sign = "+" if n.op == "add" else "-"
    out.append(f"v{i} = {_val(args[0])} {sign} {_val(args[1])}")
    if n.has_tan:
        for j in range(n_tan):
            ta, tb = _tan(nodes, args[0], j), _tan(nodes, args[1], j)
            if ta and tb:
                out.append(f"d{i}_{j} = {ta} {sign} {tb}")
            elif ta:
                out.append(f"d{i}_{j} = {ta}")
            else:
                out.append(f"d{i}_{j} = {'-' if sign == '-' else ''}{tb}")


def _emit_square(nodes: list, i: int, n, n_tan: int, out: list[str]) -> None:
    """Value and tangents of ``a * a``: d(a²) = 2a da."""
    a = n.args[0]
    out.append(f"v{i} = {_val(a)} * {_val(a)}")
    if n.has_tan:
        out.append(f"t{i} = 2.0 * {_val(a)}")
        for j in range(n_tan):
            out.append(f"d{i}_{j} = t{i} * {_tan(nodes, a, j)}")


def _emit_mul(nodes: list, i: int, n, n_tan: int, out: list[str]) -> None:
    """Value and tangents of ``a * b`` (product rule)."""
    args = n.args
    out.append(f"v{i} = {_val(args[0])} * {_val(args[1])}")
    if n.has_tan:
        for j in range(n_tan):
            ta, tb = _tan(nodes, args[0], j), _tan(nodes, args[1], j)
            terms = []
            if ta:
                terms.append(f"{ta} * {_val(args[1])}")
            if tb:
                terms.append(f"{_val(args[0])} * {tb}")
            out.append(f"d{i}_{j} = {' + '.join(terms)}")


def _emit_div(nodes: list, i: int, n, n_tan: int, out: list[str]) -> None:
    """Value and tangents of ``a / b``: d(a/b) = (da − (a/b) db) / b, with 1/b computed once."""
    args = n.args
    v = f"v{i}"
    out.append(f"{v} = {_val(args[0])} / {_val(args[1])}")
    if n.has_tan:
        tb_any = isinstance(args[1], int) and nodes[args[1]].has_tan
        r = f"r{i}"
        out.append(f"{r} = 1.0 / {_val(args[1])}")
        for j in range(n_tan):
            ta, tb = _tan(nodes, args[0], j), _tan(nodes, args[1], j)
            if ta and tb_any:
                out.append(f"d{i}_{j} = ({ta} - {v} * {tb}) * {r}")
            elif ta:
                out.append(f"d{i}_{j} = {ta} * {r}")
            else:
                out.append(f"d{i}_{j} = -{v} * {tb} * {r}")


def _emit_neg(nodes: list, i: int, n, n_tan: int, out: list[str]) -> None:
    """Value and tangents of ``-a``."""
    out.append(f"v{i} = -{_val(n.args[0])}")
    if n.has_tan:
        for j in range(n_tan):
            out.append(f"d{i}_{j} = -{_tan(nodes, n.args[0], j)}")


def _emit_math(nodes: list, i: int, n, n_tan: int, out: list[str]) -> None:
    """Value and tangents of ``sqrt``, ``sin`` or ``cos`` of a: the derivative g(a) once, then g · da."""
    a = _val(n.args[0])
    v = f"v{i}"
    out.append(f"{v} = math.{n.op}({a})")
    if n.has_tan:
        g = f"g{i}"
        if n.op == "sqrt":
            out.append(f"{g} = 0.5 / {v}")
        elif n.op == "sin":
            out.append(f"{g} = math.cos({a})")
        else:
            out.append(f"{g} = -math.sin({a})")
        for j in range(n_tan):
            out.append(f"d{i}_{j} = {g} * {_tan(nodes, n.args[0], j)}")


def _emit_node(nodes: list, i: int, n, n_tan: int, out: list[str]) -> None:
    """Append the lines computing node ``i`` (value ``v{i}``, tangents ``d{i}_{j}``) to ``out``."""
    if n.op == "in":
        out.append(f"v{i} = {n.source}")
        for j, ts in enumerate(n.tan_source):
            out.append(f"d{i}_{j} = {ts}")
    elif n.op in ("add", "sub"):
        _emit_add_sub(nodes, i, n, n_tan, out)
    elif n.op == "mul" and n.args[0] == n.args[1] and isinstance(n.args[0], int):
        _emit_square(nodes, i, n, n_tan, out)
    elif n.op == "mul":
        _emit_mul(nodes, i, n, n_tan, out)
    elif n.op == "div":
        _emit_div(nodes, i, n, n_tan, out)
    elif n.op == "neg":
        _emit_neg(nodes, i, n, n_tan, out)
    elif n.op in ("sqrt", "sin", "cos"):
        _emit_math(nodes, i, n, n_tan, out)
    else:  # pragma: no cover - the tracer creates no other op
        raise AssertionError(f"unknown op {n.op}")


def _assign(target: str, expr: str) -> str:
    """``target = expr``, or the template ``target`` with ``{}`` filled (e.g. a fused update "s[3] = s[3] + dt * {}")."""
    return target.format(expr) if "{}" in target else f"{target} = {expr}"


def _emit_outputs(nodes: list, outputs: list[tuple[str, object, tuple[str, ...]]], body: list[str]) -> None:
    """Append the assignments of the output values and tangents (0.0 for a constant or a tangent-free node)."""
    for target, var, tan_targets in outputs:
        if isinstance(var, Var):
            body.append(_assign(target, f"v{var.i}"))
            for j, tt in enumerate(tan_targets):
                body.append(_assign(tt, _tan(nodes, var.i, j) or "0.0"))
        else:
            body.append(_assign(target, repr(float(var))))
            for tt in tan_targets:
                body.append(_assign(tt, "0.0"))


def emit(tape: Tape, outputs: list[tuple[str, object, tuple[str, ...]]], n_tan: int) -> Emitted:
    """Generate forward-mode source for ``outputs``.

    Parameters
    ----------
    tape : the recorded tape.
    outputs : list of (value target, Var or float, tangent targets (n_tan strings, or empty to skip)).
        A target is a variable or element (``"sdot[3]"``) or a template with ``{}`` for the value.
    n_tan : number of tangent directions.

    Returns
    -------
    Emitted with static (loop-invariant) and body lines.
    """
    nodes = tape.nodes
    need = reachable(tape, [o[1] for o in outputs])
    static: list[str] = []
    body: list[str] = []
    for i, n in enumerate(nodes):
        if need[i]:
            _emit_node(nodes, i, n, n_tan, body if n.varying else static)
    _emit_outputs(nodes, outputs, body)
    return Emitted(static, body)
