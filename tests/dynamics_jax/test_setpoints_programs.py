"""A session plan's setpoints from two small compiled programs equal the one-program path.

:func:`bench.setpoints.plan_setpoints_for` (the servo inverse alone, the feed-forward in fixed
chunks, the wrench given) must return what :func:`bench.setpoints.cycle_setpoints_for` (one
program: RNEA, friction, base wrench, FFTs) does for the same motion; the chunked feed-forward
must equal the whole-array one for any length while compiling ONE program for all of them
(a stop's ramp out of a new duration runs code compiled before enabling).

Same sizes as the session tests (250 Hz, T = 0.8 s: 200 samples), so compiled code is shared.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench.config import mock_config
from bench.preflight import check_bus_load
from bench.setpoints import cycle_setpoints_for, plan_setpoints_for
from dynamics_jax.setpoints import FF_CHUNK, feedforward_chunked, feedforward_force
from firmware_iface.mock.truth import default_truth

RATE, PERIOD = 250.0, 0.8


@pytest.fixture(scope="module")
def model():
    return default_truth()


def _motion(n: int, period: float, rate: float):
    """A smooth periodic motion of the RPPP well inside its limits: ``q, q̇, q̈ (n, 4)``."""
    t = np.arange(n)[:, None] / rate
    w = 2 * np.pi / period
    amp = np.array([0.05, 0.02, 0.01, 0.015])
    phase = np.array([0.0, 0.7, 1.3, 2.1])
    q = amp * np.sin(w * t + phase) + 0.3 * amp * np.sin(2 * w * t)
    qd = amp * w * np.cos(w * t + phase) + 0.6 * amp * w * np.cos(2 * w * t)
    qdd = -amp * w**2 * np.sin(w * t + phase) - 1.2 * amp * w**2 * np.sin(2 * w * t)
    return q, qd, qdd


def test_plan_setpoints_equal_the_one_program_path(model):
    cfg = mock_config(rate=RATE, noise=False)
    velocity_ff = "velocity" in check_bus_load(cfg)["feedforward"]  # as the session plans it
    q, qd, qdd = _motion(round(PERIOD * RATE), PERIOD, RATE)
    one = cycle_setpoints_for(cfg, model, q, qd, qdd, PERIOD, velocity_ff=velocity_ff)
    # the wrench is passed through (that the session's is the model's along the motion is
    # tests/bench/test_plan_cache.py's check); the commands and forces are recomputed
    two = plan_setpoints_for(cfg, model, q, qd, qdd, PERIOD, one[4], velocity_ff=velocity_ff)
    for name, a, b in zip(("r", "rd", "rdd", "tau"), one[:4], two[:4], strict=True):
        assert b.shape == a.shape, name
        scale = max(float(np.abs(a).max()), 1e-12)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-10 * scale, err_msg=name)
    # the servo inverse really acted (the commands lead the motion), so the check has teeth
    assert float(np.abs(two[0] - q).max()) > 1e-3 * float(np.abs(q).max())


def test_chunked_feedforward_equals_the_whole_array_with_one_program(model):
    mech, v, c = model.mechanism, model.viscous, model.coulomb

    def whole(q, qd, qdd):  # one FF_CHUNK-sample call: the program the chunks run
        return np.asarray(feedforward_force(mech, v, c, q, qd, qdd))

    q, qd, qdd = _motion(3 * FF_CHUNK + 17, PERIOD, RATE)
    first = whole(q[:FF_CHUNK], qd[:FF_CHUNK], qdd[:FF_CHUNK])
    compiled = feedforward_force._cache_size()
    for n in (1, FF_CHUNK - 1, FF_CHUNK, FF_CHUNK + 1, 3 * FF_CHUNK + 17):
        got = feedforward_chunked(mech, v, c, q[:n], qd[:n], qdd[:n])
        assert got.shape == (n, 4)
        np.testing.assert_allclose(got[: min(n, FF_CHUNK)], first[:n], rtol=0, atol=1e-12)
        # the last sample (in a padded chunk for most n): RNEA is per sample, so it is the
        # first row of a chunk that repeats it
        last = whole(*(np.repeat(x[n - 1 : n], FF_CHUNK, axis=0) for x in (q, qd, qdd)))
        np.testing.assert_allclose(got[-1], last[0], rtol=0, atol=1e-12)
    assert float(np.abs(first).max()) > 1.0  # gravity on the y slider at least: not all zeros
    assert feedforward_force._cache_size() == compiled  # every length ran the one program
