"""The one error of bad input, :class:`ScenarioError` (exit status 2), and the one warning of
legal but pointless input, :class:`InputWarning`.

Every loader (scenario TOML, field CSV, problem JSON, the plane table, command-line values)
raises the error with a one-line message naming the file and the key or line. Lower-level
exceptions (``tomllib``, ``json``, ``OSError``, :mod:`planners` errors) are translated where
they are caught with ``raise ... from exc``.

Input that runs but cannot do what it says (a fault on a link that carries nothing, a
deadline no stage could meet) is reported with :func:`warnings.warn` and
:class:`InputWarning`; the command line shows each as one line on stderr.
"""

from __future__ import annotations

__all__ = ["ScenarioError", "InputWarning"]


class InputWarning(UserWarning):
    """Legal input that cannot do what it says: one line naming the file or flag and the key."""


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

    A message that already names its file or key (an error passed on from below) is not
    located twice; a more precise key in the message replaces ``key``:

    >>> str(ScenarioError("f.toml: fault[0].p: must be a probability", source="f.toml"))
    'f.toml: fault[0].p: must be a probability'
    >>> str(ScenarioError("fault.p: must be a probability", source="command line", key="fault"))
    'command line: fault.p: must be a probability'
    """

    exit_status: int = 2

    def __init__(
        self, message: str, *, source: str | None = None, key: str | None = None, line: int | None = None
    ) -> None:
        text = " ".join(str(message).split())  # one line, whatever the cause said
        where = source or ""
        if line is not None:
            where = f"{where} line {line}".strip()
        if where and text.startswith(f"{where}: "):
            text = text[len(where) + 2:]
        if key and text.startswith(f"{key}: "):
            text = text[len(key) + 2:]
        elif key and text.startswith((f"{key}.", f"{key}[")):
            inner, sep, rest = text.partition(": ")
            if sep and " " not in inner:  # the message names a key inside this one
                key, text = inner, rest
        self.message = text
        self.source = source
        self.key = key
        self.line = line
        parts = [p for p in (where, key) if p]
        super().__init__(": ".join([*parts, self.message]))
