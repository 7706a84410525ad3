"""What every container runtime needs from the Docker engine: a client, the image, labels, a user.

The engine is reached through the Docker Engine API's maintained Python client (``docker``),
never through shell strings. Everything a mission creates carries :data:`MISSION_LABEL` (its
name) and :data:`OWNER_LABEL` (the coordinator's host and pid), so that a later mission can
remove the leftovers of one whose coordinator died (:func:`sweep_leftovers`).
"""

from __future__ import annotations

import os
import socket
from dataclasses import dataclass
from typing import Any

from coordinator.errors import CoordinatorError
from netsim.messages import WIRE_VERSION

from .registry import pid_alive

__all__ = [
    "DEFAULT_IMAGE",
    "IMAGE_UID",
    "MISSION_LABEL",
    "OWNER_LABEL",
    "EngineError",
    "ImageError",
    "ImageInfo",
    "engine_client",
    "project_version",
    "check_image",
    "container_user",
    "owner_label",
    "sweep_leftovers",
]

#: The image ``make image`` builds (also tagged with the project's version).
DEFAULT_IMAGE = "coopsearch:latest"
#: The uid of the image's non-root user (deploy/Dockerfile).
IMAGE_UID = 10001
MISSION_LABEL = "org.coopsearch.mission"
OWNER_LABEL = "org.coopsearch.owner"
VERSION_LABEL = "org.coopsearch.version"
WIRE_LABEL = "org.coopsearch.wire"


class EngineError(CoordinatorError):
    """No Docker engine answers, or it refused what a mission asked of it (exit status 1)."""


class ImageError(EngineError):
    """The image ``--image`` names is missing or of another coopsearch (bad input: exit status 2)."""

    exit_status = 2


def project_version() -> str:
    """This installation's coopsearch version."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("coopsearch")
    except PackageNotFoundError:
        return "unknown"


def _socket_name() -> str:
    return os.environ.get("DOCKER_HOST") or "unix:///var/run/docker.sock"


def engine_client(timeout_s: float = 60.0) -> Any:
    """A client of the engine at ``$DOCKER_HOST`` (default: the local socket) that answered a ping.

    Raises
    ------
    EngineError
        One line naming the socket, if nothing answers there.
    """
    try:
        import docker
        from docker.errors import DockerException
    except ImportError as exc:  # pragma: no cover - a dependency of the package
        raise EngineError("the container runtime needs the 'docker' package (pip install docker)") from exc
    try:
        client = docker.from_env(timeout=int(timeout_s))
        client.ping()
    except DockerException as exc:
        raise EngineError(f"no Docker engine answers at {_socket_name()} (start dockerd, or set DOCKER_HOST)") from exc
    except Exception as exc:  # requests' connection errors, wrapped differently by version
        raise EngineError(f"no Docker engine answers at {_socket_name()}: {type(exc).__name__}") from exc
    return client


@dataclass(frozen=True)
class ImageInfo:
    """The image a mission runs: its reference and the coopsearch version and wire protocol it carries."""

    ref: str
    id: str
    version: str
    wire: str


def check_image(client: Any, ref: str) -> ImageInfo:
    """The image ``ref``, refused unless it carries this installation's version and wire protocol.

    Raises
    ------
    ImageError
        The image is missing (how to build it), or it is of another version (both named).
    EngineError
        The engine failed to answer about it.
    """
    from docker.errors import APIError, ImageNotFound

    try:
        image = client.images.get(ref)
    except ImageNotFound as exc:
        raise ImageError(f"image {ref} not found: build it with `make image` "
                          "(or `make base-image image BASE_IMAGE=coopsearch-base:bookworm` without a registry)") from exc
    except APIError as exc:
        raise EngineError(f"image {ref}: {exc.explanation or exc}") from exc
    labels = image.labels or {}
    info = ImageInfo(ref, image.id, labels.get(VERSION_LABEL, "unknown"), labels.get(WIRE_LABEL, "unknown"))
    ours = project_version()
    if info.version != ours or info.wire != str(WIRE_VERSION):
        raise ImageError(f"image {ref} is coopsearch {info.version} (wire {info.wire}), this coordinator is "
                          f"coopsearch {ours} (wire {WIRE_VERSION}): rebuild it with `make image`")
    return info


def container_user() -> tuple[str, int]:
    """The user the mission's containers run as, and the uid their mounted files must belong to.

    The image's own non-root user when this process may hand files to it (root); otherwise this
    user's uid and gid, so that a key file of mode 0600 written here is readable there.
    """
    if os.getuid() == 0:
        return f"{IMAGE_UID}:{IMAGE_UID}", IMAGE_UID
    return f"{os.getuid()}:{os.getgid()}", os.getuid()


def owner_label() -> str:
    """``HOST:PID`` of this coordinator."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _owner_alive(owner: str) -> bool:
    host, _, pid = owner.rpartition(":")
    if host != socket.gethostname() or not pid.isdigit():
        return True  # another host's mission: not ours to judge
    return pid_alive(int(pid))


def sweep_leftovers(client: Any) -> list[str]:
    """Remove the containers and networks of missions whose coordinator on this host is dead.

    Returns the names removed.
    """
    from docker.errors import APIError, NotFound

    removed = []
    # Sparse: no inspection per container, which a container removed meanwhile would fail.
    for container in client.containers.list(all=True, filters={"label": MISSION_LABEL}, sparse=True):
        if not _owner_alive((container.attrs.get("Labels") or {}).get(OWNER_LABEL, "")):
            try:
                container.remove(force=True)
                removed.append((container.attrs.get("Names") or [container.id])[0].lstrip("/"))
            except (NotFound, APIError):
                pass
    for network in client.networks.list(filters={"label": MISSION_LABEL}):
        if not _owner_alive(network.attrs.get("Labels", {}).get(OWNER_LABEL, "")):
            try:
                network.remove()
                removed.append(network.name)
            except (NotFound, APIError):
                pass
    return removed
