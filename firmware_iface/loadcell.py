"""The 6-axis load cell on a serial port: Bota Systems frame, streaming parser, host driver.

Frame (Bota Systems serial protocol, 37 bytes, all fields little-endian)::

    offset  size  field
    0       1     header 0xAA
    1       2     status           u16   (0 = OK; bit flags of the sensor otherwise)
    3       24    Fx Fy Fz Mx My Mz  6 x float32   (N, N·m, in the sensor's axes)
    27      4     timestamp        u32   (µs, sensor clock, wraps after ~71.6 min)
    31      4     temperature      float32 (°C)
    35      2     CRC-16/X-25 of the 34 payload bytes (offsets 1..34), u16 little-endian

CRC-16/X-25 (a.k.a. CRC-16/IBM-SDLC): polynomial 0x1021 reflected (0x8408), init 0xFFFF, input
and output reflected, final XOR 0xFFFF; check value ``crc("123456789") == 0x906E``. It is computed
with the standard library's C implementation of the non-reflected CCITT CRC (``binascii.crc_hqx``)
through the bit-reversal identity ``x25(d) = rev16(crc_hqx(rev8(d), 0xFFFF)) ^ 0xFFFF``: 0.3 µs per
frame instead of 25 µs for ``crccheck.crc.CrcX25`` (pure Python), which the tests use as reference.

The parser (:class:`FrameParser`) hunts for a header byte, checks the CRC and on a mismatch
drops that one header byte and hunts again, so after any corruption it locks on the next intact
frame: resynchronisation within one frame. A random 0xAA followed by 36 random bytes passes the
CRC with probability 2⁻¹⁶ (a "false lock"); such a frame can cost at most the following intact
frame, then the parser is back in step. It counts frames, CRC errors and dropped bytes.

:class:`LoadCell` is the host driver over any pyserial URL (device path, pty, ``loop://``, or the
mock rig's ``mockpipe://``), with a lifecycle ``open → start → read… → stop → close``. It imports
neither JAX nor dynamics_jax.
"""

from __future__ import annotations

import binascii
import dataclasses
import struct
import threading
import time
from collections import deque
from typing import Any, NamedTuple, Protocol

import serial

HEADER = 0xAA
PAYLOAD_SIZE = 34
FRAME_SIZE = 1 + PAYLOAD_SIZE + 2
#: Full scale of each channel Fx, Fy, Fz (N), Mx, My, Mz (N·m) of the default (mock) sensor: a
#: reading at or beyond it is saturated (``[safety] load_cell_range`` on a real rig).
FULL_SCALE = (2000.0, 2000.0, 2000.0, 200.0, 200.0, 200.0)
#: Bit flags of the status word are the sensor's own; any non-zero word is a fault for the host.
STATUS_OK = 0

#: Payload layout: status u16, 6 x float32 wrench, u32 timestamp (µs), float32 temperature.
PAYLOAD = struct.Struct("<H6fIf")
_CRC = struct.Struct("<H")
_HEADER = bytes((HEADER,))
assert PAYLOAD.size == PAYLOAD_SIZE

_REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def crc16_x25(data: bytes) -> int:
    """CRC-16/X-25 of ``data`` (see module docstring for the parameters and the identity used)."""
    c = binascii.crc_hqx(bytes(data).translate(_REV8), 0xFFFF)
    return ((_REV8[c & 0xFF] << 8) | _REV8[c >> 8]) ^ 0xFFFF


class LoadCellError(ValueError):
    """Bad load-cell configuration (URL, rate, timeout)."""


class LoadCellTimeout(TimeoutError):  # noqa: N818 (reads as what happened; others import it)
    """No valid frame arrived within the configured timeout: the sensor is lost."""


class Frame(NamedTuple):
    """One decoded sensor frame. ``wrench`` is ``(Fx, Fy, Fz, Mx, My, Mz)`` in sensor axes."""

    status: int
    wrench: tuple[float, float, float, float, float, float]
    timestamp_us: int
    temperature: float

    @property
    def counter(self) -> int:
        """The sensor's monotonic u32 counter (its µs timestamp), which the host's plausibility
        check requires to advance (the Net F/T's frame has one too)."""
        return self.timestamp_us


class Sample(NamedTuple):
    """A frame plus the host time (``clock.now()``, s) at which it was parsed."""

    host_time: float
    frame: Frame


