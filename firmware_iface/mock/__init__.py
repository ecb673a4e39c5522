"""The mock rig: emulates the torso rig byte for byte (CAN frames, load-cell stream, firmware,
servos and the physics of a TRUE mechanism whose parameters differ from nominal).

In-process, lockstep with a simulated clock::

    from firmware_iface.clock import SimClock
    from firmware_iface.mock import MockRig

    clock = SimClock()
    rig = MockRig(clock=clock)               # default truth; MockRig("truth.json", ...) too
    bus = rig.host_can_bus()                 # python-can BusABC (the rig's in-process channel)
    lc = LoadCell(rig.load_cell_url, threaded=False, clock=clock)
    ...                                      # send frames on bus, then
    clock.sleep_until(clock.now() + 1e-3)    # the rig runs one firmware cycle

As a process: ``torso-bench mock-rig --can slcan --serial pty`` (docs/mock_rig.md).

Importing this package registers the ``mockpipe://`` pyserial URL scheme.
"""

import serial as _serial

if "firmware_iface.mock" not in _serial.protocol_handler_packages:
    _serial.protocol_handler_packages.append("firmware_iface.mock")

from firmware_iface.mock.faults import Faults
from firmware_iface.mock.physics import ServoConfig
from firmware_iface.mock.rig import HostAdapter, MockRig
from firmware_iface.mock.truth import default_truth

__all__ = ["Faults", "HostAdapter", "MockRig", "ServoConfig", "default_truth"]
