"""The mission directory a Compose file runs from: its inputs, a fresh key, a place for the report.

:func:`write_bundle` lays out::

    DIR/compose.yaml        the services (coordinator.deploy.compose), for docker-compose
    DIR/stack.yaml          the same for docker stack deploy (a swarm)
    DIR/scenario.toml       a copy of the scenario, and the files it reads at the same relative paths
    DIR/faults.toml         the fault schedule, if any
    DIR/key                 the mission's HMAC key: 64 hex digits, mode 0600, owned by the containers' user
    DIR/out/                the coordinator's only writable mount, owned by the containers' user
    DIR/report.json         -> out/report.json (a relative link, valid on the host and in the containers)

The containers' user is this process's own, or the image's (uid 10001) when this process is
root (:func:`~coordinator.mission.docker_engine.container_user`): the one that must read the
key and write the report.
"""

from __future__ import annotations

import os
import secrets
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from .compose import FAULTS_FILE, KEY_FILE, OUT_DIR, REPORT_FILE, SCENARIO_FILE, DeployError

__all__ = ["COMPOSE_FILE", "STACK_FILE", "Bundle", "check_target", "write_bundle", "write_key"]

COMPOSE_FILE = "compose.yaml"
STACK_FILE = "stack.yaml"


@dataclass(frozen=True)
class Bundle:
    """What :func:`write_bundle` wrote (absolute paths)."""

    root: Path
    compose: Path
    stack: Path
    key: Path
    report: Path


def check_target(out: Path, *, force: bool) -> None:
    """Refuse a target that is a file, or a non-empty directory unless ``force``.

    Raises
    ------
    DeployError
    """
    if out.exists() and not out.is_dir():
        raise DeployError(f"--out {out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise DeployError(f"--out {out}: directory is not empty (--force writes over it)")


def write_key(path: Path, uid: int | None = None) -> None:
    """A fresh 32-byte key as 64 hex digits in a new file of mode 0600 (owned by ``uid`` if given)."""
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write(secrets.token_hex(32) + "\n")
    if uid is not None:
        os.chown(path, uid, uid)


def _copy(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True, mode=0o755)
    dst.unlink(missing_ok=True)
    shutil.copyfile(src, dst)
    dst.chmod(0o644)


def write_bundle(out: Path, *, compose_text: str, stack_text: str, scenario: Path, inputs: Sequence[PurePosixPath] = (),
                 faults: Path | None = None, owner_uid: int | None = None, force: bool = False) -> Bundle:
    """Write the mission directory ``out`` (see the module docstring).

    Parameters
    ----------
    compose_text, stack_text : str
        The Compose file, for docker-compose and for docker stack deploy.
    scenario : Path
        The scenario file; ``inputs`` are the files it reads, relative to its directory.
    faults : Path, optional
    owner_uid : int, optional
        The containers' uid, when it is not this process's (root hands the key and ``out/`` to it).
    force : bool
        Write into a non-empty directory (our files are replaced, a stale report removed).

    Raises
    ------
    DeployError
        A bad target, or an input that cannot be read or written (one line).
    """
    check_target(out, force=force)
    reserved = {COMPOSE_FILE, STACK_FILE, SCENARIO_FILE, FAULTS_FILE, KEY_FILE, OUT_DIR, REPORT_FILE}
    for rel in inputs:
        if rel.parts[0] in reserved:
            raise DeployError(f"{scenario}: reads {rel}, a name the mission directory keeps for its own files")
    root = out.resolve()
    try:
        root.mkdir(parents=True, exist_ok=True, mode=0o755)
        _copy(scenario, root / SCENARIO_FILE)
        for rel in inputs:
            _copy(scenario.parent / rel, root / rel)
        if faults is not None:
            _copy(faults, root / FAULTS_FILE)
        write_key(root / KEY_FILE, owner_uid)
        out_dir = root / OUT_DIR
        out_dir.mkdir(mode=0o755, exist_ok=True)
        (out_dir / REPORT_FILE).unlink(missing_ok=True)
        if owner_uid is not None:
            os.chown(out_dir, owner_uid, owner_uid)
        link = root / REPORT_FILE
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(f"{OUT_DIR}/{REPORT_FILE}")
        for name, text in ((COMPOSE_FILE, compose_text), (STACK_FILE, stack_text)):
            (root / name).write_text(text, encoding="utf-8")
            (root / name).chmod(0o644)
    except OSError as exc:
        raise DeployError(f"--out {out}: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": ")) from exc
    return Bundle(root, root / COMPOSE_FILE, root / STACK_FILE, root / KEY_FILE, link)