def encode_frame(wrench, timestamp_us: int, status: int = 0, temperature: float = 25.0) -> bytes:
    """The 37 bytes of one frame. ``wrench`` is 6 numbers (N, N·m); values are rounded to float32,
    ``timestamp_us`` is taken modulo 2³² (the sensor's counter wraps)."""
    fx, fy, fz, mx, my, mz = wrench
    payload = PAYLOAD.pack(
        int(status) & 0xFFFF,
        float(fx), float(fy), float(fz), float(mx), float(my), float(mz),
        int(timestamp_us) & 0xFFFFFFFF,
        float(temperature),
    )  # fmt: skip
    return _HEADER + payload + _CRC.pack(crc16_x25(payload))


def decode_payload(payload: bytes) -> Frame:
    """Unpack a 34-byte payload (CRC already checked)."""
    status, fx, fy, fz, mx, my, mz, ts, temp = PAYLOAD.unpack(payload)
    return Frame(status, (fx, fy, fz, mx, my, mz), ts, temp)


@dataclasses.dataclass
class ParserStats:
    """Counters of a :class:`FrameParser`: valid frames, CRC mismatches, bytes thrown away."""

    frames: int = 0
    crc_errors: int = 0
    dropped_bytes: int = 0


class FrameParser:
    """Streaming parser: ``feed(bytes) -> [Frame, ...]``; never raises on any input.

    Bytes before a header are dropped (counted); a header whose CRC does not match counts one CRC
    error and only that header byte is dropped, so a real header inside the bad window is still
    found. At most ``FRAME_SIZE - 1`` bytes of an incomplete frame are kept between calls.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stats = ParserStats()

    @property
    def pending(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[Frame]:
        buf = self._buf
        buf += data
        out: list[Frame] = []
        stats = self.stats
        pos = 0
        n = len(buf)
        while True:
            start = buf.find(HEADER, pos)
            if start < 0:
                stats.dropped_bytes += n - pos
                pos = n
                break
            stats.dropped_bytes += start - pos
            pos = start
            if n - pos < FRAME_SIZE:
                break
            payload = bytes(buf[pos + 1 : pos + 1 + PAYLOAD_SIZE])
            (crc,) = _CRC.unpack_from(buf, pos + 1 + PAYLOAD_SIZE)
            if crc == crc16_x25(payload):
                out.append(decode_payload(payload))
                stats.frames += 1
                pos += FRAME_SIZE
            else:
                stats.crc_errors += 1
                stats.dropped_bytes += 1
                pos += 1
        del buf[:pos]
        return out


class _Clock(Protocol):
    def now(self) -> float: ...


class _Monotonic:
    @staticmethod
    def now() -> float:
        return time.monotonic()


class LoadCell:
    """Host driver of the serial load cell (Bota frame) over any pyserial URL.

    Lifecycle: ``LoadCell(url) → open() → start() → read()… → stop() → close()`` (or use it as a
    context manager, which opens and starts it). ``read()`` returns the samples parsed since the
    previous call (oldest first) and raises :class:`LoadCellTimeout` once no valid frame has
    arrived for ``timeout`` seconds after ``start()`` (lost or disconnected sensor, or a stream so
    corrupted that nothing passes the CRC).

    Args:
        url: pyserial URL or device path (``/dev/ttyUSB0``, a pty path, ``loop://``,
            ``mockpipe://NAME``).
        baudrate: serial line rate (a pty or pipe ignores it). 460800 Bd carries one 37-byte
            frame per ms with 21 % margin (10 bits per byte on the wire).
        timeout: seconds without a valid frame before ``read()`` raises.
        threaded: parse in a background thread (default, for real time: the OS buffer can't
            overflow while the control loop is busy). ``False`` parses inside ``read()``; use it
            with a simulated clock so host and rig run in lockstep, deterministically.
        clock: object with ``now()`` (s) used for sample times and the timeout (default: monotonic
            wall clock; pass a ``firmware_iface.clock.SimClock`` in simulation).
        max_samples: samples kept between two ``read()`` calls; older ones are dropped (counted in
            ``overflowed``).
    """

    def __init__(
        self,
        url: str,
        *,
        baudrate: int = 460800,
        timeout: float = 0.1,
        threaded: bool = True,
        clock: _Clock | None = None,
        max_samples: int = 10000,
        **serial_kwargs: Any,
    ) -> None:
        if not isinstance(url, str) or not url:
            raise LoadCellError(
                "load cell: serial port URL is empty; give a device path, pty or pyserial URL"
            )
        if not (timeout > 0):
            raise LoadCellError(f"load cell: timeout must be > 0 s, got {timeout}")
        self.url = url
        self.baudrate = int(baudrate)
        self.timeout = float(timeout)
        self.threaded = bool(threaded)
        self.clock = clock if clock is not None else _Monotonic()
        self._serial_kwargs = serial_kwargs
        self.parser = FrameParser()
        self._port: serial.SerialBase | None = None
        self._samples: deque[Sample] = deque()
        self._max = int(max_samples)
        self.overflowed = 0
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._running = False
        self._last_valid: float | None = None
        self._error: BaseException | None = None
        self.latest: Sample | None = None

    # -- lifecycle -------------------------------------------------------------------------------
    @property
    def is_open(self) -> bool:
        return self._port is not None

    @property
    def is_running(self) -> bool:
        return self._running

    def open(self) -> LoadCell:
        """Open the serial port (raises ``OSError``/``serial.SerialException`` with the URL)."""
        if self._port is not None:
            return self
        try:
            self._port = serial.serial_for_url(
                self.url, baudrate=self.baudrate, timeout=0, **self._serial_kwargs
            )
        except (serial.SerialException, ValueError) as exc:
            raise OSError(f"load cell: cannot open '{self.url}': {exc}") from None
        return self

    def start(self) -> LoadCell:
        """Discard stale input and start parsing; the timeout counts from now."""
        if self._port is None:
            self.open()
        if self._running:
            return self
        self._port.reset_input_buffer()
        self.parser = FrameParser()
        self._samples.clear()
        self._error = None
        self._last_valid = self.clock.now()
        self._running = True
        if self.threaded:
            self._port.timeout = 0.005  # the thread blocks at most this long per read
            self._thread = threading.Thread(target=self._reader, name="loadcell", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop parsing (the port stays open)."""
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
            if self._port is not None and self._error is None:
                self._port.timeout = 0

    def close(self) -> None:
        self.stop()
        if self._port is not None:
            try:
                self._port.close()
            except (OSError, serial.SerialException):
                pass  # a vanished device: nothing left to release
            finally:
                self._port = None

    def __enter__(self) -> LoadCell:
        return self.open().start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- data ------------------------------------------------------------------------------------
    @property
    def stats(self) -> ParserStats:
        """Parser counters (frames, CRC errors, dropped bytes)."""
        return self.parser.stats

    def _ingest(self, data: bytes) -> None:
        frames = self.parser.feed(data)
        if not frames:
            return
        now = self.clock.now()
        with self._lock:
            for f in frames:
                self._samples.append(Sample(now, f))
            while len(self._samples) > self._max:
                self._samples.popleft()
                self.overflowed += 1
            self.latest = self._samples[-1]
            self._last_valid = now

    def _reader(self) -> None:
        port = self._port
        try:
            while self._running:
                data = port.read(max(1, port.in_waiting))
                if data:
                    self._ingest(data)
        except Exception as exc:  # a vanished device: surfaced by read()
            self._error = exc
            self._running = False

    def poll(self) -> None:
        """Parse whatever the port holds now (non-threaded mode; ``read()`` calls it)."""
        port = self._port
        n = port.in_waiting
        if n:
            self._ingest(port.read(n))

    def read(self) -> list[Sample]:
        """Samples parsed since the previous call, oldest first (possibly empty).

        Raises:
            LoadCellTimeout: no valid frame for ``timeout`` s (sensor lost), or the port failed.
            RuntimeError: the driver was not started.
        """
        if self._port is None or (not self._running and self._error is None):
            raise RuntimeError("load cell: call open() and start() before read()")
        if self._error is not None:
            raise LoadCellTimeout(f"load cell on '{self.url}' failed: {self._error}")
        if not self.threaded:
            try:
                self.poll()
            except (OSError, serial.SerialException) as exc:
                raise LoadCellTimeout(f"load cell on '{self.url}' failed: {exc}") from None
        with self._lock:
            out = list(self._samples)
            self._samples.clear()
            last = self._last_valid
        if not out and self.clock.now() - last > self.timeout:
            s = self.stats
            raise LoadCellTimeout(
                f"load cell on '{self.url}': no valid frame for {self.timeout * 1e3:.0f} ms "
                f"({s.frames} frames, {s.crc_errors} CRC errors so far); check cable and power"
            )
        return out

    def wait(self, n: int = 1, timeout: float | None = None) -> list[Sample]:
        """Block (wall clock) until at least ``n`` samples arrived; returns them.

        For wall-clock use only (a simulated clock never advances while we wait here).
        Raises :class:`LoadCellTimeout` after ``timeout`` (default: the driver's timeout).
        """
        limit = time.monotonic() + (self.timeout if timeout is None else timeout)
        got: list[Sample] = []
        while True:
            got += self.read()
            if len(got) >= n:
                return got
            if time.monotonic() > limit:
                raise LoadCellTimeout(
                    f"load cell on '{self.url}': {len(got)} of {n} frames before the timeout"
                )
            time.sleep(0.0005)
