"""Generation, compilation and caching of closed-loop sensitivity kernels.

For a closed-loop model (plant + controller, written once in readable form) and a choice of uncertain
parameters, :func:`build_kernels` traces one evaluation of the closed-loop right-hand side

    (ṡ, u) = F(s, q_d, p, p_n, k_c),   s = [q, ξ]

into forward-mode straight-line code (:mod:`flightsamp.sensitivity.autodiff`) whose tangents are
[Π; Π_ξ] for the state and Θ for the input (eq. 3.4 / 3.25), and wraps it in numba drivers:

- ``euler``: one explicit Euler step per desired sample (the thesis's scheme, §4.1.5); the tangent
  recursion is the exact derivative of the Euler map. A unit block of the state (the quaternion) is
  renormalised after every step, with its derivative, so the reported states stay valid.
- ``rk2``, ``rk3``, ``rk4``: explicit Runge–Kutta (tableaus in :data:`TABLEAUS`, written into the code
  as literals) with ``n_sub`` sub-steps per sample, the desired state linearly interpolated between
  samples and the feedback evaluated at every stage (the continuous-time closed loop).
- ``*_batch``: the same over B trajectories in parallel (``numba.prange``). Numba compiles a driver
  the first time it is called, so unused schemes cost nothing.

Every driver records, per sample, the tube radius of each state and input component from the weights ``w`` and
the flag ``box``: the ellipsoid's r_i = √(Σ_j X_ij² w_j) with w = δp² (eq. 3.8) when ``box`` is 0, the box's
r_i = Σ_j |X_ij| w_j with w = δp otherwise (:mod:`flightsamp.sensitivity.tubes`); X is Π, Π_ξ or Θ.

Generated sources go to a cache folder (``$FLIGHTSAMP_CACHE_DIR``, default
``~/.cache/flightsamp/kernels``) under a content hash (:mod:`flightsamp.sensitivity.codegen`), so numba's own cache (``cache=True``) makes every
later process start in milliseconds. Nobody edits the generated files: change the model instead.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType, SimpleNamespace

import numpy as np

from flightsamp.sensitivity import ckernels
from flightsamp.sensitivity.autodiff import TRACE_MATH, Tape, emit
from flightsamp.sensitivity.codegen import (
    COMPILE_ESTIMATE_S,
    ModuleCache,
    announce_compile,
    cache_dir,
    digest,
    import_path,
    load_generated,
    numba_cached,
    read_sources,
)

log = logging.getLogger(__name__)

GENERATOR_VERSION = "1"
#: LLVM fast-math flags: FMA contraction, reassociation, reciprocals, signed zeros. Not "nnan"/"ninf": the
#: kernels must keep NaN and inf semantics, so bad values are detected and never silently propagate.
FASTMATH = {"contract", "reassoc", "arcp", "nsz"}

_DRIVERS = '''
# Tangent arrays are flat, row-major (component i, direction j at i * NP + j): the generated body then
# addresses constant offsets only.


@numba.njit(cache=True, nogil=True, inline="always")
def _invalid(s0, S0):
    # 1 when the initial conditions hold NaN/inf, or the unit block (quaternion) or the DFL speed state
    # (SINGULAR_INDEX) is zero: the caller turns it into a precise error
    acc = 0.0
    for i in range(s0.shape[0]):
        acc += s0[i]
        for j in range(NP):
            acc += S0[i, j]
    if not math.isfinite(acc):
        return 1
    if UNIT_STOP > UNIT_START:
        nrm = 0.0
        for i in range(UNIT_START, UNIT_STOP):
            nrm += s0[i] * s0[i]
        if nrm < 1e-18:
            return 1
    if SINGULAR_INDEX >= 0 and abs(s0[SINGULAR_INDEX]) < 1e-9:
        return 1
    return 0


@numba.njit(cache=True, nogil=True, inline="always")
def _pad(S0, S):
    for i in range(S0.shape[0]):
        for j in range(NP):
            S[i * NP + j] = S0[i, j]


@numba.njit(cache=True, nogil=True, inline="always")
def _record_rows(k, n_rows, x, X, w, box, out, r_out, X_out, store):
    # values, tube radii and, when asked, the sensitivities. The ellipsoid (box == 0, w = dp^2):
    # r_i = sqrt(sum_j X_ij^2 dp_j^2) (eq. 3.8); the box (box != 0, w = dp): r_i = sum_j |X_ij| dp_j
    for i in range(n_rows):
        out[k, i] = x[i]
        acc = 0.0
        if box:
            for j in range(NP):
                acc += abs(X[i * NP + j]) * w[j]
            r_out[k, i] = acc
        else:
            for j in range(NP):
                acc += X[i * NP + j] * X[i * NP + j] * w[j]
            r_out[k, i] = math.sqrt(acc)
        if store:
            for j in range(NP):
                X_out[k, i, j] = X[i * NP + j]


@numba.njit(cache=True, nogil=True, inline="always")
def _record_state(k, s, S, w, box, q_out, rq_out, S_out, store):
    _record_rows(k, NS, s, S, w, box, q_out, rq_out, S_out, store)


@numba.njit(cache=True, nogil=True, inline="always")
def _record_input(k, u, U, w, box, u_out, ru_out, U_out, store):
    _record_rows(k, NU, u, U, w, box, u_out, ru_out, U_out, store)


@numba.njit(cache=True, nogil=True, inline="always")
def _record(k, s, S, u, U, w, box, q_out, u_out, rq_out, ru_out, S_out, U_out, store):
    _record_state(k, s, S, w, box, q_out, rq_out, S_out, store)
    _record_input(k, u, U, w, box, u_out, ru_out, U_out, store)


@numba.njit(cache=True, nogil=True, inline="always")
def _unpad(S, S_f):
    for i in range(S_f.shape[0]):
        for j in range(NP):
            S_f[i, j] = S[i * NP + j]


@numba.njit(cache=True, nogil=True, inline="always")
def _project(s, S):
    # Renormalise the unit block (the quaternion) after a step, with the exact derivative of the
    # normalisation x -> x/|x|: dx_hat = (dx - x_hat (x_hat . dx)) / |x|. The rotation R(x) of the model
    # is scale-invariant and x' = x (x) w/2 is linear in x, so this changes nothing but the norm.
    if UNIT_STOP > UNIT_START:
        nrm = 0.0
        for i in range(UNIT_START, UNIT_STOP):
            nrm += s[i] * s[i]
        nrm = math.sqrt(nrm)
        for i in range(UNIT_START, UNIT_STOP):
            s[i] /= nrm
        for j in range(NP):
            dot = 0.0
            for i in range(UNIT_START, UNIT_STOP):
                dot += s[i] * S[i * NP + j]
            for i in range(UNIT_START, UNIT_STOP):
                S[i * NP + j] = (S[i * NP + j] - s[i] * dot) / nrm


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def euler(pv, qd, dt, s0, S0, w, box, q_out, u_out, rq_out, ru_out, S_out, U_out, store, s_f, S_f):
    if _invalid(s0, S0):
        return 1
    n = qd.shape[0]
    s = s0.copy()
    S = np.zeros(NS * NP)
    _pad(S0, S)
    u = np.empty(NU)
    U = np.zeros(NU * NP)
    xs = s
    XS = S
{static}
    for k in range(n):
        qi = qd[k]
        _record_state(k, s, S, w, box, q_out, rq_out, S_out, store)
        # the body reads s, S and updates them in place: s += dt * sdot, S += dt * Sdot (fused)
{body_euler}
        _record_input(k, u, U, w, box, u_out, ru_out, U_out, store)
        _project(s, S)
    s_f[:] = s
    _unpad(S, S_f)
    return 0


{rk_drivers}@numba.njit(cache=True, parallel=True, error_model="numpy", fastmath=FASTMATH)
def euler_batch(pv, qd, lengths, dt, s0, S0, w, box, q_out, u_out, rq_out, ru_out, S_out, U_out, store, s_f, S_f):
    for b in numba.prange(qd.shape[0]):
        n = lengths[b]
        euler(pv[b], qd[b, :n], dt, s0[b], S0[b], w, box, q_out[b], u_out[b], rq_out[b], ru_out[b],
              S_out[b], U_out[b], store, s_f[b], S_f[b])


def rhs(pv, s, S0, qi, sdot, Sdot0, u, U0):
    # The closed-loop right-hand side with tangents (sdot, Sdot, u, Theta), for tests and solve_ivp.
    xs = s
    XS = np.zeros(NS * NP)
    _pad(S0, XS)
    Sdot = np.zeros(NS * NP)
    U = np.zeros(NU * NP)
{static_rhs}
{body_rhs}
    _unpad(Sdot, Sdot0)
    _unpad(U, U0)


rhs_jit = numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)(rhs)
'''


@dataclass(frozen=True)
class KernelSpec:
    """What a closed-loop kernel is generated from.

    Attributes
    ----------
    name : str
        Model name, part of the cache key.
    n_state, n_input, n_desired : int
        Sizes of s = [q, ξ], u and q_d.
    param_fields : tuple of str
        Fields of the true-parameter record, in the order of the parameter vector.
    n_gains : int
        Number of controller gains.
    rhs : callable
        ``rhs(s, qd, p, pn, k, M) -> (sdot, u)`` over scalars (the readable model).
    source_files : tuple of str
        Model source files whose text enters the cache key.
    unit_block : (start, stop) or None
        A block of the state kept at unit norm after every step (the quaternion).
    singular_index : int or None
        A state component that must not start at 0 (the DFL speed state ξ_v).
    """

    name: str
    n_state: int
    n_input: int
    n_desired: int
    param_fields: tuple[str, ...]
    n_gains: int
    rhs: Callable
    source_files: tuple[str, ...]
    unit_block: tuple[int, int] | None = None
    singular_index: int | None = None

    @property
    def n_pv(self) -> int:
        """Length of the runtime parameter vector pv = [p (true), p_n, k_c]."""
        return 2 * len(self.param_fields) + self.n_gains


def _lin(base: str, terms: list[tuple[float, str]]) -> str:
    """``base + c1*x1 + …`` with the zero terms left out (coefficients as literals)."""
    return " + ".join([base] + [f"{c!r} * h * {x}" for c, x in terms if c != 0.0])


def _rk_driver(name: str, A, B, C) -> str:
    """Source of an explicit Runge–Kutta driver ``name`` and its batched twin, the tableau (A, B, C)
    written as literals so LLVM folds it; ``{{static}}`` and ``{{body_rk}}`` are filled in later."""
    n_st = len(B)
    lines = []
    for st in range(n_st):
        kw = "if" if st == 0 else "elif"
        lines.append(f"                {kw} st == {st}:")
        xs_terms = [(float(A[st][m]), f"ks[{m}, i]") for m in range(st)]
        XS_terms = [(float(A[st][m]), f"KS[{m}, i]") for m in range(st)]
        lines.append("                    for i in range(NS):")
        lines.append(f"                        xs[i] = {_lin('s[i]', xs_terms)}")
        lines.append("                    for i in range(NS * NP):")
        lines.append(f"                        XS[i] = {_lin('S[i]', XS_terms)}")
        lines.append(f"                    tau = (sub + {float(C[st])!r}) / n_sub")
    prologue = "\n".join(lines)
    upd_s = _lin("s[i]", [(float(B[m]), f"ks[{m}, i]") for m in range(n_st)])
    upd_S = _lin("S[i]", [(float(B[m]), f"KS[{m}, i]") for m in range(n_st)])
    return f'''
@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def {name}(pv, qd, dt, n_sub, s0, S0, w, box, q_out, u_out, rq_out, ru_out, S_out, U_out, store, s_f, S_f):
    if _invalid(s0, S0):
        return 1
    n = qd.shape[0]
    s = s0.copy()
    S = np.zeros(NS * NP)
    _pad(S0, S)
    xs = np.empty(NS)
    XS = np.zeros(NS * NP)
    qi = np.empty(ND)
    ks = np.empty(({n_st}, NS))
    KS = np.zeros(({n_st}, NS * NP))
    sdot = np.empty(NS)
    Sdot = np.zeros(NS * NP)
    u = np.empty(NU)
    U = np.zeros(NU * NP)
    h = dt / n_sub
    tau = 0.0
{{static}}
    for k in range(n):
        kb = k + 1 if k + 1 < n else k
        for sub in range(n_sub):
            for st in range({n_st}):
{prologue}
                for i in range(ND):
                    qi[i] = qd[k, i] + tau * (qd[kb, i] - qd[k, i])
{{body_rk}}
                for i in range(NS):
                    ks[st, i] = sdot[i]
                for i in range(NS * NP):
                    KS[st, i] = Sdot[i]
                if sub == 0 and st == 0:
                    _record(k, s, S, u, U, w, box, q_out, u_out, rq_out, ru_out, S_out, U_out, store)
            for i in range(NS):
                s[i] = {upd_s}
            for i in range(NS * NP):
                S[i] = {upd_S}
            _project(s, S)
    s_f[:] = s
    _unpad(S, S_f)
    return 0


@numba.njit(cache=True, parallel=True, error_model="numpy", fastmath=FASTMATH)
def {name}_batch(pv, qd, lengths, dt, n_sub, s0, S0, w, box, q_out, u_out, rq_out, ru_out, S_out, U_out, store, s_f, S_f):
    for b in numba.prange(qd.shape[0]):
        n = lengths[b]
        {name}(pv[b], qd[b, :n], dt, n_sub, s0[b], S0[b], w, box, q_out[b], u_out[b], rq_out[b], ru_out[b],
            S_out[b], U_out[b], store, s_f[b], S_f[b])

'''


def _indent(lines: list[str], n: int) -> str:
    pad = " " * n
    return "\n".join(pad + line for line in lines) if lines else pad + "pass"


def trace(spec: KernelSpec, uncertain: tuple[str, ...], n_extra: int, options: tuple, state_tangent: Callable[[int], tuple]):
    """Record one evaluation of the model's closed-loop rhs on a :class:`~flightsamp.sensitivity.autodiff.Tape`.

    The inputs are read from ``pv`` (true parameters, nominal parameters, gains; loop-invariant), ``xs``
    (state) and ``qi`` (desired state). ``state_tangent(i)`` gives the tangent source of state i (backend
    specific). Returns (tape, sdot, u, n_tan).
    """
    for name in uncertain:
        if name not in spec.param_fields:
            raise ValueError(f"{spec.name}: unknown uncertain parameter {name!r}; choose from {spec.param_fields}")
    n_tan = len(uncertain) + n_extra
    tape = Tape()
    nf = len(spec.param_fields)

    def seed(j_hot: int) -> tuple[str, ...]:
        return tuple("1.0" if j == j_hot else "0.0" for j in range(n_tan))

    p = SimpleNamespace(
        **{
            f: tape.input(f"pv[{i}]", False, seed(uncertain.index(f)) if f in uncertain else ())
            for i, f in enumerate(spec.param_fields)
        }
    )
    pn = SimpleNamespace(**{f: tape.input(f"pv[{nf + i}]", False) for i, f in enumerate(spec.param_fields)})
    k = [tape.input(f"pv[{2 * nf + i}]", False) for i in range(spec.n_gains)]
    s = [tape.input(f"xs[{i}]", True, state_tangent(i) if n_tan else ()) for i in range(spec.n_state)]
    qd = [tape.input(f"qi[{i}]", True) for i in range(spec.n_desired)]
    sdot, u = spec.rhs(s, qd, p, pn, k, TRACE_MATH, **dict(options))
    if len(sdot) != spec.n_state or len(u) != spec.n_input:
        raise AssertionError(f"{spec.name}: rhs returned {len(sdot)} state derivatives and {len(u)} inputs")
    return tape, sdot, u, n_tan


def generate_source(spec: KernelSpec, uncertain: tuple[str, ...], n_extra: int = 0, options: tuple = ()) -> str:
    """Python (numba) source of the kernels of ``spec`` with tangents w.r.t. the true parameters
    ``uncertain``, followed by ``n_extra`` directions with no parameter seed (initial-state offsets: their
    tangents enter through S₀ only). ``options`` are keyword arguments of the model's rhs, as (name, value)
    pairs."""
    n_tan = len(uncertain) + n_extra
    tape, sdot, u, n_tan = trace(spec, uncertain, n_extra, options, lambda i: tuple(f"XS[{i * n_tan + j}]" for j in range(n_tan)))
    outputs = [(f"sdot[{i}]", v, tuple(f"Sdot[{i * n_tan + j}]" for j in range(n_tan))) for i, v in enumerate(sdot)]
    outputs += [(f"u[{i}]", v, tuple(f"U[{i * n_tan + j}]" for j in range(n_tan))) for i, v in enumerate(u)]
    em = emit(tape, outputs, n_tan)
    fused = [(f"s[{i}] = s[{i}] + dt * {{}}", v, tuple(f"S[{i * n_tan + j}] = S[{i * n_tan + j}] + dt * {{}}" for j in range(n_tan)))
             for i, v in enumerate(sdot)]
    fused += outputs[len(sdot):]
    em_euler = emit(tape, fused, n_tan)
    header = (
        f'"""Generated by flightsamp.sensitivity.kernels (v{GENERATOR_VERSION}) from {spec.name}; '
        f'tangents w.r.t. {list(uncertain)} and {n_extra} initial-state directions; options {dict(options)}. Do not edit."""\n'
        "import math\n\nimport numba\nimport numpy as np\n\n"
        f"NS = {spec.n_state}\nNU = {spec.n_input}\nND = {spec.n_desired}\nNP = {n_tan}\n"

        f"UNCERTAIN = {tuple(uncertain)!r}\n"
        f"UNIT_START, UNIT_STOP = {spec.unit_block or (0, 0)}\n"
        f"SINGULAR_INDEX = {-1 if spec.singular_index is None else spec.singular_index}\n"
        f"FASTMATH = {FASTMATH!r}\n"
        'BACKEND = "numba"\n'
    )
    rk_drivers = "".join(_rk_driver(name, *tab) for name, tab in TABLEAUS.items())
    return header + _DRIVERS.replace("{rk_drivers}", rk_drivers).format(
        static=_indent(em.static, 4),
        body_euler=_indent(em_euler.body, 8),
        body_rk=_indent(em.body, 16),
        static_rhs=_indent(em.static, 4),
        body_rhs=_indent(em.body, 4),
    )


