"""The C backend of the sensitivity kernels: the same traced model, tangents as SIMD vectors.

:mod:`flightsamp.sensitivity.kernels` emits the traced closed-loop rhs as scalar Python for numba, one
line per tangent direction. Here the same tape is emitted as C in which every scalar carries its n_p
tangents in one GCC vector (``vt``, n_p padded to a power of two), so a product costs a couple
of vector instructions instead of 2 n_p scalar ones. The drivers (Euler, the Runge–Kutta schemes of
:data:`~flightsamp.sensitivity.kernels.TABLEAUS`) are C too; thin numba wrappers with the exact
signatures of the numba backend call them (``numba.types.ExternalFunction``, cacheable), so the batched
variants run under ``numba.prange`` and :mod:`flightsamp.sensitivity.closed_loop` does not know which
backend it runs.

The library is compiled once per kernel (``gcc -O3 -march=native``) into the kernel cache; the CPU model
and the compiler version enter the cache key. :func:`start_library` runs that compile in a background thread (the
compiler is a subprocess and needs no GIL), so that a command can start it before other first-run work, such as
the steering kernels' numba compile; :func:`build` waits for it. Without a C compiler the numba backend is used
(``FLIGHTSAMP_KERNEL_BACKEND=numba`` forces it).
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import shutil
import subprocess
import threading
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path

from flightsamp.sensitivity.autodiff import Tape, Var, reachable

CC_FLAGS = (
    "-O3", "-march=native", "-ffp-contract=fast", "-fno-math-errno", "-fno-trapping-math", "-freciprocal-math", "-fno-signed-zeros",
    "-shared", "-fPIC",
)


def lanes(n_tan: int) -> int:
    """Doubles per tangent vector: n_p rounded up to a power of two ≥ 2 (GCC vector sizes; 1 without tangents)."""
    if n_tan == 0:
        return 1
    w = 2
    while w < n_tan:
        w *= 2
    return w


@functools.cache
def compiler() -> str | None:
    """The C compiler to use (``$CC``, else gcc or cc on the PATH), None when there is none."""
    for cc in (os.environ.get("CC"), "gcc", "cc"):
        if cc and shutil.which(cc):
            return cc
    return None


@functools.cache
def toolchain_id() -> str:
    """Compiler version and CPU model: part of the cache key of native code."""
    cc = compiler()
    version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[0] if cc else "none"
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("model name", "flags")):
                cpu += "|" + line.split(":", 1)[1].strip()
    except OSError:
        pass
    return version + "|" + cpu + "|" + " ".join(CC_FLAGS)


def emit_c(tape: Tape, outputs: list[tuple[str, object, str]]) -> tuple[list[str], list[str], list[str]]:
    """C source of the traced function: (struct fields of the hoisted values, init lines, body lines).

    Loop-invariant nodes become fields of a ``Consts`` struct filled once by ``init_consts``; the others
    are locals of ``body``. A node with tangents has a vector ``d<i>`` beside its value ``v<i>``.

    Parameters
    ----------
    outputs : (value target, Var or float, tangent target or "") triples, e.g. ``("sdot[3]", v, "Sdot[3]")``.
    """
    nodes = tape.nodes
    need = reachable(tape, [o[1] for o in outputs])

    fields: list[str] = []
    init: list[str] = []
    body: list[str] = []

    def val(a) -> str:
        if not isinstance(a, int):
            return repr(float(a))
        return f"c->v{a}" if not nodes[a].varying else f"v{a}"

    def tan(a) -> str | None:
        if not (isinstance(a, int) and nodes[a].has_tan):
            return None
        n = nodes[a]
        if n.op == "in" and n.tan_source and n.tan_source[0] == "VEC":
            return n.tan_source[1]
        return f"c->d{a}" if not n.varying else f"d{a}"

    for i, n in enumerate(nodes):
        if not need[i]:
            continue
        static = not n.varying
        out = init if static else body
        v = f"c->v{i}" if static else f"double v{i}"
        d = f"c->d{i}" if static else f"vt d{i}"
        if static:
            fields.append(f"double v{i};")
        if n.op == "in":
            out.append(f"{v} = {n.source};")
            if n.has_tan and n.tan_source[0] != "VEC":  # a seeded parameter: a one-hot vector
                fields.append(f"vt d{i};")
                out.append(f"{d} = (vt){{0}};")
                out.extend(f"{d}[{j}] = {ts};" for j, ts in enumerate(n.tan_source) if ts != "0.0")
            continue
        a = n.args
        if n.op in ("add", "sub", "mul", "div"):
            sym = {"add": "+", "sub": "-", "mul": "*", "div": "/"}[n.op]
            out.append(f"{v} = {val(a[0])} {sym} {val(a[1])};")
        elif n.op == "neg":
            out.append(f"{v} = -{val(a[0])};")
        else:
            out.append(f"{v} = {n.op}({val(a[0])});")
        if not n.has_tan:
            continue
        if static:
            fields.append(f"vt d{i};")
        ta, tb = tan(a[0]), tan(a[1]) if len(a) > 1 else None
        vi = f"c->v{i}" if static else f"v{i}"
        if n.op in ("add", "sub"):
            sign = "+" if n.op == "add" else "-"
            expr = f"{ta} {sign} {tb}" if ta and tb else (ta if ta else f"{'-' if sign == '-' else ''}{tb}")
        elif n.op == "mul":
            if a[0] == a[1]:
                expr = f"(2.0 * {val(a[0])}) * {ta}"
            else:
                expr = " + ".join(([f"{ta} * {val(a[1])}"] if ta else []) + ([f"{val(a[0])} * {tb}"] if tb else []))
        elif n.op == "div":
            r = f"(1.0 / {val(a[1])})"
            expr = f"({ta} - {vi} * {tb}) * {r}" if ta and tb else (f"{ta} * {r}" if ta else f"(-{vi} * {r}) * {tb}")
        elif n.op == "neg":
            expr = f"-{ta}"
        elif n.op == "sqrt":
            expr = f"(0.5 / {vi}) * {ta}"
        elif n.op == "sin":
            expr = f"cos({val(a[0])}) * {ta}"
        else:
            expr = f"(-sin({val(a[0])})) * {ta}"
        out.append(f"{d} = {expr};")

    for target, var, tan_target in outputs:
        if isinstance(var, Var):
            body.append(f"{target} = {val(var.i)};")
            if tan_target:
                body.append(f"{tan_target} = {tan(var.i) or '(vt){0}'};")
        else:
            body.append(f"{target} = {float(var)!r};")
            if tan_target:
                body.append(f"{tan_target} = (vt){{0}};")
    return fields, init, body


_C_COMMON = r"""
#include <math.h>
#include <string.h>

