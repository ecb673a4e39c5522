"""The session plan cache (bench.plan_cache): a second identical plan is loaded, not recomputed,
and equals the computed one; any changed input gives another key; a damaged entry is recomputed;
a loaded plan still goes through the pre-flight (a cached plan cannot pass the limits).

Same rig, model and sizes as tests/bench/test_session_run.py (small mannequin, T = 0.8 s,
250 Hz), so the compiled planning functions are shared within a test run.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bench import plan_cache, session
from bench.config import SafetyConfig, mock_config
from bench.errors import PreflightError
from dynamics_jax.mannequin import Mannequin
from firmware_iface.mock.truth import default_truth

RATE, PERIOD, MANNEQUIN = 250.0, 0.8, "small"


@pytest.fixture(scope="module")
def truth():
    return default_truth()


@pytest.fixture(scope="module")
def config():
    cfg = mock_config(rate=RATE, noise=False)
    return cfg.replace(safety=SafetyConfig(feedback_timeout=0.003, load_cell_timeout=0.003))


def _plan(config, model, folder, period=PERIOD):
    return session.plan_session(
        config, model, "truth", mannequin=MANNEQUIN, period=period, cycles=2, plan_cache=folder
    )


@pytest.fixture(scope="module")
def computed_and_loaded(config, truth, tmp_path_factory):
    folder = tmp_path_factory.mktemp("plans")
    first = _plan(config, truth, folder)
    second = _plan(config, truth, folder)
    return folder, first, second


def test_second_identical_plan_is_loaded_and_equal(computed_and_loaded):
    folder, first, second = computed_and_loaded
    assert "plan_cache_hit" not in first.timings
    assert second.timings.get("plan_cache_hit") == 1.0
    assert len(list(folder.glob("*.npz"))) == 1
    for name in ("q_des", "qd_des", "qdd_des", "reference", "human_reference", "predicted"):
        np.testing.assert_array_equal(getattr(second, name), getattr(first, name), err_msg=name)
    for block in ("cycle", "ramp_in", "ramp_out"):
        a, b = getattr(first, block), getattr(second, block)
        for f in ("q", "qd", "qdd", "force"):
            np.testing.assert_array_equal(getattr(b, f), getattr(a, f), err_msg=f"{block}.{f}")
    assert second.gse_message == first.gse_message
    assert second.static_offset == first.static_offset


def test_every_input_changes_the_key(config, truth):
    man = Mannequin.preset(MANNEQUIN)
    base = plan_cache.plan_key(config, truth, man, PERIOD, 200, False)
    assert plan_cache.plan_key(config, truth, man, PERIOD, 200, False) == base
    heavier = dataclasses.replace(truth, viscous=np.asarray(truth.viscous) * 1.01)
    others = {
        "model": plan_cache.plan_key(config, heavier, man, PERIOD, 200, False),
        "period": plan_cache.plan_key(config, truth, man, 1.0, 250, False),
        "rig": plan_cache.plan_key(config.with_rate(500.0), truth, man, PERIOD, 400, False),
        "mannequin": plan_cache.plan_key(config, truth, Mannequin(26.0, 1.1), PERIOD, 200, False),
        "feed-forward": plan_cache.plan_key(config, truth, man, PERIOD, 200, True),
    }
    assert len(set(others.values()) | {base}) == len(others) + 1, others


def test_damaged_entry_is_recomputed_and_rewritten(computed_and_loaded, config, truth, tmp_path):
    folder, first, _ = computed_and_loaded
    entry = next(folder.glob("*.npz"))
    (tmp_path / entry.name).write_bytes(entry.read_bytes()[:100])  # truncated
    again = _plan(config, truth, tmp_path)
    assert "plan_cache_hit" not in again.timings
    np.testing.assert_allclose(again.cycle.q, first.cycle.q, rtol=0, atol=1e-12)
    assert plan_cache.load(tmp_path, entry.stem) is not None


def test_a_loaded_plan_still_passes_the_preflight(computed_and_loaded, config, truth, tmp_path):
    folder = computed_and_loaded[0]
    entry = next(folder.glob("*.npz"))
    stored = plan_cache.load(folder, entry.stem)
    arrays = {k: stored[k] for k in plan_cache.ARRAYS}
    arrays["r"] = arrays["r"] * 50.0  # setpoints far outside the joint limits
    plan_cache.store(tmp_path, entry.stem, arrays, stored["meta"])
    with pytest.raises(PreflightError, match="gait cycle"):
        _plan(config, truth, tmp_path)


def test_the_predicted_wrench_is_the_models_along_the_desired_motion(computed_and_loaded, truth):
    # planning takes it from the GSE's output instead of computing it again (issue #15)
    from dynamics_jax.dynamics import base_wrench

    _, first, second = computed_and_loaded
    W = np.asarray(base_wrench(truth.mechanism, first.q_des, first.qd_des, first.qdd_des))
    scale = float(np.abs(W).max())
    for plan in (first, second):
        np.testing.assert_allclose(plan.predicted, W, rtol=0, atol=1e-10 * scale)
        np.testing.assert_array_equal(plan.cycle.extra["pred_Fy"], plan.predicted[:, 1])


def test_every_model_parameter_changes_the_key(config, truth):
    # the key reads the mechanism's parameter arrays and the rig model's other fields directly
    man = Mannequin.preset(MANNEQUIN)
    base = plan_cache.plan_key(config, truth, man, PERIOD, 200, False)
    mech = truth.mechanism
    leaves, topology = mech.tree_flatten()
    keys = set()
    for i in range(len(leaves)):  # each parameter array of the mechanism, one entry nudged
        nudged = list(leaves)
        flat = np.asarray(leaves[i], dtype=float).copy().reshape(-1)
        flat[-1] += 1e-9 * max(1.0, abs(flat[-1]))
        nudged[i] = flat.reshape(np.shape(leaves[i]))
        other = dataclasses.replace(truth, mechanism=type(mech).tree_unflatten(topology, nudged))
        keys.add(plan_cache.plan_key(config, other, man, PERIOD, 200, False))
    bias = dataclasses.replace(truth, load_cell_bias=np.asarray(truth.load_cell_bias) + 1e-6)
    keys.add(plan_cache.plan_key(config, bias, man, PERIOD, 200, False))
    assert base not in keys and len(keys) == len(leaves) + 1
