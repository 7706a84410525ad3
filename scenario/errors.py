"""The one error of bad input: :class:`ScenarioError` (exit status 2).

Every loader (scenario TOML, field CSV, problem JSON, the plane table, command-line values)
raises it with a one-line message naming the file and the key or line. Lower-level
exceptions (``tomllib``, ``json``, ``OSError``, :mod:`planners` errors) are translated where
they are caught with ``raise ... from exc``.
"""

from __future__ import annotations

__all__ = ["ScenarioError"]


class ScenarioError(ValueError):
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

    Attributes
    ----------
    exit_status : int
        Exit status of ``coopsearch`` when this error ends the command: 2.

    Examples
    --------
    >>> str(ScenarioError("must be strictly increasing", source="a.toml", key="team.positions"))
    'a.toml: team.positions: must be strictly increasing'
    >>> str(ScenarioError("bad cell", source="f.csv", line=3))
    'f.csv line 3: bad cell'
    """

    exit_status: int = 2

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
