"""The mock rig's real-time loop (MockRig.run_realtime) is event-driven: it runs the rig at
each firmware cycle's deadline *and* when a frame's last bit lands on the simulated wire, so
the host gets a frame when the wire delivers it, not at the next 1 ms cycle.

A scripted wall clock (``sleep_until`` jumps to the deadline) makes the schedule exact.
"""

from __future__ import annotations

import pytest

from firmware_iface import protocol as proto
from firmware_iface.mock import MockRig


class ScriptedWallClock:
    """A wall clock that sleeps instantly to the deadline (no ``register``: not a SimClock)."""

    def __init__(self) -> None:
        self.t = 100.0

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)


def test_frames_reach_the_host_when_their_last_bit_lands():
    clock = ScriptedWallClock()
    with MockRig(clock=clock) as rig:
        bus = rig.host_can_bus()
        wakes: list[float] = []
        real_advance = rig.advance_to

        def advance_to(t: float) -> None:
            wakes.append(round((t - 100.0) * 1e6, 3))  # µs after the start
            real_advance(t)

        rig.advance_to = advance_to
        rig.run_realtime(duration=0.0035)
        cycles = [w for w in wakes if w % 1000 == 0]
        assert cycles == [0.0, 1000.0, 2000.0, 3000.0]
        between = [w for w in wakes if w % 1000 != 0]
        # every cycle's two feedback frames (and the status frame) land between cycles
        assert len(between) >= 2 * len(cycles)
        assert all(0 < w % 1000 < 1000 for w in between)
        got = []
        while (m := bus.recv(0.0)) is not None:
            got.append(m.arbitration_id)
        fb = [i for i in got if i in proto.FEEDBACK_IDS]
        # the last cycle's feedback (at 3 ms) landed before the run ended at 3.5 ms: 4 cycles
        assert len(fb) == 2 * len(cycles)
        assert rig.stats()["wakeups"] == len(wakes)


def test_a_wire_event_never_runs_a_cycle_early():
    clock = ScriptedWallClock()
    with MockRig(clock=clock) as rig:
        rig.run_realtime(duration=0.0105)
        st = rig.stats()
        assert st["cycles"] == 11 and st["late_cycles"] == 0
        assert st["time_s"] == pytest.approx(0.0105, abs=1e-3)
