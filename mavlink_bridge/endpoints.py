"""Links and sockets: UDP out, UDP listen, TCP server.

A :class:`Link` is one MAVLink conversation: its own pymavlink ``MAVLink``
object (MAVLink 2, common dialect) for sequence numbers, parsing and signing,
and a way to put bytes on the wire. :class:`Network` owns the sockets and
turns what arrives into ``(link, bytes, is_datagram)``.

- ``--out udp:HOST:PORT`` (default 127.0.0.1:14550 and 127.0.0.1:14540): the
  vehicle sends to these from one UDP socket; whoever answers from that
  address is the same link.
- A ``--out`` destination that writes to a ``--listen`` socket from its own
  address is still its out link (one stream, from the out socket, not two).
- Any other peer that writes to one of our UDP sockets (the out socket or a
  ``--listen`` socket) becomes a link of its own and is sent the full stream
  until it has been silent for :data:`PEER_TIMEOUT_S`.
- ``--tcp HOST:PORT``: a TCP server; each connection is a link. A connection
  whose send buffer is full loses packets (counted), never blocks the loop.

Sockets never block. Receiving drains at most a bounded number of datagrams per
call, and the runner handles them within a time budget (``runner.INPUT_BUDGET_S``),
so a flood cannot starve the message schedule; what the kernel drops when its
queue overflows is counted through ``SO_RXQ_OVFL`` where available.
"""

from __future__ import annotations

import errno
import logging
import select
import socket
import struct
import time
from collections import deque

from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge.framing import pack_v2
from sitl.errors import HeliSitlError

log = logging.getLogger("heli_sitl.link")

#: A UDP peer that has not written for this long stops getting the stream (s).
PEER_TIMEOUT_S = 10.0
#: At most this many UDP peers at once (the oldest is dropped).
MAX_PEERS = 32
#: At most this many TCP clients at once (more are refused).
MAX_TCP_CLIENTS = 16
#: At most this many queued bytes per TCP connection before packets are dropped.
TCP_MAX_BACKLOG = 1 << 20
#: Datagrams read per socket per poll.
RX_BATCH = 256

_SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)

#: MAVLink 2 signing timestamps count 10 us since 2015-01-01T00:00:00Z.
_SIGNING_EPOCH_S = 1_420_070_400


class EndpointError(HeliSitlError):
    """An address cannot be parsed or a socket cannot be opened."""


def parse_address(text: str, default_scheme: str = "udp") -> tuple[str, str, int]:
    """``"udp:HOST:PORT"``, ``"tcp:HOST:PORT"`` or ``"HOST:PORT"`` -> (scheme, host, port)."""
    s = text.strip()
    scheme = default_scheme
    for prefix in ("udpout:", "udpin:", "udp:", "tcp:"):
        if s.lower().startswith(prefix):
            scheme = "tcp" if prefix == "tcp:" else "udp"
            s = s[len(prefix):]
            break
    if s.startswith("//"):
        s = s[2:]
    host, sep, port = s.rpartition(":")
    if not sep or not host:
        raise EndpointError(f"address {text!r} must be [udp:|tcp:]HOST:PORT")
    try:
        port_n = int(port)
    except ValueError:
        raise EndpointError(f"address {text!r}: port {port!r} is not a number") from None
    if not 0 <= port_n <= 65535:
        raise EndpointError(f"address {text!r}: port out of range")
    return scheme, host.strip("[]"), port_n


#: Largest datagram the vehicle sends (fits an Ethernet MTU without fragmentation).
MAX_DATAGRAM_BYTES = 1400


