"""Controllers: the seam (`base`), the shared outer loop, and one module per controller.

Importing this package registers every built-in controller in `CONTROLLERS` (each module
registers itself), so adding a controller is adding a module to this folder.
"""

import importlib
import pkgutil

from afc_mujoco.controllers.base import CONTROLLERS, Controller, ControllerContext, Measurement, ReferenceSample

_SUPPORT = {"base", "dynamics", "outer_loop"}
_PAPER = ("afc", "pd")  # the paper's controllers first, then the others by file name
for _name in (*_PAPER, *sorted(m.name for m in pkgutil.iter_modules(__path__))):
    if _name not in _SUPPORT:
        importlib.import_module(f"{__name__}.{_name}")

from afc_mujoco.controllers.afc import AFCGains  # noqa: E402
from afc_mujoco.controllers.ctc import CTCGains  # noqa: E402
from afc_mujoco.controllers.dob import DOBGains  # noqa: E402
from afc_mujoco.controllers.pd import PDGains  # noqa: E402
from afc_mujoco.controllers.pid import PIDGains  # noqa: E402
from afc_mujoco.controllers.tdc import TDCGains  # noqa: E402

__all__ = ["CONTROLLERS", "AFCGains", "CTCGains", "Controller", "ControllerContext", "DOBGains", "Measurement",
           "PDGains", "PIDGains", "ReferenceSample", "TDCGains"]
