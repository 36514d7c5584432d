"""``run.mcap``: the run's channels and its CAN frames, in one file Foxglove and PlotJuggler open.

Written with the ``mcap`` library (zstd chunks, indexed, with a summary), JSON messages from
:mod:`stewart_hil.monitor.channels`. One code path (:class:`McapBuilder`, :func:`follow`), in a
child process (``python -m stewart_hil.monitor.mcap SPEC``, :class:`McapProcess`) that follows
``run.bin`` and the CAN spool as the spool writer processes append them; the run starts it when
its loop ends (``run.record.mcap`` auto/close: the run shuts down meanwhile; runs no longer than
``run.record.text_max_s``) or before the loop (``during``), hands it the spool's descriptor (the
CAN log's close removes the spool once converted), and once both files are final tells it so, with
the stop's reasons as events, and waits. It reads files, not the rings: it can never miss a row
or a frame and never holds up the producer. A killed run leaves ``run.mcap.part`` (readable up
to its last chunk). :func:`write_mcap` (``stewart-hil export``) does the same after the run, from
the CAN spool or the CAN log's text form. Why at close by default: docs/monitor.md (measured).

What is in it (docs/monitor.md): every row channel (``/pose``, ``/tracking_error``, ``/legs``,
``/friction``, ``/drives``, ``/timing``) for every row; ``/tf`` (the 3-D frames) at
``run.monitor.rate_hz`` of run time and ``/scene`` once a second of run time (the 3-D view needs
no more, and the transforms are the costliest message); ``/events`` (foxglove.Log: phase changes,
drive state changes and faults, safety flags, EMCY and boot-up frames); ``/can``: every frame.
Log times: a row at ``t0 + t`` (``t`` = cycle x period, the record's time; ``t0`` the wall-clock
time the record began: the modification time of ``run.columns.json``); a CAN frame at the time
of the SYNC it follows plus its offset from that SYNC (at most a period), so that in a lockstep
run, which runs faster than real time, the frames stay with their rows; its wall-clock
timestamp is the message's publish time and its ``timestamp`` field.
"""

from __future__ import annotations

import json
import os
import select
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, BinaryIO, Iterable, Iterator

import numpy as np

from stewart_hil.monitor.channels import (
    CAN,
    LOG,
    MCAP_CHANNELS,
    ROW_CHANNELS,
    SCENE,
    TF,
    Messages,
    MonitorSettings,
)

RUN_MCAP = "run.mcap"
PROFILE = ""                # no ROS profile: JSON messages with JSON schemas
#: the CAN spool's record (stewart_hil.bus.trace.SPOOL; tests/test_monitor.py checks they agree)
SPOOL = struct.Struct("<dIBB8s")
SPOOL_RX = 1
SYNC_ID = 0x080
#: how long a finishing writer may take before the run gives up on it (s)
FINISH_TIMEOUT_S = 120.0


def t0_ns_of(run_dir: Path) -> int:
    """The record's start as wall-clock ns: when run.columns.json was written (the row ring is
    made just before the loop's first cycle)."""
    return os.stat(run_dir / "run.columns.json").st_mtime_ns


