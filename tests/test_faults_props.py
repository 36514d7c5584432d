"""Property-based tests (hypothesis) of what bad input can reach: the frame decoders on both sides
of the bus (the master's CanLink/TpdoDecoder/RpdoPacker, the rig's dispatch and each drive's
handlers) and the loading of the rig's EDS. Bad frames are counted and ignored, never raised;
a bad EDS is one ConfigError line."""

from __future__ import annotations

import itertools

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stewart_hil.bus.link import CanLink
from stewart_hil.bus.pdo import (
    PdoLayout,
    RpdoPacker,
    RxTable,
    TpdoDecoder,
    clamp_raw,
    command_table,
)
from stewart_hil.errors import ConfigError

_names = itertools.count()
FAST = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def layout(cfg):
    return PdoLayout.from_config(cfg)


payload = st.binary(min_size=0, max_size=8)
frame = st.tuples(st.integers(0, 0x7FF), payload, st.booleans(), st.booleans(), st.booleans())


# -- the master side --------------------------------------------------------------------------


@FAST
@given(data=st.data())
def test_tpdo_decoder_is_struct_exact(layout, data):
    table = RxTable(layout)
    for leg, node in enumerate(layout.node_ids):
        for spec in layout.tpdos:
            raw = data.draw(st.binary(min_size=spec.length, max_size=spec.length))
            dec = TpdoDecoder(spec, node, leg, table)
            dec.decode(raw)
            vals = spec.struct.unpack(raw)
            for e, v in zip(spec.entries, vals):
                assert table.values[e.index][leg] == v


@FAST
@given(values=st.lists(st.integers(-2**40, 2**40), min_size=6, max_size=6))
def test_rpdo_packer_round_trips_clamped_values(layout, values):
    cmd = command_table(layout)
    for spec in layout.rpdos:
        for e in spec.entries:
            cmd[e.index][:] = [clamp_raw(e.code, v) for v in values]
    for leg, node in enumerate(layout.node_ids):
        for spec in layout.rpdos:
            p = RpdoPacker(spec, node, leg, cmd)
            out = spec.struct.unpack(p.data())
            assert len(p.data()) == spec.length
            for e, v in zip(spec.entries, out):
                assert v == clamp_raw(e.code, values[leg])


class _Sink:
    def __init__(self):
        self.got = []

    def __call__(self, data):
        self.got.append(bytes(data))


@pytest.fixture()
def link(layout):
    bus = can.Bus(interface="virtual", channel=f"props-{next(_names)}")
    lk = CanLink(bus)
    sinks = {}
    for spec in layout.tpdos:
        for node in layout.node_ids:
            s = _Sink()
            lk.set_fast(spec.cob_id(node), spec.length, s)
            sinks[spec.cob_id(node)] = (s, spec.length)
    yield lk, sinks
    lk.close()
    bus.shutdown()


@FAST
@given(frames=st.lists(frame, max_size=40))
def test_master_dispatch_counts_and_ignores_bad_frames(link, frames):
    lk, sinks = link
    for s, _ in sinks.values():
        s.got.clear()
    before = lk.counters.as_dict()
    expect = {"bad_length": 0, "unknown_id": 0, "error_frames": 0}
    delivered = {k: [] for k in sinks}
    for cid, data, ext, remote, err in frames:
        msg = can.Message(arbitration_id=cid, data=data if not remote else b"",
                          is_extended_id=ext, is_remote_frame=remote, is_error_frame=err,
                          check=False)
        lk.dispatch(msg)                  # never raises
        if err:
            expect["error_frames"] += 1
        elif remote or ext:
            expect["unknown_id"] += 1
        elif cid in sinks:
            if len(data) != sinks[cid][1]:
                expect["bad_length"] += 1
            else:
                delivered[cid].append(bytes(data))
    after = lk.counters.as_dict()
    expect["unknown_id"] += sum(1 for cid, data, ext, remote, err in frames
                                if not (err or ext or remote) and cid not in sinks)
    for k, n in expect.items():
        assert after[k] - before[k] == n, k
    for cid, (s, _) in sinks.items():
        assert s.got == delivered[cid]            # only right-length frames reach a decoder


# -- the rig side ------------------------------------------------------------------------------


class _NullBus:
    def __init__(self):
        self.sent = 0

    def send(self, msg, timeout=None):
        self.sent += 1


