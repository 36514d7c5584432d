"""The live view in Foxglove (``--monitor [HOST:]PORT``): a child process with the SDK's server.

Modelled on the ``--live`` view (:mod:`stewart_hil.runtime.live`): the control thread publishes,
encodes and formats nothing. The child (``python -m stewart_hil.monitor.live SPEC``) maps the
rows' ring and the CAN log's ring read-only (their memfds are passed to it) and, every
1 / ``run.monitor.rate_hz`` seconds:

1. reads the rows published since its last look. Rows the ring overwrote before it looked (it
   holds 32,768 rows: 51 s of real time) are lost to the view and counted (``rows_missed``);
   the producer never waits for the monitor;
2. derives the events (phase changes, drive state changes and faults, safety flags, EMCY and
   boot-up frames of the CAN ring) from every row and frame it read: ``/events``;
3. takes one sample per 1 / rate_hz of run time (the newest row of each interval) into its
   outgoing queue, bounded at ``run.monitor.queue`` samples: when more wait than that (a
   lockstep run much faster than real time, a stalled monitor), the oldest are dropped and
   counted (``samples_dropped``);
4. publishes the queue's samples on every row channel, the 3-D scene once a second (and at once
   when a client subscribes to ``/scene``, so a viewer that connects to a short run still gets
   the platform's geometry; and once more at the end), and its counts on ``/monitor``.

Each client then has the SDK's own bounded queue (``run.monitor.client_backlog`` messages; the
SDK drops the oldest when a client is slower than that and does not report how many). So a slow
or stalled viewer, or a slow monitor, costs the loop nothing.

The server listens on 127.0.0.1 unless the user names another host. The child prints ``READY``
once it listens (or ``ERROR`` and a reason), before the run enables the drives: a port in use is
a one-line refusal (exit 2) before anything moves.
"""

from __future__ import annotations

import collections
import json
import mmap
import os
import select
import subprocess
import sys
import time
from typing import Any

from stewart_hil.errors import ConfigError
from stewart_hil.monitor import MonitorAddress

#: how long the run waits for the monitor's server to listen (its first import of the SDK)
START_TIMEOUT_S = 30.0


class Monitor:
    """Context manager: with an address, the child process serves the rows of the ring ``fd``
    (float64 rows of ``columns``; a Spool ring: stewart_hil.spool) and the EMCY/boot-up frames of
    the CAN log's ring ``can_fd`` until the block ends. :meth:`start` raises ConfigError
    (``option``) when the server cannot listen. ``kind``: ``run`` (the run loop's rows,
    :class:`~stewart_hil.monitor.channels.Messages`) or ``identify`` (the friction
    identification's samples, :class:`~stewart_hil.monitor.identify.IdentifyMessages`)."""

    def __init__(self, addr: MonitorAddress | None, fd: int | None, columns: list[str],
                 settings: Any, *, can_fd: int | None = None, rate_hz: float = 50.0,
                 queue: int = 64, client_backlog: int = 1024, title: str = "stewart-hil",
                 option: str = "--monitor", kind: str = "run", t0_ns: int | None = None,
                 event_fd: int | None = None) -> None:
        self.addr = addr
        self.fd = fd
        self.event_fd = event_fd
        self.columns = list(columns)
        self.settings = settings
        self.can_fd = can_fd
        self.option = option
        self.args = {"rate_hz": float(rate_hz), "queue": int(queue),
                     "client_backlog": int(client_backlog), "title": title, "kind": kind,
                     "t0_ns": int(t0_ns) if t0_ns is not None else time.time_ns()}
        self.proc: subprocess.Popen[bytes] | None = None
        self.port: int | None = None

    def start(self) -> "Monitor":
        if self.addr is None or self.fd is None:
            return self
        fds = [f for f in (self.fd, self.can_fd, self.event_fd) if f is not None]
        spec = dict(self.args, host=self.addr.host, port=self.addr.port, fd=self.fd,
                    can_fd=self.can_fd, event_fd=self.event_fd, columns=self.columns,
                    settings=self.settings.to_json())
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "stewart_hil.monitor.live", json.dumps(spec)],
                pass_fds=tuple(fds), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                close_fds=True)
        except OSError as exc:
            raise ConfigError(self.option, str(self.addr), f"monitor not started: {exc}"
                              ) from exc
        line = self._first_line(START_TIMEOUT_S)
        if not line.startswith("READY"):
            self.stop()
            why = line[len("ERROR"):].strip() if line.startswith("ERROR") else (
                line or "the monitor process ended without a word")
            raise ConfigError(self.option, str(self.addr), why)
        self.port = int(line.split()[1])
        return self

    def _first_line(self, timeout: float) -> str:
        p = self.proc
        assert p is not None and p.stdout is not None
        ready, _, _ = select.select([p.stdout], [], [], timeout)
        if not ready:
            return f"the server did not start within {timeout:g} s"
        return p.stdout.readline().decode(errors="replace").strip()

    def stop(self) -> None:
        p, self.proc = self.proc, None
        if p is None:
            return
        try:
            if p.stdin is not None:
                p.stdin.close()       # the monitor publishes what is left and ends
            p.wait(timeout=5.0)
        except (OSError, subprocess.TimeoutExpired):
            p.kill()
            p.wait()
        if p.stdout is not None:
            p.stdout.close()

    def __enter__(self) -> "Monitor":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()


