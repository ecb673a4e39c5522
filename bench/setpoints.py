"""A rig's setpoint blocks: its configuration fed to :mod:`dynamics_jax.setpoints`.

The maths (RNEA feed-forward with the model's friction, the servo inverse of the drives' lag,
the predicted wrench) is :mod:`dynamics_jax.setpoints`; the learning step across cycles is
:mod:`dynamics_jax.ilc`. This module picks, from a :class:`~bench.config.RigConfig`, what they
need: the drives' bandwidth, damping and delay (``[servo]``), whether the frame layout carries
a velocity feed-forward (the bus budget), and the rates that add to the delay.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from dynamics_jax.setpoints import cycle_setpoints, feedforward_chunked, servo_commands

#: Bandwidth (Hz) assumed when the rig's servo bandwidth is unknown (nothing is compensated).
UNKNOWN_BANDWIDTH = 1e3


def effective_delay(transport_delay: float, feedback_rate: float, control_rate: float) -> float:
    """Delay (s) from the host's write to the drive's reference: the drive's transport delay,
    one firmware cycle ``1/feedback_rate`` (the frame is acted on at the next one), and half a
    control period ``0.5/control_rate`` (the firmware holds each setpoint for a period: a
    zero-order hold, whose phase lag is that of half a period's delay)."""
    return transport_delay + 1.0 / feedback_rate + 0.5 / control_rate


def _servo(plan_cfg, n: int) -> tuple[tuple, float, float, bool]:
    """``(bandwidth (n,), damping, delay, compensate)`` of rig ``plan_cfg``'s ``[servo]``."""
    sv = plan_cfg.servo
    bw = sv.bandwidth if sv.bandwidth is not None else (UNKNOWN_BANDWIDTH,) * n
    compensate = bool(sv.compensate and sv.bandwidth is not None)
    delay = effective_delay(sv.delay, plan_cfg.feedback_rate, plan_cfg.control_rate)
    return bw, float(sv.damping), float(delay), compensate


def cycle_setpoints_for(plan_cfg, model, q, qd, qdd, period, *, velocity_ff: bool):
    """:func:`dynamics_jax.setpoints.cycle_setpoints` for rig ``plan_cfg`` (a
    :class:`~bench.config.RigConfig`; its servo and rates) and ``model`` (a
    :class:`dynamics_jax.RigModel`): ``(r, rd, rdd, tau, W_pred)`` numpy arrays, each
    ``(N, n)`` (``W_pred (N, 6)``). ``velocity_ff``: the plan's bus budget streams a velocity
    feed-forward (``"velocity" in plan.bus["feedforward"]``, computed once per plan)."""
    bw, damping, delay, compensate = _servo(plan_cfg, q.shape[1])
    r, rd, rdd, tau, W = (
        np.asarray(x)
        for x in cycle_setpoints(
            model.mechanism,
            jnp.asarray(model.viscous),
            jnp.asarray(model.coulomb),
            jnp.asarray(q),
            jnp.asarray(qd),
            jnp.asarray(qdd),
            float(period),
            jnp.asarray(bw),
            damping,
            delay,
            compensate=compensate,
            velocity_ff=velocity_ff,
        )
    )
    return r, rd, rdd, tau, W


def plan_setpoints_for(plan_cfg, model, q, qd, qdd, period, wrench, *, velocity_ff: bool):
    """What :func:`cycle_setpoints_for` returns, for a plan that already has the model's wrench
    along the motion (``wrench (N, 6)``: the GSE's ``base_wrench(model.mechanism, q, q̇, q̈)``,
    returned as ``W_pred``): the commands by :func:`dynamics_jax.setpoints.servo_commands`, the
    feed-forward by :func:`dynamics_jax.setpoints.feedforward_chunked` (the program the ramps
    use). Same maths, two small compiled programs instead of a third RNEA (issue #15)."""
    r, rd, rdd = _commands(plan_cfg, q, qd, qdd, period, velocity_ff)
    tau = feedforward_chunked(model.mechanism, model.viscous, model.coulomb, q, qd, qdd)
    return r, rd, rdd, tau, np.array(wrench, dtype=float)


def _commands(plan_cfg, q, qd, qdd, period, velocity_ff: bool):
    """``(r, ṙ, r̈)`` numpy ``(N, n)``: the servo inverse of rig ``plan_cfg``'s drives."""
    bw, damping, delay, compensate = _servo(plan_cfg, q.shape[1])
    return tuple(
        np.asarray(x)
        for x in servo_commands(
            jnp.asarray(q),
            jnp.asarray(qd),
            jnp.asarray(qdd),
            float(period),
            jnp.asarray(bw),
            damping,
            delay,
            compensate=compensate,
            velocity_ff=velocity_ff,
        )
    )