def _tableau(A, B, C):
    return np.array(A, dtype=float), np.array(B, dtype=float), np.array(C, dtype=float)


#: Butcher tableaus (A, B, C) of the explicit Runge–Kutta schemes the ``rk`` kernel runs.
TABLEAUS = {
    "rk2": _tableau([[0, 0], [0.5, 0]], [0, 1], [0, 0.5]),  # explicit midpoint
    "rk3": _tableau([[0, 0, 0], [0.5, 0, 0], [-1, 2, 0]], [1 / 6, 2 / 3, 1 / 6], [0, 0.5, 1]),  # Kutta's third order
    "rk4": _tableau([[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 0]], [1 / 6, 1 / 3, 1 / 3, 1 / 6], [0, 0.5, 0.5, 1]),
}


def backend() -> str:
    """``"c"`` (SIMD tangents, needs a C compiler) or ``"numba"``; ``$FLIGHTSAMP_KERNEL_BACKEND`` overrides."""
    choice = os.environ.get("FLIGHTSAMP_KERNEL_BACKEND", "auto")
    if choice not in ("auto", "c", "numba"):
        raise ValueError(f"FLIGHTSAMP_KERNEL_BACKEND must be auto, c or numba, got {choice!r}")
    if choice == "auto":
        return "c" if ckernels.compiler() else "numba"
    return choice


