"""Many UDP datagrams per system call: Linux's sendmmsg(2) and recvmmsg(2) through ctypes, on a
non-blocking IPv4 socket whose peers are known in advance.

A datagram exchanged one system call at a time costs the swarm client about 3 us of CPU in the
calls' entry and exit and Python's socket layer beyond the kernel's own work (bench/swarm_link.py);
a frame of N members is 2 N such calls. Here a frame's N sends are one call, and whatever has
arrived is taken in one call: the datagrams land in the rows ("slots") of one (slots, SLOT_BYTES)
byte array, their lengths and their senders (the peer's index, or -1 for an address that is no
peer's) in (slots,) arrays, so that the receiver can look at them column-wise.

Where the C library has no sendmmsg/recvmmsg (not Linux), the same is done one datagram per
call (`batched` False).
"""
from __future__ import annotations

import ctypes
import errno
import socket

import numpy as np

SLOT_BYTES = 2048
"""The bytes a received datagram may fill; a longer one is cut there. A state bundle takes at most
4 (12 + 255) bytes."""
MSG_DONTWAIT = 0x40
SOCKADDR_IN_BYTES = 16


class _IoVec(ctypes.Structure):
    _fields_ = [("iov_base", ctypes.c_void_p), ("iov_len", ctypes.c_size_t)]


class _MsgHdr(ctypes.Structure):
    _fields_ = [("msg_name", ctypes.c_void_p), ("msg_namelen", ctypes.c_uint32),
                ("msg_iov", ctypes.POINTER(_IoVec)), ("msg_iovlen", ctypes.c_size_t),
                ("msg_control", ctypes.c_void_p), ("msg_controllen", ctypes.c_size_t), ("msg_flags", ctypes.c_int)]


class _MMsgHdr(ctypes.Structure):
    _fields_ = [("msg_hdr", _MsgHdr), ("msg_len", ctypes.c_uint)]


_MMSG_BYTES = ctypes.sizeof(_MMsgHdr)
_IOVEC_BYTES = ctypes.sizeof(_IoVec)


def _field(struct, name: str) -> int:
    return getattr(struct, name).offset


_OFFSETS = {name: _field(_MsgHdr, name) for name in ("msg_name", "msg_namelen", "msg_iov", "msg_iovlen")}
_OFFSETS["msg_len"] = _field(_MMsgHdr, "msg_len")
_LIBC = ctypes.CDLL(None, use_errno=True)
_SENDMMSG = getattr(_LIBC, "sendmmsg", None)
_RECVMMSG = getattr(_LIBC, "recvmmsg", None)


def _column(raw: np.ndarray, offset: int, dtype) -> np.ndarray:
    """(rows,) view of one field of an array of structures held as (rows, size) bytes (pointers and
    sizes as np.uintp)."""
    size = np.dtype(dtype).itemsize
    return raw[:, offset:offset + size].view(dtype)[:, 0]


def _messages(rows: int) -> tuple:
    """(ctypes array of rows mmsghdr, ctypes array of rows iovec, their bytes as (rows, size) uint8),
    each message's single iovec already linked."""
    msgs, iovs = (_MMsgHdr * rows)(), (_IoVec * rows)()
    raw = np.frombuffer(msgs, dtype=np.uint8).reshape(rows, _MMSG_BYTES)
    _column(raw, _OFFSETS["msg_iov"], np.uintp)[:] = ctypes.addressof(iovs) + _IOVEC_BYTES * np.arange(rows)
    _column(raw, _OFFSETS["msg_iovlen"], np.uintp)[:] = 1
    return msgs, iovs, raw, np.frombuffer(iovs, dtype=np.uint8).reshape(rows, _IOVEC_BYTES)


def _sockaddr_keys(raw: np.ndarray) -> np.ndarray:
    """(rows,) uint64 view of sockaddr_in rows ((rows, 16) uint8): their family, port and address
    bytes read as one number (the rest, sin_zero, is zero)."""
    return raw.view(np.uint64)[:, 0]