typedef double vt __attribute__((vector_size(8 * W)));

typedef struct {
%(fields)s
} Consts;

static void init_consts(const double *pv, Consts *c) {
%(init)s
}

static inline __attribute__((always_inline)) void body(const Consts *c, const double *xs, const vt *XS, const double *qi,
                                                        double *sdot, vt *Sdot, double *u, vt *U) {
%(body)s
}

static int invalid(const double *s0, const double *S0) {
    double acc = 0.0;
    for (int i = 0; i < NS; i++) {
        acc += s0[i];
        for (int j = 0; j < NP; j++) acc += S0[i * NP + j];
    }
    if (!isfinite(acc)) return 1;
    if (UNIT_STOP > UNIT_START) {
        double nrm = 0.0;
        for (int i = UNIT_START; i < UNIT_STOP; i++) nrm += s0[i] * s0[i];
        if (nrm < 1e-18) return 1;
    }
    if (SINGULAR_INDEX >= 0 && fabs(s0[SINGULAR_INDEX > 0 ? SINGULAR_INDEX : 0]) < 1e-9) return 1;
    return 0;
}

static void pad(const double *S0, vt *S) {
    for (int i = 0; i < NS; i++) {
        S[i] = (vt){0};
        for (int j = 0; j < NP; j++) S[i][j] = S0[i * NP + j];
    }
}

