"""Fixtures and gating for the SocketCAN (vcan0) test suite.

Tests marked ``@pytest.mark.vcan`` need a kernel with SocketCAN and an interface ``vcan0`` that is
up. Where there is none (this project's dev machines and CI have no CAN in their kernel) they are
skipped with a reason that says how to run them, unless ``STEWART_HIL_REQUIRE_VCAN=1`` is set
(``tools/vcan-vm`` sets it in its guest): then a missing vcan0 is an error, so a CI run can never
pass by silently skipping the whole suite.

Every vcan test also gets a hard per-test timeout via ``signal.alarm`` (pytest-timeout is not a
dependency): a blocked ``recv`` would otherwise hang the VM until its overall timeout.
"""

from __future__ import annotations

import errno
import functools
import os
import signal
import socket

import pytest

CHANNEL = "vcan0"
HOW_TO_RUN = (
    "needs SocketCAN vcan0: run `tools/vcan-vm .venv/bin/python -m pytest -m vcan tests/vcan` "
    "(or on a Linux box: sudo ip link add dev vcan0 type vcan && sudo ip link set vcan0 up)"
)
# Seconds per test; the guest runs Python about 16x slower than the host (`import can` takes ~3 s).
TEST_TIMEOUT = int(os.environ.get("STEWART_HIL_VCAN_TEST_TIMEOUT", "120"))


def pytest_configure(config: pytest.Config) -> None:
    # Registered here as well as in pyproject.toml, so the marker is known however pytest is run.
    config.addinivalue_line("markers", "vcan: needs SocketCAN vcan0 (run inside tools/vcan-vm)")
    config.addinivalue_line("markers", "vcan_timeout(seconds): this vcan test's own limit "
                            "instead of STEWART_HIL_VCAN_TEST_TIMEOUT")


@functools.cache
def vcan_problem() -> str | None:
    """None if a raw CAN socket can be bound to vcan0, else a description of what failed."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN"
    try:
        sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return f"AF_CAN socket failed ({exc}; errno 97 means the kernel has no SocketCAN)"
    with sock:
        try:
            sock.bind((CHANNEL,))
        except OSError as exc:
            if exc.errno == errno.ENODEV:
                return f"there is no interface {CHANNEL}"
            return f"cannot bind to {CHANNEL}: {exc}"
    try:
        with open(f"/sys/class/net/{CHANNEL}/operstate") as f:
            state = f.read().strip()
    except OSError:
        state = "unknown"
    if state not in ("up", "unknown"):  # a vcan interface that is up reports "unknown"
        return f"{CHANNEL} is not up (operstate {state})"
    return None


def pytest_runtest_setup(item: pytest.Item) -> None:
    if item.get_closest_marker("vcan") is None:
        return
    problem = vcan_problem()
    if problem is None:
        return
    if os.environ.get("STEWART_HIL_REQUIRE_VCAN") == "1":
        pytest.fail(f"STEWART_HIL_REQUIRE_VCAN=1 but {problem}; {HOW_TO_RUN}", pytrace=False)
    pytest.skip(f"{HOW_TO_RUN} [here: {problem}]")


class VcanTestTimeout(Exception):
    pass


@pytest.fixture(autouse=True)
def vcan_test_timeout(request: pytest.FixtureRequest):
    """Fail a vcan test that runs longer than TEST_TIMEOUT seconds, or its module's
    ``vcan_timeout(seconds)`` (SIGALRM, main thread only)."""
    if request.node.get_closest_marker("vcan") is None:
        yield
        return
    own = request.node.get_closest_marker("vcan_timeout")
    limit = int(own.args[0]) if own is not None else TEST_TIMEOUT
    what = "its vcan_timeout" if own is not None else "STEWART_HIL_VCAN_TEST_TIMEOUT"

    def on_alarm(signum, frame):
        raise VcanTestTimeout(f"vcan test exceeded {limit} s ({what})")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(limit)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
