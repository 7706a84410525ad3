"""Check that a refactor leaves the ``coopsearch ... --json`` reports unchanged.

Runs a fixed set of CLI cases against any checkout (old or new: only the CLI is called, by
path), normalises each report (drops timings and process identities) and writes one JSON
file per case; ``compare`` then diffs two such snapshots.

    python bench/report_parity.py snapshot --coopsearch /path/.venv/bin/coopsearch --root /path/checkout OUT_DIR
    python bench/report_parity.py compare DIR_A DIR_B   # exit 0 if identical, else 1 + a diff per case

Cases run sequentially with cwd = --root (scenario paths are relative to it); one line per
case (name, exit status, seconds) goes to stderr. A command that exits non-zero is recorded
as its exit status and last stderr line instead of a report. The demo's scenario is found in
the old (coordinator/scenarios/) or new (scenario/builtin/) layout; args record the old path.
"""
from __future__ import annotations

import argparse
import difflib
import json
import re
import subprocess
import sys
import time
from collections.abc import Collection
from pathlib import Path
from typing import Any

ALGORITHMS = ("optimal", "best-leader", "best-paths")
FAULTS = "examples/faults.toml"
# `coopsearch demo`'s built-in scenario: where it lives in the old and in the new layout.
DEMO_PATHS = ("coordinator/scenarios/example1.toml", "scenario/builtin/example1.toml")
# (case prefix, scenario path, lattice?, --stages of spawned missions or None = the file's)
SCENARIOS: list[tuple[str, str, bool, int | None]] = [
    ("example1", DEMO_PATHS[0], True, 8),
    ("scenario", "examples/scenario.toml", True, None),
    ("random", "examples/random.toml", True, None),
    ("plane", "examples/plane.toml", False, None),
    ("plane_explicit", "examples/plane_explicit.toml", False, None),
]
# Dropped everywhere: timings and process identities (differ between two runs of one tree).
DROP_KEYS = {"processes", "mission", "pid", "pids", "endpoint", "endpoints", "uptime", "time"}
DROP_SUFFIXES = ("_s", "_ms")
PID_RE = re.compile(r"\bpid \d+")
# Spawned (Zenoh) missions: copies are sent by timers racing the real scheduler (retransmits
# every 1 % of the budget, an explicit ack when an answer is later than half that, docs/faults.md
# "Reliability"), so message/byte counts and protocol housekeeping vary run to run even without
# faults; under faults the per-link loss draws and range drops then vary too. Dropped there only
# (dotted paths; a list's items share its path); the in-memory cases compare all of them.
_COUNTS = [f"messages.{part}.{c}" for part in ("totals", "per_stage") for c in ("sent", "delivered", "bytes")]
SPAWN_DROP = {"protocol", "messages_by_kind", *_COUNTS}
SPAWN_FAULT_DROP = SPAWN_DROP | {f"messages.{part}.{c}" for part in ("totals", "per_stage")
                                 for c in ("dropped_fault", "dropped_range")} | {
    f"faults.effects.{c}" for c in ("dropped", "delayed", "duplicated")}
CASE_TIMEOUT_S = 300.0


def cases() -> list[tuple[str, list[str], set[str]]]:
    """(name, CLI arguments, dotted paths to drop besides the global ones) of every case, in run order."""
    out: list[tuple[str, list[str], set[str]]] = []
    for prefix, path, lattice, spawn_stages in SCENARIOS:
        for alg in ALGORITHMS:
            out.append((f"{prefix}.simulate.{alg}", ["simulate", path, "--algorithm", alg, "--json"], set()))
        for alg in ALGORITHMS:
            out.append((f"{prefix}.memory.{alg}", ["mission", path, "--in-memory", "--algorithm", alg, "--json"], set()))
        stages = ["--stages", str(spawn_stages)] if spawn_stages else []
        for alg in ALGORITHMS:
            out.append((f"{prefix}.spawn.{alg}", ["mission", path, *stages, "--algorithm", alg, "--json"], SPAWN_DROP))
        if lattice:
            for alg in ALGORITHMS:
                out.append((f"{prefix}.memory-faults.{alg}",
                            ["mission", path, "--in-memory", "--faults", FAULTS, "--algorithm", alg, "--json"], set()))
            for alg in ALGORITHMS:
                out.append((f"{prefix}.spawn-faults.{alg}",
                            ["mission", path, *stages, "--faults", FAULTS, "--algorithm", alg, "--json"],
                            SPAWN_FAULT_DROP))
    return out


