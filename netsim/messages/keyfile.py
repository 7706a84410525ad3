"""The mission key: the HMAC key every process of a mission shares, and where it comes from.

Keys travel in a file (mode 0600) or the environment, never on a command line, where ``ps``
would show them.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

from ..errors import NetsimError

__all__ = ["load_key"]


def load_key(path: str | os.PathLike[str] | None = None,
             env: Mapping[str, str] | None = None) -> bytes | None:
    """Load the mission's HMAC key, from a file or the environment; None if neither is set.

    Looks at ``path``, else ``$COOPSEARCH_KEY_FILE``, else ``$COOPSEARCH_KEY`` (hex). A key
    file must not be readable by group or others (mode 0600 or stricter) and holds the key as
    hex text. Keys travel this way, never on a command line, where ``ps`` would show them.

    Raises
    ------
    NetsimError
        If the file is missing, too permissive, or the key is not hex of at least 16 bytes.
    """
    env = os.environ if env is None else env
    if path is None and env.get("COOPSEARCH_KEY_FILE"):
        path = env["COOPSEARCH_KEY_FILE"]
    if path is not None:
        try:
            st = os.stat(path)
            if st.st_mode & 0o077:
                raise NetsimError(f"key file {path}: mode {st.st_mode & 0o777:o} is readable by "
                                  "others; chmod 600 it")
            with open(path, encoding="ascii") as fh:
                text = fh.read().strip()
        except OSError as exc:
            raise NetsimError(f"key file {path}: {exc.strerror}") from exc
        except UnicodeDecodeError as exc:
            raise NetsimError(f"key file {path}: not hex text") from exc
    elif env.get("COOPSEARCH_KEY"):
        text = env["COOPSEARCH_KEY"].strip()
    else:
        return None
    try:
        key = bytes.fromhex(text)
    except ValueError as exc:
        raise NetsimError("mission key: not hex") from exc
    if len(key) < 16:
        raise NetsimError("mission key: need at least 16 bytes (32 hex digits)")
    return key
