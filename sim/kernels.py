"""Compiled simulator kernels: the readable models traced into numba code, and the rollout driver.

:func:`build` traces two readable kernels with the tracer of :mod:`flightsamp.sensitivity.autodiff`
(no tangents): the plant :func:`flightsamp.sim.rigid_body.dynamics` (the planning model with a full inertia, so a
caught ring can join the body) and the controller :func:`flightsamp.control.lee.lee_control`. Around
them the simulators' one rollout driver (:mod:`flightsamp.sim.rollout_driver`, here with no controller state) integrates one
rollout with the quadrotor's hooks:

- RK4 (or explicit Euler) with step h = 1 / rate, the desired state linearly interpolated between its
  samples (after the last sample + one period: the last position held at rest);
- the controller either at its own rate with zero-order hold (every ``ctrl_every`` steps), or evaluated at
  every stage (``ctrl_every = 0``, the continuous-time closed loop of the core engine's ``rk4``);
- commands clipped to [u_min, u_max] (optional) with every out-of-limit command counted as saturation;
- optional first-order motor lag u̇ = (u_cmd − u)/τ (integrated with the state);
- optional mocap latency (whole steps) and noise (pre-drawn per controller tick by the caller's
  ``np.random.Generator``: position, velocity, small attitude rotation, angular velocity);
- ring catching: when the perch tip crosses a ring plane (along the ring axis) within the inner radius,
  the ring's mass joins the body at the tip (:func:`flightsamp.sim.rigid_body.attach_point_mass`, done in place);
- the quaternion renormalised after every step (as the core engine).

``rollouts`` runs a batch in parallel (``numba.prange``, one rollout per iteration, no cross-rollout
reduction: the results do not depend on the thread count). Generated sources are cached by the core
engine's loader (:mod:`flightsamp.sensitivity.codegen`, ``$FLIGHTSAMP_CACHE_DIR``).
"""

from __future__ import annotations

from types import ModuleType

from flightsamp.sim import rigid_body, rollout_driver

from flightsamp.control import lee
from flightsamp.sensitivity.autodiff import TRACE_MATH, Tape, emit
from flightsamp.sensitivity.codegen import COMPILE_ESTIMATE_S, ModuleCache, cache_dir, digest, load_generated, read_sources

GENERATOR_VERSION = "4"
#: No fast-math: reassociation, FMA contraction and reciprocals may differ between a loop's vectorised body
#: and its alignment-dependent scalar remainder, which made results differ in the last bit between
#: executors. Strict IEEE arithmetic keeps the same seed → the same report everywhere.
FASTMATH = False

#: Fields of the nominal-parameter vector the controller reads (QuadrotorParams order).
PN_FIELDS = ("m", "x_cx", "x_cy", "x_cz", "J_x", "J_y", "J_z", "k_f", "k_tau", "l", "g")
#: Columns of the per-rollout info array.
INFO_FIELDS = rollout_driver.INFO_FIELDS
#: Columns of the ring array: centre (3, m), unit axis (3), inner radius (m).
RING_FIELDS = ("cx", "cy", "cz", "nx", "ny", "nz", "r_in")

