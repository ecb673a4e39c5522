"""One-sample base wrench / joint forces specialised to one mechanism, compiled ahead of time.

:func:`dynamics_jax.base_wrench` takes the mechanism as a pytree argument, so each call of a
jitted one-sample evaluation flattens it (8 leaves), checks every argument against the
compiled signature and converts it (``_call``'s ``jnp.asarray``), then runs a program that
reads the mechanism's numbers from memory one by one (a small XLA thunk each).

:class:`SingleSample` removes the per-call part: the mechanism's parameters (and the base
motion, if any) are closed over as compile-time constants, so they fold into the fused kernel
(docs/dynamics.md, "Kernel layout"): the program is ONE fused loop of 461 flops (RPPP wrench)
to ~3,000 (13-joint joint forces), lowered and compiled once, at construction
(``jax.jit(f).lower(spec).compile()``), for ``q, qd, qdd`` of shape ``(n_dof,)`` float64. A call
hands the three arrays to the executable and nothing else. The numbers are those of
:func:`~dynamics_jax.base_wrench` (same kernels,
``tests/dynamics_jax/test_dynamics_single_sample.py``: to 1e-12).

It is for loops that need one sample at a time (a controller tick, a per-cycle prediction);
batches should keep using :func:`~dynamics_jax.base_wrench`. A new mechanism (or new masses)
needs a new :class:`SingleSample` (a compilation: 0.35 s for the RPPP, 1.0 s for the 13-joint
tree in ``benchmarks/bench_dynamics.py --single-only`` on a quiet 2-core machine); that is the
price of the constants.

JAX's default *asynchronous* CPU dispatch runs a program inline only when XLA's cost analysis
counts fewer than 1,000 flops (PjRt CPU client, ``cheap_computation_``); the RPPP's programs
do, the 13-joint ones go through a worker thread (~10 µs more). The real-time entry points run
JAX with synchronous dispatch anyway (:mod:`bench.jax_dispatch`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from dynamics_jax.dynamics import _KERNELS, FIXED_BASE, BaseMotion
from dynamics_jax.mechanism import Mechanism

#: Outputs a :class:`SingleSample` can compute, and the kernel each one runs.
OUTPUTS = {"wrench": "wrench", "joint_forces": "joint"}


class SingleSample:
    """``f(q, qd, qdd)`` for one sample of one mechanism: ``(6,)`` wrench or ``(n_dof,)`` forces.

    Args:
        mech: the mechanism; its numbers are frozen into the compiled program.
        output: ``"wrench"`` (as :func:`~dynamics_jax.base_wrench`: ``[Fx, Fy, Fz, Mx, My, Mz]``,
            N and N·m about O, O's axes) or ``"joint_forces"`` (as
            :func:`~dynamics_jax.joint_forces`: N·m for revolute, N for prismatic joints).
        base: optional :class:`~dynamics_jax.BaseMotion` of O, ``(3,)`` each, also frozen
            (default: O fixed, gravity −9.81 along y).

    Calling it with ``q, qd, qdd`` of shape ``(n_dof,)`` (float64 JAX or NumPy arrays are
    passed straight through; anything else convertible is converted once) returns a JAX array.
    """

    def __init__(self, mech: Mechanism, output: str = "wrench", base: BaseMotion | None = None):
        if output not in OUTPUTS:
            raise ValueError(
                f"single-sample output must be one of {sorted(OUTPUTS)}, got {output!r}"
            )
        if base is not None:
            base = BaseMotion(*(jnp.asarray(x, dtype=jnp.float64) for x in base))
            if any(x.shape != (3,) for x in base):
                shapes = [tuple(x.shape) for x in base]
                raise ValueError(
                    f"single-sample base motion: each field must be (3,), got {shapes}"
                )
        self.mechanism = mech
        self.output = output
        self.n_dof = mech.n_dof
        kernel = _KERNELS[OUTPUTS[output]]
        pi = mech.inertial_vector()
        frozen_base = FIXED_BASE if base is None else base

        def one_sample(q, qd, qdd):
            # mech, pi and the base are closed over: constants of the program, not arguments
            return kernel(mech, pi, q, qd, qdd, frozen_base)

        spec = jax.ShapeDtypeStruct((self.n_dof,), jnp.float64)
        self._compiled = jax.jit(one_sample).lower(spec, spec, spec).compile()

    def __call__(self, q, qd, qdd) -> jax.Array:
        try:  # the fast path: the executable checks the three arrays itself
            return self._compiled(q, qd, qdd)
        except (TypeError, ValueError):
            pass
        # not float64 (n_dof,) arrays: convert once, or say what is wrong
        args = []
        for name, x in (("q", q), ("qd", qd), ("qdd", qdd)):
            try:
                a = np.asarray(x, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(
                    f"single-sample {self.output}: {name} must be {self.n_dof} numbers, "
                    f"got {type(x).__name__}"
                ) from None
            if a.shape != (self.n_dof,):
                raise ValueError(
                    f"single-sample {self.output}: {name} must have shape ({self.n_dof},), got "
                    f"{a.shape}; batches go through dynamics_jax.base_wrench / joint_forces"
                )
            args.append(a)
        return self._compiled(*args)


def single_sample_wrench(mech: Mechanism, base: BaseMotion | None = None) -> SingleSample:
    """:class:`SingleSample` of the base wrench: ``W = f(q, qd, qdd)`` ``(6,)``."""
    return SingleSample(mech, "wrench", base)


def single_sample_joint_forces(mech: Mechanism, base: BaseMotion | None = None) -> SingleSample:
    """:class:`SingleSample` of the joint forces: ``τ = f(q, qd, qdd)`` ``(n_dof,)``."""
    return SingleSample(mech, "joint_forces", base)