# ------------------------------------------------------------------------------------------------
# The child process


class _Ring:
    """A read-only view of a Spool ring (stewart_hil.spool: 64-byte header of u64 counters)."""

    def __init__(self, fd: int) -> None:
        import numpy as np

        from stewart_hil.spool import HEADER_BYTES

        size = os.fstat(fd).st_size
        self.buf = mmap.mmap(fd, size, prot=mmap.PROT_READ)
        self.hdr = np.frombuffer(self.buf, dtype=np.uint64, count=8)
        self.cap = int(self.hdr[3])
        self.size = int(self.hdr[4])
        self.base = HEADER_BYTES
        self.seen = 0
        self.missed = 0

    def take(self, limit: int | None = None) -> tuple[bytes, int]:
        """The records published since the last call (at most the ring's capacity; older ones
        were overwritten: counted in :attr:`missed`), as bytes, and their count."""
        w = int(self.hdr[0])
        start = max(self.seen, w - self.cap + 1)
        if limit is not None:
            start = max(start, w - limit)
        self.missed += start - self.seen
        n = w - start
        if n <= 0:
            self.seen = max(self.seen, w)
            return b"", 0
        parts = []
        i = start
        while i < w:
            k = i % self.cap
            m = min(w - i, self.cap - k)
            o = self.base + k * self.size
            parts.append(self.buf[o:o + m * self.size])
            i += m
        # the producer may have lapped us while we copied: drop what it overwrote
        w2 = int(self.hdr[0])
        lapped = max(0, w2 - self.cap + 1 - start)
        data = b"".join(parts)
        if lapped:
            data = data[lapped * self.size:]
            self.missed += min(lapped, n)
            n = max(0, n - lapped)
        self.seen = w
        return data, n