_MODEL = '''

@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def desired_at(qd, i, c, S, qi):
    # q_d at time (i + c) h, h = dt / S: linear interpolation of the samples; past t0 + N dt the last
    # position at rest.
    n = qd.shape[0]
    k = i // S
    if k >= n:
        for j in range(ND):
            qi[j] = qd[n - 1, j]
        for j in range(3, 9):
            qi[j] = 0.0
        qi[10] = 0.0
        return
    kb = k + 1 if k + 1 < n else k
    fr = ((i % S) + c) / S
    for j in range(ND):
        qi[j] = qd[k, j] + fr * (qd[kb, j] - qd[k, j])


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def controller(pn, k, y, xi, qi, xid, u):
    # The Lee controller has no state (NXI = 0).
    control(pn, k, y, qi, u)


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def measure(y, nz):
    # Mocap noise: position, velocity, a small attitude rotation (rotation vector nz[6:9]), angular velocity.
    for j in range(6):
        y[j] += nz[j]
    qw, qx, qy, qz = y[6], y[7], y[8], y[9]
    ax, ay, az = 0.5 * nz[6], 0.5 * nz[7], 0.5 * nz[8]
    y[6] = qw - qx * ax - qy * ay - qz * az
    y[7] = qx + qw * ax + qy * az - qz * ay
    y[8] = qy + qw * ay + qz * ax - qx * az
    y[9] = qz + qw * az + qx * ay - qy * ax
    for j in range(3):
        y[10 + j] += nz[9 + j]


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def tip_position(x, tip, out):
    w, a, b2, c = x[6], x[7], x[8], x[9]
    s = 1.0 / (w * w + a * a + b2 * b2 + c * c)
    r00 = (w * w + a * a - b2 * b2 - c * c) * s
    r01 = 2.0 * (a * b2 - w * c) * s
    r02 = 2.0 * (a * c + w * b2) * s
    r10 = 2.0 * (a * b2 + w * c) * s
    r11 = (w * w - a * a + b2 * b2 - c * c) * s
    r12 = 2.0 * (b2 * c - w * a) * s
    r20 = 2.0 * (a * c - w * b2) * s
    r21 = 2.0 * (b2 * c + w * a) * s
    r22 = (w * w - a * a - b2 * b2 + c * c) * s
    out[0] = x[0] + r00 * tip[0] + r01 * tip[1] + r02 * tip[2]
    out[1] = x[1] + r10 * tip[0] + r11 * tip[1] + r12 * tip[2]
    out[2] = x[2] + r20 * tip[0] + r21 * tip[1] + r22 * tip[2]


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def attach(b, mr, r):
    # flightsamp.sim.rigid_body.attach_point_mass, in place.
    m0 = b[0]
    m1 = m0 + mr
    for j in range(3):
        b[1 + j] = (m0 * b[1 + j] + mr * r[j]) / m1
    b[0] = m1
    b[4] += mr * (r[1] * r[1] + r[2] * r[2])
    b[5] += mr * (r[0] * r[0] + r[2] * r[2])
    b[6] += mr * (r[0] * r[0] + r[1] * r[1])
    b[7] -= mr * r[0] * r[1]
    b[8] -= mr * r[0] * r[2]
    b[9] -= mr * r[1] * r[2]


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def start(x, b, ext, aux):
    # aux[0:3]: the perch tip before the step (world, m); ext = (rings, ring_mass, tip, ring_step, ring_miss, body_out).
    tip_position(x, ext[2], aux[0:3])


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def post_step(x, xi, b, i, ext, aux):
    # Divergence check, quaternion renormalisation, then ring catching at the perch tip.
    nrm = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    finite = nrm > 0.0 and nrm < 1e300
    for j in range(NX):
        if not (x[j] == x[j]) or abs(x[j]) > 1e12:
            finite = False
    if not finite:
        return False
    for j in range(6, 10):
        x[j] /= nrm
    rings, ring_mass, tip, ring_step, ring_miss = ext[0], ext[1], ext[2], ext[3], ext[4]
    n_rings = rings.shape[0]
    if n_rings > 0:
        tip_prev = aux[0:3]
        tip_now = aux[3:6]
        tip_position(x, tip, tip_now)
        for rj in range(n_rings):
            if ring_step[rj] >= 0:
                continue
            sp = 0.0
            sn = 0.0
            for j in range(3):
                sp += rings[rj, 3 + j] * (tip_prev[j] - rings[rj, j])
                sn += rings[rj, 3 + j] * (tip_now[j] - rings[rj, j])
            if sp < 0.0 and sn >= 0.0:
                lam = sp / (sp - sn)
                d = np.empty(3)
                along = 0.0
                for j in range(3):
                    d[j] = tip_prev[j] + lam * (tip_now[j] - tip_prev[j]) - rings[rj, j]
                    along += d[j] * rings[rj, 3 + j]
                rad = 0.0
                for j in range(3):
                    e = d[j] - along * rings[rj, 3 + j]
                    rad += e * e
                rad = math.sqrt(rad)
                if rad < ring_miss[rj]:
                    ring_miss[rj] = rad
                if rad <= rings[rj, 6]:
                    ring_step[rj] = i + 1
                    attach(b, ring_mass[rj], tip)
        for j in range(3):
            tip_prev[j] = tip_now[j]
    return True


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def finish(b, ext):
    body_out = ext[5]
    for j in range(b.shape[0]):
        body_out[j] = b[j]


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def ext_at(ext, bi):
    return (ext[0], ext[1][bi], ext[2], ext[3][bi], ext[4][bi], ext[5][bi])
'''


