"""Interleaved A/B of the distributed stage latency of two revisions, measured in one run.

Usage::

    python -m bench.ab BASE [REV] [--pairs 6] [--stages 30] [--algorithms optimal,best-paths]

``BASE`` and ``REV`` are git revisions (``REV`` defaults to the working tree, ``.``). Each
is checked out in a temporary worktree; then, ``--pairs`` times, one N = 7 mission per
protocol flies from each side in turn (A, B, A, B, ...), so that the machine's slow drifts
hit both alike. Printed per protocol: every pair's ratio B/A of the median stage latency,
their geometric mean, the same for CPU a stage, and both sides' radio messages a stage
(a check that the sides really run different code where they should).

Each side runs in a child process whose working directory is its own tree: the agent and
netsim processes are started with ``python -m``, which puts the current directory first on
``sys.path``, so a child started elsewhere would run that directory's code on both sides.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["main"]

ROOT = Path(__file__).resolve().parent.parent

#: What a side runs, from its own tree: the latency scenario of bench.distributed. Spelled
#: out (keep it in step with ``latency_section``), not imported: BASE may predate any helper.
_CHILD = """
import json, statistics, sys, tempfile
from pathlib import Path
from bench.distributed import fly, scenario_text
path = Path(tempfile.mkdtemp()) / "ab.toml"
stages = int(sys.argv[1])
path.write_text(scenario_text(7, stages, seed=2003, spacing=3, margin=11, width=40))
out = {}
for alg in sys.argv[2:]:
    r = fly(path, alg, cpu_window=(min(7, stages // 2), stages - 1))
    lat = [x for x in r["latency_s"][1:] if x is not None]
    out[alg] = {"latency_s": statistics.median(lat), "centralised_s": statistics.median(r["centralised_s"][1:]),
                "cpu_s": r["cpu_s_per_stage"]["total"], "messages": statistics.median(r["messages_per_stage"]),
                "matches": r["matches_centralised"]}
print("AB-RESULT " + json.dumps(out))
"""


def _git(*args: str, cwd: Path = ROOT) -> str:
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True).stdout.strip()


def _side(rev: str, tmp: Path, name: str) -> Path:
    """The tree of ``rev``: the working tree for ``.``, else a detached worktree."""
    if rev == ".":
        return ROOT
    path = tmp / name
    _git("worktree", "add", "--detach", "--force", str(path), rev)
    return path


def _fly(tree: Path, stages: int, algorithms: Sequence[str]) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    env.pop("ZENOH_RUNTIME", None)
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(stages), *algorithms], cwd=tree, env=env,
                          capture_output=True, text=True)
    for line in proc.stdout.splitlines():
        if line.startswith("AB-RESULT "):
            return json.loads(line[len("AB-RESULT "):])
    tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
    raise RuntimeError(f"{tree}: the mission did not report ({tail})")


def _geomean(xs: list[float]) -> float:
    return math.exp(statistics.mean(math.log(x) for x in xs))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    p = argparse.ArgumentParser(prog="python -m bench.ab", description=__doc__.splitlines()[0])
    p.add_argument("base", help="revision A (e.g. HEAD~3)")
    p.add_argument("rev", nargs="?", default=".", help="revision B (default: the working tree)")
    p.add_argument("--pairs", type=int, default=6)
    p.add_argument("--stages", type=int, default=30)
    p.add_argument("--algorithms", default="optimal,best-leader,best-paths")
    args = p.parse_args(argv)
    algorithms = [a for a in args.algorithms.split(",") if a]
    if args.pairs < 1 or args.stages < 4 or not algorithms:
        p.error("need --pairs >= 1, --stages >= 4 and at least one algorithm")
    with tempfile.TemporaryDirectory(prefix="bench-ab-") as tmp:
        trees: list[Path] = []
        try:
            for name, rev in (("a", args.base), ("b", args.rev)):
                try:
                    trees.append(_side(rev, Path(tmp), name))
                except subprocess.CalledProcessError as exc:
                    print(f"bench.ab: error: cannot check out {rev!r}: {exc.stderr.strip()}", file=sys.stderr)
                    return 2
            runs: dict[str, list[dict[str, Any]]] = {"a": [], "b": []}
            for i in range(args.pairs):
                for side, tree in zip("ab", trees):
                    runs[side].append(_fly(tree, args.stages, algorithms))
                print(f"pair {i + 1}/{args.pairs} done", file=sys.stderr, flush=True)
        finally:
            for tree in trees:
                if tree != ROOT:
                    subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT,
                                   capture_output=True)
    print(f"A = {args.base}, B = {args.rev}: {args.pairs} interleaved pairs, N = 7, {args.stages} stages")
    for alg in algorithms:
        a, b = [r[alg] for r in runs["a"]], [r[alg] for r in runs["b"]]
        lat = [y["latency_s"] / x["latency_s"] for x, y in zip(a, b)]
        cpu = [y["cpu_s"] / x["cpu_s"] for x, y in zip(a, b)]
        print(f"{alg}: latency B/A {' '.join(f'{r:.2f}' for r in lat)}, geomean {_geomean(lat):.3f}; "
              f"CPU geomean {_geomean(cpu):.3f}; median stage A {1e3 * statistics.median(x['latency_s'] for x in a):.1f} "
              f"ms, B {1e3 * statistics.median(x['latency_s'] for x in b):.1f} ms; radio messages a stage "
              f"A {statistics.median(x['messages'] for x in a):.0f}, B {statistics.median(x['messages'] for x in b):.0f}; "
              f"all match: {all(x['matches'] for x in a + b)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