_modules = ModuleCache()


def build_kernels(spec: KernelSpec, uncertain: tuple[str, ...], n_extra: int = 0, options: tuple = ()) -> ModuleType:
    """The compiled kernel module of ``spec`` for the tangent set ``uncertain`` (+ ``n_extra`` unseeded
    directions) and model ``options`` (generated once, cached)."""
    uncertain, options = tuple(uncertain), tuple(options)
    return _modules.get(_module_key(spec, uncertain, n_extra, options, backend()), lambda: _build(spec, uncertain, n_extra, options))


def _module_key(spec: KernelSpec, uncertain: tuple[str, ...], n_extra: int, options: tuple, backend_name: str) -> tuple:
    """The key of :func:`build_kernels`'s module cache."""
    return (spec.name, uncertain, n_extra, options, backend_name)


def _digest(spec: KernelSpec, uncertain: tuple[str, ...], n_extra: int, options: tuple) -> str:
    return digest(GENERATOR_VERSION + repr(sorted(FASTMATH)) + spec.name + repr((uncertain, n_extra, options))
                  + read_sources(spec.source_files) + _DRIVERS + repr(TABLEAUS))


def prefetch_kernels(spec: KernelSpec, uncertain: tuple[str, ...], n_extra: int = 0, options: tuple = ()) -> bool:
    """Start the C compiler on the kernels that :func:`build_kernels` will ask for with the same arguments, in a
    background thread (:func:`ckernels.start_library`), when the C backend is chosen and the library is not cached;
    :func:`build_kernels` then waits for it and handles a failed compile as it handles its own. Returns whether a
    compile started."""
    uncertain, options = tuple(uncertain), tuple(options)
    if backend() != "c" or _module_key(spec, uncertain, n_extra, options, "c") in _modules:
        return False
    return ckernels.start_library(*_c_library_args(spec, uncertain, n_extra, options, _digest(spec, uncertain, n_extra, options)))


