"""Fault tests: print the measured (not asserted) violation tallies at the end of the run."""

from __future__ import annotations

from _faults_common import MEASURED, STAGES_FLOWN, TALLY


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:  # noqa: ANN001 - pytest hook
    """One section with the lossy-schedule tallies, if the in-memory fault tests ran."""
    if not TALLY:
        return
    terminalreporter.section("fault tallies (measured, not asserted)")
    terminalreporter.write_line(f"in-memory stages flown: {sum(STAGES_FLOWN.values())} ({dict(STAGES_FLOWN)})")
    for name, t in sorted(TALLY.items()):
        vs = t.get("vehicle_stages", 0)
        rate = f"{1e4 * t.get('violations', 0) / vs:.2f}" if vs else "-"
        terminalreporter.write_line(
            f"{name}: {t.get('missions', 0)} missions, {t.get('stages', 0)} stages, {vs} vehicle-stages, "
            f"{t.get('violations', 0)} violations ({rate} per 10,000 vehicle-stages), "
            f"{t.get('disagreeing_links', 0)} disagreeing link-stages, {t.get('contingency', 0)} contingency commits")
    for name, repro, seen in MEASURED[:5]:
        terminalreporter.write_line(f"  {name}: {seen}\n    replay: {repro}")
    if len(MEASURED) > 5:
        terminalreporter.write_line(f"  ... and {len(MEASURED) - 5} more missions with violations")
