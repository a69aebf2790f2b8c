"""A MAVLink 2 connection by URL: UDP (listen or send), TCP, serial; signing; sysid/compid pinning; partner latching.

We use pymavlink's generated MAVLink 2 ``common`` dialect (``pymavlink.dialects.v20.common``) for packing and
decoding, and our own transports and framing (:mod:`flightsamp.bridge.transport`), so no process-wide state of
``pymavlink.mavutil`` changes (``mavutil`` switches the dialect globally on import and with ``dialect=``). The only
global we touch is ``MAVLINK20=1`` in the environment, set (if unset) before pymavlink is imported, as pymavlink
needs it for MAVLink 2. The SIL vehicle (:mod:`flightsamp.sim.sitl.vehicle`) is a :class:`Link` over the same
:class:`~flightsamp.bridge.transport.UdpTransport`, with ``latch="first"``.

Who is heard
------------
Only *valid* frames count: a valid CRC and, when a signing key is set, a valid signature. Garbage (bytes outside
such frames), refused signatures and frames from others are dropped and counted (:class:`LinkStats`); none of them
ever changes where we send. A UDP link latches its partner from valid frames only: ``latch="heartbeat"`` (the
default, the bridge's link to PX4) on the first valid HEARTBEAT from the pinned (sysid, compid), or without a pin
from an autopilot (component 1, autopilot not MAV_AUTOPILOT_INVALID); ``latch="first"`` (the vehicle, as PX4) on
the first valid frame of any kind. Until then valid frames from anyone are delivered (pin permitting); once a
partner is latched, frames from other addresses or another system id are *foreign*: counted, not delivered. A
listening link (``udp://``, ``udpin://``) sends to its partner; ``udpout`` always sends to its fixed remote.

URLs
----
``udp://:14540`` or ``udpin://HOST:PORT``   listen, latch the vehicle (above) and send to it (PX4 SITL's API link: PX4 sends to 14540).
``udpout://HOST:PORT``                     send to HOST:PORT from an ephemeral port (``udpout://127.0.0.1:0`` is invalid).
``tcp://HOST:PORT``                        TCP client (PX4 SITL's TCP port, a serial-to-TCP bridge).
``serial:///dev/ttyACM0:921600``           serial port at a baud rate (needs ``pyserial``).

>>> Link.parse_url("udp://:14540")
('udpin', '0.0.0.0', 14540)
"""

from __future__ import annotations

import logging
import select
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from flightsamp.bridge.transport import FrameParser, LinkError, SerialTransport, TcpTransport, UdpTransport, mavlink

log = logging.getLogger(__name__)

#: Seconds between 1970-01-01 and 2015-01-01 (the MAVLink signing epoch).
SIGNING_EPOCH_S = 1420070400


# ------------------------------------------------------------------------------------------------- link
@dataclass
class LinkStats:
    """Counters of a link (monotone), ``fly``'s ``link`` in its result and ``--json``.

    sent, send_failed : messages handed to the transport, and those it could not send.
    received : valid messages delivered (from the partner / pinned system).
    datagrams : datagrams (UDP) or reads (TCP, serial) received.
    garbage_datagrams, garbage_bytes : datagrams/reads holding bytes outside any frame with a valid CRC, and those
        bytes (stray start bytes, corrupted frames, unknown message ids, a frame cut by the datagram's end).
    bad_data : runs of garbage bytes and valid-CRC frames pymavlink cannot decode.
    bad_signature : frames signed with another key, replayed or reordered.  unsigned_rejected : unsigned frames while
        a key is set.
    foreign : valid frames from a system/component other than the pinned one, or (once a partner is latched) from
        another address or system id than the partner's.
    foreign_peers : source addresses other than the partner that sent anything (garbage included; the first 4096).
    """

    sent: int = 0
    send_failed: int = 0
    received: int = 0
    datagrams: int = 0
    garbage_datagrams: int = 0
    garbage_bytes: int = 0
    bad_data: int = 0
    bad_signature: int = 0
    unsigned_rejected: int = 0
    foreign: int = 0
    foreign_peers: int = 0


