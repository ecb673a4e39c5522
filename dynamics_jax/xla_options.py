"""The XLA:CPU code generator the rigid-body kernels are compiled with.

The fused kernels (:mod:`dynamics_jax.kinematics`, "Kernel layout" in docs/dynamics.md) are
single loops of a few thousand elementwise operations. XLA:CPU's default MLIR fusion emitters
compile such a loop several times slower than its classic loop emitters, and the code they
produce ran slower too: for the 13-joint tree's base wrench, 26–39 s against 8–12 s to compile,
1.2 against 0.55 µs per sample (one run each, load 6–7). The choice is an XLA debug option
that XLA reads once, when JAX creates its CPU backend, and that cannot be set for a jitted
function that other jitted functions call; so :mod:`dynamics_jax` asks for it on import.
"""

from __future__ import annotations

import os

FLAG = "--xla_cpu_use_fusion_emitters=false"


def use_classic_cpu_emitters() -> bool:
    """Add :data:`FLAG` to ``XLA_FLAGS`` unless the user chose the emitters themselves or JAX's
    backend already exists (then nothing changes). ``True`` if the flag is in effect."""
    from jax._src import xla_bridge  # jax 0.10 has no public "backend created" query

    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" in flags:
        return FLAG in flags.split()
    if xla_bridge.backends_are_initialized():
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {FLAG}".strip()
    return True
