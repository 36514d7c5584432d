"""Bus-load budget: the stuffing formula, the default mapping's figure, warning and refusal."""

from __future__ import annotations

import pytest

from stewart_hil.bus.budget import check_budget, compute_budget, frame_bits
from stewart_hil.config import load_config
from stewart_hil.errors import ConfigError


def test_frame_bits_match_the_design_notes():
    # design notes section 5: SYNC 55, 2 bytes 75, 4 bytes 95, 8 bytes 135 bit times
    assert [frame_bits(n) for n in (0, 2, 4, 8)] == [55, 75, 95, 135]
    assert frame_bits(1) == 65
    with pytest.raises(ValueError):
        frame_bits(9)


def test_default_mapping_is_1075_us_or_68_5_percent():
    cfg = load_config()
    b = compute_budget(cfg)
    assert b.bits_per_cycle == 1075
    assert b.time_per_cycle_s == pytest.approx(1075e-6)
    assert b.fraction == pytest.approx(1075 / 1570)
    assert round(b.fraction * 100, 1) == 68.5
    assert check_budget(cfg, b) is None
    text = "\n".join(b.lines())
    assert "1075.0 us = 68.5 %" in text
    assert "RPDO2 is event driven" in text and "TPDO2 is event driven" in text
    assert "heartbeats" in text


def test_time_scales_with_bit_rate():
    b = compute_budget(load_config(sets=["can.bitrate=500000", "run.period_s=0.004"]))
    assert b.time_per_cycle_s == pytest.approx(2150e-6)
    assert b.fraction == pytest.approx(2150 / 4000)


BIG = [  # SYNC + 6 x RPDO(4 B) + 6 x TPDO(8 B) = 1435 us = 91 % of 1.57 ms (design notes)
    "can.pdo.rpdo=[{number: 1, cob_base: 0x200, transmission: 1, "
    "entries: [[0x6071, 0, 16], [0x6040, 0, 16]]}]",
    "can.pdo.tpdo=[{number: 1, cob_base: 0x180, transmission: 1, "
    "entries: [[0x6064, 0, 32], [0x6041, 0, 16], [0x6077, 0, 16]]}]",
]


def test_too_big_mapping_is_refused_in_one_line():
    cfg = load_config(sets=BIG)
    b = compute_budget(cfg)
    assert b.bits_per_cycle == 1435
    assert round(b.fraction * 100) == 91
    with pytest.raises(ConfigError) as ei:
        check_budget(cfg, b)
    msg = str(ei.value)
    assert "91.4 %" in msg and "budget_refuse" in msg and "\n" not in msg
    assert msg.startswith("config/can.yaml") or msg.startswith("--set")


def test_between_warn_and_refuse_is_a_warning():
    cfg = load_config(sets=BIG + ["can.budget_refuse=0.95"])
    warning = check_budget(cfg, compute_budget(cfg))
    assert warning is not None and warning.startswith("warning:") and "91.4 %" in warning


def test_sync_pdo_every_nth_sync_still_counts_fully():
    # worst case: the cycle that carries it
    cfg = load_config(sets=["can.pdo.tpdo=[{number: 1, cob_base: 0x180, transmission: 4, "
                            "entries: [[0x6064, 0, 32]]}]"])
    assert compute_budget(cfg).bits_per_cycle == 1075
