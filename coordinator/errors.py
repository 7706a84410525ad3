"""The coordinator error hierarchy and its exit statuses.

Every error the coordinator raises for bad input or an impossible mission is a
:class:`CoordinatorError`; lower-level exceptions (``tomllib``, ``json``, ``OSError``,
:mod:`planners` errors) are translated where they are caught with ``raise ... from exc``.
Each class carries the process exit status the CLI returns for it, so the mapping lives
in one place:

===========================  ======  ==========================================
class                        status  meaning
===========================  ======  ==========================================
:class:`CoordinatorError`    1       anything else the coordinator refuses
:class:`ScenarioError`       2       bad input (file, key, value, command line)
:class:`InfeasibleError`     3       well-formed input, but no feasible plan
===========================  ======  ==========================================
"""

from __future__ import annotations

__all__ = ["CoordinatorError", "ScenarioError", "InfeasibleError"]


class CoordinatorError(Exception):
    """Base class of every error raised by :mod:`coordinator`.

    Attributes
    ----------
    exit_status : int
        Exit status of ``coopsearch`` when this error ends the command.
    """

    exit_status: int = 1


class ScenarioError(CoordinatorError, ValueError):
    """Bad input: the message is one line that names the file and the key or line.

    Parameters
    ----------
    message : str
        What is wrong, without the location.
    source : str, optional
        The file (or ``"command line"``) the input came from.
    key : str, optional
        Dotted name of the offending key, e.g. ``"team.positions"``.
    line : int, optional
        1-based line of the offending input (CSV, or a TOML/JSON syntax error).

    Examples
    --------
    >>> str(ScenarioError("must be strictly increasing", source="a.toml", key="team.positions"))
    'a.toml: team.positions: must be strictly increasing'
    >>> str(ScenarioError("bad cell", source="f.csv", line=3))
    'f.csv line 3: bad cell'
    """

    exit_status = 2

    def __init__(
        self, message: str, *, source: str | None = None, key: str | None = None, line: int | None = None
    ) -> None:
        self.message = " ".join(str(message).split())  # one line, whatever the cause said
        self.source = source
        self.key = key
        self.line = line
        where = source or ""
        if line is not None:
            where = f"{where} line {line}".strip()
        parts = [p for p in (where, key) if p]
        super().__init__(": ".join([*parts, self.message]))


class InfeasibleError(CoordinatorError):
    """The input is valid but no feasible joint plan exists (the CLI exits with 3).

    Parameters
    ----------
    message : str
        The planner's one-line reason.
    stage : int, optional
        The mission stage at which planning failed (``None`` for a single plan).
    """

    exit_status = 3

    def __init__(self, message: str, *, stage: int | None = None) -> None:
        self.stage = stage
        text = " ".join(str(message).split())
        super().__init__(f"stage {stage}: {text}" if stage is not None else text)
