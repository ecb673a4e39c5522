"""The mock's RPPP step (firmware_iface/mock/rppp_step.py, and its numba-compiled twin
rppp_kernel.py that the rig runs) is today's physics.

Three levels: its single-sample model (M, τ, W) equals dynamics_jax's equations on the catalog
truths and on an RPPP with arbitrary placements and axes; one tick equals the compiled JAX
step (physics.make_step) in every branch (tracking, force saturation, braked axes, a
feed-forward); a whole Plant run (transport delay, 1500 ticks) follows the same trajectory as the
JAX plant. The compiled tick equals the Python-float tick bit for bit (same operations in the
same order, no fastmath) on every truth and branch. A truth of another topology falls back to
the JAX step.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dynamics_jax import RigModel, base_wrench, joint_forces, mass_matrix, mechanisms
from firmware_iface.mock import physics, rppp_kernel, rppp_step
from firmware_iface.mock.truth import default_truth

SERVO = physics.ServoConfig()


def _fast(truth, servo=SERVO, dt=1e-3, substeps=4):
    return rppp_step.RpppStep(
        truth.mechanism,
        dt,
        substeps,
        2 * np.pi * np.asarray(servo.bandwidth_hz),
        servo.damping,
        servo.force_limit,
        truth.viscous,
        truth.coulomb,
        physics.COULOMB_VELOCITY,
    )


def _skewed_truth(seed=1):
    """The default truth with every placement rotated, every axis tilted, offsets moved."""
    t = default_truth()
    rng = np.random.default_rng(seed)
    ax = rng.normal(size=(5, 3))
    mech = t.mechanism.replace(
        place_rot=Rotation.random(5, random_state=seed).as_matrix(),
        axis=ax / np.linalg.norm(ax, axis=1, keepdims=True),
        place_pos=rng.normal(size=(5, 3)) * 0.2,
        com=rng.normal(size=(5, 3)) * 0.05,
    )
    return RigModel(mech, t.load_cell_bias, t.load_cell_rotation, t.viscous, t.coulomb)


TRUTHS = {
    "standard": default_truth(),
    "small": default_truth("rppp-small"),
    "fat": default_truth("rppp-fat"),
    "skewed": _skewed_truth(),
}


@pytest.mark.parametrize("name", list(TRUTHS))
def test_model_equals_dynamics_jax(name):
    truth = TRUTHS[name]
    fast, mech = _fast(truth), truth.mechanism
    rng = np.random.default_rng(7)
    for _ in range(4):
        q = rng.normal(size=4) * [0.6, 0.05, 0.02, 0.05]
        qd, qdd = rng.normal(size=4), rng.normal(size=4) * 10
        np.testing.assert_allclose(fast.mass_matrix(q), mass_matrix(mech, q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            fast.joint_forces(q, qd, qdd), joint_forces(mech, q, qd, qdd), rtol=0, atol=1e-11
        )
        # |W| ~ 500 N: 1e-10 is round-off
        np.testing.assert_allclose(
            fast.base_wrench(q, qd, qdd), base_wrench(mech, q, qd, qdd), rtol=0, atol=1e-10
        )


@pytest.fixture(scope="module")
def jax_step():
    truth = TRUTHS["skewed"]
    params = np.concatenate(
        [2 * np.pi * np.asarray(SERVO.bandwidth_hz), SERVO.force_limit, truth.viscous,
         truth.coulomb, [SERVO.damping]]
    )  # fmt: skip
    compiled = physics.compiled_step(1e-3, 4, truth.mechanism, params, 20)
    return lambda x: np.asarray(compiled(truth.mechanism, params, np.asarray(x, float)))


@pytest.mark.parametrize(
    "case",
    [
        ("tracking", [0.02, 0.01, -0.005, 0.01], [0.0] * 4, [1, 1, 1, 1]),
        ("saturating", [1.0, 0.3, 0.2, -0.3], [0.0] * 4, [1, 1, 1, 1]),
        ("braked q1 q3", [0.02, 0.01, -0.005, 0.01], [0.0] * 4, [0, 1, 0, 1]),
        ("braked sliders", [0.5, 0.0, 0.0, 0.0], [0.0] * 4, [1, 0, 0, 0]),
        ("feed-forward", [0.02, 0.01, -0.005, 0.01], [0.3, -0.1, 0.05, 0.2], [1, 1, 1, 1]),
    ],
    ids=lambda c: c[0],
)
@pytest.mark.parametrize("impl", ["python", "numba"])
def test_one_tick_equals_the_compiled_jax_step(jax_step, case, impl):
    _, r, v, on = case
    fast = _fast(TRUTHS["skewed"])
    if impl == "numba":
        fast = rppp_kernel.CompiledRpppStep(fast)
    q, qd = [0.01, 0.02, 0.0, -0.01], [0.3, -0.2, 0.1, 0.05]
    r = [ri if o else qi for ri, qi, o in zip(r, q, on, strict=True)]  # as Plant.tick does
    want = jax_step([*q, *qd, *r, *v, *on])
    got = np.concatenate(fast.step(q, qd, r, v, on))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)
    if case[0] == "saturating":  # the branch is really taken: τ at the limit
        assert np.max(np.abs(got[12:16]) / SERVO.force_limit) > 0.99


Z4, ON = [0.0] * 4, [1] * 4
CASES = [  # (q, q̇, r, v, on): tracking, saturating, braked rows, feed-forward, fast q̇
    ([0.01, 0.02, 0.0, -0.01], [0.3, -0.2, 0.1, 0.05], [0.02, 0.01, -0.005, 0.01], Z4, ON),
    ([0.01, 0.02, 0.0, -0.01], [0.3, -0.2, 0.1, 0.05], [1.0, 0.3, 0.2, -0.3], Z4, ON),
    ([0.4, -0.03, 0.01, 0.02], Z4, [0.4, 0.01, 0.01, 0.0], Z4, [0, 1, 0, 1]),
    ([0.2, 0, 0, 0], [1.5, 0.4, -0.3, 0.2], [0.5, 0, 0, 0], [0.3, -0.1, 0.05, 0.2], [1, 0, 0, 0]),
    ([-1.2, 0.05, -0.04, 0.03], [-2.0, 1.0, 0.5, -0.8], [-1.0, 0.0, 0.0, 0.0], Z4, ON),
]


@pytest.mark.parametrize("name", list(TRUTHS))
def test_compiled_tick_is_the_python_tick_bit_for_bit(name):
    py = _fast(TRUTHS[name])
    nb = rppp_kernel.CompiledRpppStep(py)
    for q, qd, r, v, on in CASES:
        r = [ri if o else qi for ri, qi, o in zip(r, q, on, strict=True)]
        got, want = nb.step(q, qd, r, v, on), py.step(q, qd, r, v, on)
        assert got == want  # tuples of floats: every bit
        assert all(type(x) is float for part in got for x in part)


def test_plant_compiled_and_python_runs_are_identical():
    """A whole Plant run (transport delay, saturating jumps, brakes) with the rig's default
    compiled tick and with the Python-float tick: the same trajectory, every bit."""
    truth = TRUTHS["skewed"]
    servo = physics.ServoConfig(delay_s=0.002)
    nb = physics.Plant(truth, servo, q0=[0.05, 0.0, 0.01, 0.0])
    py = physics.Plant(truth, servo, q0=[0.05, 0.0, 0.01, 0.0], python_step=True)
    assert nb.wait_compiled(timeout=120.0) and not py.wait_compiled(timeout=0.0)
    assert isinstance(nb._step.__self__, rppp_kernel.CompiledRpppStep)
    assert isinstance(py._step.__self__, rppp_step.RpppStep)
    for k in range(600):
        s = np.sin(2 * np.pi * 3.0 * k * 1e-3)
        target = [0.8, 0.2, 0.1, 0.2] if k % 200 == 0 else [0.1 * s, 0.04 * s, 0.01 * s, 0.0]
        on = [True, k < 300 or k > 400, True, k < 500]
        for p in (nb, py):
            p.tick(target, [0.2 * s, 0.0, 0.0, 0.0], on)
        assert (nb._q, nb._qd, nb._tau, nb.wrench) == (py._q, py._qd, py._tau, py.wrench)


def test_a_plant_runs_python_floats_until_the_compiled_tick_arrives():
    """The first rig of a process does not wait for numba: it ticks with the Python-float step
    while the compiled one loads in the background, and switches without a trace (same bits)."""
    truth = TRUTHS["standard"]
    servo = physics.ServoConfig(delay_s=0.0)
    ref = physics.Plant(truth, servo, python_step=True)
    plant = physics.Plant(truth, servo)  # may or may not have the compiled tick yet
    for k in range(300):
        if k == 150:
            assert plant.wait_compiled(timeout=120.0), getattr(plant, "kernel_error", "")
        for p in (plant, ref):
            p.tick([0.02, 0.01, 0.0, -0.01], [0.0] * 4, [True] * 4)
        assert (plant._q, plant._qd, plant._tau, plant.wrench) == (
            ref._q,
            ref._qd,
            ref._tau,
            ref.wrench,
        )


def test_plant_run_follows_the_jax_plant():
    truth = TRUTHS["standard"]
    servo = physics.ServoConfig(delay_s=0.002)
    fast = physics.Plant(truth, servo, q0=[0.05, 0.0, 0.01, 0.0])
    ref = physics.Plant(truth, servo, q0=[0.05, 0.0, 0.01, 0.0], jax_step=True)
    np.testing.assert_allclose(fast.wrench, ref.wrench, atol=1e-10)
    worst = 0.0
    for k in range(1500):
        s = np.sin(2 * np.pi * 1.5 * k * 1e-3)
        target = [0.1 * s, 0.04 * s, 0.01 * s, -0.05 * s]
        if k % 400 == 0:
            target = [0.8, 0.2, 0.1, 0.2]  # a jump that saturates the drives
        on = [True, k < 700 or k > 900, True, k < 1200]
        for p in (fast, ref):
            p.tick(target, [0.0] * 4, on)
        for a, b in ((fast.q, ref.q), (fast.qd, ref.qd), (fast.tau, ref.tau)):
            worst = max(worst, float(np.max(np.abs(a - b))))
        np.testing.assert_allclose(fast.wrench, ref.wrench, rtol=0, atol=1e-8)
    # same trajectory to round-off (the integration is stable: differences do not grow)
    assert worst < 1e-8
    np.testing.assert_allclose(fast.reference, ref.reference, atol=1e-12)
    np.testing.assert_allclose(fast.encoders(), ref.encoders(), atol=1e-12)


def test_other_topologies_fall_back_to_the_jax_step():
    serial = mechanisms.from_topology("RPPP")  # a serial chain, no fixed base: not the RPPP
    assert not rppp_step.supports(serial)
    with pytest.raises(ValueError, match="needs an RPPP"):
        rppp_step.RpppStep(serial, 1e-3, 4, [1.0] * 4, 0.7, [1.0] * 4, [0] * 4, [0] * 4, 1e-3)
    truth = RigModel(serial, np.zeros(6), np.zeros(3), np.zeros(4), np.zeros(4))
    plant = physics.Plant(truth, physics.ServoConfig(delay_s=0.0))
    for _ in range(300):
        plant.tick([0.01, 0.01, 0.0, 0.0], [0.0] * 4, [True] * 4)
    np.testing.assert_allclose(plant.q[:2], [0.01, 0.01], atol=1e-4)


def test_load_cell_model_equals_the_truths_measure():
    truth = TRUTHS["standard"]
    W = np.random.default_rng(2).normal(size=(5, 6)) * 100
    sensor = physics.LoadCellModel(truth)
    got = np.array([sensor.measure(w) for w in W])
    np.testing.assert_allclose(got, truth.measure(W), rtol=0, atol=1e-12)
    # noise: the seeded stream as before (one normal(0, 1, 6) draw per sample, times the std)
    std = np.array([0.5, 0.5, 0.5, 0.05, 0.05, 0.05])
    noisy = physics.LoadCellModel(truth, std, seed=4)
    rng = np.random.default_rng(4)
    want = truth.measure(W[0]) + rng.normal(0.0, 1.0, 6) * std
    np.testing.assert_allclose(noisy.measure(W[0]), want, rtol=0, atol=1e-12)
