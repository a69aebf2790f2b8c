"""The SIL vehicle's log server (:mod:`flightsamp.sim.sitl.logserver`) answers MAVLink's log protocol as PX4 does: a request
past the end of a log is one empty LOG_DATA, a range is sent in 90-byte LOG_DATA packets paced by the link's byte rate
(the client side, ``flightsamp log fetch``, is tested in tests/bridge/test_logfetch.py)."""

import tempfile
from pathlib import Path

from flightsamp.sim.sitl.logserver import LogServer

from flightsamp.bridge.link import mavlink


def test_the_server_answers_as_px4_past_the_end_and_ranges():
    class M:
        def __init__(self, kind, **kw):
            self.kind, self.__dict__ = kind, {**kw, "kind": kind}

        def get_type(self):
            return self.kind

    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "a.ulg").write_bytes(bytes(range(200)))
        s = LogServer(d, bytes_per_s=90 / 0.002)
        assert [type(m) for m in s.handle(M("LOG_REQUEST_DATA", id=0, ofs=200, count=10), 0.0)] == [mavlink.MAVLink_log_data_message]
        assert s.handle(M("LOG_REQUEST_DATA", id=0, ofs=95, count=100), 0.0) == []
        pk = s.due(0.0) + s.due(0.002) + s.due(1.0)
        assert [(p.ofs, p.count) for p in pk] == [(95, 90), (185, 10)] and bytes(pk[1].data[:10]) == bytes(range(185, 195))