class McapBuilder:
    """Turns rows and CAN frames into run.mcap's messages (rows and frames may come in any
    interleaving; each stream in order)."""

    def __init__(self, out: BinaryIO, settings: MonitorSettings, columns: list[str], t0_ns: int,
                 sync0: int | None, rate_hz: float, metadata: dict[str, str] | None = None
                 ) -> None:
        from mcap.writer import CompressionType, Writer

        self.m = Messages(settings, columns)
        self.t0 = int(t0_ns)
        self.period_ns = settings.period_s * 1e9
        self.sync0 = sync0                      # the SYNC count before the loop's first cycle
        self.tf_step = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self.next_tf = -1e300
        self.next_scene = -1e300
        self.w = Writer(out, compression=CompressionType.ZSTD)
        self.w.start(profile=PROFILE, library="stewart-hil")
        self.ids: dict[str, int] = {}
        for c in MCAP_CHANNELS:
            sid = self.w.register_schema(c.schema_name, "jsonschema", c.schema_bytes())
            self.ids[c.topic] = self.w.register_channel(c.topic, "json", sid,
                                                        {"description": c.description})
        if metadata:
            self.w.add_metadata("stewart-hil", metadata)
        self.rows = 0
        self.frames = 0
        self.messages = 0
        self._seq: dict[int, int] = {}
        # CAN: the SYNC count so far and the wall time of the last SYNC; frames before the first
        # SYNC wait for it (commissioning: a few hundred frames)
        self.syncs = 0
        self.ts_sync = 0.0
        self._early: list[tuple[float, int, int, int, bytes]] = []

    def _add(self, topic: str, log_ns: int, data: bytes, publish_ns: int | None = None) -> None:
        cid = self.ids[topic]
        seq = self._seq.get(cid, 0)
        self._seq[cid] = seq + 1
        log_ns = max(int(log_ns), 0)
        self.w.add_message(cid, log_ns, data, log_ns if publish_ns is None else
                           max(int(publish_ns), 0), seq)
        self.messages += 1

    # -- rows ---------------------------------------------------------------------------------

    def add_rows(self, rows: np.ndarray) -> None:
        m = self.m
        it = m.i_t
        events: dict[int, list[tuple[int, str]]] = {}
        for i, level, text in m.events_block(rows):
            events.setdefault(i, []).append((level, text))
        for k, r in enumerate(rows):
            t = float(r[it])
            ns = self.t0 + int(round(t * 1e9))
            if self.sync0 is None:
                s = r[m.ix["sync"]]
                self.sync0 = int(s) - 1 if s == s else 0
            for topic, data in m.row_numeric(r):
                self._add(topic, ns, data)
            if t >= self.next_tf:
                self._add(TF.topic, ns, m.transforms(r, ns))
                self.next_tf = t + self.tf_step
            if t >= self.next_scene:
                self._add(SCENE.topic, ns, m.scene(ns))
                self.next_scene = t + 1.0
            for level, text in events.get(k, ()):
                self._add(LOG.topic, ns, m.log(ns, level, text))
        self.rows += rows.shape[0]

    # -- CAN frames ---------------------------------------------------------------------------

    def _frame_ns(self, ts: float) -> int:
        """A frame's log time: its SYNC's row time plus its offset from that SYNC (< a period)."""
        s0 = self.sync0 if self.sync0 is not None else 0
        k = self.syncs - (s0 + 1)                 # row index (cycle) of the last SYNC
        off = min(max(ts - self.ts_sync, 0.0) * 1e9, 0.999 * self.period_ns)
        return self.t0 + int(round(k * self.period_ns + off))

    def add_frames(self, frames: Iterable[tuple[float, int, int, int, bytes]]) -> None:
        for f in frames:
            ts, cid, dlc, flags, data = f
            if cid == SYNC_ID and dlc == 0 and not flags & SPOOL_RX:
                self.syncs += 1
                self.ts_sync = ts
                if self._early:
                    early, self._early = self._early, []
                    base = self._frame_ns(ts)
                    for e in early:
                        self._frame(e, base - int(round((ts - e[0]) * 1e9)), started=False)
            elif self.syncs == 0:
                self._early.append(f)
                if len(self._early) < 200_000:
                    continue
                early, self._early = self._early, []     # no SYNC at all: wall-clock offsets
                for e in early:
                    self._frame(e, self.t0 + int(round((e[0] - early[0][0]) * 1e9)), False)
                continue
            self._frame(f, self._frame_ns(ts))

    def _frame(self, f: tuple[float, int, int, int, bytes], log_ns: int,
               started: bool = True) -> None:
        ts, cid, dlc, flags, data = f
        m = self.m
        self._add(CAN.topic, log_ns, m.can_frame(ts, cid, dlc, flags, data),
                  int(round(ts * 1e9)))
        ev = m.can_event(cid, dlc, data, started=started)
        if ev is not None:
            self._add(LOG.topic, log_ns, m.log(log_ns, *ev))
        self.frames += 1

    def add_event(self, cycle: int, level: int, text: str) -> None:
        """An event the rows do not hold (the stop's reason), at its cycle's time."""
        ns = self.t0 + int(round(cycle * self.period_ns))
        self._add(LOG.topic, ns, self.m.log(ns, level, f"cycle {cycle}: {text}"))

    def finish(self) -> None:
        if self._early:
            early, self._early = self._early, []
            for e in early:
                self._frame(e, self.t0 + int(round((e[0] - early[0][0]) * 1e9)), False)
        self.w.finish()

    def counts(self) -> dict[str, int]:
        return {"rows": self.rows, "frames": self.frames, "messages": self.messages}


