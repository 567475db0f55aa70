"""Model files shipped with arm4dof, found through one small helper.

The MJCF files live next to this module, so they are found after a regular
``pip install .`` (a wheel) as well as from a source checkout.
"""

from __future__ import annotations

from pathlib import Path

import mujoco

from arm4dof.errors import ModelFileError

__all__ = ["ModelFileError", "model_path", "load_model"]

_HERE = Path(__file__).resolve().parent


def model_path(name: str = "arm4dof.xml") -> Path:
    """Return the path of a shipped model file.

    Args:
        name: File name inside the ``assets`` package.

    Raises:
        ModelFileError: If no such file is shipped.
    """
    path = _HERE / name
    if not path.is_file():
        raise ModelFileError(f"model file not found: {path}")
    return path


def load_model(path: str | Path | None = None) -> mujoco.MjModel:
    """Compile an MJCF file into an ``MjModel``.

    Args:
        path: An MJCF file; ``None`` loads the shipped ``arm4dof.xml``.

    Raises:
        ModelFileError: If the file is missing or MuJoCo cannot compile it. The
            message names the file and carries MuJoCo's own error text.
    """
    file = model_path() if path is None else Path(path)
    if file.is_dir():
        raise ModelFileError(f"model file {file} is a directory: give an MJCF file")
    if file.exists() and not file.is_file():  # /dev/null, a FIFO
        raise ModelFileError(f"model file {file} is not a regular file: give an MJCF file")
    if not file.is_file():
        raise ModelFileError(f"model file not found: {file}")
    try:
        return mujoco.MjModel.from_xml_path(str(file))
    except ValueError as exc:
        raise ModelFileError(f"cannot load model file {file}: {exc}") from exc
