"""The byte side of a MAVLink link: transports (UDP, TCP, serial) and the frame parser both ends of a link use.

:class:`~flightsamp.bridge.link.Link` (the bridge) and :class:`flightsamp.sim.sitl.vehicle.SitlVehicle` (the SIL vehicle) both
read through :class:`UdpTransport` and :class:`FrameParser`; what a frame is, what garbage is and who the partner is
are decided here and in :meth:`Link.recv <flightsamp.bridge.link.Link.recv>`, once for both.

Framing
-------
UDP is message-framed: every datagram is parsed on its own (``FrameParser.feed(data, datagram=True)``), so a partial
frame never carries over into the next datagram. Within a datagram (or a TCP/serial byte stream) the parser looks
for a MAVLink 1 (0xFE) or 2 (0xFD) start byte, reads the frame's length from its header and checks it: a message id
of the dialect, a payload no longer than that message's, the CRC (with the message's CRC_EXTRA). A candidate that
fails, or that the datagram ends inside, costs one byte: the parser moves one byte on and looks again, so a stray
start byte in front of a genuine frame never hides it. Bytes that are not part of a frame with a valid CRC are
*garbage* (counted). On a byte stream an incomplete candidate waits (at most one frame, 280 bytes) for the next read.

Partners
--------
A :class:`UdpTransport` has *partners*: up to ``max_partners`` source addresses, latched by
:class:`~flightsamp.bridge.link.Link` from valid frames only and never evicted (PX4's UDP link latches the first
sender and sends only there until it restarts, ``/work/shared/FIELD_NOTES.md``); once one is latched, frames from
other addresses are foreign. A listening transport (no fixed remote) sends to its partners, and before one is latched
to its configured ``remotes`` (PX4 SITL: UDP 14540). A transport with a fixed remote (``udpout``) always sends there;
its partner (the address the vehicle answers from, which a host name, a broadcast address or a router may make
differ from the remote) only filters what is received.
"""

from __future__ import annotations

import os
import socket
import threading
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

MAGIC_V1, MAGIC_V2 = 0xFE, 0xFD
HEADER_V1, HEADER_V2 = 6, 10
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
#: The longest MAVLink frame, bytes (MAVLink 2, 255-byte payload, signed).
MAX_FRAME = HEADER_V2 + 255 + 2 + SIGNATURE_LEN


class LinkError(ValueError):
    """A URL, key or device that cannot be used (one line)."""


# ------------------------------------------------------------------------------------------------ frames
@dataclass
class Parsed:
    """What one :meth:`FrameParser.feed` found.

    messages : decoded pymavlink messages (valid CRC; valid signature when the parser's ``mav`` has a key).
    garbage_bytes : bytes not part of any frame with a valid CRC (stray bytes, corrupted or unknown frames; on a
        datagram also an incomplete frame at its end).  garbage_runs : maximal runs of such bytes.
    bad_signature, unsigned_rejected : frames with a valid CRC refused by signing (signed with another key, replayed
        or reordered / unsigned while a key is set).  undecodable : frames with a valid CRC pymavlink cannot unpack.
    """

    messages: list
    garbage_bytes: int = 0
    garbage_runs: int = 0
    bad_signature: int = 0
    unsigned_rejected: int = 0
    undecodable: int = 0


