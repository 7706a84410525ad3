"""``--record-agents`` with real processes: every agent process writes its own file, a restarted
one a second file, and the coordinator merges them all into its recording."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from _cli import run
from _rrd import read_recording

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.mark.processes
def test_spawned_agents_recordings_merge_with_a_restart(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rrd = tmp_path / "spawned.rrd"
    faults = tmp_path / "crash.toml"
    faults.write_text('[[fault]]\nkind = "crash"\nagent = 3\nfrom_stage = 2\nuntil_stage = 4\n')
    code, out, err = run(capsys, "mission", EXAMPLES / "scenario.toml", "--faults", faults, "--record", rrd,
                         "--record-agents", "--deadline", 1, "--stages", 6, "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["processes"]["restarted"], "the schedule's crash restarts agent 3"
    rec = read_recording(rrd)
    assert len(rec.recordings) == 1
    lateral = rec.by_stage("world/uavs", "lateral")
    assert [list(lateral[k]) for k in range(report["stages"] + 1)] == report["trajectory"]
    for n in range(4):
        committed = {r["stage"] for r in rec.rows(f"agents/{n}/position")}
        missing = {int(k) for k, who in report["missing_commits"].items() if n in who}
        # An agent records each stage it committed itself; a killed one may lose its last stage.
        lost = {min(missing) - 1} if missing else set()
        assert committed >= set(range(report["stages"])) - missing - lost, n
    restarted = {r["stage"] for r in rec.rows("agents/3/position")}
    assert max(restarted) == report["stages"] - 1, "the restarted agent's own file is merged too"
