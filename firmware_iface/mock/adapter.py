"""The in-process mock rig as a python-can interface: ``interface="torso_mock"``.

A :class:`~firmware_iface.mock.MockRig` built with ``can="virtual"`` registers its channel here;
``can.Bus(interface="torso_mock", channel=rig.can_channel)`` (or
:func:`firmware_iface.canbus.open_bus`) then opens the host's USB-CAN adapter to it, exactly as
``interface="socketcan", channel="can0"`` opens one to the real rig. The entry point is declared
in pyproject (``[project.entry-points."can.interface"]``), the way python-can plugins are.

Underneath it is the rig's in-process channel (:mod:`firmware_iface.mock.channel`: the frames'
bytes go straight into the rig's receive queue and come back from the rig's transmissions, with
python-can ``virtual``'s semantics but none of its per-frame locks and deep copies); sends fail
with ``can.CanOperationError`` while the rig's bus is bus-off (an injected fault), as a real
controller's do.
"""

from __future__ import annotations

import weakref
from typing import Any

import can

#: A :class:`firmware_iface.mock.MockRig` (not imported: the rig imports this module).
MockRig = Any

#: channel -> the in-process rig serving it (weak: a closed, dropped rig disappears)
_RIGS: weakref.WeakValueDictionary[str, Any] = weakref.WeakValueDictionary()


def register(channel: str, rig: MockRig) -> None:
    """Make ``rig`` reachable as ``interface="torso_mock", channel=channel``."""
    _RIGS[channel] = rig


def unregister(channel: str) -> None:
    _RIGS.pop(channel, None)


def rig_on(channel: str) -> MockRig:
    """The in-process rig on ``channel``; a one-line ``CanInitializationError`` if none."""
    rig = _RIGS.get(str(channel))
    if rig is None:
        known = ", ".join(sorted(_RIGS)) or "none"
        raise can.CanInitializationError(
            f"no in-process mock rig on channel {channel!r} (open channels: {known}); start one "
            "with MockRig(can='virtual') in this process, or use the mock-rig command's slcan pty"
        )
    return rig


class MockAdapter(can.BusABC):
    """The host's USB-CAN adapter to an in-process mock rig (module docstring).

    ``MockAdapter(channel)`` looks the rig up; ``rig=`` passes it directly (the rig's own
    :meth:`~firmware_iface.mock.MockRig.host_can_bus`). It is shut down with the rig.
    """

    def __init__(self, channel: str, rig: MockRig | None = None, **kwargs) -> None:
        channel = str(channel)
        self._rig = rig if rig is not None else rig_on(channel)
        self._channel = self._rig.can_link
        self._inbox = self._channel.attach()
        self._open = True
        self.channel_info = f"mock rig adapter on in-process channel {channel!r}"
        kwargs.pop("bitrate", None)  # a software bus: the rig simulates its own bit rate
        super().__init__(channel=channel, **kwargs)
        self._rig._host_buses.append(self)

    @property
    def rig(self) -> MockRig:
        """The rig behind this adapter (tests, diagnostics; the host's loop does not use it)."""
        return self._rig

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            raise can.CanOperationError("mock CAN adapter: send on a bus that was shut down")
        if self._rig.faults.bus_off:
            raise can.CanOperationError("mock CAN adapter: transmit failed, controller is bus-off")
        self._channel.from_host(self._inbox, msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """``BusABC.recv``; without filters (the host's loop) one deque pop, no wrapper calls."""
        if self._filters is None and self._open:
            frames = self._inbox.frames
            if frames:
                return frames.popleft()
            if timeout is not None and timeout <= 0:
                return None
        return super().recv(timeout)

    def _recv_internal(self, timeout: float | None):
        if not self._open:
            raise can.CanOperationError("mock CAN adapter: receive on a bus that was shut down")
        return self._inbox.get(timeout), False

    def shutdown(self) -> None:
        super().shutdown()
        if self._open:
            self._open = False
            self._channel.detach(self._inbox)

    @property
    def state(self) -> can.BusState:
        return can.BusState.ERROR if self._rig.faults.bus_off else can.BusState.ACTIVE
