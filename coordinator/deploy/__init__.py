"""Deployments of a mission outside this process's control: Compose files and their directories.

:mod:`coordinator.deploy.compose`
    The Compose document of a mission (pure: a config in, a dict out) and its YAML.
:mod:`coordinator.deploy.bundle`
    The mission directory it runs from: the scenario and its inputs, a fresh key, ``out/``.
"""

from .bundle import COMPOSE_FILE, Bundle, write_bundle
from .compose import ComposeConfig, DeployError, compose_document, dump_compose, scenario_inputs

__all__ = [
    "COMPOSE_FILE",
    "Bundle",
    "ComposeConfig",
    "DeployError",
    "compose_document",
    "dump_compose",
    "scenario_inputs",
    "write_bundle",
]