/* Row k of a recorded trajectory of n values (the state: n = NS; the input: n = NU): the values v, their tube radii and,
   when asked, the sensitivities V. The ellipsoid (box == 0, w = dp^2): r_i = sqrt(sum_j V_ij^2 dp_j^2) (eq. 3.8); the
   box (box != 0, w = dp): r_i = sum_j |V_ij| dp_j. */
static void record(int k, int n, const double *v, const vt *V, const double *w, int box, double *v_out, double *r_out,
                   double *V_out, int store) {
    for (int i = 0; i < n; i++) {
        v_out[k * n + i] = v[i];
        double acc = 0.0;
        if (box) {
            for (int j = 0; j < NP; j++) acc += fabs(V[i][j]) * w[j];
            r_out[k * n + i] = acc;
        } else {
            for (int j = 0; j < NP; j++) acc += V[i][j] * V[i][j] * w[j];
            r_out[k * n + i] = sqrt(acc);
        }
        if (store)
            for (int j = 0; j < NP; j++) V_out[(k * n + i) * NP + j] = V[i][j];
    }
}

/* Renormalise the unit block (the quaternion) after a step, with the derivative of x -> x/|x|. */
static void project(double *s, vt *S) {
    if (UNIT_STOP <= UNIT_START) return;
    double nrm = 0.0;
    for (int i = UNIT_START; i < UNIT_STOP; i++) nrm += s[i] * s[i];
    nrm = sqrt(nrm);
    for (int i = UNIT_START; i < UNIT_STOP; i++) s[i] /= nrm;
    vt dot = (vt){0};
    for (int i = UNIT_START; i < UNIT_STOP; i++) dot += s[i] * S[i];
    for (int i = UNIT_START; i < UNIT_STOP; i++) S[i] = (S[i] - s[i] * dot) / nrm;
}

static void finish(const double *s, const vt *S, double *s_f, double *S_f) {
    for (int i = 0; i < NS; i++) {
        s_f[i] = s[i];
        for (int j = 0; j < NP; j++) S_f[i * NP + j] = S[i][j];
    }
}

void %(prefix)s_rhs(const double *pv, const double *s, const double *S0, const double *qi, double *sdot, double *Sdot0,
                   double *u, double *U0) {
    Consts c;
    init_consts(pv, &c);
    vt S[NS], Sdot[NS], U[NU];
    pad(S0, S);
    body(&c, s, S, qi, sdot, Sdot, u, U);
    for (int i = 0; i < NS; i++)
        for (int j = 0; j < NP; j++) Sdot0[i * NP + j] = Sdot[i][j];
    for (int i = 0; i < NU; i++)
        for (int j = 0; j < NP; j++) U0[i * NP + j] = U[i][j];
}

