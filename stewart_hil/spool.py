"""Records that stream to disk from another process: a shared-memory ring and a writer process.

A run's control thread must not write files (a ``write`` can block, a writer thread takes the
GIL) and must not hold the whole run in memory (hours of run). So every record stream of a run
(the cycle rows, the CAN frames) is a :class:`Spool`:

- a **ring** of fixed-size records in shared memory (an anonymous ``memfd``, mapped by both
  processes; nothing named is left behind when either process dies), written by the producer in
  place (:meth:`Spool.slot`, :meth:`Spool.put`) and published by one counter store
  (:meth:`Spool.publish`);
- a **writer process** (``python -m stewart_hil.spool``: a few standard-library imports, started
  once per stream) that every ``poll_s`` appends what was published to the stream's file and
  advances the read counter. It exits when the producer closes the stream and everything is
  written, and, when the producer dies, after writing everything it had published.

The producer never waits on the writer, except when the ring is full (the writer stalled for as
long as the ring holds: :attr:`Spool.stalls`); if the writer process is gone, the producer
writes the ring to the file itself, so nothing published is lost either way. :meth:`Spool.close`
publishes the rest, waits for the writer to finish the file and returns.

Ring layout: a 64-byte header of unsigned 64-bit counters (``written``: records published,
``read``: records the writer has appended, ``closed``, ``capacity``, ``record size``), then
``capacity`` records. One producer, one consumer; a counter is written by one side only
(x86-64 and aarch64 keep an aligned 8-byte store whole; the producer fills a record before it
publishes the count that covers it).
"""

from __future__ import annotations

import mmap
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HEADER_BYTES = 64
_W, _R, _CLOSED, _CAP, _SIZE = 0, 1, 2, 3, 4
#: how long close() waits for the writer process before it writes the rest itself
CLOSE_TIMEOUT_S = 10.0


def _shared_fd(size: int, name: str) -> int:
    """An anonymous shared-memory file of ``size`` bytes (memfd; an unlinked temporary file
    where memfd_create does not exist)."""
    create = getattr(os, "memfd_create", None)
    if create is not None:
        fd = create(f"stewart-hil-{name}", 0)      # no MFD_CLOEXEC: the writer inherits it
    else:  # pragma: no cover - non-Linux
        fh = tempfile.TemporaryFile()
        fd = os.dup(fh.fileno())
        fh.close()
        os.set_inheritable(fd, True)
    os.ftruncate(fd, size)
    return fd


