"""A mission as a Compose project: the netsim, one service per agent and the coordinator.

:func:`compose_document` turns a :class:`ComposeConfig` into the Compose file's document (a
plain dict, written as YAML by :func:`dump_compose`), :func:`stack_document` into the same for
``docker stack deploy``; they touch no file, clock or engine, so what a deployment runs is
testable as data. :func:`scenario.inputs.scenario_inputs` names the files a scenario
reads besides itself, which travel with it into the mission directory.

The document uses the Compose Specification without a ``version:`` key, which both Compose v1
(1.27 and later) and Compose v2 read, and which keeps ``depends_on`` conditions: the agents and
the coordinator start once the netsim's router listens (its health check).

Every service mounts the mission directory read-only at :data:`MISSION_DIR`: the scenario, the
fault schedule and the mission key (a file of mode 0600; the key is never in an environment
variable or on a command line, where ``docker inspect`` would show it). Only the coordinator
writes, to the directory's ``out/`` (its report).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import PurePosixPath
from typing import Any

from coordinator.errors import CoordinatorError
from coordinator.mission.docker_engine import DEFAULT_IMAGE, IMAGE_UID, MISSION_LABEL

__all__ = [
    "ComposeConfig",
    "DeployError",
    "KEY_FILE",
    "MISSION_DIR",
    "OUT_DIR",
    "PART_LABEL",
    "REPORT_FILE",
    "ROUTER_PORT",
    "SCENARIO_FILE",
    "FAULTS_FILE",
    "agent_command",
    "compose_document",
    "coordinator_command",
    "dump_compose",
    "netsim_command",
    "stack_document",
]

#: Where every service sees the mission directory (read-only).
MISSION_DIR = "/mission"
#: Names inside the mission directory.
SCENARIO_FILE = "scenario.toml"
FAULTS_FILE = "faults.toml"
KEY_FILE = "key"
OUT_DIR = "out"
REPORT_FILE = "report.json"
#: The netsim's router port inside its container (and the service name agents reach it by).
ROUTER_PORT = 7447
NETSIM_SERVICE = "netsim"
COORDINATOR_SERVICE = "coordinator"
#: Which part of the mission a container runs (netsim, agent-i, coordinator).
PART_LABEL = "org.coopsearch.part"

# An agent leaves when the coordinator says Shutdown, before the coordinator has asked the
# netsim for its statistics and written the report; under `--abort-on-container-exit` that
# exit may stop the coordinator too, before it is done. So an agent that ended well waits to be stopped; one
# that failed ends its container with the agent's status (and so the mission).
_AGENT_WRAPPER = 'coopsearch "$@" && exec sleep infinity'


class DeployError(CoordinatorError):
    """Bad input for a deployment (exit status 2)."""

    exit_status = 2


@dataclass(frozen=True)
class ComposeConfig:
    """What a mission's Compose file says.

    Attributes
    ----------
    mission : str
        The mission name (a valid one: the caller checks).
    n_agents : int
        Team size, one ``agent-i`` service each.
    image : str
        The coopsearch image every service runs.
    algorithm : str
        The protocol the coordinator asks for.
    stages : int or None
        ``--stages`` for every part, or None for the scenario's own.
    seed : int
        The link model's seed (netsim and coordinator).
    faults : bool
        Whether the mission directory holds a fault schedule.
    user : str
        ``uid:gid`` every container runs as (the owner of the key file).
    """

    mission: str
    n_agents: int
    image: str = DEFAULT_IMAGE
    algorithm: str = "optimal"
    stages: int | None = None
    seed: int = 0
    faults: bool = False
    user: str = f"{IMAGE_UID}:{IMAGE_UID}"


def _in_mission(name: str) -> str:
    return str(PurePosixPath(MISSION_DIR) / name)


def _stages(cfg: ComposeConfig) -> list[str]:
    return [] if cfg.stages is None else ["--stages", str(cfg.stages)]


def _service(cfg: ComposeConfig, part: str, command: list[str], entrypoint: list[str] | None = None) -> dict[str, Any]:
    return {
        "image": cfg.image,
        "user": cfg.user,
        **({"entrypoint": entrypoint} if entrypoint is not None else {}),
        "command": command,
        "volumes": [{"type": "bind", "source": ".", "target": MISSION_DIR, "read_only": True}],
        "labels": {MISSION_LABEL: cfg.mission, PART_LABEL: part},
        "networks": ["mission"],
        "restart": "no",
    }


def netsim_command(cfg: ComposeConfig) -> list[str]:
    """The netsim's arguments: the router on every interface of its container, the link model's seed."""
    return ["netsim", _in_mission(SCENARIO_FILE), "--listen", f"tcp/0.0.0.0:{ROUTER_PORT}", "--mission", cfg.mission,
            *_stages(cfg), "--seed", str(cfg.seed), "--key-file", _in_mission(KEY_FILE),
            *(["--faults", _in_mission(FAULTS_FILE)] if cfg.faults else [])]


def agent_command(cfg: ComposeConfig, index: int) -> list[str]:
    """Agent ``index``'s arguments; it reaches the router by the netsim's service name."""
    return ["agent", "--id", str(index), "--connect", f"tcp/{NETSIM_SERVICE}:{ROUTER_PORT}", "--mission", cfg.mission,
            *_stages(cfg), "--key-file", _in_mission(KEY_FILE), _in_mission(SCENARIO_FILE)]


def coordinator_command(cfg: ComposeConfig) -> list[str]:
    """The coordinator's arguments: a mission of parts it did not start, its report into ``out/``."""
    return ["mission", _in_mission(SCENARIO_FILE), "--no-spawn", "--connect", f"tcp/{NETSIM_SERVICE}:{ROUTER_PORT}",
            "--mission", cfg.mission, "--key-file", _in_mission(KEY_FILE), "--algorithm", cfg.algorithm,
            *_stages(cfg), "--seed", str(cfg.seed), *(["--faults", _in_mission(FAULTS_FILE)] if cfg.faults else []),
            "--report", f"{_in_mission(OUT_DIR)}/{REPORT_FILE}", "--json"]


