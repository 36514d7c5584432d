"""The suite's own layout: CI runs the vcan tests in the qemu guest by collecting `tests/vcan/`
alone (collecting the whole suite there costs about a minute of emulated CPU), so a test marked
`vcan` anywhere else would be deselected on the host and never collected in the guest."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MARK = re.compile(r"\bpytest\.mark\.vcan\b|pytestmark\s*=.*\bvcan\b")


def test_every_vcan_test_is_under_tests_vcan_which_ci_runs_in_the_guest():
    outside = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "tests").rglob("test_*.py")
                     if "vcan" not in p.relative_to(ROOT / "tests").parts[:-1]
                     and p.name != Path(__file__).name and MARK.search(p.read_text()))
    assert outside == [], f"vcan tests outside tests/vcan/ (CI's guest never collects them): " \
                          f"{outside}"
    inside = [p for p in (ROOT / "tests" / "vcan").glob("test_*.py") if MARK.search(p.read_text())]
    assert len(inside) >= 6, inside                 # the mark is still what the pattern finds
    # the guest's command line (its output redirected on the continuation line)
    guest = [ln.rstrip(" \\").split(">")[0].split() for ln in
             (ROOT / ".ci" / "run").read_text().splitlines() if ln.startswith("tools/vcan-vm ")]
    assert len(guest) == 1 and guest[0][-3:] == ["-m", "vcan", "tests/vcan"], guest
