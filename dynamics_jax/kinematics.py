"""Forward kinematics of a mechanism: pose, velocity and acceleration of every body in frame O.

Recursion over the tree (bodies are stored parent-first), for body ``i`` with parent ``p``,
placement ``(Rp_i, tp_i)``, unit joint axis ``s`` (body frame) and joint variable ``q``:

``R_i = R_p · Rpl_i · Rot(s, q)`` (revolute) or ``R_p · Rpl_i`` (prismatic, fixed)
``p_i = p_p + R_p · (tp_i + [prismatic] Rpl_i · s · q)``
``ω_i = ω_p + [revolute] ŝ q̇``                      with ``ŝ = R_i · s`` the axis in O
``v_i = v_p + ω_p × r + [prismatic] ŝ q̇``           with ``r = p_i − p_p``
``α_i = α_p + [revolute] (ŝ q̈ + ω_p × ŝ q̇)``
``a_i = a_p + α_p × r + ω_p × (ω_p × r) + [prismatic] (ŝ q̈ + 2 ω_p × ŝ q̇)``

The root state is the base motion of O (zero for a fixed embedding). All vectors are inertial
quantities expressed in O's axes at the current instant, so the same formulas serve a moving base.

Internal layout ("components"): the kernels here and in :mod:`dynamics_jax.dynamics` take
``q, qd, qdd`` as ``(*B, n)`` (the project's time-first layout; ``B`` may be empty for one
sample) and work on components (:mod:`dynamics_jax.vec3`): every vector is three arrays of
shape ``(*B)`` (or Python floats when known at trace time), and the tree is unrolled body by
body, so each output component is one elementwise expression that XLA fuses into a single loop
over the samples; :func:`dynamics_jax.vec3.assemble` writes the components back as ``(*B, k)``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from dynamics_jax import vec3 as v3
from dynamics_jax.mechanism import Mechanism


def bcast(x: jnp.ndarray, n_batch: int) -> jnp.ndarray:
    """Append ``n_batch`` unit axes so a per-body constant broadcasts against ``(..., *B)``."""
    return x.reshape(x.shape + (1,) * n_batch)


class BodyStates(NamedTuple):
    """Kinematic state of every body origin (body frame = joint frame), shapes ``(..., nb, ...)``.

    ``R`` rotation body→O ``(nb, 3, 3)``; ``p`` origin position; ``omega`` angular velocity;
    ``v`` origin velocity; ``alpha`` angular acceleration; ``a`` origin acceleration
    (all ``(nb, 3)``, in O's axes). ``axis`` is each joint axis in O ``(nb, 3)``.
    """

    R: jnp.ndarray
    p: jnp.ndarray
    omega: jnp.ndarray
    v: jnp.ndarray
    alpha: jnp.ndarray
    a: jnp.ndarray
    axis: jnp.ndarray


class Frame(NamedTuple):
    """One body's state on components (:mod:`dynamics_jax.vec3`): as :class:`BodyStates`."""

    R: v3.Mat
    p: v3.Vec
    omega: v3.Vec
    v: v3.Vec
    alpha: v3.Vec
    a: v3.Vec
    axis: v3.Vec


def _row(x, i: int) -> tuple:
    """Components of row ``i`` of a per-body leaf (floats when the mechanism is a constant)."""
    return v3.components(x[i] if isinstance(x, jax.core.Tracer) else np.asarray(x)[i])


def frames(mech: Mechanism, q, qd, qdd, root, store=None) -> list[Frame]:
    """The recursion (module docstring), unrolled body by body: ``q, qd, qdd (*B, n)``;
    ``root = (omega0, v0, alpha0, a0)`` of frame O, each a :data:`~dynamics_jax.vec3.Vec`.

    Returns one :class:`Frame` per body, parent-first. A revolute joint costs one sine and one
    cosine per sample; a fixed or prismatic joint's rotation is its placement's (constants).
    ``store``, if given, maps each body's frame before its children read it (e.g.
    :func:`stored`, to compute it once into memory when many outputs need it).
    """
    qs, qds, qdds = (v3.components(x) if mech.n_dof else () for x in (q, qd, qdd))
    O = Frame(v3.EYE, v3.ZERO, *root, v3.ZERO)
    jnt = {b: j for j, b in enumerate(mech.dof_bodies)}
    out: list[Frame] = []
    for i, (parent, kind) in enumerate(zip(mech.parents, mech.joint_types, strict=True)):
        par = O if parent < 0 else out[parent]
        place = tuple(_row(mech.place_rot[i], k) for k in range(3))
        s = _row(mech.axis, i)
        s_par = v3.matvec(place, s)  # joint axis in the parent frame
        t_loc = _row(mech.place_pos, i)
        R_loc = place
        if kind == "revolute":
            x = qs[jnt[i]]
            R_loc = v3.matmul(place, v3.axis_rotation(s, jnp.cos(x), jnp.sin(x)))
        elif kind == "prismatic":
            t_loc = v3.vadd(t_loc, v3.scale(qs[jnt[i]], s_par))
        R = v3.matmul(par.R, R_loc)
        r = v3.matvec(par.R, t_loc)
        s_o = v3.matvec(par.R, s_par)
        w_r = v3.cross(par.omega, r)
        omega, v, alpha = par.omega, v3.vadd(par.v, w_r), par.alpha
        a = v3.vsum(par.a, v3.cross(par.alpha, r), v3.cross(par.omega, w_r))
        if kind != "fixed":
            sv = v3.scale(qds[jnt[i]], s_o)
            sa = v3.scale(qdds[jnt[i]], s_o)
            w_sv = v3.cross(par.omega, sv)
            if kind == "revolute":
                omega = v3.vadd(omega, sv)
                alpha = v3.vsum(alpha, sa, w_sv)
            else:
                v = v3.vadd(v, sv)
                a = v3.vsum(a, sa, w_sv, w_sv)
        f = Frame(R, v3.vadd(par.p, r), omega, v, alpha, a, s_o)
        out.append(f if store is None else store(f))
    return out


def stored(frame: Frame, batch: tuple[int, ...]) -> Frame:
    """The frame computed once into one ``(*B, 21)`` array and read back from it.

    For outputs with hundreds of components (the regressor): without it, every output column's
    fused loop would recompute the frame's whole chain of ancestors (vec3.assemble).
    """
    leaves, tree = jax.tree.flatten(frame)
    block = jax.lax.optimization_barrier(v3.assemble(tuple(leaves), batch))
    return jax.tree.unflatten(tree, [block[..., j] for j in range(len(leaves))])


def body_states(
    mech: Mechanism,
    q: jnp.ndarray,
    qd: jnp.ndarray,
    qdd: jnp.ndarray,
    root: tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray, jnp.ndarray],
) -> BodyStates:
    """:func:`frames` as arrays: states ``(*B, nb, 3[, 3])`` for ``q, qd, qdd (*B, n)`` and a
    root ``(omega0, v0, alpha0, a0)`` of ``(*B, 3)`` or ``(3,)`` arrays."""
    batch = jnp.broadcast_shapes(q.shape[:-1], *(jnp.shape(x)[:-1] for x in root))
    fs = frames(mech, q, qd, qdd, tuple(v3.components(x) for x in root))

    def arr(x):  # nested tuples of components -> array, component axes after the batch axes
        if isinstance(x, tuple):
            return jnp.stack([arr(c) for c in x], len(batch))
        return jnp.broadcast_to(jnp.asarray(x, dtype=jnp.float64), batch)

    return BodyStates(*(jnp.stack([arr(f[k]) for f in fs], len(batch)) for k in range(7)))