int %(prefix)s_euler(const double *pv, const double *qd, int n, double dt, const double *s0, const double *S0,
                     const double *w, int box, double *q_out, double *u_out, double *rq_out, double *ru_out, double *S_out,
                     double *U_out, int store, double *s_f, double *S_f) {
    if (invalid(s0, S0)) return 1;
    Consts c;
    init_consts(pv, &c);
    double s[NS], sdot[NS], u[NU];
    vt S[NS], Sdot[NS], U[NU];
    memcpy(s, s0, sizeof(s));
    pad(S0, S);
    for (int k = 0; k < n; k++) {
        record(k, NS, s, S, w, box, q_out, rq_out, S_out, store);
        body(&c, s, S, qd + k * ND, sdot, Sdot, u, U);
        record(k, NU, u, U, w, box, u_out, ru_out, U_out, store);
        for (int i = 0; i < NS; i++) {
            s[i] += dt * sdot[i];
            S[i] += dt * Sdot[i];
        }
        project(s, S);
    }
    finish(s, S, s_f, S_f);
    return 0;
}
"""

_C_RK = r"""
int %(prefix)s_%(name)s(const double *pv, const double *qd, int n, double dt, int n_sub, const double *s0, const double *S0,
                   const double *w, int box, double *q_out, double *u_out, double *rq_out, double *ru_out, double *S_out,
                   double *U_out, int store, double *s_f, double *S_f) {
    static const double A[%(n_st)d][%(n_st)d] = %(A)s;
    static const double B[%(n_st)d] = %(B)s;
    static const double C[%(n_st)d] = %(C)s;
    if (invalid(s0, S0)) return 1;
    Consts c;
    init_consts(pv, &c);
    double s[NS], xs[NS], qi[ND], ks[%(n_st)d][NS], sdot[NS], u[NU];
    vt S[NS], XS[NS], KS[%(n_st)d][NS], Sdot[NS], U[NU];
    memcpy(s, s0, sizeof(s));
    pad(S0, S);
    double h = dt / n_sub;
    for (int k = 0; k < n; k++) {
        int kb = k + 1 < n ? k + 1 : k;
        for (int sub = 0; sub < n_sub; sub++) {
            for (int st = 0; st < %(n_st)d; st++) {
                for (int i = 0; i < NS; i++) {
                    double x = s[i];
                    vt X = S[i];
                    for (int m = 0; m < st; m++) {
                        x += h * A[st][m] * ks[m][i];
                        X += (h * A[st][m]) * KS[m][i];
                    }
                    xs[i] = x;
                    XS[i] = X;
                }
                double tau = (sub + C[st]) / n_sub;
                for (int i = 0; i < ND; i++) qi[i] = qd[k * ND + i] + tau * (qd[kb * ND + i] - qd[k * ND + i]);
                body(&c, xs, XS, qi, sdot, Sdot, u, U);
                for (int i = 0; i < NS; i++) {
                    ks[st][i] = sdot[i];
                    KS[st][i] = Sdot[i];
                }
                if (sub == 0 && st == 0) {
                    record(k, NS, s, S, w, box, q_out, rq_out, S_out, store);
                    record(k, NU, u, U, w, box, u_out, ru_out, U_out, store);
                }
            }
            for (int i = 0; i < NS; i++) {
                for (int m = 0; m < %(n_st)d; m++) {
                    s[i] += h * B[m] * ks[m][i];
                    S[i] += (h * B[m]) * KS[m][i];
                }
            }
            project(s, S);
        }
    }
    finish(s, S, s_f, S_f);
    return 0;
}
"""

_PY_WRAPPER = '''"""Generated by flightsamp.sensitivity.ckernels: numba wrappers of {lib}. Do not edit."""
import llvmlite.binding as _llvm
import numba
from numba import types as _t

_llvm.load_library_permanently({lib!r})

NS = {ns}
NU = {nu}
ND = {nd}
NP = {np}
UNCERTAIN = {uncertain!r}
BACKEND = "c"

_p = _t.voidptr
_sig = _t.int32(_p, _p, _t.int32, _t.float64, _p, _p, _p, _t.int32, _p, _p, _p, _p, _p, _p, _t.int32, _p, _p)
_sig_rk = _t.int32(_p, _p, _t.int32, _t.float64, _t.int32, _p, _p, _p, _t.int32, _p, _p, _p, _p, _p, _p, _t.int32, _p, _p)
_c_euler = _t.ExternalFunction("{prefix}_euler", _sig)
_c_rhs = _t.ExternalFunction("{prefix}_rhs", _t.void(_p, _p, _p, _p, _p, _p, _p, _p))
{rk_externals}


@numba.njit(cache=True, nogil=True)
def euler(pv, qd, dt, s0, S0, w, box, q_out, u_out, rq_out, ru_out, S_out, U_out, store, s_f, S_f):
    return _c_euler(pv.ctypes, qd.ctypes, qd.shape[0], dt, s0.ctypes, S0.ctypes, w.ctypes, 1 if box else 0, q_out.ctypes, u_out.ctypes,
                    rq_out.ctypes, ru_out.ctypes, S_out.ctypes, U_out.ctypes, 1 if store else 0, s_f.ctypes, S_f.ctypes)


@numba.njit(cache=True, nogil=True)
def rhs_jit(pv, s, S, qi, sdot, Sdot, u, U):
    """The closed-loop right-hand side with tangents (sdot, Sdot, u, Theta), for tests and solve_ivp."""
    _c_rhs(pv.ctypes, s.ctypes, S.ctypes, qi.ctypes, sdot.ctypes, Sdot.ctypes, u.ctypes, U.ctypes)


@numba.njit(cache=True, parallel=True)
def euler_batch(pv, qd, lengths, dt, s0, S0, w, box, q_out, u_out, rq_out, ru_out, S_out, U_out, store, s_f, S_f):
    for b in numba.prange(qd.shape[0]):
        euler(pv[b], qd[b, :lengths[b]], dt, s0[b], S0[b], w, box, q_out[b], u_out[b], rq_out[b], ru_out[b], S_out[b], U_out[b],
              store, s_f[b], S_f[b])
{rk_wrappers}
'''

_PY_RK = '''

@numba.njit(cache=True, nogil=True)
def {name}(pv, qd, dt, n_sub, s0, S0, w, box, q_out, u_out, rq_out, ru_out, S_out, U_out, store, s_f, S_f):
    return _c_{name}(pv.ctypes, qd.ctypes, qd.shape[0], dt, n_sub, s0.ctypes, S0.ctypes, w.ctypes, 1 if box else 0, q_out.ctypes,
                     u_out.ctypes, rq_out.ctypes, ru_out.ctypes, S_out.ctypes, U_out.ctypes, 1 if store else 0, s_f.ctypes, S_f.ctypes)


@numba.njit(cache=True, parallel=True)
def {name}_batch(pv, qd, lengths, dt, n_sub, s0, S0, w, box, q_out, u_out, rq_out, ru_out, S_out, U_out, store, s_f, S_f):
    for b in numba.prange(qd.shape[0]):
        {name}(pv[b], qd[b, :lengths[b]], dt, n_sub, s0[b], S0[b], w, box, q_out[b], u_out[b], rq_out[b], ru_out[b], S_out[b],
               U_out[b], store, s_f[b], S_f[b])
'''


def _c_array(a) -> str:
    if hasattr(a[0], "__len__"):
        return "{" + ", ".join(_c_array(r) for r in a) + "}"
    return "{" + ", ".join(repr(float(x)) for x in a) + "}"


def state_tangent(i: int) -> tuple[str, str]:
    """The tangent source of state i for :func:`flightsamp.sensitivity.kernels.trace`: the vector ``XS[i]``."""
    return ("VEC", f"XS[{i}]")


def generate(spec, uncertain: tuple[str, ...], n_extra: int, options: tuple, prefix: str, tableaus: dict, traced) -> str:
    """C source of the kernels of ``spec`` from ``traced`` = (tape, sdot, u, n_tan), the model traced by
    :func:`flightsamp.sensitivity.kernels.trace` with :func:`state_tangent`."""
    tape, sdot, u, n_tan = traced
    outputs = [(f"sdot[{i}]", v, f"Sdot[{i}]" if n_tan else "") for i, v in enumerate(sdot)]
    outputs += [(f"u[{i}]", v, f"U[{i}]" if n_tan else "") for i, v in enumerate(u)]
    fields, init, body = emit_c(tape, outputs)
    unit = spec.unit_block or (0, 0)
    defines = (
        f"/* Generated by flightsamp.sensitivity.ckernels from {spec.name}; tangents w.r.t. {list(uncertain)} and "
        f"{n_extra} initial-state directions; options {dict(options)}. Do not edit. */\n"
        f"#define NS {spec.n_state}\n#define NU {spec.n_input}\n#define ND {spec.n_desired}\n#define NP {n_tan}\n"
        f"#define W {lanes(n_tan)}\n#define UNIT_START {unit[0]}\n#define UNIT_STOP {unit[1]}\n"
        f"#define SINGULAR_INDEX {-1 if spec.singular_index is None else spec.singular_index}\n"
    )
    src = defines + _C_COMMON % dict(
        fields="\n".join("    " + f for f in fields) or "    int unused;",
        init="\n".join("    " + line for line in init),
        body="\n".join("    " + line for line in body),
        prefix=prefix,
    )
    for name, (A, B, C) in tableaus.items():
        src += _C_RK % dict(prefix=prefix, name=name, n_st=len(B), A=_c_array(A), B=_c_array(B), C=_c_array(C))
    return src


def _prefix(spec, digest: str) -> str:
    return f"fs_{spec.name}_{hashlib.sha256((digest + toolchain_id() + Path(__file__).read_text()).encode()).hexdigest()[:16]}"


def paths(spec, digest: str, cache: Path) -> tuple[Path, Path]:
    """(shared library, numba wrapper module) that :func:`build` writes for the model digest ``digest``."""
    prefix = _prefix(spec, digest)
    return cache / f"{prefix}.so", cache / f"{prefix}_c.py"


#: Libraries being compiled by :func:`start_library`'s threads, by library path.
_pending: dict[Path, Future] = {}
_pending_lock = threading.Lock()


def _compile_library(spec, uncertain, n_extra, options, digest: str, cache: Path, tableaus: dict, trace: Callable[[], tuple]) -> None:
    """Write the C source and compile the shared library of :func:`paths` unless it exists (temporary files named
    after the process and thread, then :func:`os.replace`); RuntimeError naming the first compiler error."""
    prefix = _prefix(spec, digest)
    so, _ = paths(spec, digest, cache)
    if so.exists():
        return
    tag = f"{os.getpid()}-{threading.get_ident()}"
    c_path = cache / f"{prefix}.c"
    tmp_c = c_path.with_suffix(f".{tag}.c")
    tmp_c.write_text(generate(spec, tuple(uncertain), n_extra, tuple(options), prefix, tableaus, trace()))
    os.replace(tmp_c, c_path)
    tmp_so = so.with_suffix(f".{tag}.so")
    r = subprocess.run([compiler(), *CC_FLAGS, "-o", str(tmp_so), str(c_path), "-lm"], capture_output=True, text=True)
    if r.returncode != 0:
        first = next((line for line in r.stderr.splitlines() if "error" in line), r.stderr.strip()[-200:])
        raise RuntimeError(f"C kernel compilation failed ({c_path}): {first}")
    os.replace(tmp_so, so)


def start_library(spec, uncertain, n_extra, options, digest: str, cache: Path, tableaus: dict, trace: Callable[[], tuple]) -> bool:
    """Start compiling the shared library of :func:`build` in a background thread, so that the C compiler (a
    subprocess, no GIL) runs while this process does other work; :func:`build` then waits for it and raises its
    error. Nothing starts when the library is cached or already being compiled. The thread is not a daemon: a
    process that ends first waits for the compiler, which leaves the library in the cache and no process behind.
    Returns whether a thread started."""
    so, _ = paths(spec, digest, cache)
    with _pending_lock:
        if so in _pending or so.exists():
            return False
        done: Future = Future()
        _pending[so] = done

    def work() -> None:
        try:
            _compile_library(spec, uncertain, n_extra, options, digest, cache, tableaus, trace)
        except BaseException as e:  # handed to build(), which reports it
            done.set_exception(e)
        else:
            done.set_result(None)

    threading.Thread(target=work, name=f"flightsamp-cc-{so.stem}", daemon=False).start()
    return True


def build(spec, uncertain, n_extra, options, digest: str, cache: Path, tableaus: dict, trace: Callable[[], tuple]) -> Path:
    """Compile the C kernels (or wait for :func:`start_library`'s compile) and write their numba wrapper module;
    returns the wrapper's path. ``trace()`` gives the traced model (see :func:`generate`), called only when the
    library is not in the cache yet."""
    prefix = _prefix(spec, digest)
    so, py = paths(spec, digest, cache)
    with _pending_lock:
        started = _pending.get(so)
    if started is not None:
        try:
            started.result()
        finally:
            with _pending_lock:
                _pending.pop(so, None)
    else:
        _compile_library(spec, uncertain, n_extra, options, digest, cache, tableaus, trace)
    if not py.exists():
        rk_ext = "\n".join(f'_c_{name} = _t.ExternalFunction("{prefix}_{name}", _sig_rk)' for name in tableaus)
        rk_wrap = "".join(_PY_RK.format(name=name) for name in tableaus)
        text = _PY_WRAPPER.format(
            lib=str(so), ns=spec.n_state, nu=spec.n_input, nd=spec.n_desired, np=len(uncertain) + n_extra,
            uncertain=tuple(uncertain), prefix=prefix, rk_externals=rk_ext, rk_wrappers=rk_wrap,
        )
        tmp = py.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, py)
    return py
