"""The transport contract (:mod:`flightsamp.bridge.transport`: ``send(bytes) -> bool``, ``read() -> [(bytes, source)]``,
``datagrams``, ``close()``), through :class:`~flightsamp.bridge.link.Link`, over every transport: UDP (udpout to a
peer socket), TCP (a client of a loopback server) and serial (a pseudo-terminal, when pyserial is installed). Each
carries the same MAVLink frame both ways unchanged, and garbage around a frame (split across two writes on a byte
stream) costs no frame and is counted byte for byte."""

from __future__ import annotations

import os
import socket
import time

import pytest

from flightsamp.bridge.link import Link, mavlink
from flightsamp.bridge.transport import FrameParser, SerialTransport, TcpTransport, UdpTransport

#: Bytes without a MAVLink start byte (0xFD, 0xFE), so none of them can begin a candidate frame.
GARBAGE_HEAD, GARBAGE_TAIL = b"\x00\x01not mavlink\x7f", b"\x10tail\xff"
DEADLINE_S = 10.0


def _autopilot_heartbeat() -> bytes:
    mav = mavlink.MAVLink(None, 1, 1)
    msg = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                                            mavlink.MAV_STATE_STANDBY, 3)
    return msg.pack(mav)


class _Udp:
    def __init__(self):
        self.peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.peer.bind(("127.0.0.1", 0))
        self.peer.settimeout(DEADLINE_S)
        self.transport = UdpTransport(bind=("127.0.0.1", 0), remote=self.peer.getsockname())

    def peer_writes(self, chunks):
        self.peer.sendto(b"".join(chunks), self.transport.local_address)   # one datagram: framing is the datagram's

    def peer_reads(self) -> bytes:
        return self.peer.recv(65535)

    def close(self):
        self.peer.close()


class _Tcp:
    def __init__(self):
        srv = socket.create_server(("127.0.0.1", 0))
        self.transport = TcpTransport(*srv.getsockname()[:2])
        self.peer, _ = srv.accept()
        srv.close()
        self.peer.settimeout(DEADLINE_S)

    def peer_writes(self, chunks):
        for c in chunks:
            self.peer.sendall(c)
            time.sleep(0.01)   # separate segments, so the frame may span the transport's reads

    def peer_reads(self) -> bytes:
        return self.peer.recv(65535)

    def close(self):
        self.peer.close()


class _Serial:
    def __init__(self):
        pytest.importorskip("serial")
        import tty

        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.transport = SerialTransport(os.ttyname(slave), 115200)
        os.close(slave)

    def peer_writes(self, chunks):
        for c in chunks:
            os.write(self.master, c)
            time.sleep(0.01)

    def peer_reads(self) -> bytes:
        import select

        select.select([self.master], [], [], DEADLINE_S)
        return os.read(self.master, 65535)

    def close(self):
        os.close(self.master)


@pytest.fixture(params=[_Udp, _Tcp, _Serial], ids=["udp", "tcp", "serial-pty"])
def pair(request):
    p = request.param()
    yield p
    p.transport.close()
    p.close()


def _recv_until(link: Link, n: int) -> list:
    got, deadline = [], time.monotonic() + DEADLINE_S
    while len(got) < n and time.monotonic() < deadline:
        got += link.recv(0.1)
    return got


def test_a_frame_from_the_peer_arrives_unchanged_and_the_garbage_around_it_is_counted(pair):
    link = Link(pair.transport)
    frame = _autopilot_heartbeat()
    cut = 7   # inside the header: a byte stream must keep the candidate for the next read
    pair.peer_writes([GARBAGE_HEAD + frame[:cut], frame[cut:] + GARBAGE_TAIL])
    got = _recv_until(link, 1)
    assert [m.get_type() for m in got] == ["HEARTBEAT"]
    m = got[0]
    assert (m.get_srcSystem(), m.get_srcComponent(), m.autopilot, m.type) == (1, 1, mavlink.MAV_AUTOPILOT_PX4,
                                                                              mavlink.MAV_TYPE_QUADROTOR)
    assert m.get_msgbuf() == frame
    assert link.stats.garbage_bytes == len(GARBAGE_HEAD) + len(GARBAGE_TAIL) and link.stats.received == 1


def test_a_frame_sent_reaches_the_peer_as_one_valid_frame(pair):
    link = Link(pair.transport, sysid=255, compid=190)
    link.send(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    data = pair.peer_reads()
    p = FrameParser(mavlink.MAVLink(None, 1, 1)).feed(data, datagram=pair.transport.datagrams)
    assert p.garbage_bytes == 0 and [m.get_type() for m in p.messages] == ["COMMAND_LONG"]
    m = p.messages[0]
    assert (m.get_srcSystem(), m.get_srcComponent(), m.command, m.param1) == (255, 190, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