def _c_library_args(spec: KernelSpec, uncertain: tuple[str, ...], n_extra: int, options: tuple, dg: str) -> tuple:
    """The arguments of :func:`ckernels.start_library` and :func:`ckernels.build`: the kernel's, its digest, the cache,
    the tableaus and the model's trace with :func:`ckernels.state_tangent` (called only when a library compiles)."""
    return (spec, uncertain, n_extra, options, dg, cache_dir(), TABLEAUS,
            lambda: trace(spec, uncertain, n_extra, options, ckernels.state_tangent))


def _build(spec: KernelSpec, uncertain: tuple[str, ...], n_extra: int, options: tuple) -> ModuleType:
    dg = _digest(spec, uncertain, n_extra, options)
    what = f"the {spec.name} sensitivity kernels, {len(uncertain) + n_extra} parameters"
    if backend() == "c":
        so, py = ckernels.paths(spec, dg, cache_dir())
        if not (so.exists() and numba_cached(py)):
            announce_compile(what + ", C backend", COMPILE_ESTIMATE_S["c"])
        try:
            path = ckernels.build(*_c_library_args(spec, uncertain, n_extra, options, dg))
        except (RuntimeError, OSError) as e:  # a broken toolchain must not stop the engine
            log.warning("C kernels unavailable (%s); using the numba backend", e)
        else:
            return import_path(path, "flightsamp_kernels")
    path = cache_dir() / f"{spec.name}_{len(uncertain) + n_extra}p_{dg}.py"
    return load_generated(path, lambda: generate_source(spec, uncertain, n_extra, options), "flightsamp_kernels",
                          (what + ", numba backend", COMPILE_ESTIMATE_S["numba"]))
