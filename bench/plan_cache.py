"""A session plan's computed arrays cached on disk, keyed by everything they are computed from.

Planning a session (:func:`bench.session.plan_session`) computes, before anything is checked,
three things from its inputs: the mannequin's reference wrench over one cycle, the periodic GSE
solution and the cycle's setpoints (feed-forward, lag compensation, predicted wrench). In a fresh
process most of that time is JAX tracing and lowering the GSE, which JAX's persistent compilation
cache does not save (it skips XLA's compilation only). The same rig, model, mannequin and period
give the same arrays, so a later start loads them instead (a few ms).

**What is cached**: the reference ``W_h (N, 6)`` and the upper part's mass, the GSE's
``q, q̇, q̈ (N, n)`` and its message, the setpoints ``r, ṙ, r̈, τ (N, n)`` and the predicted
wrench ``(N, 6)``. **What is not**: every check. The pre-flight (joint, velocity, acceleration
and force limits of the cycle and its ramps, the bus budget) runs on the loaded arrays exactly as
on computed ones, so a cached plan can never command the rig outside its configured limits.

**Key** (:func:`plan_key`): SHA-256 of a canonical JSON of the rig configuration
(``RigConfig.to_dict()``, so limits, rates, servo, drives), the model (the mechanism's topology
and every parameter array of it, the friction, the load cell: :func:`_model_payload`), the
mannequin (mass, height, sex), the period, the samples per cycle, the velocity feed-forward
flag, and a fingerprint of the code that computes the arrays:
the source text of every ``dynamics_jax`` module, of ``bench/session.py``, ``bench/setpoints.py``,
``bench/records.py`` (the GSE's input components) and this module, and the versions of jax,
jaxlib and numpy. **Invalidation**: any change of an input or of that code gives another key,
so a stale entry is never read; a file that cannot be read or whose stored key differs is
ignored and recomputed. Plans of measured motion (``--motion``) are not cached. At most
:data:`MAX_ENTRIES` files are kept (oldest removed).

Files: ``<dir>/<key>.npz`` (NumPy arrays, ``allow_pickle=False``; ``meta`` a JSON string).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

#: Layout version of the files (bump when the stored arrays change).
FORMAT = 1
#: Files kept in a cache folder; older ones are removed when a new plan is stored.
MAX_ENTRIES = 32
#: The arrays of an entry, in the order :func:`store` takes them.
ARRAYS = ("W_h", "q", "qd", "qdd", "r", "rd", "rdd", "tau", "W_pred")

_ROOT = Path(__file__).resolve().parents[1]
_fingerprint: str | None = None


def code_fingerprint() -> str:
    """SHA-256 of the planning code's source text and the numerical libraries' versions."""
    global _fingerprint
    if _fingerprint is None:
        import jax
        import jaxlib

        h = hashlib.sha256()
        files = sorted((_ROOT / "dynamics_jax").rglob("*.py"))
        # session.py plans, setpoints.py feeds the rig's servo, records.py names the GSE inputs
        own = ("session.py", "setpoints.py", "records.py", "plan_cache.py")
        files += [_ROOT / "bench" / f for f in own]
        for f in files:
            h.update(str(f.relative_to(_ROOT)).encode())
            h.update(f.read_bytes())
        for v in (jax.__version__, jaxlib.__version__, np.__version__):
            h.update(v.encode())
        _fingerprint = h.hexdigest()
    return _fingerprint


def plan_key(config, model, mannequin, period: float, n: int, velocity_ff: bool) -> str:
    """The entry's key (module docstring): hex SHA-256 of the plan's inputs and the code."""
    payload = {
        "format": FORMAT,
        "code": code_fingerprint(),
        "rig": config.to_dict(),
        "model": _model_payload(model),
        "mannequin": [mannequin.mass, mannequin.height, mannequin.sex],
        "period": float(period),
        "n": int(n),
        "velocity_ff": bool(velocity_ff),
    }
    text = json.dumps(payload, sort_keys=True, default=_jsonable)
    return hashlib.sha256(text.encode()).hexdigest()


def _model_payload(model) -> dict:
    """The rig model as the key sees it: the mechanism's topology (names, parents, joint types)
    and every parameter array it computes with (its pytree leaves), then every other field of
    the :class:`~dynamics_jax.RigModel` (friction, load cell, extra). Host arrays only, no JAX
    operation: ``RigModel.to_dict()`` converts the mechanism body by body with ~100 small
    JAX operations, 0.3 s of a warm start (issue #15)."""
    mech = model.mechanism
    leaves, topology = mech.tree_flatten()
    out: dict = {"topology": topology, "leaves": [np.asarray(x) for x in leaves]}
    for f in dataclasses.fields(model):
        if f.name != "mechanism":
            v = getattr(model, f.name)
            out[f.name] = v if isinstance(v, dict) or v is None else np.asarray(v)
    return out


def _jsonable(x):
    if isinstance(x, np.ndarray | np.generic):
        return np.asarray(x).tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"plan key: cannot encode {type(x).__name__}")


def load(folder: Path | None, key: str) -> dict | None:
    """The entry ``key`` as ``{name: array, "meta": dict}``, or None (absent, unreadable, or
    stored under another key)."""
    if folder is None:
        return None
    path = Path(folder) / f"{key}.npz"
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("key") != key or meta.get("format") != FORMAT:
                return None
            out = {name: np.array(z[name]) for name in ARRAYS}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None  # absent or damaged: recomputed and stored again
    out["meta"] = meta
    return out


def store(folder: Path | None, key: str, arrays: dict, meta: dict) -> None:
    """Write the entry atomically (a temporary file renamed); a folder that cannot be written
    only costs the next start its speed, so the error is swallowed."""
    if folder is None:
        return
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
        with os.fdopen(fd, "wb") as fh:
            np.savez(
                fh,
                meta=np.asarray(json.dumps({**meta, "key": key, "format": FORMAT})),
                **{name: np.asarray(arrays[name], dtype=float) for name in ARRAYS},
            )
        os.replace(tmp, folder / f"{key}.npz")
        _prune(folder)
    except OSError:
        pass


def _prune(folder: Path) -> None:
    entries = sorted(folder.glob("*.npz"), key=lambda p: p.stat().st_mtime)
    for old in entries[:-MAX_ENTRIES]:
        old.unlink(missing_ok=True)


def default_plan_cache_dir(jax_cache_dir: Path) -> Path:
    """Plans live beside (inside) the JAX cache folder, so an empty cache folder is a truly cold
    start and ``--cache-dir`` moves both."""
    return Path(jax_cache_dir) / "plans"
