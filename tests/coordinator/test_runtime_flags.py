"""``mission --runtime``: what each runtime refuses before anything starts (no engine needed)."""

from __future__ import annotations

from pathlib import Path

import pytest

from coordinator.cli import main

pytestmark = pytest.mark.unit

SCENARIO = str(Path(__file__).resolve().parents[2] / "examples" / "scenario.toml")


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.startswith("coopsearch: error: ") and err.count("\n") == 1, err
    return err


def test_no_engine_answering_is_one_line_naming_the_socket(monkeypatch: pytest.MonkeyPatch,
                                                           capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    socket = f"unix://{tmp_path}/no-docker.sock"
    monkeypatch.setenv("DOCKER_HOST", socket)
    assert main(["mission", SCENARIO, "--runtime", "docker"]) == 1  # a runtime failure, not bad input
    assert f"no Docker engine answers at {socket}" in _one_line_error(capsys)


def test_disconnect_faults_need_the_container_runtime(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    faults = tmp_path / "faults.toml"
    faults.write_text('[[fault]]\nkind = "disconnect"\nagent = 1\nfrom_stage = 2\n')
    assert main(["mission", SCENARIO, "--runtime", "memory", "--faults", str(faults)]) == 2
    assert "need the container runtime (--runtime docker)" in _one_line_error(capsys)


@pytest.mark.parametrize(("argv", "message"), [
    (["--image", "x:y"], "--image needs --runtime docker"),
    (["--runtime", "docker", "--connect", "tcp/127.0.0.1:7447"], "the container runtime publishes the netsim's router"),
    (["--runtime", "docker", "--no-spawn"], "not with --runtime docker"),
    (["--runtime", "docker", "--in-memory"], "--in-memory contradicts --runtime docker"),
])
def test_runtime_flags_that_contradict_each_other_are_refused(argv: list[str], message: str,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["mission", SCENARIO, *argv]) == 2
    assert message in _one_line_error(capsys)


@pytest.mark.parametrize("table", ['agent = 1\nnetsim = true', '', 'netsim = false'])
def test_a_disconnect_names_exactly_one_part(table: str, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    faults = tmp_path / "faults.toml"
    faults.write_text(f'[[fault]]\nkind = "disconnect"\n{table}\n')
    assert main(["mission", SCENARIO, "--runtime", "memory", "--faults", str(faults)]) == 2
    assert "a disconnect names one part" in _one_line_error(capsys)