def compose_document(cfg: ComposeConfig) -> dict[str, Any]:
    """The Compose file of the mission ``cfg`` describes, as a YAML-ready dict.

    Raises
    ------
    DeployError
        A team of no agents.
    """
    if cfg.n_agents < 1:
        raise DeployError(f"a mission needs at least one agent, got {cfg.n_agents}")
    after_netsim = {NETSIM_SERVICE: {"condition": "service_healthy"}}
    netsim = _service(cfg, NETSIM_SERVICE, netsim_command(cfg))
    # Healthy once the router listens: checked every second, so the team starts soon after.
    netsim["healthcheck"] = {"test": ["CMD", "python", "-m", "netsim.health"], "interval": "1s", "timeout": "3s",
                             "retries": 3, "start_period": "60s"}
    services: dict[str, Any] = {NETSIM_SERVICE: netsim}
    for i in range(cfg.n_agents):
        agent = _service(cfg, f"agent-{i}", agent_command(cfg, i),
                         entrypoint=["dumb-init", "--", "sh", "-c", _AGENT_WRAPPER, f"agent-{i}"])
        agent["depends_on"] = dict(after_netsim)
        services[f"agent-{i}"] = agent
    coordinator = _service(cfg, COORDINATOR_SERVICE, coordinator_command(cfg))
    coordinator["volumes"] = [*coordinator["volumes"],
                              {"type": "bind", "source": f"./{OUT_DIR}", "target": _in_mission(OUT_DIR),
                               "read_only": False}]
    coordinator["depends_on"] = {**after_netsim, **{f"agent-{i}": {"condition": "service_started"}
                                                    for i in range(cfg.n_agents)}}
    services[COORDINATOR_SERVICE] = coordinator
    return _literal({
        "services": services,
        "networks": {"mission": {"name": f"coopsearch-{cfg.mission}",
                                 "labels": {MISSION_LABEL: cfg.mission}}},
    })


def stack_document(cfg: ComposeConfig) -> dict[str, Any]:
    """The same mission for ``docker stack deploy`` (a swarm), as a YAML-ready dict.

    The stack's loader refuses ``depends_on`` conditions (it takes a plain list, and ignores it)
    and ``restart``, so the start-up order rests on retries instead: the netsim and the agents are
    restarted on failure (an agent that found no router yet), the coordinator never (a finished
    mission is not flown again; it retries its own connection for up to 60 s). The netsim is
    reached through DNS round robin (``endpoint_mode: dnsrr``): the name resolves to its task's
    own address, where the default virtual IP needs the kernel's IPVS, which not every host has.
    """
    doc = compose_document(cfg)
    for name, svc in doc["services"].items():
        svc.pop("depends_on", None)
        svc.pop("restart", None)
        if name == COORDINATOR_SERVICE:
            svc["deploy"] = {"restart_policy": {"condition": "none"}}
        else:
            svc["deploy"] = {"restart_policy": {"condition": "on-failure", "delay": "2s", "max_attempts": 10}}
    doc["services"][NETSIM_SERVICE]["deploy"]["endpoint_mode"] = "dnsrr"
    return doc


def _literal(value: Any) -> Any:
    """``value`` with every ``$`` doubled: Compose interpolates ``$NAME`` in every string, and
    ``$$`` is its literal dollar (the agents' shell line needs ``$@`` as it is)."""
    if isinstance(value, str):
        return value.replace("$", "$$")
    if isinstance(value, dict):
        return {k: _literal(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_literal(v) for v in value]
    return value


def dump_compose(document: Mapping[str, Any], *, header: str = "") -> str:
    """``document`` as block-style YAML (keys in the document's order), after ``header`` as comments."""
    import yaml

    class _Dumper(yaml.SafeDumper):
        def ignore_aliases(self, data: Any) -> bool:  # every list written out, never as &anchor / *alias
            return True

    body = yaml.dump(dict(document), Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=1000)
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    return "\n".join([*lines, body]) if lines else body