def forward_kinematics(mech: Mechanism, q: jnp.ndarray, qd=None, qdd=None) -> BodyStates:
    """Every body's pose (and velocity, acceleration) in frame O for a fixed base.

    Args:
        mech: the mechanism.
        q, qd, qdd: joint positions, velocities, accelerations ``(..., n_dof)``; ``qd``, ``qdd``
            default to zero.

    Returns:
        :class:`BodyStates` with leading axes ``(...)`` then the body axis.
    """
    q = jnp.asarray(q, dtype=jnp.float64)
    qd = jnp.zeros_like(q) if qd is None else jnp.asarray(qd, dtype=jnp.float64)
    qdd = jnp.zeros_like(q) if qdd is None else jnp.asarray(qdd, dtype=jnp.float64)
    return _forward_kinematics(mech, q, qd, qdd)


@jax.jit
def _forward_kinematics(mech: Mechanism, q, qd, qdd) -> BodyStates:
    lead = jnp.broadcast_shapes(q.shape, qd.shape, qdd.shape)[:-1]
    q, qd, qdd = (jnp.broadcast_to(x, (*lead, q.shape[-1])) for x in (q, qd, qdd))
    return body_states(mech, q, qd, qdd, (np.zeros(3),) * 4)  # NumPy: folded constants


def com_positions(mech: Mechanism, states: BodyStates) -> jnp.ndarray:
    """CoM of every body in O, ``(..., nb, 3)``."""
    return states.p + jnp.einsum("...bij,bj->...bi", states.R, mech.com)
