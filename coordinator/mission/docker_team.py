"""A team in Docker containers: the netsim and every agent each in its own container.

:class:`DockerTeam` creates, for one mission, a user-defined bridge network (a subnet of its
own), the netsim's container on it (its router's port published on 127.0.0.1 only, for this
coordinator) and one container per agent, which reach the router by the netsim container's
name. After start-up it is a :class:`~coordinator.mission.process_team.ZenohTeam` like any
other: the same protocols, faults and report.

* Each part's keys reach its container alone, as a read-only mounted file of mode 0600 (never
  in an environment variable or on a command line: ``docker inspect`` shows both); beside it,
  every container mounts copies of the scenario and the files it reads, the fault schedule and
  the shared pair cache.
* Each container's stdin is attached to this process and closes with it (``StdinOnce``): if
  the coordinator dies, every part exits by itself, as spawned processes do. Everything
  carries the mission's labels; :meth:`close` removes it all, and a later mission removes what
  a killed coordinator left (:func:`~coordinator.mission.docker_engine.sweep_leftovers`).
* Crash faults ``docker kill`` the agent's container and start a new one for the restart.
* ``disconnect`` faults take a container off the mission network and put it back: the
  Zenoh sessions through it break for real.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from coordinator.errors import CoordinatorError
from netsim.messages import Keyring, Party, draw_secret, party_file
from netsim.zenoh_transport import free_tcp_port
from scenario import load_scenario
from scenario.inputs import scenario_inputs

from .crashes import NETSIM_PART
from .docker_engine import (
    DEFAULT_IMAGE,
    MISSION_LABEL,
    OWNER_LABEL,
    EngineError,
    check_image,
    container_user,
    engine_client,
    owner_label,
    sweep_leftovers,
)
from .launcher import LaunchError
from .process_team import ZenohTeam, await_agents_gone
from .team import TeamSetup

__all__ = ["DockerTeam", "ROUTER_PORT"]

#: The netsim's router port inside its container.
ROUTER_PORT = 7447


_MISSION_DIR = "/mission"
_RECORDS_DIR = "/records"  # writable: the agents' own recordings (--record-agents)
_KEY_FILE = "/keys/own.key"  # each part's own key file, mounted on its own
#: The team knows when each part is up (the netsim's READY, each agent's Hello) and down (its
#: Zenoh liveliness): the image's health check, a Python process every few seconds in every
#: container, would only take CPU from the mission (a fifth of both cores at N = 32).
_NO_HEALTHCHECK = {"test": ["NONE"]}
#: Zenoh settings of a container mission's agents and router. An agent whose container is off
#: the network goes silent: the router gives its session up after the 3 s lease the agent
#: declares (instead of 10), and an agent cut off retries the router every 0.2-1 s. The router
#: closes a session whose queue stays full for 0.5 s (instead of 5): protocol messages block
#: when a queue is full, and its fan-out to one unreachable agent would hold up everyone's
#: traffic meanwhile. The router's own lease, which its clients (the coordinator among them)
#: judge it by, stays Zenoh's 10 s.
AGENT_ZENOH = {"transport": {"link": {"tx": {"lease": 3000, "keep_alive": 4}}},
               "connect": {"retry": {"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2}}}
ROUTER_ZENOH = {"transport": {"link": {"tx": {"queue": {"congestion_control": {"block": {"wait_before_close": 500_000}}}}}}}


class DockerTeam(ZenohTeam):
    """The netsim and one agent per UAV, each in a container of ``image``.

    Parameters
    ----------
    image : str
        The coopsearch image (``make image``); refused unless of this installation's version.
    ready_timeout_s : float
        How long the netsim may take to become ready.
    zenoh_config : str, optional
        The coordinator's own Zenoh client config.
    """

    runtime = "docker"
    can_disconnect = True

    def __init__(self, *, image: str = DEFAULT_IMAGE, ready_timeout_s: float = 60.0,
                 zenoh_config: str | None = None) -> None:
        super().__init__(zenoh_config=zenoh_config)
        self.image = image
        self._image_ref = image
        self.ready_timeout_s = ready_timeout_s
        self._client: Any = None
        self._network: Any = None
        self._netsim: Any = None
        self._agents: dict[int, Any] = {}
        self._stdins: list[Any] = []
        self._workdir: Path | None = None
        self._keydir: Path | None = None
        self._setup: TeamSetup | None = None
        self._initial: list[str] = []
        self._restarted: list[str] = []
        self._restarts = 0
        self._labels: dict[str, str] = {}
        self._user = ""
        self._subnet = ""

    # -- start-up ---------------------------------------------------------------------

    def start(self, setup: TeamSetup) -> None:
        super().start(setup)
        if setup.scenario_path is None:
            raise CoordinatorError("a container mission needs a scenario file the agents can load")
        self._setup = setup
        self._t0 = time.monotonic()
        self._client = client = engine_client()
        image = check_image(client, self.image)
        self.image = image.id
        sweep_leftovers(client)
        self.mission = setup.mission or f"m{secrets.token_hex(4)}"
        self._secret = draw_secret()
        self.keys = Keyring.from_secret(self._secret, Party.COORDINATOR, self.n)
        self._labels = {MISSION_LABEL: self.mission, OWNER_LABEL: owner_label()}
        self._user, uid = container_user()
        self._workdir = self._mission_files(setup, uid)
        if setup.agent_records is not None and os.geteuid() == 0:
            os.chown(setup.agent_records.directory, uid, -1)  # the agents' user writes its own files there
        from docker.errors import APIError

        try:
            self._network = client.networks.create(f"coopsearch-{self.mission}", driver="bridge",
                                                   labels=self._labels, check_duplicate=True)
            self._network.reload()
            configs = self._network.attrs.get("IPAM", {}).get("Config") or [{}]
            self._subnet = configs[0].get("Subnet", "")
            self._netsim = self._start_netsim(setup)
            with ThreadPoolExecutor(max_workers=8) as pool:
                started = list(pool.map(lambda i: self._start_agent(i, rejoin=False), range(self.n)))
        except APIError as exc:
            raise EngineError(f"docker: {exc.explanation or exc}") from exc
        self._agents = dict(enumerate(started))
        self._initial = [c.name for c in started]

    def _mission_files(self, setup: TeamSetup, uid: int) -> Path:
        """The host directory mounted read-only at /mission (faults, the shared pair cache),
        and beside it each part's key file, which only that part's container mounts."""
        work = Path(tempfile.mkdtemp(prefix="coopsearch-docker-"))
        work.chmod(0o755)
        self._keydir = Path(tempfile.mkdtemp(prefix="coopsearch-keys-"))
        parties = [(Party.NETSIM, None)] + [(Party.AGENT, i) for i in range(self.n)]
        for party, i in parties:
            key = self._keydir / _key_name(party, i)
            fd = os.open(key, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "w", encoding="ascii") as fh:
                fh.write(party_file(self._secret, party, self.n, i))
            if os.getuid() == 0:
                os.chown(key, uid, uid)
        if setup.faults_path is not None:
            shutil.copy(setup.faults_path, work / "faults.toml")
            (work / "faults.toml").chmod(0o644)
        for name, conf in (("zenoh-agent.json5", AGENT_ZENOH), ("zenoh-router.json5", ROUTER_ZENOH)):
            (work / name).write_text(json.dumps(conf, indent=2) + "\n")
            (work / name).chmod(0o644)
        # The scenario and what it reads, copied: its own directory may be private to this user.
        scenario_dir = work / "scenario"
        scenario_dir.mkdir(mode=0o755)
        source = Path(str(setup.scenario_path))
        shutil.copy(source, scenario_dir / source.name)
        for rel in scenario_inputs(load_scenario(source)):
            (scenario_dir / rel).parent.mkdir(mode=0o755, parents=True, exist_ok=True)
            shutil.copy(source.parent / rel, scenario_dir / rel)
        for p in scenario_dir.rglob("*"):
            p.chmod(0o755 if p.is_dir() else 0o644)
        pairs = work / "pairs"
        pairs.mkdir(mode=0o755)
        setup.world.share_precomputed(str(pairs))
        for p in pairs.iterdir():
            p.chmod(0o644)
        return work

    def _volumes(self, key_name: str) -> dict[str, dict[str, str]]:
        assert self._workdir is not None and self._setup is not None and self._keydir is not None
        volumes = {str(self._workdir): {"bind": _MISSION_DIR, "mode": "ro"},
                   str(self._keydir / key_name): {"bind": _KEY_FILE, "mode": "ro"}}
        records = self._setup.agent_records
        if records is not None:
            volumes[str(Path(records.directory).resolve())] = {"bind": _RECORDS_DIR, "mode": "rw"}
        return volumes

    def _scenario_arg(self) -> str:
        assert self._setup is not None and self._setup.scenario_path is not None
        return f"{_MISSION_DIR}/scenario/{Path(self._setup.scenario_path).name}"

    def _create(self, name: str, command: list[str], key_name: str, **kwargs: Any) -> Any:
        """Create and start one part (with its own key file), its stdin attached to this
        process (closed with it)."""
        assert self._client is not None and self._network is not None
        container = self._client.containers.create(
            self.image, command, name=name, labels=self._labels, network=self._network.name, user=self._user,
            volumes=self._volumes(key_name), environment={"COOPSEARCH_KEY_FILE": _KEY_FILE},
            stdin_open=True, detach=False, init=False, healthcheck=_NO_HEALTHCHECK, **kwargs)
        sock = self._client.api.attach_socket(container.id, params={"stdin": 1, "stream": 1})
        self._stdins.append(sock)
        container.start()
        return container

    def _start_netsim(self, setup: TeamSetup) -> Any:
        args = ["netsim", self._scenario_arg(), "--stages", str(setup.stages), "--listen", f"tcp/0.0.0.0:{ROUTER_PORT}",
                "--mission", self.mission, "--seed", str(setup.seed), "--watch-stdin",
                "--zenoh-config", f"{_MISSION_DIR}/zenoh-router.json5"]
        if setup.faults_path is not None:
            args += ["--faults", f"{_MISSION_DIR}/faults.toml"]
        # A fixed host port: Docker keeps it when the container is put back on the network
        # after a disconnect, so the coordinator's session finds the router again.
        netsim = self._create(f"coopsearch-{self.mission}-netsim", args, _key_name(Party.NETSIM),
                              ports={f"{ROUTER_PORT}/tcp": ("127.0.0.1", free_tcp_port())})
        deadline = time.monotonic() + self.ready_timeout_s
        while True:
            netsim.reload()
            if netsim.status not in ("created", "running"):
                tail = netsim.logs(stdout=True, stderr=True, tail=3).decode(errors="replace").strip()
                raise LaunchError(f"the netsim's container exited: {' '.join(tail.split())}")
            if b"READY" in netsim.logs(stdout=True, stderr=False):
                break
            if time.monotonic() > deadline:
                raise LaunchError(f"the netsim's container was not ready within {self.ready_timeout_s:.0f} s")
            time.sleep(0.05)
        port = netsim.ports[f"{ROUTER_PORT}/tcp"][0]["HostPort"]
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self._connect_timeout_s = self.ready_timeout_s
        return netsim

    def _start_agent(self, i: int, *, rejoin: bool) -> Any:
        assert self._setup is not None and self._netsim is not None
        args = ["agent", "--id", str(i), "--connect", f"tcp/{self._netsim.name}:{ROUTER_PORT}", "--mission", self.mission,
                "--stages", str(self._setup.stages), "--pair-cache", f"{_MISSION_DIR}/pairs", "--watch-stdin",
                "--zenoh-config", f"{_MISSION_DIR}/zenoh-agent.json5", self._scenario_arg()]
        if self._setup.agent_records is not None:
            args[-1:-1] = ["--record-dir", _RECORDS_DIR, "--recording-id", self._setup.agent_records.recording_id]
        name = f"coopsearch-{self.mission}-agent-{i}"
        if rejoin:
            self._restarts += 1
            args.append("--rejoin")
            name += f"-r{self._restarts}"
        return self._create(name, args, _key_name(Party.AGENT, i))

    def _why_silent(self) -> str:
        words = []
        for i, c in sorted(self._agents.items()):
            try:
                c.reload()
            except Exception:  # noqa: BLE001 - diagnostics only
                continue
            if c.status not in ("created", "running"):
                tail = c.logs(stdout=False, stderr=True, tail=2).decode(errors="replace").strip()
                words.append(f"agent {i}: {' '.join(tail.split())}")
        return "; ".join(words)

    # -- faults -----------------------------------------------------------------------

    def crash(self, agent: int) -> str | None:
        container = self._agents[agent]
        container.kill()  # SIGKILL: the autopilot flies the contingency
        container.remove(force=True)
        return f"agent {agent} crashed (container {container.name} killed)"

    def restart(self, agent: int) -> str | None:
        self._agents[agent] = container = self._start_agent(agent, rejoin=True)
        self._restarted.append(container.name)
        return f"agent {agent} restarted (container {container.name})"

    def _part(self, part: int) -> Any:
        return self._netsim if part == NETSIM_PART else self._agents[part]

    @staticmethod
    def _part_name(part: int) -> str:
        return "the netsim" if part == NETSIM_PART else f"agent {part}"

    def disconnect(self, part: int) -> str | None:
        container = self._part(part)
        self._network.disconnect(container, force=True)
        return f"{self._part_name(part)} disconnected (container {container.name} off network {self._network.name})"

    def reconnect(self, part: int) -> str | None:
        container = self._part(part)
        self._network.connect(container)
        return f"{self._part_name(part)} reconnected (container {container.name})"

    # -- the end ----------------------------------------------------------------------

    def _settle(self) -> None:
        await_agents_gone(self._transport)

    def processes(self) -> dict[str, Any]:
        return {"netsim": self._netsim.name if self._netsim is not None else None, "agents": list(self._initial),
                "restarted": list(self._restarted), "endpoint": self.endpoint, "runtime": self.runtime,
                "image": self._image_ref, "subnet": self._subnet}

    def close(self) -> None:
        super().close()
        for sock in self._stdins:
            try:
                sock.close()
            except OSError:
                pass
        self._stdins = []
        if self._client is not None:
            from docker.errors import APIError, NotFound

            parts = [self._netsim, *self._agents.values()] if self._netsim is not None else list(self._agents.values())
            with ThreadPoolExecutor(max_workers=8) as pool:
                list(pool.map(_remove, [p for p in parts if p is not None]))
            if self._network is not None:
                try:
                    self._network.remove()
                except (NotFound, APIError):
                    pass
            self._client.close()
            self._client = None
        self._netsim, self._agents, self._network = None, {}, None
        if self._workdir is not None:
            shutil.rmtree(self._workdir, ignore_errors=True)
            self._workdir = None
        if self._keydir is not None:
            shutil.rmtree(self._keydir, ignore_errors=True)
            self._keydir = None


def _key_name(party: Party, agent: int | None = None) -> str:
    return f"{party}.key" if agent is None else f"agent-{agent}.key"


def _remove(container: Any) -> None:
    from docker.errors import APIError, NotFound

    try:
        container.remove(force=True)
    except (NotFound, APIError):
        pass
