"""The flight session both ``fly`` (:class:`~flightsamp.bridge.fly.Bridge`) and ``replay``
(:class:`~flightsamp.bridge.replay.Replayer`) drive (:mod:`flightsamp.bridge.session`): telemetry the parser refuses
(:class:`~flightsamp.bridge.telemetry.TelemetryError`) is ignored and the session goes on; any other exception in a
handler is a fault of the code and propagates instead of being counted as rejected telemetry. One test per contract,
parametrised over both sessions."""

import math

import numpy as np
import pytest

from flightsamp.bridge import telemetry
from flightsamp.bridge.clock import ManualClock
from flightsamp.bridge.fly import Bridge
from flightsamp.bridge.link import mavlink
from flightsamp.bridge.replay import ReplayConfig, Replayer, ReplayStreams
from flightsamp.bridge.session import FlightSession


class _QueueLink:
    """A link whose ``recv`` hands out the queued messages once (what a transport would have decoded)."""

    def __init__(self):
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.queue, self.sent = [], []

    def send(self, msg):
        self.sent.append(msg)

    def recv(self, timeout_s=0.0):
        out, self.queue = self.queue, []
        return out


def _bridge(plan, link):
    b = Bridge(plan, link)
    return b, lambda: b._pump(0.0), lambda: b.result.telemetry_rejected


def _replayer(plan, link):
    streams = ReplayStreams("none.mcap", None, "", np.zeros(0, np.int64), np.zeros((0, 11)), "", np.zeros(0, np.int64), None)
    r = Replayer(streams, link, ReplayConfig(), ManualClock(), step=None)
    rejected = []
    r._rejected = lambda m, e: rejected.append((m.get_type(), str(e)))
    return r, r.pump, lambda: len(rejected)


SESSIONS = [pytest.param(_bridge, id="fly"), pytest.param(_replayer, id="replay")]


def _position(x=1.0):
    return mavlink.MAVLink_local_position_ned_message(1000, x, 2.0, -3.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("make", SESSIONS)
def test_both_sessions_are_flight_sessions(short_plan, make):
    s, _, _ = make(short_plan, _QueueLink())
    assert isinstance(s, FlightSession)


@pytest.mark.parametrize("make", SESSIONS)
def test_absurd_telemetry_is_rejected_and_the_session_goes_on(short_plan, make):
    link = _QueueLink()
    s, pump, rejected = make(short_plan, link)
    ack = mavlink.MAVLink_command_ack_message(176, 0)
    link.queue = [_position(math.nan), ack]
    pump()
    assert rejected() == 1 and s.acks == {176: 0}          # the NaN position refused, the next message still handled


@pytest.mark.parametrize("make", SESSIONS)
def test_a_programming_error_in_a_handler_is_not_swallowed_as_rejected_telemetry(short_plan, make, monkeypatch):
    link = _QueueLink()
    s, pump, rejected = make(short_plan, link)

    def broken(m, align=None):
        raise TypeError("a bug of ours")

    monkeypatch.setattr(telemetry, "local_position", broken)
    link.queue = [_position()]
    with pytest.raises(TypeError, match="a bug of ours"):
        pump()
    assert rejected() == 0


def test_telemetry_error_is_a_value_error_with_its_reason():
    with pytest.raises(telemetry.TelemetryError, match="non-finite position"):
        telemetry.local_position(_position(math.nan))
    assert issubclass(telemetry.TelemetryError, ValueError)
