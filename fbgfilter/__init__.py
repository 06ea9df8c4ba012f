"""fbgfilter: probabilistic estimation of the external loads on a flexible instrument
from the curvature measured by Fiber Bragg Gratings in a multicore fiber.

Data flows one way — loads → rod → curvature → fiber → wavelengths — and the
estimators invert it. Conventions (frames, signs, units): ``docs/conventions.md``.
"""

from .rod import (
    BatchSolution,
    ConvergenceError,
    DistributedLoad,
    ElasticRangeError,
    LoadStructure,
    PointLoad,
    PointMoment,
    Rod,
    RodSolution,
    SolverOptions,
    solve_batch,
    solve_static,
)
from .fiber import Calibration, CurvatureMeasurement, MulticoreFiber, calibrate

__version__ = "0.1.0"
from .loads import LoadModel, parse_load_spec
from .model import MeasurementModel, ModelEvaluation
from .sensor import Sensor
from .noise import NoiseLevel, estimate_noise
from .shape import Shape, ShapeSeries, shape, shapes
from .misfit import MISFIT_P, GoodnessOfFit, MisfitWarning
from .estimate import Estimate, EstimateSeries
from .process import ProcessModel
from .estimators.segmentation import segment_curvature, small_deflection_curvature
from .estimators.snapshot import Hypothesis, crlb, estimate_snapshot
from .estimators.axial import AxialChoice
from .estimators.tracking import track
from .estimators.tuning import NoiseTuning, tune_noise
from .recording import Recording
from .io.estimates import read_process
from .io.instrument import PeakMap, read_instrument, write_instrument
from .io.peaklog import read_peak_log
from .simulate import moving_point_load, sample_process, simulate_recording


def __getattr__(name: str):
    # the filterpy-backed trackers load filterpy only when asked for
    if name in ("EKFTracker", "UKFTracker"):
        from .estimators import kalman
        return getattr(kalman, name)
    if name in ("GraphSmoother", "ISAM2Tracker", "FixedLagTracker"):
        from .estimators import graph
        return getattr(graph, name)
    raise AttributeError(f"module 'fbgfilter' has no attribute {name!r}")
