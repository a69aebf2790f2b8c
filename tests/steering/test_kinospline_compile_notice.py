"""The kinospline kernels say that they compile before a first (uncached) compile, once per process."""

from __future__ import annotations

import logging

from flightsamp.steering import _kinospline
from flightsamp.steering.kinospline import KinosplineSteering


def _notices(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if "compiling the kinospline" in r.getMessage()]


def test_an_uncached_kinospline_announces_its_compile_once(monkeypatch, caplog):
    monkeypatch.setattr(_kinospline, "numba_cached", lambda path: False)
    monkeypatch.setattr(_kinospline, "_announced", False)
    with caplog.at_level(logging.INFO, logger="flightsamp"):
        KinosplineSteering()
        KinosplineSteering()
    assert len(_notices(caplog)) == 1
    assert "first run only, ≈" in _notices(caplog)[0]


def test_a_cached_kinospline_says_nothing(monkeypatch, caplog):
    monkeypatch.setattr(_kinospline, "numba_cached", lambda path: True)
    monkeypatch.setattr(_kinospline, "_announced", False)
    with caplog.at_level(logging.INFO, logger="flightsamp"):
        KinosplineSteering()
    assert _notices(caplog) == []


def test_the_first_steer_announces_an_uncached_compile(monkeypatch, caplog):
    import numpy as np

    from flightsamp.steering import kinospline

    monkeypatch.setattr(_kinospline, "numba_cached", lambda path: False)
    monkeypatch.setattr(_kinospline, "_announced", False)
    start, goal = np.zeros((4, 3)), np.zeros((4, 3))
    goal[:, 0] = 1.0
    with caplog.at_level(logging.INFO, logger="flightsamp"):
        kinospline.steer(start, goal)
        kinospline.steer(start, goal)
    assert len(_notices(caplog)) == 1