#: How many distinct source addresses a link remembers for ``LinkStats.foreign_peers``.
MAX_TRACKED_PEERS = 4096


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
    latch : how a UDP transport learns its partner from valid frames (module docstring): "heartbeat", "first", or
        None (the default: "heartbeat" over UDP; TCP and serial have one peer and nothing to latch).
    """

    LATCH_MODES = ("heartbeat", "first")

    def __init__(self, transport, *, sysid: int = 255, compid: int = 190, signing_key: bytes | None = None, link_id: int = 0,
                 pin: tuple[int, int] | None = None, latch: str | None = None):
        self.transport = transport
        self.mav = _MAVLink(_Writer(self), srcSystem=sysid, srcComponent=compid)
        self.parser = FrameParser(self.mav)
        self.stats = LinkStats()
        self._send_lock = threading.Lock()
        self.pinned = pin
        latches = hasattr(transport, "latch")
        if latch is None:
            latch = "heartbeat" if latches else None
        if latch is not None and latch not in self.LATCH_MODES:
            raise LinkError(f"latch must be one of {self.LATCH_MODES} or None, got {latch!r}")
        self.latch = latch if latches else None
        self.partner_sysids: dict = {}      # latched partner address -> its system id
        self._seen: set = set()             # source addresses (for LinkStats.foreign_peers)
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
    def open(cls, url: str, *, local_port: int = 0, **kw) -> Link:
        """The link of ``url``; ``local_port``: the UDP port a ``udpout`` link sends from (0: ephemeral). PX4 latches
        the first sender's address, so a client that reconnects to the same vehicle sends from the same port."""
        kind, a, b = cls.parse_url(url)
        if kind == "udpin":
            t = UdpTransport(bind=(a, b))
        elif kind == "udpout":
            t = UdpTransport(bind=("0.0.0.0", int(local_port)), remote=(a, b))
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

    @property
    def partner(self):
        """The first latched partner's address (None: none yet; TCP, serial: the peer)."""
        t = self.transport
        if hasattr(t, "partners"):
            return t.partners[0] if t.partners else None
        return getattr(t, "peer", None)

    def unlatch(self) -> None:
        """Forget the latched partners (a rebooted vehicle does): the next valid sender is latched again."""
        if hasattr(self.transport, "unlatch"):
            self.transport.unlatch()
        self.partner_sysids.clear()

    def recv(self, timeout_s: float = 0.0) -> list:
        """Valid messages received within ``timeout_s`` (all that are waiting; [] on timeout). Never raises on bad input.

        Each UDP datagram is parsed on its own; garbage, refused signatures and foreign frames are counted in
        :attr:`stats` and dropped (module docstring).
        """
        if timeout_s > 0 and not self.wait_readable(timeout_s):
            return []
        out = []
        st = self.stats
        datagrams = bool(getattr(self.transport, "datagrams", False))
        for data, addr in self.transport.read():
            st.datagrams += 1
            p = self.parser.feed(data, datagram=datagrams)
            if p.garbage_bytes:
                st.garbage_datagrams += 1
                st.garbage_bytes += p.garbage_bytes
            st.bad_data += p.garbage_runs + p.undecodable
            st.bad_signature += p.bad_signature
            st.unsigned_rejected += p.unsigned_rejected
            for m in p.messages:
                if self._accept(m, addr):
                    st.received += 1
                    out.append(m)
            if addr not in self._seen and len(self._seen) < MAX_TRACKED_PEERS:
                self._seen.add(addr)
        if self._seen:
            st.foreign_peers = sum(1 for a in self._seen if not self.transport.is_partner(a))
        return out

    def _accept(self, m, addr) -> bool:
        """Whether a valid message ``m`` from ``addr`` is delivered (latching its sender first if it may)."""
        src = (m.get_srcSystem(), m.get_srcComponent())
        t = self.transport
        if self.latch is not None:
            if not t.is_partner(addr) and t.can_latch() and self._latches(m, src):
                t.latch(addr)
                self.partner_sysids[addr] = src[0]
                log.info("link: partner %s:%s latched (sysid %d compid %d, %s)", addr[0], addr[1], src[0], src[1], m.get_type())
            if t.partners:
                if not t.is_partner(addr) or self.partner_sysids.get(addr, src[0]) != src[0]:
                    self.stats.foreign += 1
                    return False
        if self.pinned is not None and src != self.pinned:
            self.stats.foreign += 1
            return False
        return True

    def _latches(self, m, src) -> bool:
        if self.latch == "first":
            return self.pinned is None or src == self.pinned
        if m.get_type() != "HEARTBEAT":
            return False
        if self.pinned is not None:
            return src == self.pinned
        return src[1] == mavlink.MAV_COMP_ID_AUTOPILOT1 and m.autopilot != mavlink.MAV_AUTOPILOT_INVALID

    def close(self) -> None:
        self.transport.close()

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["Link", "LinkError", "LinkStats", "FrameParser", "UdpTransport", "TcpTransport", "SerialTransport", "load_signing_key", "mavlink"]