@pytest.fixture(scope="module")
def rig(cfg):
    from drives.rig import Rig
    from drives.rig.fake_plant import SpringPlant

    r = Rig(cfg, _NullBus(), plant=SpringPlant())
    r.boot()
    return r


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frames=st.lists(frame, max_size=30))
def test_rig_dispatch_never_raises_on_any_frame(rig, frames):
    c0 = rig.counters()
    n_ignored = 0
    for cid, data, ext, remote, err in frames:
        msg = can.Message(arbitration_id=cid, data=data if not remote else b"",
                          is_extended_id=ext, is_remote_frame=remote, is_error_frame=err,
                          check=False)
        rig.dispatch(msg)                 # raises nothing, whatever the frame
        n_ignored += bool(ext or remote or err)
    c1 = rig.counters()
    assert c1["errors"] == c0["errors"]
    assert c1["unknown_frames"] - c0["unknown_frames"] >= n_ignored


@FAST
@given(cob=st.integers(0, 0x7FF), data=payload)
def test_a_drive_counts_unknown_and_wrong_length_frames(cfg, cob, data):
    from drives.cia402.drive import Drive

    d = Drive(1, cfg, lambda c, b: None)
    d.boot(0.0)
    unknown, bad = d.unknown_frames, d.bad_length_frames
    known = cob in d.handlers
    d.on_frame(cob, data)                 # raises nothing
    if not known:
        assert (d.unknown_frames, d.bad_length_frames) == (unknown + 1, bad)
    elif (cob == 0x601 and len(data) != 8) or (cob == 0x000 and len(data) != 2) or \
            (cob == 0x080 and len(data) > 1):
        assert (d.unknown_frames, d.bad_length_frames) == (unknown, bad + 1)


# -- the EDS -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def eds_lines(cfg):
    return cfg.path("drive.eds").read_text().splitlines()


def _load(cfg, text: bytes, tmp_path_factory) -> None:
    from stewart_hil.cli import _check_eds

    p = tmp_path_factory.mktemp("eds") / f"e{next(_names)}.eds"
    p.write_bytes(text)
    _check_eds(cfg.with_overrides([f"drive.eds={p}"]))


mutation = st.one_of(
    st.tuples(st.just("delete"), st.integers(0, 10**6)),
    st.tuples(st.just("value"), st.integers(0, 10**6),
              st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=12)),
    st.tuples(st.just("bytes"), st.integers(0, 10**6), st.binary(max_size=12)),
    st.tuples(st.just("truncate"), st.integers(0, 10**6)),
)


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(muts=st.lists(mutation, min_size=1, max_size=4))
def test_a_mutated_eds_loads_or_is_one_config_error(cfg, eds_lines, tmp_path_factory, muts):
    lines = [line.encode() for line in eds_lines]
    for m in muts:
        if not lines:
            break
        i = m[1] % len(lines)
        if m[0] == "delete":
            del lines[i]
        elif m[0] == "value":
            head = lines[i].split(b"=", 1)[0]
            lines[i] = head + b"=" + m[2].encode("utf-8", "replace")
        elif m[0] == "bytes":
            lines[i] = lines[i][: len(lines[i]) // 2] + m[2]
        else:
            lines = lines[:i]
    try:
        _load(cfg, b"\n".join(lines) + b"\n", tmp_path_factory)
    except ConfigError as exc:
        msg = str(exc)
        assert "\n" not in msg and "drive.eds" in msg and "not a usable EDS" in msg


@settings(max_examples=10, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(value=st.integers(0, 0xFFFF))
def test_a_valid_eds_edit_round_trips(cfg, eds_lines, tmp_path_factory, value):
    """Changing a default that nothing overrides (the producer heartbeat 0x1017) keeps the EDS
    valid, and the drive starts with that value."""
    from drives.cia402.od import load_dictionary

    out, in_1017 = [], False
    for line in eds_lines:
        if line.startswith("["):
            in_1017 = line.strip() == "[1017]"
        if in_1017 and line.startswith("DefaultValue="):
            line = f"DefaultValue=0x{value:04X}"
        out.append(line)
    p = tmp_path_factory.mktemp("eds") / f"ok{next(_names)}.eds"
    p.write_text("\n".join(out) + "\n")
    c = cfg.with_overrides([f"drive.eds={p}"])
    from stewart_hil.cli import _check_eds

    _check_eds(c)
    assert load_dictionary(p, 1).entries[(0x1017, 0)].default == value

