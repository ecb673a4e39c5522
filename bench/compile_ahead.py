"""A session plan's own compiled programs, compiled in a background thread ahead of their use.

Planning runs its steps one after the other (:func:`bench.session.plan_session`): the
reference, the GSE, then the cycle's setpoints and the ramps' feed-forward. The last two need
programs whose shapes are known before the first step starts (the feed-forward's fixed chunk,
:data:`dynamics_jax.setpoints.FF_CHUNK`; the servo inverse of one cycle, ``N × n``), so they
are compiled meanwhile: XLA's compilation releases the interpreter, so on a machine with a
free core it runs beside the reference's and the GSE's compilation instead of after them
(issue #15). With the plan cache hit, the feed-forward is traced and loaded from the
compilation cache while the plan is loaded and checked.

Each job is the very call planning makes later, on zeros of the same shapes and types, so it
fills the same in-memory caches of the jitted functions; its result is dropped. A job that
fails is ignored: the real call then computes (and reports) it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence


class CompileAhead:
    """Runs ``jobs`` (callables, no arguments) in order in one daemon thread, started at once."""

    def __init__(self, jobs: Sequence[Callable[[], object]]) -> None:
        self._jobs = tuple(jobs)
        self._thread = threading.Thread(target=self._run, name="compile-ahead", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        for job in self._jobs:
            try:
                job()
            except Exception:
                pass

    def wait(self) -> None:
        """Block until every job has finished (the programs are then compiled and cached)."""
        self._thread.join()
