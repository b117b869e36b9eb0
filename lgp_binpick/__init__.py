"""lgp_binpick: multi-arm bin-picking by combined task and motion planning.

Stages (data flows one way): perception -> task -> motion (sample -> optimise -> retime) -> execution.
Standard data types (:mod:`lgp_binpick.types`) are the only currency between stages.
"""

import logging

from lgp_binpick.cell import CellSpec, load_cell
from lgp_binpick.errors import LgpError
from lgp_binpick.workcell import Workcell

__version__ = "0.1.0"
__all__ = ["CellSpec", "LgpError", "Workcell", "load_cell", "__version__"]

logging.getLogger(__name__).addHandler(logging.NullHandler())
