"""What a session's start pays to import: ``python -X importtime`` in fresh processes.

For each module (``ml_dtypes``, ``jax``, ``bench.session``, ``bench.commands.session`` and what
the session command imports before it plans) the cumulative import time, median of
``--rounds`` fresh interpreters, with the versions of the packages that dominate it. ``--site
DIR`` puts DIR first on the path (a ``pip install --target DIR`` of another version, e.g.
``ml_dtypes==0.7.0``) and records the entry under ``site:<versions>``, so two versions of a
package are compared in one environment (issue #15: ml_dtypes 0.7.0 registers its numpy ufunc
loops in quadratic time).

Usage: ``python benchmarks/import_cost.py [--site DIR] [--rounds 5]``; prints the table and
merges it into benchmarks/results/import_cost.json (with the load average and the commit).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from provenance import commit

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "import_cost.json"
#: Modules timed, each in its own fresh interpreter (the cumulative time of its import).
MODULES = ("ml_dtypes", "jax", "bench.session", "bench.rig_io")
VERSIONS = (
    "import numpy, ml_dtypes, jax; print(numpy.__version__, ml_dtypes.__version__, jax.__version__)"
)


def import_seconds(module: str, env: dict) -> float:
    """Cumulative ``-X importtime`` of ``module`` in a fresh interpreter (s)."""
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", f"import {module}"],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        check=True,
    )
    for line in reversed(out.stderr.splitlines()):
        parts = line.split("|")
        if len(parts) == 3 and parts[2].strip() == module:
            return int(parts[1]) / 1e6
    raise RuntimeError(f"no import time for {module}: {out.stderr[-500:]}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--site", type=Path, help="a folder put first on the path (other versions)")
    ap.add_argument("--rounds", type=int, default=5, help="fresh interpreters per module (5)")
    args = ap.parse_args()
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    if args.site is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(args.site), env.get("PYTHONPATH", "")])
    versions = subprocess.run(
        [sys.executable, "-c", VERSIONS], capture_output=True, text=True, env=env, check=True
    ).stdout.split()
    load = os.getloadavg()
    entry = {
        "numpy": versions[0],
        "ml_dtypes": versions[1],
        "jax": versions[2],
        "site": str(args.site) if args.site else None,
        "rounds": args.rounds,
        "import_s_median": {},
        "load_average_start": load,
        "commit": commit(),
    }
    for module in MODULES:
        times = [import_seconds(module, env) for _ in range(args.rounds)]
        entry["import_s_median"][module] = statistics.median(times)
        print(
            f"{module:<16} {statistics.median(times):6.3f} s  (runs {min(times):.3f}-"
            f"{max(times):.3f} s)"
        )
    entry["load_average_end"] = os.getloadavg()
    label = f"numpy {versions[0]}, ml_dtypes {versions[1]}, jax {versions[2]}"
    print(f"{label}; load {load[0]:.1f} -> {entry['load_average_end'][0]:.1f}")
    res = json.loads(RESULTS.read_text()) if RESULTS.is_file() else {}
    res[label] = entry
    RESULTS.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
