"""A simulated classic-CAN wire shared by two nodes (host, rig), with its bit time.

Every frame occupies the wire for ``bits(frame) / bitrate`` seconds (``bits`` from
:mod:`firmware_iface.busload`, worst-case stuffing by default, so the simulation is at least as
pessimistic as the budget). When the wire goes idle, the pending frame with the lowest
identifier wins arbitration (ties: the one queued first), exactly as CAN's bitwise arbitration
does. Each node has a bounded transmit queue (``tx_queue_depth`` frames: controller mailboxes plus
driver ring); when a node offers more than the wire carries, its queue grows (latency) and then
overflows (loss, counted). Nothing is dropped or delayed silently: :class:`WireStats` has it all.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
from collections.abc import Callable

import can

HOST, RIG = 0, 1


@dataclasses.dataclass
class WireStats:
    """Counters and figures of a :class:`Wire` (index 0: host, 1: rig)."""

    sent: list[int] = dataclasses.field(default_factory=lambda: [0, 0])
    delivered: list[int] = dataclasses.field(default_factory=lambda: [0, 0])
    overflow_dropped: list[int] = dataclasses.field(default_factory=lambda: [0, 0])
    refused_bus_off: list[int] = dataclasses.field(default_factory=lambda: [0, 0])
    busy_time: float = 0.0
    max_latency: float = 0.0
    max_queue: list[int] = dataclasses.field(default_factory=lambda: [0, 0])

    def load(self, elapsed: float) -> float:
        """Fraction of ``elapsed`` seconds the wire was busy."""
        return self.busy_time / elapsed if elapsed > 0 else 0.0


class Wire:
    """The shared bus. ``submit(node, msg, t)`` queues a frame; ``advance(t)`` returns the frames
    whose last bit is on the wire by ``t`` as ``(t_delivered, destination_node, msg)``.

    Args:
        bitrate: bit/s (classic CAN nominal rate).
        bits: ``bits(msg) -> int``, the frame's length on the wire including stuffing and
            inter-frame space.
        tx_queue_depth: frames each node can hold waiting for the wire (one number, or
            ``(host, rig)``).
        extra_delay: seconds added to every delivery (fault injection "delay frames").
    """

    def __init__(
        self,
        bitrate: float,
        bits: Callable[[can.Message], int],
        tx_queue_depth: int | tuple[int, int] = 32,
        extra_delay: float = 0.0,
    ) -> None:
        if not bitrate > 0:
            raise ValueError(f"wire: bitrate must be > 0, got {bitrate}")
        self.bitrate = float(bitrate)
        self.bits = bits
        d = tx_queue_depth if isinstance(tx_queue_depth, tuple) else (tx_queue_depth,) * 2
        self.depth = (int(d[0]), int(d[1]))
        self.extra_delay = float(extra_delay)
        self.bus_off = False
        self.busy_until = 0.0
        # heaps of plain tuples (cheaper to compare than dataclasses; ``seq`` is unique, so a
        # message is never compared): pending (t_enq, seq, node, msg), in flight
        # (t_done, seq, destination, msg)
        self._pending: list[tuple[float, int, int, can.Message]] = []
        self._count = [0, 0]
        self._seq = itertools.count()
        self._flight: list[tuple[float, int, int, can.Message]] = []
        self.stats = WireStats()

    def queued(self, node: int) -> int:
        return self._count[node]

    def submit(self, node: int, msg: can.Message, t: float) -> bool:
        """Queue ``msg`` from ``node`` at ``t``; ``False`` if refused (bus-off or queue full)."""
        if self.bus_off:
            self.stats.refused_bus_off[node] += 1
            return False
        if self._count[node] >= self.depth[node]:
            self.stats.overflow_dropped[node] += 1
            return False
        heapq.heappush(self._pending, (t, next(self._seq), node, msg))
        c = self._count[node] = self._count[node] + 1
        st = self.stats
        st.sent[node] += 1
        if c > st.max_queue[node]:
            st.max_queue[node] = c
        return True

    def _arbitrate(self, t: float) -> None:
        pend = self._pending
        st = self.stats
        while pend:
            start = self.busy_until
            if pend[0][0] > start:
                start = pend[0][0]
            if start > t:
                return
            # every frame queued by `start` competes; the lowest identifier wins (ties: the one
            # queued first, i.e. the lower seq)
            if len(pend) == 1:
                win = pend.pop()
            else:
                best = None
                for i, p in enumerate(pend):
                    if p[0] <= start:
                        key = (p[3].arbitration_id, p[1])
                        if best is None or key < best[0]:
                            best = (key, i)
                win = pend[best[1]]
                last = pend.pop()
                if best[1] < len(pend):
                    pend[best[1]] = last
                    heapq.heapify(pend)
            t_enq, seq, node, msg = win
            self._count[node] -= 1
            dur = self.bits(msg) / self.bitrate
            self.busy_until = start + dur
            st.busy_time += dur
            done = self.busy_until + self.extra_delay
            if done - t_enq > st.max_latency:
                st.max_latency = done - t_enq
            heapq.heappush(self._flight, (done, seq, 1 - node, msg))

    def next_event(self) -> float:
        """The earliest time after which :meth:`advance` has work: a frame in flight whose last
        bit lands, or a queued frame that can start (``math.inf`` when the wire is idle)."""
        t = self._flight[0][0] if self._flight else math.inf
        if self._pending:
            start = max(self.busy_until, self._pending[0][0])  # heap: [0] is the oldest queued
            t = min(t, start)
        return t

    def advance(self, t: float) -> list[tuple[float, int, can.Message]]:
        """Run the wire to time ``t``; frames completed by then, in delivery order."""
        self._arbitrate(t)
        out = []
        fl = self._flight
        while fl and fl[0][0] <= t:
            done, _, dest, msg = heapq.heappop(fl)
            self.stats.delivered[dest] += 1
            out.append((done, dest, msg))
        return out

    def clear(self) -> None:
        """Drop everything queued or in flight (bus-off: the controllers reset)."""
        self._pending.clear()
        self._flight.clear()
        self._count = [0, 0]
