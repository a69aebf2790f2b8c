"""A MAVLink 2 connection by URL: UDP (listen or send), TCP, serial; signing; sysid/compid pinning.

We use pymavlink's generated MAVLink 2 ``common`` dialect (``pymavlink.dialects.v20.common``) for packing and
parsing, and our own transports, so no process-wide state of ``pymavlink.mavutil`` changes (``mavutil`` switches
the dialect globally on import and with ``dialect=``). The only global we touch is ``MAVLINK20=1`` in the
environment, set (if unset) before pymavlink is imported, as pymavlink needs it for MAVLink 2.

URLs
----
``udp://:14540`` or ``udpin://HOST:PORT``   listen, reply to whoever spoke last (the PX4 SITL API link: PX4 sends to 14540).
``udpout://HOST:PORT``                     send to HOST:PORT from an ephemeral port (``udpout://127.0.0.1:0`` is invalid).
``tcp://HOST:PORT``                        TCP client (PX4 SITL's TCP port, a serial-to-TCP bridge).
``serial:///dev/ttyACM0:921600``           serial port at a baud rate (needs ``pyserial``).

>>> Link.parse_url("udp://:14540")
('udpin', '0.0.0.0', 14540)
"""

from __future__ import annotations

import logging
import os
import select
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

log = logging.getLogger(__name__)

#: Seconds between 1970-01-01 and 2015-01-01 (the MAVLink signing epoch).
SIGNING_EPOCH_S = 1420070400


class LinkError(ValueError):
    """A URL or key that cannot be used (one line)."""


# ------------------------------------------------------------------------------------------- transports
class UdpTransport:
    """A UDP socket: bound (listen) or connected to a fixed remote; replies go to the last sender when listening."""

    def __init__(self, bind=("0.0.0.0", 0), remote=None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.fixed_remote = remote
        self.peer = remote

    @property
    def local_address(self):
        return self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, data: bytes) -> bool:
        if self.peer is None:
            return False
        try:
            self.sock.sendto(data, self.peer)
            return True
        except OSError:  # ECONNREFUSED from an earlier datagram, buffer full: UDP may lose packets
            return False

    def read(self) -> list[bytes]:
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:  # ICMP port unreachable reported on a later call
                return out
            if self.fixed_remote is None:
                self.peer = addr
            out.append(data)

    def close(self) -> None:
        self.sock.close()


class TcpTransport:
    def __init__(self, host: str, port: int, timeout_s: float = 5.0):
        self.sock = socket.create_connection((host, port), timeout=timeout_s)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)
        self.peer = (host, port)
        self._lock = threading.Lock()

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

    def read(self) -> list[bytes]:
        out = []
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return out
            if not data:
                return out
            out.append(data)

    def close(self) -> None:
        self.sock.close()


class SerialTransport:
    def __init__(self, device: str, baud: int):
        try:
            import serial
        except ImportError:
            raise LinkError("serial links need pyserial (pip install pyserial)") from None
        self.port = serial.Serial(device, baud, timeout=0, write_timeout=0.1)
        self.peer = device
        self.local_address = device

    def fileno(self) -> int:
        return self.port.fileno()

    def send(self, data: bytes) -> bool:
        try:
            self.port.write(data)
            return True
        except Exception:  # serial.SerialTimeoutException and OS errors
            return False

    def read(self) -> list[bytes]:
        n = self.port.in_waiting
        return [self.port.read(n)] if n else []

    def close(self) -> None:
        self.port.close()


# ------------------------------------------------------------------------------------------------- link
@dataclass
class LinkStats:
    """Counters of a link (monotone)."""

    sent: int = 0
    send_failed: int = 0
    received: int = 0
    bad_data: int = 0          # CRC errors, garbage, unknown messages
    bad_signature: int = 0     # signed with another key, or replayed
    unsigned_rejected: int = 0
    foreign: int = 0           # from a sysid/compid other than the pinned one


def load_signing_key(path) -> bytes:
    """A 32-byte signing key from a file: 64 hex digits, or 32 raw bytes."""
    raw = Path(path).read_bytes()
    text = raw.strip()
    try:
        if len(text) == 64:
            return bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        pass
    if len(raw) == 32:
        return raw
    raise LinkError(f"{path}: a signing key is 64 hex digits or 32 bytes, got {len(raw)} bytes")