# ------------------------------------------------------------------------------------------------
# Reading the growing files


class _Tail:
    """Complete records of ``size`` bytes appended to ``fh`` since the last call."""

    def __init__(self, fh: BinaryIO, size: int) -> None:
        self.fh = fh
        self.size = size
        self.rest = b""

    def read(self, limit: int = 1 << 20) -> bytes:
        data = self.fh.read(limit)
        if not data:
            return b""
        data = self.rest + data
        whole = len(data) - len(data) % self.size
        self.rest = data[whole:]
        return data[:whole]


def _frames(buf: bytes) -> Iterator[tuple[float, int, int, int, bytes]]:
    return SPOOL.iter_unpack(buf)   # type: ignore[return-value]


def follow(spec: dict[str, Any], wake: Any = None) -> dict[str, Any]:
    """Build run.mcap from ``spec['run_dir']``'s run.bin and the CAN spool, following them while
    they grow (``wake``: a file whose EOF says they are final; None: they are final now)."""
    run_dir = Path(spec["run_dir"])
    settings = MonitorSettings.from_json(spec["settings"])
    cols = json.loads((run_dir / "run.columns.json").read_text())
    nc = len(cols)
    final_path = run_dir / RUN_MCAP
    part = run_dir / (RUN_MCAP + ".part")
    rows_fh = open(run_dir / "run.bin", "rb")
    spool = spec.get("can_spool")
    if spec.get("can_fd") is not None:        # opened by the run: the spool may be gone by now
        can_fh: BinaryIO | None = os.fdopen(int(spec["can_fd"]), "rb")
    else:
        can_fh = open(spool, "rb") if spool and Path(spool).exists() else None
    rows_t, can_t = _Tail(rows_fh, nc * 8), (_Tail(can_fh, SPOOL.size) if can_fh else None)
    parent = os.getppid()
    poll = float(spec.get("poll_s", 0.05))
    t_cpu = time.process_time()
    with open(part, "wb") as out:
        b = McapBuilder(out, settings, cols, int(spec.get("t0_ns") or t0_ns_of(run_dir)),
                        spec.get("sync0"), float(spec.get("rate_hz", 50.0)),
                        spec.get("metadata"))
        final = wake is None
        quiet_since = None
        said: list[bytes] = []        # what the run tells us at the end: its stop's reasons
        while True:
            got = False
            buf = rows_t.read()
            if buf:
                b.add_rows(np.frombuffer(buf, dtype=np.float64).reshape(-1, nc))
                got = True
            if can_t is not None:
                buf = can_t.read()
                if buf:
                    b.add_frames(_frames(buf))
                    got = True
            if got:
                continue
            if final:
                break
            if os.getppid() != parent:
                # the run died: the spool writers drain what it published, then stop; finish
                # once the files stay unchanged for a second
                quiet_since = quiet_since or time.monotonic()
                if time.monotonic() - quiet_since > 1.0:
                    break
                time.sleep(poll)
                continue
            ready, _, _ = select.select([wake], [], [], poll)
            if ready:
                chunk = os.read(wake.fileno(), 1 << 16)
                said.append(chunk)
                if not chunk:
                    final = True        # EOF: the files are final; drain them and finish
        for line in b"".join(said).decode(errors="replace").splitlines():
            try:
                cycle, level, text = json.loads(line)
            except ValueError:
                continue
            b.add_event(int(cycle), int(level), str(text))
        b.finish()
    rows_fh.close()
    if can_fh is not None:
        can_fh.close()
    os.replace(part, final_path)
    return dict(b.counts(), file=str(final_path), cpu_s=round(time.process_time() - t_cpu, 3))


