"""Controller selection: :data:`CONTROLLERS` by name, and :func:`make_controller`, which also
selects the tick's backend (the compiled tick of :mod:`wip_wbc.compiled` or the Python
reference)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from wip_wbc.config import TICK_BACKENDS, WbcConfig
from wip_wbc.controllers.base import WholeBodyController
from wip_wbc.controllers.pseudo_inverse import PseudoInverseController
from wip_wbc.controllers.res_clf_qp import ResClfQpController
from wip_wbc.controllers.weighted_qp import WeightedQpController

if TYPE_CHECKING:  # pragma: no cover
    from wip_wbc.model import FullBodyModel

FloatArray = NDArray[np.float64]


CONTROLLERS: dict[str, type[WholeBodyController]] = {
    PseudoInverseController.name: PseudoInverseController,
    ResClfQpController.name: ResClfQpController,
    WeightedQpController.name: WeightedQpController,
}


def make_controller(
    model: FullBodyModel,
    config: WbcConfig,
    q_nominal: FloatArray | None = None,
    backend: str | None = None,
) -> WholeBodyController:
    """Controller named by ``config.controller``, its tick compiled
    (:class:`wip_wbc.compiled.CompiledController`) or the Python reference (:data:`CONTROLLERS`),
    as ``backend`` (default ``config.backend``) says: ``"compiled"`` | ``"reference"``."""
    backend = config.backend if backend is None else backend
    if backend == "compiled":
        from wip_wbc.compiled import CompiledController

        return CompiledController(model, config, q_nominal=q_nominal)
    if backend != "reference":
        raise ValueError(f"backend must be one of {TICK_BACKENDS}, got {backend!r}")
    return CONTROLLERS[config.controller](model, config, q_nominal=q_nominal)
