"""A run log's writer process started ahead (bench.runlog.StandbyWriter): the log it writes is
the same as a writer started by the RunLog itself, and one no run log took ends when discarded.

Two short subprocesses (the writers), no JAX.
"""

from __future__ import annotations

import can
import numpy as np

from bench.runlog import RunLog, StandbyWriter, read_can_log, read_samples


def _write(directory, writer):
    log = RunLog(directory, ["t", "x"], flush_rows=4, writer=writer)
    for k in range(10):
        log.add_row(np.array([k * 1e-3, k * k + 0.5]))
        log.can_message(can.Message(timestamp=k * 1e-3, arbitration_id=0x100 + k, data=[k, 1]))
    log.close({"exit": "ok"})


def test_a_standby_writer_writes_the_same_log(tmp_path):
    standby = StandbyWriter()
    _write(tmp_path / "ahead", standby)
    assert standby.take() is None  # the run log took it
    _write(tmp_path / "here", None)
    ahead, here = read_samples(tmp_path / "ahead"), read_samples(tmp_path / "here")
    np.testing.assert_array_equal(ahead["x"], here["x"])
    assert ahead["x"][3] == 9.5 and len(ahead["t"]) == 10
    frames = [(m.arbitration_id, bytes(m.data)) for m in read_can_log(tmp_path / "ahead")]
    assert frames == [(m.arbitration_id, bytes(m.data)) for m in read_can_log(tmp_path / "here")]
    assert frames[4] == (0x104, bytes([4, 1]))


def test_an_unused_standby_writer_ends_when_discarded():
    standby = StandbyWriter()
    proc = standby._proc
    standby.discard()
    assert proc.returncode == 0  # exited on its own at the end of its input
    standby.discard()  # a second discard is a no-op