class McapProcess:
    """The parent's side of the writer process: start it when the record begins; :meth:`finish`
    once run.bin and the CAN spool are final (the record and the CAN log closed)."""

    def __init__(self, run_dir: Path, settings: MonitorSettings, can_spool: Path | None,
                 sync0: int, rate_hz: float, metadata: dict[str, str] | None = None) -> None:
        self.spec = {"run_dir": str(run_dir), "settings": settings.to_json(),
                     "can_spool": str(can_spool) if can_spool else None, "sync0": int(sync0),
                     "rate_hz": float(rate_hz), "metadata": metadata or {},
                     "t0_ns": t0_ns_of(run_dir)}
        self.proc: subprocess.Popen[bytes] | None = None
        self.result: dict[str, Any] = {"file": None}
        # the spool is opened here and the descriptor handed over: the CAN log's close removes
        # the spool once converted, possibly before the child has started
        fh = None
        try:
            fh = open(can_spool, "rb") if can_spool is not None else None
        except OSError:
            fh = None
        self.spec["can_fd"] = fh.fileno() if fh is not None else None
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "stewart_hil.monitor.mcap", json.dumps(self.spec)],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, close_fds=True,
                pass_fds=(fh.fileno(),) if fh is not None else ())
        except OSError as exc:
            self.result["error"] = f"writer not started: {exc}"
        finally:
            if fh is not None:
                fh.close()

    def finish(self, events: Iterable[tuple[int, int, str]] = (),
               timeout: float = FINISH_TIMEOUT_S) -> dict[str, Any]:
        """Tell the writer the files are final (with ``events``: (cycle, level, text) the rows do
        not hold) and wait for run.mcap (idempotent)."""
        p, self.proc = self.proc, None
        if p is None:
            return self.result
        t0 = time.perf_counter()
        said = "".join(json.dumps(list(e)) + "\n" for e in events).encode()
        try:
            out, _ = p.communicate(said, timeout=timeout)   # then EOF: the files are final
            line = out.decode(errors="replace").strip().splitlines()[-1:] if out else []
            self.result = json.loads(line[0]) if line else {"file": None}
            if p.returncode != 0:
                self.result["error"] = f"writer exit status {p.returncode}"
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()
            self.result = {"file": None, "error": f"writer not done after {timeout:g} s "
                                                  f"(stewart-hil export DIR writes run.mcap)"}
        except (OSError, ValueError) as exc:
            self.result = {"file": None, "error": f"writer: {exc}"}
        self.result["finish_wait_s"] = round(time.perf_counter() - t0, 3)
        return self.result


def write_mcap(run_dir: str | Path, settings: MonitorSettings, rate_hz: float = 50.0,
               metadata: dict[str, str] | None = None) -> Path:
    """run.mcap of a finished run directory: from run.bin and the CAN spool, or the CAN log's text
    form (asc, log, blf) when the spool was converted (``stewart-hil export``)."""
    d = Path(run_dir)
    spools = sorted(d.glob("*.spool"))
    spec = {"run_dir": str(d), "settings": settings.to_json(), "rate_hz": rate_hz,
            "can_spool": str(spools[0]) if spools else None, "metadata": metadata or {}}
    logs = [p for ext in ("asc", "log", "blf") for p in sorted(d.glob(f"*.{ext}"))]
    if spools or not logs:
        follow(spec)
    else:
        _add_log_frames(d, settings, logs[0], spec)
    return d / RUN_MCAP


def _add_log_frames(d: Path, settings: MonitorSettings, log: Path, spec: dict[str, Any]) -> None:
    """Rebuild run.mcap with the frames of a text CAN log (python-can's LogReader)."""
    import can

    frames = []
    with can.LogReader(str(log)) as reader:
        for msg in reader:
            if msg.is_error_frame or msg.is_remote_frame:
                continue
            frames.append((float(msg.timestamp), int(msg.arbitration_id), int(msg.dlc),
                           SPOOL_RX if msg.is_rx else 0, bytes(msg.data).ljust(8, b"\0")))
    cols = json.loads((d / "run.columns.json").read_text())
    nc = len(cols)
    rows = np.fromfile(d / "run.bin", dtype=np.float64)
    rows = rows[:rows.size - rows.size % nc].reshape(-1, nc)
    part = d / (RUN_MCAP + ".part")
    with open(part, "wb") as out:
        b = McapBuilder(out, settings, cols, t0_ns_of(d), None, float(spec["rate_hz"]),
                        spec.get("metadata"))
        b.add_rows(rows)
        b.add_frames(frames)
        b.finish()
    os.replace(part, d / RUN_MCAP)


def main(spec_json: str) -> int:
    spec = json.loads(spec_json)
    try:
        res = follow(spec, wake=sys.stdin)
    except Exception as exc:  # noqa: BLE001 - the run goes on; the record says why
        print(json.dumps({"file": None, "error": f"{type(exc).__name__}: {exc}"}), flush=True)
        return 1
    print(json.dumps(res), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))


__all__ = ["McapBuilder", "McapProcess", "RUN_MCAP", "ROW_CHANNELS", "follow", "write_mcap"]
