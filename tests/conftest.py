"""Shared by every test directory: the test kinds, and one import path for the helpers.

Every test is of exactly one kind, so that ``-m`` selects the suite's parts: ``unit`` (logic in
this process, no network), ``memory`` (whole missions on the in-memory network, virtual time),
``processes`` (real OS processes and Zenoh sessions), ``containers`` (missions in Docker
containers: they need an engine and an image of this tree, and are skipped with the reason where
there is none — except with ``CI=true``, where such a skip is a failure). ``make test-fast`` runs
the first two.

This file not being in a package, pytest (``prepend`` import mode, the default) puts its
directory, ``tests/``, on ``sys.path`` when it loads it, before any test module: so the test
modules of every directory import :mod:`_wait` (waiting for a condition instead of sleeping),
:mod:`_scale` (how much of the random sampling runs) and :mod:`_cli` (running ``coopsearch`` in
this process) from this one place.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from typing import Any

import pytest

KINDS = ("unit", "memory", "processes", "containers")
ROOT = Path(__file__).resolve().parents[1]
#: The image the container tests run (``make image`` builds it from this tree).
TEST_IMAGE = os.environ.get("COOPSEARCH_TEST_IMAGE", "coopsearch:latest")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Refuse to run a test that is not marked with exactly one kind."""
    bad = []
    for item in items:
        kinds = {m.name for m in item.iter_markers() if m.name in KINDS}
        if len(kinds) != 1:
            bad.append(f"{item.nodeid}: {sorted(kinds) or 'no kind'}")
    if bad:
        raise pytest.UsageError("every test needs exactly one of the markers " + ", ".join(KINDS) + ":\n  "
                                + "\n  ".join(bad[:20]))


def _image_build() -> Any:
    """``deploy/image/build.py`` as a module."""
    spec = importlib.util.spec_from_file_location("coopsearch_image_build", ROOT / "deploy" / "image" / "build.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _no_containers(reason: str) -> None:
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"container tests cannot run on CI: {reason}", pytrace=False)
    pytest.skip(reason)


@pytest.fixture(scope="session")
def docker_image() -> Any:
    """The engine's client, once it answers and :data:`TEST_IMAGE` is of this tree; else skip (fail on CI)."""
    from coordinator.mission.docker_engine import EngineError, check_image, engine_client

    try:
        client = engine_client(timeout_s=10)
        info = check_image(client, TEST_IMAGE)
    except EngineError as exc:
        _no_containers(str(exc))
    source_hash = _image_build().source_hash  # the hash `make image` labels the image with
    built_from = client.images.get(info.ref).labels.get("org.coopsearch.source")
    if built_from != source_hash():
        _no_containers(f"image {TEST_IMAGE} was built from another tree ({built_from}, this one is {source_hash()}): "
                       "make image")
    yield client
    client.close()
