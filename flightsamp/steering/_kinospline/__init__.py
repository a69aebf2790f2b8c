"""Numba kernels of the snap-limited kinospline (thesis §3.2.2.2, after [BCS19]).

Pure functions over floats and small arrays; :mod:`flightsamp.steering.kinospline` wraps them.
This package exports the entry points that module uses; the families live in their own modules.

One axis is a chain of four integrators x' = v, v' = a, a' = j, j' = s with |v| ≤ V, |a| ≤ A,
|j| ≤ J, |s| ≤ S, from (x0, v0, a0, j=0) to (x1, v1, a1, j=0). A profile is a list of
``NPIECE`` pieces of constant snap: ``dur[k]`` (s) and ``snap[k]`` (m/s⁴); pieces of zero duration
are padding.

Building blocks
---------------
*Jerk pulse* JP(a → b): snap σS for τ, 0 for t_j (jerk held at σJ), −σS for τ, with σ = sign(b − a),
τ = √(|b − a|/S) and t_j = 0 when |b − a| ≤ J²/S, else τ = J/S and t_j = |b − a|/J − J/S. It takes
the acceleration from a to b with zero jerk at both ends in minimum time; its mean acceleration is
(a + b)/2, so it changes the velocity by dur·(a + b)/2.

*Velocity change* (v, a) → (v', a'): JP(a → p), plateau at p (only when |p| = A), JP(p → a'):
the time-optimal snap-limited transfer of the (v, a, j) sub-chain (the third-order problem one
derivative up, as solved by ruckig for jerk). ``_vsolve`` finds the peak p.

Families (candidates; the solver keeps the fastest one within all bounds)
-------------------------------------------------------------------------
* ``S2`` — JP(a0 → p1), plateau, JP(p1 → p2), plateau, JP(p2 → a1): three jerk pulses whose middle
  one crosses a = 0 with jerk ≠ 0. Without active bounds this is the bang-bang snap profile with
  three switchings (+, −, +, − of durations τ1, τ1+τ2, τ2+τ3, τ3), the time-optimal structure of a
  fourth-order chain. p1 (or the plateau length) is scanned and refined so that x(T) = x1; p2 is
  set by the velocity condition (the time-optimal velocity change (v, p1) → (v1, a1)).
* mirrored ``S2`` — the same pulses with p2 (or its plateau) scanned and p1 set by the velocity
  condition. A velocity change of a given Δv can have several peaks; S2 keeps the time-optimal one
  for its second part, so a profile whose second part is not time-optimal on its own (an a_max
  hold, then a dip below zero and back up) is only here. Scanned where the S2 scan jumps (its
  velocity change switches peak there) or neither S2 nor S1 has a member.
* ``S1`` — velocity change to (±V, 0), cruise at ±V, velocity change to (v1, a1).
* ``F3`` — the nested structure of the thesis (Fig. 3.6): velocity change to (vc, 0), cruise for
  tc ≥ 0, velocity change; vc is scanned. Used as a fallback when S1 and S2 give nothing valid,
  and, with the duration fixed, to synchronise axes (a secant on vc from the mean velocity).

Synchronisation (:func:`~.sync.steer_axes`) solves the axis with the largest estimated duration and fits
the others to its duration T with F3 directly; an axis is solved on its own only when that fails.
An axis that cannot last T at all (T lies in one of its blocked intervals) gives the next duration
it can last, from its F3 duration set (:func:`~.duration_set.duration_set`: intervals, computed once) and the jump
of its snap-scaled optimum; T moves to the largest of these over the axes until every axis lasts it:
the smallest common duration ≥ the slowest optimum in the axes' feasible sets.
Truncation with zero end jerk: :func:`~.truncate.truncate_zero_jerk`.

Modules
-------
* ``common`` — pieces, status codes, jerk pulses, velocity changes, bound checks, Illinois bracket.
* ``s2`` — family S2 and mirrored S2.  ``f3`` — families S1 and F3 (also F3 at a fixed duration).
* ``axis`` — one axis: boundary check, time-optimal profile (:func:`solve_opt`), snap-scaled fixed duration.
* ``duration_set`` — the F3 duration set of one axis.  ``sync`` — the synchronisation of several axes.
* ``evaluate`` — knots, evaluation and the one-call fast paths.  ``truncate`` — zero-jerk truncation.

Every kernel is ``njit(cache=True)``; :func:`steer_knots` and :func:`truncated_zero_jerk` are Python functions over
kernels (a kernel that calls another links the callee's compiled library and LLVM
optimises all of it again, so a thin jitted wrapper around the solver costs its whole optimisation once more at
the first run). numba stores a caller's cache entry with the callees it compiled in, and
checks only the caller's own source file for changes: after editing a module here, delete the ``__pycache__``
folder of this package (or set ``NUMBA_CACHE_DIR`` to a fresh folder) so that the other modules recompile.
"""

import threading
from pathlib import Path

from flightsamp.sensitivity.codegen import COMPILE_ESTIMATE_S, announce_compile, numba_cached
from flightsamp.steering._kinospline.axis import check_boundary, solve_opt
from flightsamp.steering._kinospline.common import BAD_LIMITS, INFEASIBLE_GOAL, INFEASIBLE_START, NO_SOLUTION, NPIECE, OK
from flightsamp.steering._kinospline.evaluate import all_finite_positive, end_states, evaluate, evaluate_axes, knots, sample_desired, steer_knots
from flightsamp.steering._kinospline.sync import steer_axes
from flightsamp.steering._kinospline.truncate import truncate_zero_jerk, truncated_zero_jerk

__all__ = [
    "BAD_LIMITS",
    "INFEASIBLE_GOAL",
    "INFEASIBLE_START",
    "NO_SOLUTION",
    "NPIECE",
    "OK",
    "all_finite_positive",
    "announce_compile_once",
    "check_boundary",
    "end_states",
    "evaluate",
    "evaluate_axes",
    "knots",
    "sample_desired",
    "solve_opt",
    "steer_axes",
    "steer_knots",
    "truncate_zero_jerk",
    "truncated_zero_jerk",
]


#: Whether :func:`announce_compile_once` has run in this process (the one flag of the announcement).
_announced = False
_announce_lock = threading.Lock()


def announce_compile_once() -> None:
    """Says (once per process, :func:`flightsamp.sensitivity.codegen.announce_compile`) that the kinospline kernels
    compile, when numba's cache holds none of the synchronisation's entry point yet (``sync.*.nbi`` in this package's
    ``__pycache__``). Called before every steer: after the first call it only reads :data:`_announced`."""
    global _announced
    if _announced:
        return
    with _announce_lock:
        if _announced:
            return
        _announced = True
    if not numba_cached(Path(__file__).with_name("sync.py")):
        announce_compile("the kinospline steering kernels", COMPILE_ESTIMATE_S["kinospline"])
