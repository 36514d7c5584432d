"""Changing the weight between series: on the emulated rig directly, on a real rig by the operator.

The runner keeps the SYNC loop running (the drive holds the cylinder at standstill in its velocity
loop, and a drive's SYNC watchdog must never starve) while a change is in progress: it calls
:meth:`WeightChanger.begin` once, then polls :meth:`WeightChanger.poll` every cycle until it
returns the weight actually on the cylinder (kg).
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from typing import Any, Callable

from stewart_hil.errors import StewartError


class WeightChangeAborted(StewartError):
    """The operator stopped the protocol at a weight change."""


class WeightChanger(ABC):
    """Puts the weight of the next series on the cylinder."""

    @abstractmethod
    def begin(self, weight_kg: float, series: int, total: int) -> None:
        """Start putting ``weight_kg`` on (series ``series`` of ``total``, 0-based)."""

    @abstractmethod
    def poll(self) -> float | None:
        """None while the change is in progress; then the weight now on the cylinder (kg).
        Raises :class:`WeightChangeAborted` if the operator gave up."""

    def close(self) -> None:
        """Release what :meth:`begin` started (idempotent)."""


class RigWeightChanger(WeightChanger):
    """The emulated single-cylinder rig: ``plant.set_weight(kg)`` between two SYNCs (the rig's
    time only moves on SYNC, so the change lands exactly between two periods)."""

    def __init__(self, plant: Any) -> None:
        self.plant = plant
        self._weight: float | None = None

    def begin(self, weight_kg: float, series: int, total: int) -> None:
        self.plant.set_weight(weight_kg)
        self._weight = float(weight_kg)

    def poll(self) -> float | None:
        return self._weight


class InteractiveWeightChanger(WeightChanger):
    """A real rig: the operator is asked to mount the weight and confirm with Enter, or to type
    the mass actually mounted (kg; it then replaces the planned one in F_L), or ``q`` to stop.

    The question is asked on a background thread so that the SYNC loop keeps running. ``ask`` and
    ``tell`` default to :func:`input` and :func:`print` (tests pass their own)."""

    def __init__(self, ask: Callable[[str], str] = input,
                 tell: Callable[[str], None] = print) -> None:
        self.ask = ask
        self.tell = tell
        self._thread: threading.Thread | None = None
        self._result: float | None = None
        self._error: BaseException | None = None
        self._lock = threading.Lock()

    def begin(self, weight_kg: float, series: int, total: int) -> None:
        self._result = None
        self._error = None
        prompt = (f"series {series + 1}/{total}: put {weight_kg:g} kg on the cylinder (it holds "
                  f"still), then press Enter, or type the mass mounted in kg, or q to stop: ")

        def run() -> None:
            while True:
                try:
                    answer = self.ask(prompt).strip()
                except (EOFError, KeyboardInterrupt) as exc:
                    err: BaseException = WeightChangeAborted(f"no answer at the weight change "
                                                             f"of series {series + 1} ({exc!r})")
                    with self._lock:
                        self._error = err
                    return
                if answer.lower() in ("q", "quit", "stop"):
                    with self._lock:
                        self._error = WeightChangeAborted(
                            f"stopped by the operator at the weight change of series "
                            f"{series + 1}")
                    return
                if not answer:
                    value = float(weight_kg)
                else:
                    try:
                        value = float(answer)
                    except ValueError:
                        self.tell(f"not a mass in kg: {answer!r}")
                        continue
                    if not 0.0 <= value < 1e4:
                        self.tell(f"a mass between 0 and 10000 kg, please (got {value:g})")
                        continue
                with self._lock:
                    self._result = value
                return

        self._thread = threading.Thread(target=run, name="weight-change", daemon=True)
        self._thread.start()

    def poll(self) -> float | None:
        with self._lock:
            if self._error is not None:
                raise self._error
            return self._result

    def close(self) -> None:
        self._thread = None  # a daemon thread blocked in input() dies with the process