def main(spec_json: str) -> int:
    spec = json.loads(spec_json)
    try:
        import foxglove
    except ImportError as exc:
        print(f"ERROR the Foxglove SDK is not installed ({exc}): pip install "
              f"'stewart-hil[monitor]'", flush=True)
        return 2
    import numpy as np

    from stewart_hil.monitor.channels import EVENT, LOG, SCENE, STATS, unpack_event
    from stewart_hil.monitor.mcap import SPOOL

    cols = spec["columns"]
    nc = len(cols)
    # the CAN spool's record (stewart_hil.monitor.mcap.SPOOL) as a numpy record
    FRAME_DTYPE = np.dtype([("ts", "<f8"), ("id", "<u4"), ("dlc", "u1"), ("flags", "u1"),
                            ("data", "V8")])
    if spec.get("kind") == "identify":
        from stewart_hil.monitor.identify import IDENTIFY_CHANNELS as channels
        from stewart_hil.monitor.identify import IdentifyMessages, IdentifySettings

        msgs: Any = IdentifyMessages(IdentifySettings.from_json(spec["settings"]), cols)
    else:
        from stewart_hil.monitor.channels import LIVE_CHANNELS as channels
        from stewart_hil.monitor.channels import Messages, MonitorSettings

        msgs = Messages(MonitorSettings.from_json(spec["settings"]), cols)
    ctx = foxglove.Context()
    scene_wanted = [False]      # set by the SDK's thread when a client subscribes to /scene

    class Listener(foxglove.ServerListener):
        def on_subscribe(self, client: Any, channel: Any) -> None:
            if channel.topic == SCENE.topic:
                scene_wanted[0] = True

    try:
        server = foxglove.start_server(name=spec["title"], host=spec["host"], port=spec["port"],
                                       context=ctx, server_listener=Listener(),
                                       message_backlog_size=int(spec["client_backlog"]))
    except Exception as exc:  # noqa: BLE001 - one line for the run to refuse with
        text = " ".join(str(exc).split()) or type(exc).__name__
        print(f"ERROR cannot listen on {spec['host']}:{spec['port']}: {text}", flush=True)
        return 2
    chans = {c.topic: foxglove.Channel(
        c.topic, schema=foxglove.Schema(name=c.schema_name, encoding="jsonschema",
                                        data=c.schema_bytes()),
        message_encoding="json", context=ctx) for c in channels}
    rows = _Ring(int(spec["fd"]))
    frames = _Ring(int(spec["can_fd"])) if spec.get("can_fd") is not None else None
    stops = _Ring(int(spec["event_fd"])) if spec.get("event_fd") is not None else None
    period = float(getattr(getattr(msgs, "s", None), "period_s", 0.0) or 0.0)
    print(f"READY {server.port}", flush=True)

    rate = float(spec["rate_hz"])
    step = 1.0 / rate
    queue: collections.deque[Any] = collections.deque()
    qmax = max(1, int(spec["queue"]))
    t0_ns = int(spec["t0_ns"])      # the record's start (wall clock): log time t0 + t
    stats = {"rows_read": 0, "rows_missed": 0, "samples_published": 0, "samples_dropped": 0,
             "frames_read": 0, "frames_missed": 0, "rate_hz": rate, "queue": qmax}
    next_sample = -1e300
    last_scene = last_stats = 0.0
    started = False
    wake = [sys.stdin]
    parent = os.getppid()
    i_t = msgs.i_t

    def log(ns: int, level: int, text: str) -> None:
        chans[LOG.topic].log(msgs.log(ns, level, text), log_time=ns)

    done = False
    while not done:
        ready, _, _ = select.select(wake, [], [], step)
        if ready and not os.read(sys.stdin.fileno(), 64):
            done = True            # the run is over: publish what is left, then end
        if os.getppid() != parent:
            done = True
        data, n = rows.take()
        stats["rows_read"] += n
        stats["rows_missed"] = rows.missed
        last_ns = None
        if n:
            block = np.frombuffer(data, dtype=np.float64).reshape(n, nc)
            for i, level, text in msgs.events_block(block):
                log(t0_ns + int(round(float(block[i, i_t]) * 1e9)), level, text)
            for r in block:
                t = float(r[i_t])
                ns = t0_ns + int(round(t * 1e9))
                if t >= next_sample:
                    next_sample = t + step if t - next_sample > step else next_sample + step
                    queue.append((ns, r.copy()))
                    if len(queue) > qmax:
                        queue.popleft()
                        stats["samples_dropped"] += 1
                last_ns = ns
        if frames is not None:
            fdata, fn = frames.take()
            stats["frames_read"] += fn
            stats["frames_missed"] = frames.missed
            if fn:
                # only the frames that can be events (EMCY, heartbeat ranges) are decoded
                ids = np.frombuffer(fdata, dtype=FRAME_DTYPE)["id"]
                first_sync = np.flatnonzero(ids == 0x080)
                keep = np.flatnonzero(((ids > 0x080) & (ids <= 0x0FF)) | ((ids > 0x700) &
                                                                         (ids <= 0x77F)))
                for k in keep.tolist():
                    ts, cid, dlc, flags, payload = SPOOL.unpack_from(fdata, k * SPOOL.size)
                    early = not started and (first_sync.size == 0 or k < first_sync[0])
                    ev = msgs.can_event(cid, dlc, payload, started=not early)
                    if ev is not None:
                        log(last_ns or time.time_ns(), *ev)
                if first_sync.size:
                    started = True
        if stops is not None:
            edata, _ = stops.take()
            for k in range(0, len(edata), EVENT.size):
                cycle, level, text = unpack_event(edata[k:k + EVENT.size])
                log(t0_ns + int(round(cycle * period * 1e9)), level, f"cycle {cycle}: {text}")
        while queue:
            ns, r = queue.popleft()
            for topic, payload in msgs.row(r, ns):
                chans[topic].log(payload, log_time=ns)
            stats["samples_published"] += 1
            last_ns = ns
        now = time.monotonic()
        if now - last_scene >= 1.0 or scene_wanted[0] or done:
            scene_wanted[0] = False
            ns = last_ns or time.time_ns()
            chans[SCENE.topic].log(msgs.scene(ns), log_time=ns)
            last_scene = now
        if now - last_stats >= 1.0 or done:
            chans[STATS.topic].log(json.dumps(stats).encode(), log_time=last_ns or
                                   time.time_ns())
            last_stats = now
    time.sleep(0.2)             # let the server flush the last messages
    server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
