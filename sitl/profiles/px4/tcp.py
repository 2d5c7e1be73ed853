"""One TCP connection to PX4: non-blocking reads into MAVLink messages, buffered non-blocking
writes, so that a PX4 that stops reading can never block the SITL (past MAX_OUTBOX bytes queued,
the connection is closed)."""
from __future__ import annotations

import socket

from sitl.mavio import Decoder

MAX_OUTBOX = 1 << 20
BACKLOG = 1 << 16
"""Queued bytes past which the link stops producing frames until PX4 has read them."""
RECV_BYTES = 65536


class Connection:
    def __init__(self, sock: socket.socket, decoder: Decoder, tlog=None):
        self.sock = sock
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.peer = sock.getpeername()
        self._decoder = decoder
        self._tlog = tlog
        self._outbox = bytearray()
        self.closed = False

    def read(self) -> list:
        """The messages that arrived (possibly none); sets `closed` when PX4 hung up."""
        try:
            data = self.sock.recv(RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError:
            data = b""
        if not data:
            self.close()
            return []
        msgs = self._decoder.decode(data, datagram=False)
        if self._tlog:
            for m in msgs:
                self._tlog.write(bytes(m.get_msgbuf()))
        return msgs

    def send(self, frames: list[bytes]) -> None:
        """Queue MAVLink frames (each recorded in the tlog on its own) and send what the socket takes."""
        if self.closed:
            return
        for frame in frames:
            if self._tlog:
                self._tlog.write(frame)
            self._outbox += frame
        self.flush()

    def flush(self) -> None:
        try:
            n = self.sock.send(self._outbox)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError:
            self.close()
            return
        del self._outbox[:n]
        if len(self._outbox) > MAX_OUTBOX:
            self.close()

    def hung_up(self) -> bool:
        """Whether PX4 closed its side (an end of stream waits in the socket, nothing read before
        it is lost: only peeked); closes this side too."""
        try:
            ended = self.sock.recv(1, socket.MSG_PEEK) == b""
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            ended = True
        if ended:
            self.close()
        return ended

    @property
    def backlogged(self) -> bool:
        return len(self._outbox) > BACKLOG and not self.closed

    @property
    def wants_write(self) -> bool:
        return bool(self._outbox) and not self.closed

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.sock.close()
