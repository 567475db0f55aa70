"""Reading the TOML files a user writes (task files, motor datasheets, campaign specs), with typed errors.

Every key of such a file is checked by its reader; this module only turns the file into a dict
and a failure to do so into one error that names the file.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from arm4dof.errors import ConfigFileError, InputFileError, UsageError

__all__ = ["read_toml", "read_toml_text", "check_keys", "number", "vector"]


def read_toml(path: str | Path, what: str, error: type[UsageError] = ConfigFileError) -> dict[str, Any]:
    """The TOML document of ``path``, ``what`` naming the kind of file in messages.

    Raises:
        error: If the file is not UTF-8 or not TOML, naming it (a usage error, exit 2).
        InputFileError: If it is missing, a directory or unreadable, naming it and why (a runtime failure,
            exit 1, as every missing file is).
    """
    return read_toml_text(path, what, error)[0]


def read_toml_text(path: str | Path, what: str,
                   error: type[UsageError] = ConfigFileError) -> tuple[dict[str, Any], str]:
    """:func:`read_toml`'s document and the text it was parsed from, read once (a pipe can be read only once)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}); "
                    f"save the {what} as UTF-8") from None
    except OSError as exc:
        raise InputFileError(f"{what} {path} cannot be read: {exc.strerror or exc}") from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None


def check_keys(where: str, table: Any, allowed: tuple[str, ...], error: type[UsageError] = ConfigFileError, *,
               at: str = "") -> dict:
    """``table`` as a dict whose keys are all in ``allowed``: the one check, and the one wording, of the
    keys of every TOML file a user writes.

    Args:
        where: The file, as messages name it (``""``: none).
        table: The table read.
        allowed: Its keys.
        at: The table's dotted name in the file (``"reach"``, ``"gains.velocity"``; ``""``: the document).

    Raises:
        error: On a value that is not a table, or an unknown key, e.g. ``t.toml: unknown key 'reach.foo';
            allowed: ...`` (the whole dotted name quoted).
    """
    prefix = f"{where}: " if where else ""
    if not isinstance(table, dict):
        raise error(f"{prefix}{at or 'the document'} must be a table, got {table!r}")
    for key in table:
        if key not in allowed:
            name = f"{at}.{key}" if at else key
            raise error(f"{prefix}unknown key {name!r}; allowed: {', '.join(allowed)}")
    return table


def number(where: str, value: Any, *, minimum: float = -math.inf, strict: bool = False,
           error: type[UsageError] = ConfigFileError) -> float:
    """A finite number >= ``minimum`` (> with ``strict``), else ``error`` naming ``where``."""
    bound = f"> {minimum:g}" if strict else f">= {minimum:g}"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or (
            value <= minimum if strict else value < minimum):
        raise error(f"{where} must be a finite number{'' if minimum == -math.inf else ' ' + bound}, got {value!r}")
    return float(value)


def vector(where: str, value: Any, length: int, error: type[UsageError] = ConfigFileError) -> tuple[float, ...]:
    """A list of ``length`` finite numbers, else ``error`` naming ``where``."""
    if not isinstance(value, list) or len(value) != length:
        raise error(f"{where} must be a list of {length} numbers, got {value!r}")
    return tuple(number(f"{where}[{i}]", v, error=error) for i, v in enumerate(value))
