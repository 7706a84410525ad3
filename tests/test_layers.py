"""The layers import only downwards: planners <- scenario <- netsim <- agent <- coordinator."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("planners", "scenario", "netsim", "agent", "coordinator")


def _imported(path: Path) -> set[str]:
    """Top-level packages ``path`` imports, at any depth of its code (lazy imports included)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def upward_imports(root: Path = ROOT) -> list[str]:
    """Every ``file: package`` where a layer imports a layer above it."""
    bad = []
    for rank, layer in enumerate(LAYERS):
        above = set(LAYERS[rank + 1:])
        for path in sorted((root / layer).rglob("*.py")):
            for pkg in sorted(_imported(path) & above):
                bad.append(f"{path.relative_to(root)}: {pkg}")
    return bad


def test_no_layer_imports_a_layer_above_it() -> None:
    assert upward_imports() == []


def test_the_check_sees_an_upward_import(tmp_path: Path) -> None:
    for layer in LAYERS:
        (tmp_path / layer).mkdir()
    (tmp_path / "netsim" / "bad.py").write_text("def f():\n    from coordinator.errors import CoordinatorError\n")
    (tmp_path / "scenario" / "ok.py").write_text("import planners\nfrom .loader import x\n")
    assert upward_imports(tmp_path) == ["netsim/bad.py: coordinator"]