class _MAVLink(mavlink.MAVLink):
    """pymavlink's MAVLink 2 parser with the signature checked before its timestamp is trusted.

    pymavlink (``check_signature``) records a stream's timestamp *before* it compares the signature, so one forged
    packet (any key) with a far-future timestamp and the victim's (link id, sysid, compid) makes every genuine packet
    after it "old" and rejected: a denial of service by anyone on the link. Here a packet moves the stream's
    timestamp only once its signature is valid (MAVLink 2 signing spec: the timestamp of *accepted* packets).
    """

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        import hashlib

        s = self.signing
        h = hashlib.new("sha256")
        h.update(s.secret_key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            return False
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        key = (msgbuf[-13], srcSystem, srcComponent)
        last = s.stream_timestamps.get(key)
        if last is not None and timestamp <= last:
            return False                       # replayed or reordered
        if last is None and timestamp + 6000 * 1000 < s.timestamp:
            return False                       # a new stream more than a minute old
        s.stream_timestamps[key] = timestamp
        s.timestamp = max(s.timestamp, timestamp)
        return True


class _Writer:
    def __init__(self, link):
        self.link = link

    def write(self, data):
        self.link._write(bytes(data))


class Link:
    """A MAVLink 2 endpoint over one transport.

    Parameters
    ----------
    transport : UdpTransport, TcpTransport or SerialTransport (see :meth:`open`).
    sysid, compid : our own system and component ids (255/190: a ground station / onboard companion).
    signing_key : 32 bytes: sign what we send, accept only correctly signed messages (unsigned and foreign-key
        packets are rejected and counted).
    link_id : signing link id.
    pin : (sysid, compid) of the peer whose messages are accepted (others dropped and counted); None accepts all
        (use :meth:`pin_to` after the handshake).
    """

    def __init__(self, transport, *, sysid: int = 255, compid: int = 190, signing_key: bytes | None = None, link_id: int = 0,
                 pin: tuple[int, int] | None = None):
        self.transport = transport
        self.mav = _MAVLink(_Writer(self), srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.stats = LinkStats()
        self._send_lock = threading.Lock()
        self.pinned = pin
        if signing_key is not None:
            self.enable_signing(signing_key, link_id)

    # -------------------------------------------------------------- construction
    @staticmethod
    def parse_url(url: str) -> tuple:
        """(kind, host or device, port or baud) of a connection URL."""
        scheme, sep, rest = url.partition("://")
        if not sep:
            raise LinkError(f"{url!r}: expected SCHEME://…, e.g. udp://:14540, udpout://127.0.0.1:14580, tcp://host:5760, serial:///dev/ttyACM0:921600")
        if scheme in ("udp", "udpin", "udpout", "tcp"):
            host, _, port = rest.rpartition(":")
            try:
                port = int(port)
            except ValueError:
                raise LinkError(f"{url!r}: port must be a number") from None
            if not 0 <= port < 65536:
                raise LinkError(f"{url!r}: port out of range")
            kind = "udpin" if scheme == "udp" else scheme
            if kind != "udpin" and (not host or port == 0):
                raise LinkError(f"{url!r}: {scheme} needs HOST:PORT")
            return kind, host or "0.0.0.0", port
        if scheme == "serial":
            dev, _, baud = rest.rpartition(":")
            if not dev:
                dev, baud = rest, "57600"
            try:
                return "serial", dev, int(baud)
            except ValueError:
                raise LinkError(f"{url!r}: baud must be a number") from None
        raise LinkError(f"{url!r}: unknown scheme {scheme!r} (udp, udpin, udpout, tcp, serial)")

    @classmethod
    def open(cls, url: str, **kw) -> Link:
        kind, a, b = cls.parse_url(url)
        if kind == "udpin":
            t = UdpTransport(bind=(a, b))
        elif kind == "udpout":
            t = UdpTransport(bind=("0.0.0.0", 0), remote=(a, b))
        elif kind == "tcp":
            try:
                t = TcpTransport(a, b)
            except OSError as e:
                raise LinkError(f"{url}: {e}") from None
        else:
            t = SerialTransport(a, b)
        return cls(t, **kw)

    def enable_signing(self, key: bytes, link_id: int = 0) -> None:
        if len(key) != 32:
            raise LinkError(f"a MAVLink 2 signing key has 32 bytes, got {len(key)}")
        s = self.mav.signing
        s.secret_key = bytes(key)
        s.link_id = int(link_id)
        s.timestamp = int((time.time() - SIGNING_EPOCH_S) * 100_000)
        s.sign_outgoing = True
        s.allow_unsigned_callback = lambda mav, msg_id: False

    def pin_to(self, sysid: int, compid: int) -> None:
        """Accept messages from (sysid, compid) only from now on."""
        self.pinned = (int(sysid), int(compid))

    # -------------------------------------------------------------- I/O
    def fileno(self) -> int:
        return self.transport.fileno()

    @property
    def local_address(self):
        return self.transport.local_address

    def _write(self, data: bytes) -> None:
        if self.transport.send(data):
            self.stats.sent += 1
        else:
            self.stats.send_failed += 1

    def send(self, msg) -> None:
        """Pack (sign) and send a pymavlink message object (thread-safe)."""
        with self._send_lock:
            self.mav.send(msg)

    def wait_readable(self, timeout_s: float) -> bool:
        r, _, _ = select.select([self.transport], [], [], max(0.0, timeout_s))
        return bool(r)

    def recv(self, timeout_s: float = 0.0) -> list:
        """Messages received within ``timeout_s`` (all that are waiting; [] on timeout). Never raises on bad input."""
        if timeout_s > 0 and not self.wait_readable(timeout_s):
            return []
        out = []
        sig = self.mav.signing
        for data in self.transport.read():
            bad0, rej0 = sig.badsig_count, sig.reject_count
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:  # pymavlink raises on some malformed inputs even with robust parsing
                self.stats.bad_data += 1
                self.mav.buf = bytearray()
                self.mav.buf_index = 0
                continue
            self.stats.bad_signature += sig.badsig_count - bad0
            self.stats.unsigned_rejected += max(0, sig.reject_count - rej0 - (sig.badsig_count - bad0))
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    if "signature" not in str(getattr(m, "reason", "")).lower():
                        self.stats.bad_data += 1
                    continue
                if isinstance(m, mavlink.MAVLink_unknown):   # an id outside the dialect: its CRC cannot be checked
                    self.stats.bad_data += 1
                    continue
                if self.pinned is not None and (m.get_srcSystem(), m.get_srcComponent()) != self.pinned:
                    self.stats.foreign += 1
                    continue
                self.stats.received += 1
                out.append(m)
        return out

    def close(self) -> None:
        self.transport.close()

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["Link", "LinkError", "LinkStats", "UdpTransport", "TcpTransport", "SerialTransport", "load_signing_key", "mavlink"]