def normalise(value: Any, drop: Collection[str] = frozenset(), path: str = "") -> Any:
    """Copy ``value`` without timing / identity keys (at any depth) and the dotted ``drop`` paths."""
    if isinstance(value, dict):
        return {k: normalise(v, drop, f"{path}.{k}" if path else k) for k, v in value.items()
                if not (k in DROP_KEYS or k.endswith(DROP_SUFFIXES) or (f"{path}.{k}" if path else k) in drop)}
    if isinstance(value, list):
        return [normalise(v, drop, path) for v in value]
    if isinstance(value, str):
        return PID_RE.sub("pid N", value)
    return value


def run_case(exe: str, root: Path, args: list[str], drop: Collection[str]) -> dict[str, Any]:
    """Run one case; the result names the arguments and holds the report or the failure."""
    result: dict[str, Any] = {"args": args}
    demo = next((p for p in DEMO_PATHS if (root / p).is_file()), DEMO_PATHS[0])
    try:
        proc = subprocess.run([exe, *(demo if a == DEMO_PATHS[0] else a for a in args)], cwd=root,
                              capture_output=True, text=True, timeout=CASE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return {**result, "exit": "timeout"}
    result["exit"] = proc.returncode
    if proc.returncode != 0:
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        return {**result, "stderr": PID_RE.sub("pid N", lines[-1] if lines else "")}
    try:
        result["report"] = normalise(json.loads(proc.stdout), drop)
    except json.JSONDecodeError:
        result["stdout"] = proc.stdout[-2000:]
    return result


def snapshot(exe: str, root: Path, out_dir: Path, only: str | None) -> int:
    out_dir.mkdir(parents=True, exist_ok=True)
    t_all = time.monotonic()
    for name, args, drop in cases():
        if only and only not in name:
            continue
        t0 = time.monotonic()
        result = run_case(exe, root, args, drop)
        (out_dir / f"{name}.json").write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
        print(f"{name:40s} exit={result['exit']!s:8s} {time.monotonic() - t0:6.1f} s", file=sys.stderr, flush=True)
    print(f"snapshot: {time.monotonic() - t_all:.0f} s -> {out_dir}", file=sys.stderr)
    return 0


def compare(dir_a: Path, dir_b: Path, max_lines: int = 30) -> int:
    names_a = {p.name for p in dir_a.glob("*.json")}
    names_b = {p.name for p in dir_b.glob("*.json")}
    differing = 0
    for name in sorted(names_a | names_b):
        if name not in names_a or name not in names_b:
            print(f"{name}: only in {dir_a if name in names_a else dir_b}")
            differing += 1
            continue
        a = json.dumps(json.loads((dir_a / name).read_text()), indent=1, sort_keys=True).splitlines()
        b = json.dumps(json.loads((dir_b / name).read_text()), indent=1, sort_keys=True).splitlines()
        if a == b:
            continue
        differing += 1
        diff = list(difflib.unified_diff(a, b, str(dir_a / name), str(dir_b / name), n=2, lineterm=""))
        print(f"{name}: differs")
        print("\n".join(diff[:max_lines]) + (f"\n... ({len(diff) - max_lines} more diff lines)" if len(diff) > max_lines else ""))
    total = len(names_a | names_b)
    print(f"{total - differing} of {total} cases identical" + (f", {differing} differ" if differing else ""))
    return 1 if differing else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    snap = sub.add_parser("snapshot", help="run every case and write OUT_DIR/<case>.json")
    snap.add_argument("--coopsearch", required=True, help="path of the checkout's coopsearch executable")
    snap.add_argument("--root", required=True, type=Path, help="the checkout (cwd of every case)")
    snap.add_argument("--only", help="run only the cases whose name contains this")
    snap.add_argument("out_dir", type=Path)
    cmp = sub.add_parser("compare", help="diff two snapshots")
    cmp.add_argument("dir_a", type=Path)
    cmp.add_argument("dir_b", type=Path)
    args = parser.parse_args(argv)
    if args.command == "snapshot":
        return snapshot(str(Path(args.coopsearch).absolute()), args.root.resolve(), args.out_dir, args.only)
    return compare(args.dir_a, args.dir_b)


if __name__ == "__main__":
    sys.exit(main())