class Spool:
    """One record stream: a shared ring of ``capacity`` records of ``record_size`` bytes and the
    writer process that appends them to ``path`` (created or truncated)."""

    def __init__(self, path: str | Path, record_size: int, capacity: int = 1 << 15, *,
                 poll_s: float = 0.02, name: str = "spool") -> None:
        if record_size <= 0 or capacity <= 0:
            raise ValueError("record_size and capacity must be > 0")
        self.path = Path(path)
        self.record_size = int(record_size)
        self.capacity = int(capacity)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_bytes(b"")
        size = HEADER_BYTES + self.record_size * self.capacity
        self._fd = _shared_fd(size, name)
        #: the ring's file descriptor (another process may map it to read: a live view)
        self.fd = self._fd
        # populated at once: the ring's memory is all there from the start (no page faults in
        # the loop, a resident size that does not creep up while the ring fills)
        flags = mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0)
        self.buf = mmap.mmap(self._fd, size, flags=flags)
        self._hdr = memoryview(self.buf)[:HEADER_BYTES].cast("Q")
        self._hdr[_CAP] = self.capacity
        self._hdr[_SIZE] = self.record_size
        #: records handed out so far (slot/put); published up to :attr:`published`
        self.count = 0
        self.published = 0
        #: times the ring was full and the producer had to wait or write itself
        self.stalls = 0
        self.closed = False
        self._final = 0
        self._proc: subprocess.Popen[bytes] | None = None
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "stewart_hil.spool", str(self._fd), str(self.path),
                 repr(float(poll_s))], pass_fds=(self._fd,), stdin=subprocess.PIPE,
                close_fds=True)
        except OSError:
            self._proc = None           # no writer: close() writes everything (counted)

    # -- producer ----------------------------------------------------------------------------

    def offset(self, index: int) -> int:
        """Byte offset of record ``index`` (a running count) in :attr:`buf`."""
        return HEADER_BYTES + (index % self.capacity) * self.record_size

    def room(self) -> int:
        """Records that can be reserved now without waiting for the writer."""
        return self.capacity - (self.count - int(self._hdr[_R]))

    def reserve(self) -> int:
        """The next record's running index; its bytes are ``buf[offset(i):offset(i)+size]``,
        free to fill until it is published."""
        i = self.count
        if i - self._hdr[_R] >= self.capacity:
            self._make_room()
        self.count = i + 1
        return i

    def put(self, record: bytes) -> None:
        """Copy one record in and publish it."""
        i = self.reserve()
        o = self.offset(i)
        self.buf[o:o + self.record_size] = record
        self.publish()

    def publish(self, count: int | None = None) -> None:
        """Make records up to ``count`` (default: all reserved) visible to the writer."""
        c = self.count if count is None else count
        if c > self.published:
            self.published = c
            self._hdr[_W] = c

    def _make_room(self) -> None:
        """The ring is full: the writer is behind. Wait for it while it lives; if it is gone,
        append what is published here (nothing is lost either way)."""
        self.stalls += 1
        self.publish()
        while self.count - self._hdr[_R] >= self.capacity:
            if self._proc is None or self._proc.poll() is not None:
                self._write_rest()
                return
            time.sleep(0.001)

    def _write_rest(self) -> None:
        """Append every published record the writer has not written (the writer is gone)."""
        r, w = self._hdr[_R], self._hdr[_W]
        if w > r:
            with open(self.path, "r+b") as fh:
                fh.truncate(r * self.record_size)   # a write the writer did not finish
                fh.seek(0, os.SEEK_END)
                _drain(fh, self.buf, r, w, self.capacity, self.record_size)
            self._hdr[_R] = w

    # -- end ---------------------------------------------------------------------------------

    @property
    def written(self) -> int:
        """Records in the file so far."""
        return self._final if self.closed else int(self._hdr[_R])

    def close(self, timeout: float = CLOSE_TIMEOUT_S) -> None:
        """Publish everything, let the writer finish the file, release the ring. Idempotent."""
        if self.closed:
            return
        self.publish()
        self._hdr[_CLOSED] = 1
        proc = self._proc
        if proc is not None:
            try:
                if proc.stdin is not None:
                    proc.stdin.close()      # wakes the writer at once (EOF on its stdin)
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self._write_rest()          # whatever a dead or killed writer left
        self._final = int(self._hdr[_R])
        self.closed = True
        self._hdr.release()
        try:
            self.buf.close()
        except BufferError:         # a numpy view of the ring is still alive: let GC unmap it
            pass
        os.close(self._fd)

    def __enter__(self) -> "Spool":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Ring:
    """A shared ring of fixed-size records with no writer process and no file: the producer
    overwrites the oldest record and never waits (the header as :class:`Spool`'s, ``read`` kept
    equal to ``written``). For a reader that only looks (the live monitor of a loop that keeps
    its own record, e.g. the friction identification)."""

    def __init__(self, record_size: int, capacity: int = 1 << 14, name: str = "ring") -> None:
        self.record_size = int(record_size)
        self.capacity = int(capacity)
        size = HEADER_BYTES + self.record_size * self.capacity
        self.fd = _shared_fd(size, name)
        self.buf = mmap.mmap(self.fd, size, flags=mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE",
                                                                             0))
        self._hdr = memoryview(self.buf)[:HEADER_BYTES].cast("Q")
        self._hdr[_CAP] = self.capacity
        self._hdr[_SIZE] = self.record_size
        self.count = 0
        self.closed = False

    def put(self, record: bytes) -> None:
        """Copy one record in and publish it (overwriting the oldest when full)."""
        o = HEADER_BYTES + (self.count % self.capacity) * self.record_size
        self.buf[o:o + self.record_size] = record
        self.count += 1
        self._hdr[_W] = self.count
        self._hdr[_R] = self.count

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._hdr[_CLOSED] = 1
        self._hdr.release()
        self.buf.close()
        os.close(self.fd)


def _drain(fh: "object", buf: mmap.mmap, r: int, w: int, cap: int, size: int) -> None:
    """Append records r..w-1 of the ring (at most two contiguous pieces) to ``fh``."""
    while r < w:
        i = r % cap
        n = min(w - r, cap - i)
        o = HEADER_BYTES + i * size
        fh.write(buf[o:o + n * size])          # type: ignore[attr-defined]
        r += n


def _writer(fd: int, path: str, poll_s: float) -> int:
    """The writer process: append published records to ``path`` until closed (or orphaned) and
    drained."""
    import select

    parent = os.getppid()
    wake = [sys.stdin]              # the producer closes our stdin at close: EOF wakes us
    size = os.fstat(fd).st_size
    buf = mmap.mmap(fd, size)
    hdr = memoryview(buf)[:HEADER_BYTES].cast("Q")
    cap, rsize = int(hdr[_CAP]), int(hdr[_SIZE])
    with open(path, "ab", buffering=0) as fh:
        while True:
            closed = hdr[_CLOSED] or os.getppid() != parent
            r, w = int(hdr[_R]), int(hdr[_W])
            if w > r:
                _drain(fh, buf, r, w, cap, rsize)
                hdr[_R] = w
            elif closed:
                break
            if not closed:
                ready, _, _ = select.select(wake, [], [], poll_s)
                if ready and not os.read(sys.stdin.fileno(), 64):
                    wake = []           # EOF: the closed flag is set; drain and end
    hdr.release()
    buf.close()
    return 0


if __name__ == "__main__":
    sys.exit(_writer(int(sys.argv[1]), sys.argv[2], float(sys.argv[3])))
