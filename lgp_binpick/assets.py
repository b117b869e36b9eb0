"""Where the robot files are: the Panda URDF, SRDF and STL meshes of the ``example-robot-data`` wheel.

The wheel has no Python module; its files are found through :mod:`importlib.metadata`. Nothing is copied.
"""

from __future__ import annotations

import functools
import importlib.metadata as md
from pathlib import Path

from lgp_binpick.errors import LgpError

_ROBOT_DIRS = {"panda": "panda_description"}


@functools.cache
def erd_share_dir() -> Path:
    """The ``share`` folder that holds ``example-robot-data/robots/...`` (the URDFs' package root)."""
    try:
        dist = md.distribution("example-robot-data")
    except md.PackageNotFoundError as exc:  # pragma: no cover - an install problem
        raise LgpError("the 'example-robot-data' wheel is not installed (pip install example-robot-data)") from exc
    for f in dist.files or []:
        s = str(f)
        if s.endswith("panda_description/urdf/panda.urdf"):
            urdf = Path(dist.locate_file(f)).resolve()
            return urdf.parents[4]  # .../share
    raise LgpError("example-robot-data is installed but holds no panda_description/urdf/panda.urdf")


def robot_dir(model: str = "panda") -> Path:
    """Folder of one robot description, e.g. ``.../example-robot-data/robots/panda_description``."""
    return erd_share_dir() / "example-robot-data" / "robots" / _ROBOT_DIRS[model]


def urdf_path(model: str = "panda") -> Path:
    return robot_dir(model) / "urdf" / f"{model}.urdf"


def srdf_path(model: str = "panda") -> Path:
    return robot_dir(model) / "srdf" / f"{model}.srdf"


def collision_mesh_path(link: str, model: str = "panda") -> Path:
    """STL collision mesh of one link (``link0`` ... ``link7``, ``hand``, ``finger``)."""
    return robot_dir(model) / "meshes" / "collision" / f"{link}.stl"