class _Rec:
    """Attribute access to traced inputs ``name[i]`` for the fields of a record."""

    def __init__(self, tape: Tape, name: str, fields):
        for i, f in enumerate(fields):
            setattr(self, f, tape.input(f"{name}[{i}]", True))


def _function(name: str, args: str, em) -> str:
    lines = ["@numba.njit(cache=True, nogil=True, error_model='numpy', fastmath=FASTMATH)", f"def {name}({args}):"]
    lines += ["    " + s for s in em.static + em.body] or ["    pass"]
    return "\n".join(lines) + "\n"


def generate_source() -> str:
    """Python source of the simulator kernels (traced plant and controller, then the driver)."""
    tape = Tape()
    b = [tape.input(f"b[{i}]", True) for i in range(rigid_body.BODY_SIZE)]
    x = [tape.input(f"x[{i}]", True) for i in range(13)]
    u = [tape.input(f"u[{i}]", True) for i in range(4)]
    xdot = rigid_body.dynamics(x, u, b, TRACE_MATH)
    plant = _function("plant", "b, x, u, xdot", emit(tape, [(f"xdot[{i}]", v, ()) for i, v in enumerate(xdot)], 0))
    tape = Tape()
    pn = _Rec(tape, "pn", PN_FIELDS)
    k = [tape.input(f"k[{i}]", True) for i in range(12)]
    y = [tape.input(f"y[{i}]", True) for i in range(13)]
    qi = [tape.input(f"qi[{i}]", True) for i in range(11)]
    uc = lee.lee_control(y, qi, pn, k, TRACE_MATH)
    control = _function("control", "pn, k, y, qi, u", emit(tape, [(f"u[{i}]", v, ()) for i, v in enumerate(uc)], 0))
    header = (
        f'"""Generated by flightsamp.sim.kernels (v{GENERATOR_VERSION}) from sim/rigid_body.py and flightsamp/control/lee.py. '
        'Do not edit."""\nimport math\n\nimport numba\nimport numpy as np\n\n'
        f"NX = 13\nNXI = 0\nNU = 4\nND = 11\nNAUX = 6\nFASTMATH = {FASTMATH!r}\n\n\n"
    )
    return header + plant + "\n\n" + control + _MODEL + rollout_driver.DRIVER


_modules = ModuleCache()


def build() -> ModuleType:
    """The compiled simulator module (generated once per model version, cached on disk)."""
    return _modules.get("quad", _build)


def _build() -> ModuleType:
    from flightsamp.dynamics import quadrotor
    from flightsamp.sensitivity import autodiff

    sources = (rigid_body.__file__, lee.__file__, quadrotor.__file__, autodiff.__file__, rollout_driver.__file__, __file__)
    path = cache_dir() / f"sim_quadrotor_{digest(GENERATOR_VERSION + repr(FASTMATH) + read_sources(sources))}.py"
    return load_generated(path, generate_source, "flightsamp_sim", ("the SIL simulator's kernels", COMPILE_ESTIMATE_S["sim"]))
