"""Zenoh's own authentication for a team over several machines (issue 5).

The netsim relay hosts the mission's router; with ``--zenoh-config`` it takes Zenoh's
``transport/auth/usrpwd`` (a ``dictionary_file`` of ``user:password`` lines) and
``transport/link/tls`` settings, and every client (agents, coordinator) presents a ``user`` /
``password`` and, over ``tls/`` endpoints, checks the router's certificate. These tests use
the shipped example files in ``deploy/zenoh/`` (TLS ones with certificates made here by
``openssl``), so the documented configuration is the tested one:

* right password: the client connects and a radio message goes agent -> netsim -> agent;
* wrong password, unknown user, no credentials: the session is refused at once
  (``TransportError: cannot open zenoh session: Unable to connect ...``): by the router, on
  the one attempt, not by a timeout running out;
* TLS: a client trusting the CA connects over ``tls/``, one without the CA or over ``tcp/``
  is refused; mutual TLS refuses a client without a certificate.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import select
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from _security_procs import ROOT, write_key
from _wait import wait_until

from netsim import messages as m
from netsim.errors import TransportError
from netsim.transport import Node
from netsim.zenoh_transport import ZenohTransport, free_tcp_port

pytestmark = pytest.mark.processes

DEPLOY = ROOT / "deploy" / "zenoh"
MISSION = "auth"


def derive(src: Path, dst: Path, **settings: Any) -> Path:
    """Write ``src`` (a Zenoh JSON5 file) with some settings changed to ``dst`` (mode 0600).

    ``settings`` maps config paths, with ``__`` for ``/``, to JSON values, e.g.
    ``transport__auth__usrpwd__password="wrong"``. Going through :class:`zenoh.Config` also
    checks that the shipped file parses and that the keys exist.
    """
    conf = zenoh.Config.from_file(str(src))
    for path, value in settings.items():
        conf.insert_json5(path.replace("__", "/"), json.dumps(value))
    dst.write_text(str(conf))
    os.chmod(dst, 0o600)
    return dst


@contextlib.contextmanager
def relay(tmp_path: Path, config: Path, *, scheme: str = "tcp", host: str = "127.0.0.1",
          key: bytes | None = None) -> Iterator[str]:
    """A netsim relay (2 agents, range 10) with ``--zenoh-config config``; yields its endpoint."""
    args = ["--mission", MISSION, "--agents", "2", "--comm-range", "10", "--zenoh-config", str(config)]
    if key is not None:
        key_file = tmp_path / "mission.key"
        write_key(key_file, key)
        args += ["--key-file", str(key_file)]
    env = {k: v for k, v in os.environ.items() if not k.startswith("COOPSEARCH_KEY")}
    env["PYTHONPATH"] = str(ROOT)
    for _ in range(3):
        ep = f"{scheme}/{host}:{free_tcp_port()}"
        p = subprocess.Popen([sys.executable, "-m", "netsim.relay", "--listen", ep, *args],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             env=env, cwd=ROOT)  # cwd: the example dictionary path is relative
        try:
            ready, _, _ = select.select([p.stdout], [], [], 15.0)
            line = p.stdout.readline().decode() if ready else ""  # type: ignore[union-attr]
            if line.startswith("READY"):
                yield ep
                return
            p.kill()
            err = p.communicate(timeout=10)[1].decode()
            if "in use" not in err:
                raise AssertionError(f"relay did not start: {line!r} {err[-600:]}")
        finally:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=10)
            for f in (p.stdin, p.stdout, p.stderr):
                if f:
                    f.close()
    raise AssertionError("no free port")


_SEQ = itertools.count(1)


def exchange(endpoint: str, config: Path | None, key: bytes | None = None) -> dict[str, Any]:
    """Agents 0 and 1 and a coordinator connect with ``config``; agent 0 sends agent 1 one
    signed radio message through the netsim. Returns the netsim's statistics, with
    ``delivered_now``: the radio deliveries this exchange added."""
    inbox: list[bytes] = []
    cfg = None if config is None else str(config)
    # Every party's keys, derived from the mission secret as the netsim does.
    keys = None if key is None else m.Keyring.from_secret(key, m.Party.NETSIM, 2)
    nodes: list[ZenohTransport] = []
    try:
        a0 = ZenohTransport(MISSION, Node.agent(0), endpoint, lambda ch, p: None, config_file=cfg)
        nodes.append(a0)
        a1 = ZenohTransport(MISSION, Node.agent(1), endpoint,
                            lambda ch, p: inbox.append(p) if ch == "radio" else None, config_file=cfg)
        nodes.append(a1)
        coord = ZenohTransport(MISSION, Node.coordinator(), endpoint, lambda ch, p: None, config_file=cfg)
        nodes.append(coord)
        for i, t in enumerate((a0, a1)):
            t.publish("telemetry", m.encode(m.Telemetry(mission=MISSION, sender=i,
                                                        position=np.array([float(i)])),
                                      keys and keys.agent_key(i)))
        wait_until(lambda: None not in coord.query_stats()["positions"].values(), 5,
                   "the netsim to know both positions (telemetry)")
        before = coord.query_stats()["totals"]["delivered"]
        # A new transmission each exchange: the netsim routes each once.
        msg = m.Ack(mission=MISSION, sender=0, recipient=1, stage=0, seq=next(_SEQ), acked_seq=0)
        a0.send_radio(1, m.encode(msg, keys and keys.agent_key(0)))
        assert a1.run(until=lambda: bool(inbox), timeout=5), "the message did not arrive"
        assert m.decode(inbox[0], keys and keys.delivery_key(1)) == msg  # as the netsim re-signed it
        stats = coord.query_stats()
        stats["delivered_now"] = stats["totals"]["delivered"] - before
        return stats
    finally:
        for t in nodes:
            t.close()


#: How long a refused attempt may take before the test calls it hung (a bound on the wait
#: only: a refusal comes at once, the timeouts it could otherwise end by are an hour).
HUNG_S = 60.0


def refused(endpoint: str, config: Path | None) -> str:
    """Connect once with ``config``; assert the router refuses the session; return the error.

    Refused at once, not timed out: the client's Zenoh open timeout (the handshake's) is set
    to an hour, and one attempt is made (``connect_timeout=0``), so only an active refusal
    ends the attempt before :data:`HUNG_S`. (With the default 10 s timeout a router that
    ignored the client would fail it too, with the same message.)
    """
    outcome: list[BaseException | None] = []

    def attempt() -> None:
        try:
            t = ZenohTransport(MISSION, Node.agent(0), endpoint, lambda ch, p: None,
                               config_file=None if config is None else str(config), connect_timeout=0.0,
                               extra_config={"transport/unicast/open_timeout": 3_600_000})
        except BaseException as exc:  # noqa: BLE001 - handed to the test thread
            outcome.append(exc)
        else:
            t.close()
            outcome.append(None)

    worker = threading.Thread(target=attempt, name="refused-attempt", daemon=True)
    worker.start()
    worker.join(HUNG_S)
    assert outcome, f"the attempt neither connected nor was refused within {HUNG_S:g} s"
    err = outcome[0]
    assert isinstance(err, TransportError) and "cannot open zenoh session" in str(err), \
        f"not refused: {err!r}"
    return str(err)


def test_usrpwd_right_password_connects_wrong_is_refused(tmp_path: Path) -> None:
    key = bytes(range(32))
    client = DEPLOY / "client-usrpwd.json5"
    with relay(tmp_path, DEPLOY / "router-usrpwd.json5", key=key) as ep:
        stats = exchange(ep, client, key)
        assert stats["delivered_now"] == 1 and stats["authenticated"]

        wrong = derive(client, tmp_path / "wrong.json5", transport__auth__usrpwd__password="wrong")
        stranger = derive(client, tmp_path / "stranger.json5", transport__auth__usrpwd__user="mallory")
        err = refused(ep, wrong)
        assert "Unable to connect" in err
        refused(ep, stranger)
        refused(ep, None)  # no credentials at all

        # Every user of the dictionary may connect, e.g. a read-only observer.
        observer = derive(client, tmp_path / "observer.json5", transport__auth__usrpwd__user="observer",
                          transport__auth__usrpwd__password="change-me-observer-5b77")
        with contextlib.closing(ZenohTransport(MISSION, Node.coordinator(), ep, lambda ch, p: None,
                                               config_file=str(observer))) as t:
            assert t.query_stats()["totals"]["delivered"] == 1


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def make_pki(d: Path) -> dict[str, Path]:
    """A throw-away CA, a server certificate for localhost/127.0.0.1 and a client one (P-256)."""
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    _openssl("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", "2",
             "-subj", "/CN=coopsearch test CA", cwd=d)
    for name, ext in (("server", "subjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth\n"),
                      ("client", "subjectAltName=DNS:agent3\nextendedKeyUsage=clientAuth\n")):
        _openssl("req", *ec, "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={name}", cwd=d)
        (d / f"{name}.ext").write_text("basicConstraints=CA:FALSE\n" + ext)
        _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
                 "-CAcreateserial", "-out", f"{name}.pem", "-days", "2", "-extfile", f"{name}.ext", cwd=d)
    return {n: d / n for n in ("ca.pem", "server.pem", "server.key", "client.pem", "client.key")}


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl to make certificates")
def test_tls_with_usrpwd_and_mutual_tls(tmp_path: Path) -> None:
    pki = make_pki(tmp_path)
    creds = str(DEPLOY / "credentials.example.txt")
    tls = "transport__link__tls__"
    router = derive(DEPLOY / "router-tls.json5", tmp_path / "router.json5", **{
        tls + "listen_certificate": str(pki["server.pem"]), tls + "listen_private_key": str(pki["server.key"]),
        "transport__auth__usrpwd__dictionary_file": creds})
    client = derive(DEPLOY / "client-tls.json5", tmp_path / "client.json5",
                    **{tls + "root_ca_certificate": str(pki["ca.pem"])})
    untrusting = derive(DEPLOY / "client-tls.json5", tmp_path / "untrusting.json5")  # no CA: WebPKI roots
    with relay(tmp_path, router, scheme="tls", host="localhost") as ep:
        assert exchange(ep, client)["delivered_now"] == 1
        assert exchange(ep.replace("localhost", "127.0.0.1"), client)["delivered_now"] == 1
        refused(ep, untrusting)  # cannot verify the router's certificate
        refused(ep.replace("tls/", "tcp/"), client)  # no plain TCP on a tls/ listener
        wrong = derive(client, tmp_path / "wrong.json5", transport__auth__usrpwd__password="wrong")
        refused(ep, wrong)  # TLS does not replace the password

    mtls_router = derive(router, tmp_path / "mtls-router.json5", **{
        tls + "enable_mtls": True, tls + "root_ca_certificate": str(pki["ca.pem"])})
    mtls_client = derive(client, tmp_path / "mtls-client.json5", **{
        tls + "enable_mtls": True, tls + "connect_certificate": str(pki["client.pem"]),
        tls + "connect_private_key": str(pki["client.key"])})
    half = derive(client, tmp_path / "half.json5", **{  # a certificate, but enable_mtls unset
        tls + "connect_certificate": str(pki["client.pem"]), tls + "connect_private_key": str(pki["client.key"])})
    with relay(tmp_path, mtls_router, scheme="tls", host="localhost") as ep:
        assert exchange(ep, mtls_client)["delivered_now"] == 1
        refused(ep, client)  # no client certificate
        refused(ep, half)  # Zenoh sends the certificate only with enable_mtls on the client too
