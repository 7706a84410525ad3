"""Deployments of a mission outside this process's control: Compose files and their directories.

:mod:`coordinator.deploy.compose`
    The Compose document of a mission (pure: a config in, a dict out), its swarm stack variant, and
    their YAML.
:mod:`coordinator.deploy.bundle`
    The mission directory it runs from: the scenario and its inputs, a fresh key, ``out/``.
"""

from .bundle import COMPOSE_FILE, STACK_FILE, Bundle, write_bundle
from .compose import ComposeConfig, DeployError, compose_document, dump_compose, stack_document

__all__ = [
    "COMPOSE_FILE",
    "STACK_FILE",
    "Bundle",
    "ComposeConfig",
    "DeployError",
    "compose_document",
    "dump_compose",
    "stack_document",
    "write_bundle",
]