class FrameParser:
    """MAVLink 1/2 frames out of datagrams or a byte stream (see the module docstring), decoded by ``mav``.

    ``mav``: a ``pymavlink`` ``MAVLink`` object (its ``decode`` checks the signature with its signing state).
    """

    def __init__(self, mav):
        self.mav = mav
        self._tail = b""           # byte streams only: an incomplete candidate frame waiting for more bytes

    def feed(self, data: bytes, *, datagram: bool) -> Parsed:
        """Parse ``data``: one whole datagram (``datagram=True``, nothing kept), or the next bytes of a stream."""
        buf = bytes(data) if datagram else self._tail + bytes(data)
        out = Parsed([])
        n = len(buf)
        i = 0
        run = 0                    # length of the garbage run in progress
        while i < n:
            j = _next_magic(buf, i)
            if j < 0:
                run += n - i
                i = n
                break
            run += j - i
            i = j
            size = self._candidate(buf, i)
            if size is None:                       # the buffer ends inside the candidate
                if not datagram:
                    break                          # a stream: wait for the rest
                size = 0                           # a datagram: it never comes
            if size <= 0 or not self._decode(buf[i:i + size], out):   # not a frame here: one byte on
                run += 1
                i += 1
                continue
            if run:
                out.garbage_bytes += run
                out.garbage_runs += 1
                run = 0
            i += size
        if run:
            out.garbage_bytes += run
            out.garbage_runs += 1
        self._tail = b"" if datagram else buf[i:]
        return out

    @staticmethod
    def _candidate(buf: bytes, i: int) -> int | None:
        """Size of the frame a start byte at ``buf[i]`` announces, if its header is plausible (a known message id, a
        payload no longer than that message's); 0: not a frame; None: ``buf`` ends before the frame does."""
        n = len(buf) - i
        if buf[i] == MAGIC_V2:
            if n < HEADER_V2:
                return None
            plen, iflags = buf[i + 1], buf[i + 2]
            if iflags & ~IFLAG_SIGNED:
                return 0
            msg_id = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
            size = HEADER_V2 + plen + 2 + (SIGNATURE_LEN if iflags & IFLAG_SIGNED else 0)
        else:
            if n < HEADER_V1:
                return None
            plen, msg_id = buf[i + 1], buf[i + 5]
            size = HEADER_V1 + plen + 2
        cls = mavlink.mavlink_map.get(msg_id)
        if cls is None or plen > cls.unpacker.size:
            return 0                               # an id outside the dialect, or a payload longer than the message's
        return None if n < size else size

    def _decode(self, frame: bytes, out: Parsed) -> bool:
        """Decode one candidate frame into ``out``; False if its CRC is wrong (not a frame: the caller moves on).

        pymavlink's ``decode`` checks the CRC (with CRC_EXTRA) before the signature, so a corrupted candidate never
        touches the signing state."""
        try:
            m = self.mav.decode(bytearray(frame))
        except mavlink.MAVError as e:
            text = str(e)
            if "CRC" in text:
                return False
            if "signature" in text.lower():
                if frame[0] == MAGIC_V2 and frame[2] & IFLAG_SIGNED:
                    out.bad_signature += 1
                else:
                    out.unsigned_rejected += 1
            else:
                out.undecodable += 1
            return True
        except Exception:  # pymavlink raises others on some absurd payloads (valid CRC)
            out.undecodable += 1
            return True
        out.messages.append(m)
        return True


def _next_magic(buf: bytes, i: int) -> int:
    a, b = buf.find(MAGIC_V2, i), buf.find(MAGIC_V1, i)
    if a < 0:
        return b
    if b < 0:
        return a
    return min(a, b)


