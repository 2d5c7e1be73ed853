"""The datagram pump of the SITL's UDP links (the plain lock-step link of sitl.server, ArduPilot's
JSON backend): one bounded wait, then a burst of reads, each datagram handed on.

Every wait is bounded by MAX_WAIT_S, whatever the caller asks: a signal that the kernel delivers
to another thread of the process (Zenoh's, the telemetry's) only flags the main thread, whose
handler runs when it next executes Python code; with a bounded wait that is within MAX_WAIT_S.
"""
from __future__ import annotations

import gc
import select
import socket
import threading
from collections import Counter
from typing import Callable

MAX_WAIT_S = 0.2
"""The longest any loop of the SITL sleeps in select(), s: the bound on how long a signal may wait."""
MAX_DATAGRAM = 65535
BURST = 64
"""Datagrams read in one turn before the caller's wall-clock duties are looked at again."""


COLLECT_EVERY = 100_000
"""Allocations between the cyclic collector's passes over its youngest generation while a loop
serves (Python's default: 700). A frame's objects die young, by reference counting; each pass
scans those still alive and promotes them, and the older generations' passes follow. A fleet of
1000 members spent 9% of its CPU in the collector at the default, 1% at this."""


def settle_collector() -> None:
    """Before a loop serves: the start-up objects (numpy, pymavlink's tables, the members) out of
    the cyclic collector's scans for good (gc.freeze), and its passes COLLECT_EVERY allocations
    apart (the older generations' ratios kept)."""
    gc.freeze()
    gc.set_threshold(COLLECT_EVERY, *gc.get_threshold()[1:])


_cancelled: set[int] = set()
"""Idents of the threads whose next wait raises Cancelled (a despawned fleet member's link)."""


class Cancelled(BaseException):
    """Raised in the thread of a fleet member's link when the member is despawned or its world
    stops (sitl.world); a BaseException, so that the links' per-message safety nets let it through."""


def cancel(thread_ident: int) -> None:
    """That thread's next `wait` (within MAX_WAIT_S, as every loop waits here) raises Cancelled."""
    _cancelled.add(thread_ident)


def forget(thread_ident: int) -> None:
    """A cancelled thread has ended (its ident may be reused)."""
    _cancelled.discard(thread_ident)


def wait(readable: list, timeout_s: float | None, writable: list = ()) -> tuple[list, list]:
    """select() on the sockets for at most timeout_s (None: as long as allowed), never longer than
    MAX_WAIT_S: (readable, writable). Cancelled in a cancelled thread."""
    if _cancelled and threading.get_ident() in _cancelled:
        _cancelled.discard(threading.get_ident())
        raise Cancelled()
    limit = MAX_WAIT_S if timeout_s is None else min(max(0.0, timeout_s), MAX_WAIT_S)
    r, w, _ = select.select(readable, list(writable), [], limit)
    return r, w


def receive(sock: socket.socket, drops: Counter) -> tuple[bytes, tuple] | None:
    """The next datagram of the non-blocking `sock` and its sender, None if there is none; a
    receive error is counted as drops['recv_error'] (None too)."""
    try:
        return sock.recvfrom(MAX_DATAGRAM)
    except (BlockingIOError, InterruptedError):
        return None
    except OSError:
        drops["recv_error"] += 1
        return None


class Readers:
    """What reads each of many sockets, and which are ready: a loop serving a thousand (a fleet)
    waits on one epoll (poll where there is none) and calls the handlers of those ready, each
    ready socket costing a dictionary lookup (the selectors module builds a key tuple for each)."""

    def __init__(self):
        self._poll = select.epoll() if hasattr(select, "epoll") else select.poll()
        self._scale = 1.0 if hasattr(select, "epoll") else 1000.0
        """epoll waits in seconds, poll in milliseconds."""
        self._handlers: dict[int, Callable[[], None]] = {}

    def register(self, fileobj, handler: Callable[[], None]) -> None:
        """handler() when `fileobj` (a socket, or a file descriptor) is readable."""
        fd = fileobj if isinstance(fileobj, int) else fileobj.fileno()
        self._poll.register(fd, select.POLLIN)
        self._handlers[fd] = handler

    def unregister(self, fileobj) -> None:
        fd = fileobj if isinstance(fileobj, int) else fileobj.fileno()
        self._poll.unregister(fd)
        del self._handlers[fd]

    def ready(self, timeout_s: float) -> list[Callable[[], None]]:
        """The handlers of the sockets readable within timeout_s (at most MAX_WAIT_S)."""
        handlers = self._handlers
        return [handlers[fd] for fd, _ in self._poll.poll(min(max(0.0, timeout_s), MAX_WAIT_S) * self._scale)]

    def close(self) -> None:
        if hasattr(self._poll, "close"):
            self._poll.close()
        self._handlers.clear()


def pump(sock: socket.socket, handle: Callable[[bytes, tuple], None], drops: Counter,
         burst: int = BURST) -> int:
    """Read up to `burst` datagrams from the non-blocking `sock` (`receive`), handle(data, addr)
    each; none left or a receive error ends the burst. The number read."""
    n = 0
    for _ in range(burst):
        got = receive(sock, drops)
        if got is None:
            break
        n += 1
        handle(*got)
    return n
