"""The paper's control stack: pure numpy + OSQP, no MuJoCo, no I/O.

One module per paper object: :mod:`~controllers.model` (1)/(24),
:mod:`~controllers.identification` (3)-(5), (10), :mod:`~controllers.error_bound` (11),
:mod:`~controllers.switching` (16) and Sec. III-B, :mod:`~controllers.aclf` (17)-(18), (27)-(29),
:mod:`~controllers.rod` (26)/(38), :mod:`~controllers.acbf` (30)-(36),
:mod:`~controllers.safety_filter` (37)-(40), :mod:`~controllers.combined_qp` (the combined
CLF-CBF-QP baseline), :mod:`~controllers.qp` (OSQP), :mod:`~controllers.active_set` (the
exact, certified solution of the QPs' hard form tried before OSQP),
:mod:`~controllers.deadlock`, and :mod:`~controllers.transport_controller` (Fig. 2).
:mod:`~controllers.kernels` compiles the step's hot loops with numba when asked
(``ControllerSettings.kernels``); numba is imported only then.
"""

from controllers.acbf import AcbfParams, BarrierRows, ObstacleBarriers
from controllers.aclf import AclfParams, ClfOverflowError, QuadraticClf, clf_rate_margin
from controllers.combined_qp import CombinedQp
from controllers.deadlock import DeadlockMonitor, DeadlockParams
from controllers.error_bound import AxisErrorBound, ErrorBound, max_estimation_error
from controllers.escape import EscapeGridError
from controllers.identification import (
    EstimationParams,
    IdentificationBank,
    IdentificationDivergedError,
    initial_estimates,
)
from controllers.kernels import KERNELS, Kernels
from controllers.model import TransportModel
from controllers.qp import QpProblem, QpResult, QpSettings
from controllers.rod import ROD_CONSTRAINTS, RodConstraint, RodParams
from controllers.safety_filter import AclfQp, SafetyFilterQp
from controllers.switching import JumpDetector, LogicSwitch, PerformanceIndex, SwitchingParams
from controllers.transport_controller import (
    STRUCTURES,
    ControllerConfig,
    ControllerSettings,
    ControlStep,
    TransportController,
)

__all__ = [
    "KERNELS",
    "ROD_CONSTRAINTS",
    "STRUCTURES",
    "AcbfParams",
    "AclfParams",
    "AclfQp",
    "AxisErrorBound",
    "BarrierRows",
    "ClfOverflowError",
    "CombinedQp",
    "ControlStep",
    "ControllerConfig",
    "ControllerSettings",
    "DeadlockMonitor",
    "DeadlockParams",
    "ErrorBound",
    "EscapeGridError",
    "EstimationParams",
    "IdentificationBank",
    "IdentificationDivergedError",
    "JumpDetector",
    "Kernels",
    "LogicSwitch",
    "ObstacleBarriers",
    "PerformanceIndex",
    "QpProblem",
    "QpResult",
    "QpSettings",
    "QuadraticClf",
    "RodConstraint",
    "RodParams",
    "SafetyFilterQp",
    "SwitchingParams",
    "TransportController",
    "TransportModel",
    "clf_rate_margin",
    "initial_estimates",
    "max_estimation_error",
]