# ------------------------------------------------------------------------------------------- transports
class UdpTransport:
    """One UDP socket with latched partners (module docstring): ``remote`` fixed (udpout: always send there), or listening.

    bind : (host, port) to bind (port 0: any free one).  remote : (host, port) to send to, or None (listen).
    remotes : where a listening transport sends before a partner is latched (PX4 SITL: 127.0.0.1:14540).
    max_partners : how many partners it latches (PX4: 1); the first ones stay, never evicted.
    """

    datagrams = True

    def __init__(self, bind=("0.0.0.0", 0), remote=None, *, remotes=(), max_partners: int = 1):
        if int(max_partners) < 1:
            raise ValueError(f"max_partners must be at least 1, got {max_partners}")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.fixed_remote = tuple(remote) if remote is not None else None
        self.remotes = [tuple(r) for r in remotes]
        self.max_partners = int(max_partners)
        self.partners: list[tuple] = []
        self._lock = threading.Lock()

    # -------------------------------------------------------------- partners
    @property
    def listening(self) -> bool:
        """True when the partners are latched from what arrives (no fixed remote)."""
        return self.fixed_remote is None

    @property
    def peer(self):
        """Where we send: the fixed remote, else the first partner (None: nobody latched yet)."""
        if self.fixed_remote is not None:
            return self.fixed_remote
        return self.partners[0] if self.partners else None

    def is_partner(self, addr) -> bool:
        return addr in self.partners

    def can_latch(self) -> bool:
        return len(self.partners) < self.max_partners

    def latch(self, addr) -> bool:
        """Make ``addr`` a partner (if a slot is free); whether it is one now."""
        with self._lock:
            if addr in self.partners:
                return True
            if not self.can_latch():
                return False
            self.partners.append(tuple(addr))
            return True

    def unlatch(self) -> None:
        """Forget every partner (a reboot): listening, send to the configured remotes again until someone valid speaks."""
        with self._lock:
            self.partners = []

    # -------------------------------------------------------------- I/O
    @property
    def local_address(self):
        return self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, data: bytes) -> bool:
        """Send one datagram to the fixed remote, else to every partner, else to the configured remotes."""
        if self.fixed_remote is not None:
            targets = (self.fixed_remote,)
        else:
            targets = tuple(self.partners) or tuple(self.remotes)
        ok = False
        for addr in targets:
            try:
                self.sock.sendto(data, addr)
                ok = True
            except OSError:  # ECONNREFUSED from an earlier datagram, buffer full: UDP may lose packets
                pass
        return ok

    def read(self) -> list[tuple[bytes, tuple]]:
        """Every datagram waiting, with its source address."""
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:  # ICMP port unreachable reported on a later call
                return out
            out.append((data, addr))

    def close(self) -> None:
        self.sock.close()


class TcpTransport:
    """A TCP client (a byte stream: frames may span reads)."""

    datagrams = False
    listening = False

    def __init__(self, host: str, port: int, timeout_s: float = 5.0):
        self.sock = socket.create_connection((host, port), timeout=timeout_s)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)
        self.peer = (host, port)
        self._lock = threading.Lock()

    def is_partner(self, addr) -> bool:
        return True

    @property
    def local_address(self):
        return self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, data: bytes) -> bool:
        with self._lock:
            try:
                self.sock.setblocking(True)
                self.sock.sendall(data)
                return True
            except OSError:
                return False
            finally:
                self.sock.setblocking(False)

    def read(self) -> list[tuple[bytes, tuple]]:
        out = []
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                return out
            if not data:
                return out
            out.append((data, self.peer))

    def close(self) -> None:
        self.sock.close()


class SerialTransport:
    """A serial port (a byte stream; needs pyserial)."""

    datagrams = False
    listening = False

    def __init__(self, device: str, baud: int):
        try:
            import serial
        except ImportError:
            raise LinkError("serial links need pyserial (pip install pyserial)") from None
        self.port = serial.Serial(device, baud, timeout=0, write_timeout=0.1)
        self.peer = device
        self.local_address = device

    def is_partner(self, addr) -> bool:
        return True

    def fileno(self) -> int:
        return self.port.fileno()

    def send(self, data: bytes) -> bool:
        try:
            self.port.write(data)
            return True
        except Exception:  # serial.SerialTimeoutException and OS errors
            return False

    def read(self) -> list[tuple[bytes, str]]:
        n = self.port.in_waiting
        return [(self.port.read(n), self.peer)] if n else []

    def close(self) -> None:
        self.port.close()


__all__ = ["MAX_FRAME", "FrameParser", "LinkError", "Parsed", "SerialTransport", "TcpTransport", "UdpTransport", "mavlink"]
