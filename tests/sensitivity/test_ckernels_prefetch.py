"""The C sensitivity kernels compiled in a background thread (ClosedLoop.prefetch_kernels, ckernels.start_library):
the library build() then uses is the one the thread compiled, a failed background compile reaches build()'s caller as
the same error an inline compile raises, and Problem.from_mission starts it before the steering compiles."""

import threading

import numpy as np
import pytest

from flightsamp.examples import quadrotor_figure_eight
from flightsamp.sensitivity import ckernels
from flightsamp.sensitivity import kernels as _kernels
from flightsamp.systems.quadrotor import quadrotor_lee


def _cc_threads():
    return [t for t in threading.enumerate() if t.name.startswith("flightsamp-cc-")]


def test_prefetched_c_kernels_are_the_ones_build_uses(tmp_path, monkeypatch):
    if ckernels.compiler() is None:
        pytest.fail("no C compiler: the C backend (the default where one exists) cannot be checked")
    monkeypatch.setenv("FLIGHTSAMP_KERNEL_BACKEND", "c")
    monkeypatch.setenv("FLIGHTSAMP_CACHE_DIR", str(tmp_path / "k"))
    monkeypatch.setattr(_kernels, "_modules", _kernels.ModuleCache())  # this cache folder's modules only
    cl = quadrotor_lee(integrator="euler")
    assert cl.prefetch_kernels() is True
    assert cl.prefetch_kernels() is False  # already compiling: one compiler run per library
    assert len(_cc_threads()) == 1 and not _cc_threads()[0].daemon
    k = cl.kernels()
    assert k.BACKEND == "c" and not _cc_threads()
    libs = list((tmp_path / "k").glob("*.so"))
    assert len(libs) == 1 and not list((tmp_path / "k").glob("*-*.so"))  # the thread's temporary file was renamed
    assert cl.prefetch_kernels() is False  # built: nothing to start
    traj = quadrotor_figure_eight(30)
    fresh = quadrotor_lee(integrator="euler")  # the same library from the cache, compiled inline by no one
    a, b = cl.tubes(traj), fresh.tubes(traj)
    np.testing.assert_array_equal(a.r_q, b.r_q)
    np.testing.assert_array_equal(a.q_n, b.q_n)


def test_a_failed_background_compile_is_raised_by_build(tmp_path, monkeypatch):
    spec = quadrotor_lee().system.spec

    def broken_trace():
        raise RuntimeError("C kernel compilation failed (x.c): x.c:1: error: broken")

    args = (spec, (), 0, (), "0123456789abcdef", tmp_path, _kernels.TABLEAUS, broken_trace)
    assert ckernels.start_library(*args) is True
    with pytest.raises(RuntimeError, match="C kernel compilation failed .*broken"):
        ckernels.build(*args)
    assert not _cc_threads() and ckernels.paths(spec, "0123456789abcdef", tmp_path)[0] not in ckernels._pending
    with pytest.raises(RuntimeError, match="broken"):  # the next build compiles inline, failing the same way
        ckernels.build(*args)


def test_problem_from_mission_prefetches_before_the_steering(monkeypatch):
    from flightsamp.planning.base import Problem
    from flightsamp.steering import kinospline
    from flightsamp.worlds import load_mission

    order = []
    monkeypatch.setattr(_kernels, "prefetch_kernels", lambda spec, names, n_extra, options: order.append(("c", spec.name, names)))
    monkeypatch.setattr(kinospline._k, "announce_compile_once", lambda: order.append(("steering",)))
    problem = Problem.from_mission(load_mission("missions/window.toml"))
    with problem:
        names = tuple(problem.closed_loop.uncertainty.parameter_names)
        assert order[0] == ("c", problem.closed_loop.system.spec.name, names)
        assert ("steering",) in order[1:]