class Link:
    """One MAVLink conversation (a UDP destination or peer, or a TCP connection)."""

    _next_link_id = 0

    def __init__(self, name: str, sysid: int, compid: int, signing_key: bytes | None, sender):
        self.name = name
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        if signing_key is not None:
            sg = self.mav.signing
            sg.secret_key = signing_key
            sg.sign_outgoing = True
            sg.link_id = Link._next_link_id & 0xFF
            sg.timestamp = int((time.time() - _SIGNING_EPOCH_S) * 100_000)
            # accept everything in the parser; the vehicle decides (and counts) what to drop
            sg.allow_unsigned_callback = lambda mav, msg_id: True
        Link._next_link_id += 1
        self._sender = sender
        self.streaming = True
        self.last_rx = time.monotonic()
        self.param_queue: deque = deque()
        self.tx_packets = 0
        self.tx_dropped = 0
        self.rx_bytes = 0
        self._pending: list[bytes] = []
        self._pending_len = 0

    def send_msg(self, msg) -> None:
        """Queue one message; :meth:`flush` sends the queue.

        Packets queued within one pass of the vehicle loop leave together, several
        to a datagram (at most :data:`MAX_DATAGRAM_BYTES`), as MAVLink receivers
        parse any number of packets per datagram; this saves one system call per
        message.
        """
        buf = msg.pack(self.mav) if self.mav.signing.sign_outgoing else pack_v2(msg, self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        if self._pending_len + len(buf) > MAX_DATAGRAM_BYTES:
            self.flush()
        self._pending.append(buf)
        self._pending_len += len(buf)

    def flush(self) -> None:
        if not self._pending:
            return
        n = len(self._pending)
        data = b"".join(self._pending)
        self._pending.clear()
        self._pending_len = 0
        if self._sender(data):
            self.tx_packets += n
        else:
            self.tx_dropped += n


class _TcpConn:
    def __init__(self, sock: socket.socket, addr):
        self.sock = sock
        self.addr = addr
        self.out = bytearray()
        self.closed = False

    def send(self, buf: bytes) -> bool:
        if self.closed:
            return False
        if len(self.out) + len(buf) > TCP_MAX_BACKLOG:
            return False
        self.out += buf
        self.flush()
        return True

    def flush(self) -> None:
        while self.out and not self.closed:
            try:
                n = self.sock.send(self.out)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.closed = True
                return
            del self.out[:n]


class Network:
    """The vehicle's sockets and links.

    Parameters
    ----------
    sysid, compid : int
        Our MAVLink ids (each link's MAVLink object packs with them).
    outs : list of (host, port)
        UDP destinations streamed to from the out socket.
    listens : list of (host, port)
        UDP ports to bind; peers writing to them become links.
    tcp : (host, port) or None
        TCP server address.
    signing_key : bytes or None
        MAVLink 2 signing key for every link.
    """

    def __init__(self, sysid: int, compid: int, outs, listens=(), tcp=None, signing_key: bytes | None = None):
        self.sysid, self.compid, self.key = sysid, compid, signing_key
        self.links: list[Link] = []
        self._udp_links: dict[tuple, Link] = {}   # (sock fileno, addr) -> link
        self._fixed: set[tuple] = set()
        self._out_links: dict[tuple, Link] = {}   # --out destination addr -> its link
        self._tcp_links: dict[int, tuple[Link, _TcpConn]] = {}
        self._socks: list[socket.socket] = []
        self.kernel_dropped = 0
        self._ovfl_seen: dict[int, int] = {}
        self.out_sock = None
        self.listen_socks: list[socket.socket] = []
        self.tcp_server = None
        if outs:
            bind_host = "127.0.0.1" if all(_is_loopback(h) for h, _ in outs) else "0.0.0.0"
            self.out_sock = self._udp_socket((bind_host, 0))
            for host, port in outs:
                try:
                    addr = (socket.gethostbyname(host), port)
                except (socket.gaierror, UnicodeError):
                    self.close()
                    raise EndpointError(f"--out {host}:{port}: host {host!r} cannot be resolved") from None
                if port == 0:
                    self.close()
                    raise EndpointError(f"--out {host}:{port}: port 0 is no destination")
                key = (self.out_sock.fileno(), addr)
                link = self._new_link(f"udp-out {addr[0]}:{addr[1]}", self._udp_sender(self.out_sock, addr))
                self._udp_links[key] = link
                self._fixed.add(key)
                self._out_links.setdefault(addr, link)
        for host, port in listens:
            s = self._udp_socket((host, port))
            self.listen_socks.append(s)
            log.info("listening for MAVLink on udp %s:%d", *s.getsockname()[:2])
        if tcp is not None:
            self.tcp_server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.tcp_server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                self.tcp_server.bind(tcp)
            except OSError as exc:
                self.tcp_server.close()
                self.close()
                raise EndpointError(f"cannot open TCP server on {tcp[0]}:{tcp[1]}: {exc.strerror}") from None
            self.tcp_server.listen(8)
            self.tcp_server.setblocking(False)
            self._socks.append(self.tcp_server)
            log.info("TCP server on %s:%d", *self.tcp_server.getsockname()[:2])

    # -- construction helpers
    def _udp_socket(self, addr) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.setsockopt(socket.SOL_SOCKET, _SO_RXQ_OVFL, 1)
        except OSError:
            pass
        try:
            s.bind(addr)
        except OSError as exc:
            s.close()
            self.close()
            raise EndpointError(f"cannot bind UDP {addr[0]}:{addr[1]}: {exc.strerror}") from None
        s.setblocking(False)
        self._socks.append(s)
        return s

    def _udp_sender(self, sock, addr):
        def send(buf: bytes) -> bool:
            try:
                sock.sendto(buf, addr)
                return True
            except (BlockingIOError, InterruptedError):
                return False
            except OSError as exc:
                if exc.errno in (errno.ECONNREFUSED, errno.ENETUNREACH, errno.EHOSTUNREACH):
                    return False
                return False
        return send

    def _new_link(self, name: str, sender) -> Link:
        link = Link(name, self.sysid, self.compid, self.key, sender)
        self.links.append(link)
        return link

    # -- addresses for tests and logs
    def udp_addresses(self) -> list[tuple[str, int]]:
        socks = ([self.out_sock] if self.out_sock else []) + self.listen_socks
        return [s.getsockname()[:2] for s in socks]

    def tcp_address(self):
        return self.tcp_server.getsockname()[:2] if self.tcp_server else None

    def peer_count(self) -> int:
        """Links that have written to us in the last PEER_TIMEOUT_S (the status line's "peers")."""
        now = time.monotonic()
        return sum(1 for link in self.links if link.rx_bytes and now - link.last_rx < PEER_TIMEOUT_S)

    # -- the loop's calls
    def poll(self, timeout_s: float) -> list[tuple[Link, bytes, bool]]:
        """Wait up to ``timeout_s`` for input; return ``(link, data, is_datagram)`` items."""
        socks = self._socks + [c.sock for _, c in self._tcp_links.values()]
        wsocks = [c.sock for _, c in self._tcp_links.values() if c.out]
        try:
            r, w, _ = select.select(socks, wsocks, [], max(0.0, timeout_s))
        except (InterruptedError, ValueError, OSError):
            return []
        for s in w:
            entry = self._tcp_links.get(s.fileno())
            if entry:
                entry[1].flush()
        out = []
        for s in r:
            if s is self.tcp_server:
                self._accept()
            elif s.type == socket.SOCK_DGRAM:
                self._read_udp(s, out)
            else:
                self._read_tcp(s, out)
        return out

    def _accept(self) -> None:
        try:
            conn, addr = self.tcp_server.accept()
        except OSError:
            return
        if len(self._tcp_links) >= MAX_TCP_CLIENTS:
            log.warning("TCP client from %s:%d refused: already %d connected", addr[0], addr[1], MAX_TCP_CLIENTS)
            conn.close()
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        tc = _TcpConn(conn, addr)
        link = self._new_link(f"tcp {addr[0]}:{addr[1]}", tc.send)
        self._tcp_links[conn.fileno()] = (link, tc)
        log.info("TCP client connected from %s:%d", *addr[:2])

    def _read_udp(self, s: socket.socket, out: list) -> None:
        fileno = s.fileno()
        for _ in range(RX_BATCH):
            try:
                data, anc, _flags, addr = s.recvmsg(65535, socket.CMSG_SPACE(4))
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            for level, kind, cdata in anc:
                if level == socket.SOL_SOCKET and kind == _SO_RXQ_OVFL and len(cdata) >= 4:
                    total = struct.unpack("I", cdata[:4])[0]
                    prev = self._ovfl_seen.get(fileno, 0)
                    if total > prev:
                        self.kernel_dropped += total - prev
                        self._ovfl_seen[fileno] = total
            key = (fileno, addr[:2])
            link = self._udp_links.get(key)
            if link is None:
                # an --out destination writing to a --listen port is the same peer: keep it on its
                # out link (streamed from the out socket) rather than streaming to it twice
                link = self._out_links.get(addr[:2])
            if link is None:
                link = self._add_peer(s, key, addr[:2])
            link.last_rx = time.monotonic()
            link.streaming = True
            link.rx_bytes += len(data)
            out.append((link, data, True))

    def _add_peer(self, s, key, addr) -> Link:
        peers = [k for k in self._udp_links if k not in self._fixed]
        if len(peers) >= MAX_PEERS:
            oldest = min(peers, key=lambda k: self._udp_links[k].last_rx)
            self._drop_udp(oldest)
        link = self._new_link(f"udp-peer {addr[0]}:{addr[1]}", self._udp_sender(s, addr))
        self._udp_links[key] = link
        log.info("new UDP peer %s:%d", *addr)
        return link

    def _drop_udp(self, key) -> None:
        link = self._udp_links.pop(key, None)
        if link is not None and link in self.links:
            self.links.remove(link)

    def _read_tcp(self, s: socket.socket, out: list) -> None:
        entry = self._tcp_links.get(s.fileno())
        if entry is None:
            return
        link, tc = entry
        try:
            data = s.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._close_tcp(s.fileno())
            return
        link.last_rx = time.monotonic()
        link.rx_bytes += len(data)
        out.append((link, data, False))

    def _close_tcp(self, fileno: int) -> None:
        link, tc = self._tcp_links.pop(fileno)
        tc.closed = True
        try:
            tc.sock.close()
        except OSError:
            pass
        if link in self.links:
            self.links.remove(link)
        log.info("TCP client %s:%d disconnected", *tc.addr[:2])

    def flush(self) -> None:
        """Send what every link has queued."""
        for link in self.links:
            link.flush()

    def housekeeping(self) -> None:
        """Forget silent UDP peers and closed TCP connections."""
        now = time.monotonic()
        for key in [k for k, link in self._udp_links.items()
                    if k not in self._fixed and now - link.last_rx > PEER_TIMEOUT_S]:
            log.info("UDP peer %s silent for %.0f s: stop streaming to it", self._udp_links[key].name, PEER_TIMEOUT_S)
            self._drop_udp(key)
        for fileno in [f for f, (_, tc) in self._tcp_links.items() if tc.closed]:
            self._close_tcp(fileno)

    def tx_dropped(self) -> int:
        return sum(link.tx_dropped for link in self.links)

    def close(self) -> None:
        for fileno in list(self._tcp_links):
            self._close_tcp(fileno)
        for s in self._socks:
            try:
                s.close()
            except OSError:
                pass
        self._socks.clear()


def _is_loopback(host: str) -> bool:
    return host in ("localhost",) or host.startswith("127.")