class BatchSocket:
    """Datagrams to and from `peers` ((host, port) IPv4 each) over the non-blocking UDP socket
    `sock`, many per system call unless `batched` is False; up to `slots` received datagrams are
    held at once."""

    def __init__(self, sock: socket.socket, peers: list[tuple[str, int]], slots: int, batched: bool | None = None):
        can = _SENDMMSG is not None and _RECVMMSG is not None
        if batched and not can:
            raise OSError("this C library has no sendmmsg/recvmmsg")
        self.batched = can if batched is None else batched
        """Many datagrams per system call (else one per call; None: where the C library has them)."""
        self._sock, self._fd = sock, sock.fileno()
        self._peers = [(socket.gethostbyname(host), int(port)) for host, port in peers]
        self._index = {a: i for i, a in enumerate(self._peers)}
        n = len(peers)
        names = np.zeros((n, SOCKADDR_IN_BYTES), dtype=np.uint8)
        for i, (host, port) in enumerate(self._peers):
            names[i, 0:2] = np.frombuffer(np.uint16(socket.AF_INET).tobytes(), np.uint8)
            names[i, 2:4] = np.frombuffer(port.to_bytes(2, "big"), np.uint8)
            names[i, 4:8] = np.frombuffer(socket.inet_aton(host), np.uint8)
        self._names = names
        keys = _sockaddr_keys(names)
        self._order = np.argsort(keys, kind="stable")
        self._sorted_keys = keys[self._order]
        self._send, self._send_iovs, self._send_raw, self._send_iov_raw = _messages(max(n, 1))
        _column(self._send_raw, _OFFSETS["msg_namelen"], np.uint32)[:] = SOCKADDR_IN_BYTES
        self.buffer = np.zeros((slots, SLOT_BYTES), dtype=np.uint8)
        """The received datagrams, one a row (slot)."""
        self._recv, self._recv_iovs, self._recv_raw, recv_iov_raw = _messages(slots)
        self.lengths = _column(self._recv_raw, _OFFSETS["msg_len"], np.uint32)
        """Each slot's datagram length, bytes (a longer datagram than SLOT_BYTES is cut there: no
        bundle); a view of the messages' msg_len, where recvmmsg writes it."""
        self.sources = np.full(slots, -1, dtype=np.int64)
        """Each slot's sender: the index of its peer, -1 for any other address."""
        self._recv_names = np.zeros((slots, SOCKADDR_IN_BYTES), dtype=np.uint8)
        _column(self._recv_raw, _OFFSETS["msg_name"], np.uintp)[:] = \
            self._recv_names.ctypes.data + SOCKADDR_IN_BYTES * np.arange(slots)
        # an AF_INET socket's senders are sockaddr_in: the kernel writes this length back unchanged
        _column(self._recv_raw, _OFFSETS["msg_namelen"], np.uint32)[:] = SOCKADDR_IN_BYTES
        _column(recv_iov_raw, _field(_IoVec, "iov_base"), np.uintp)[:] = \
            self.buffer.ctypes.data + SLOT_BYTES * np.arange(slots)
        _column(recv_iov_raw, _field(_IoVec, "iov_len"), np.uintp)[:] = SLOT_BYTES

    @property
    def slots(self) -> int:
        return len(self.lengths)

    def send(self, block: np.ndarray, peers: np.ndarray) -> int:
        """Row j of `block` ((G, W) uint8) to peer peers[j] (an index into the peers); how many rows went, in order (a full send buffer stops the rest; a row the
        kernel refuses with an error of an earlier datagram, ECONNREFUSED, is skipped)."""
        rows = len(peers)
        if rows > len(self._send_raw):
            raise ValueError(f"{rows} datagrams for {len(self._send_raw)} peers")
        if not rows:
            return 0
        block = np.ascontiguousarray(block)
        if not self.batched:
            return self._send_each(block, peers)
        width = block.shape[1]
        raw, iov = self._send_raw[:rows], self._send_iov_raw[:rows]
        _column(raw, _OFFSETS["msg_name"], np.uintp)[:] = self._names.ctypes.data + SOCKADDR_IN_BYTES * peers
        _column(iov, _field(_IoVec, "iov_base"), np.uintp)[:] = block.ctypes.data + width * np.arange(rows)
        _column(iov, _field(_IoVec, "iov_len"), np.uintp)[:] = width
        done = 0
        while done < rows:
            sent = _SENDMMSG(self._fd, ctypes.byref(self._send, done * _MMSG_BYTES), rows - done, 0)
            if sent >= 0:
                done += sent
                continue
            code = ctypes.get_errno()
            if code in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ENOBUFS):
                break
            if code == errno.ECONNREFUSED:
                done += 1
                continue
            if code != errno.EINTR:
                raise OSError(code, f"sendmmsg: {errno.errorcode.get(code, code)}")
        return done

    def _send_each(self, block: np.ndarray, peers: np.ndarray) -> int:
        data, width = block.tobytes(), block.shape[1]
        for j, i in enumerate(peers.tolist()):
            try:
                self._sock.sendto(data[j * width:(j + 1) * width], self._peers[i])
            except BlockingIOError:
                return j
            except ConnectionRefusedError:
                pass
        return len(peers)

    def receive(self, first: int) -> int:
        """The datagrams waiting (at most slots - first), into slots first..; how many came (0:
        none waiting). Their `lengths` and `sources` are set."""
        free = self.slots - first
        if free <= 0:
            return 0
        if not self.batched:
            return self._receive_each(first)
        while True:
            got = _RECVMMSG(self._fd, ctypes.byref(self._recv, first * _MMSG_BYTES), free, MSG_DONTWAIT, None)
            if got >= 0:
                break
            code = ctypes.get_errno()
            if code in (errno.EAGAIN, errno.EWOULDBLOCK):
                return 0
            if code not in (errno.ECONNREFUSED, errno.EINTR):
                raise OSError(code, f"recvmmsg: {errno.errorcode.get(code, code)}")
        if got:
            keys = _sockaddr_keys(self._recv_names[first:first + got])
            at = np.searchsorted(self._sorted_keys, keys)
            at[at == len(self._sorted_keys)] = 0
            self.sources[first:first + got] = np.where(self._sorted_keys[at] == keys, self._order[at], -1)
        return got

    def _receive_each(self, first: int) -> int:
        slot = first
        while slot < self.slots:
            try:
                size, address = self._sock.recvfrom_into(self.buffer[slot])
            except BlockingIOError:
                break
            except ConnectionRefusedError:
                continue
            self.lengths[slot] = size
            self.sources[slot] = self._index.get(address[:2], -1)
            slot += 1
        return slot - first

    def datagram(self, slot: int) -> bytes:
        """The datagram in `slot`, as bytes."""
        return self.buffer[slot, :self.lengths[slot]].tobytes()

    def move(self, slots: np.ndarray) -> None:
        """Slots `slots` become slots 0..len(slots) - 1 (their data, lengths and sources)."""
        k = len(slots)
        self.buffer[:k] = self.buffer[slots]
        self.lengths[:k] = self.lengths[slots]
        self.sources[:k] = self.sources[slots]
