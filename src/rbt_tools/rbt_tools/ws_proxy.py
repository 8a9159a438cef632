"""A TCP relay in front of the Foxglove SDK's WebSocket server that also admits ``foxglove.websocket.v1``.

``foxglove-sdk`` servers accept only the subprotocol ``foxglove.sdk.v1`` (HTTP 400 otherwise), while
older Foxglove Studio, Lichtblick and PlotJuggler releases, and clients written from the
ws-protocol specification, offer only its former name ``foxglove.websocket.v1`` for the same
protocol. The relay reads each connection's HTTP upgrade request, names the SDK's subprotocol
where the client offered only the old one (``rbt_tools.core.bridge.subprotocol_request``), names
the old one again in the server's answer, and from then on copies bytes both ways unchanged
(64 KiB reads: no per-frame work). Standard library only; one thread per direction and connection.
"""

from __future__ import annotations

import contextlib
import socket
import threading
from collections.abc import Callable

from rbt_tools.core.bridge import subprotocol_request, subprotocol_response

__all__ = ["SubprotocolRelay"]

_HEAD_LIMIT = 64 * 1024  # an HTTP head larger than this is refused
_CHUNK = 64 * 1024


def _read_head(sock: socket.socket) -> tuple[bytes, bytes]:
    """(HTTP head up to and with the blank line, the bytes that came after it); ValueError if too long."""
    buf = b""
    while b"\r\n\r\n" not in buf:
        data = sock.recv(4096)
        if not data:
            raise ConnectionError("closed during the handshake")
        buf += data
        if len(buf) > _HEAD_LIMIT:
            raise ValueError("HTTP head too long")
    end = buf.index(b"\r\n\r\n") + 4
    return buf[:end], buf[end:]


def _pump(src: socket.socket, dst: socket.socket) -> None:
    """Copy until ``src`` ends, then end ``dst``'s sending side."""
    try:
        while True:
            data = src.recv(_CHUNK)
            if not data:
                break
            dst.sendall(data)
    except OSError:
        pass
    finally:
        with contextlib.suppress(OSError):
            dst.shutdown(socket.SHUT_WR)


class SubprotocolRelay:
    """Listen on (host, port) and relay every connection to 127.0.0.1:``upstream_port``."""

    def __init__(self, host: str, port: int, upstream_port: int,
                 on_error: Callable[[str], None] | None = None) -> None:
        self.upstream_port = upstream_port
        self._on_error = on_error
        self._listen = socket.create_server((host, port), reuse_port=False)
        self.port = int(self._listen.getsockname()[1])
        self._open: set[socket.socket] = set()
        self._lock = threading.Lock()
        self._stopped = False
        threading.Thread(target=self._accept, name="ws-relay-accept", daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                conn, _addr = self._listen.accept()
            except OSError:
                return  # closed by stop()
            threading.Thread(target=self._serve, args=(conn,), name="ws-relay", daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        up: socket.socket | None = None
        try:
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            head, rest = _read_head(conn)
            head, legacy = subprotocol_request(head)
            up = socket.create_connection(("127.0.0.1", self.upstream_port))
            up.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                if self._stopped:
                    return
                self._open.update((conn, up))
            up.sendall(head + rest)
            answer, after = _read_head(up)
            conn.sendall(subprotocol_response(answer, legacy) + after)
            back = threading.Thread(target=_pump, args=(up, conn), name="ws-relay-down", daemon=True)
            back.start()
            _pump(conn, up)
            back.join()
        except (OSError, ValueError) as exc:
            if self._on_error is not None and not self._stopped:
                self._on_error(f"WebSocket relay: a connection ended: {exc}")
        finally:
            for s in (conn, up):
                if s is not None:
                    with self._lock:
                        self._open.discard(s)
                    with contextlib.suppress(OSError):
                        s.close()

    def stop(self) -> None:
        """Stop listening and close every relayed connection."""
        with self._lock:
            self._stopped = True
            socks = list(self._open)
        with contextlib.suppress(OSError):
            self._listen.close()
        for s in socks:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            with contextlib.suppress(OSError):
                s.close()
