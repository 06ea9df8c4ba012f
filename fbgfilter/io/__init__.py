"""Files: configurations (TOML), recordings (CSV) and estimates (CSV + NPZ).

The formats are documented in ``docs/file-formats.md``; this package is their reference
implementation, one module per concern:

* :mod:`~fbgfilter.io.config` — :func:`load_config` / :func:`write_config` /
  :func:`default_config`: the rod, the fiber, the noise and the estimation settings as
  a :class:`Config`, whose :meth:`Config.sensor` builds the :class:`~fbgfilter.Sensor`.
  Key names carry their unit (``length_m``, ``youngs_modulus_pa``,
  ``bragg_wavelength_nm``) and values outside a plausible range are refused with a hint
  at the likely unit mistake.
* :mod:`~fbgfilter.io.recordings` — :func:`read_recording` / :func:`write_recording`:
  a time series of curvatures (``t, u1_0, u2_0, ...``, 1/m) or Bragg wavelengths
  (``t, wl_0_0, wl_0_1, ...``, nm), optionally with truth columns ``true_<name>``, as a
  :class:`~fbgfilter.Recording`; :func:`classify_columns` gives the role of each header
  column (also used by the live stream of :mod:`fbgfilter.live`).
* :mod:`~fbgfilter.io.estimates` — :func:`write_estimates` / :func:`read_estimates`: an
  :class:`~fbgfilter.EstimateSeries` as a readable CSV plus an ``.npz`` with the full
  covariances (the round-trip source); the one estimate-row writer
  (:func:`estimate_columns`, :func:`estimate_rows`, :func:`format_estimate_row`) that
  the live stream shares.
* :mod:`~fbgfilter.io.tip_track` — :func:`write_tip_track`: the tip position ± σ per
  frame of a :class:`~fbgfilter.ShapeSeries` (``fbgfilter estimate --tip-track``).

* :mod:`~fbgfilter.io.instrument` — :func:`read_instrument` / :func:`write_instrument`
  / :func:`read_peak_map`: an instrument file (TOML, or a needle ``.json``) as a
  :class:`~fbgfilter.Sensor`, with the :class:`PeakMap` of its interrogator.
* :mod:`~fbgfilter.io.peaklog` — :func:`read_peak_log`: an interrogator's wavelength
  peak log as a :class:`~fbgfilter.Recording`, mapped by the instrument's peak map.

Bad files raise :class:`FileFormatError` (a ``ValueError``); configuration problems
raise its subclass :class:`ConfigError`. Every message is one line that starts with
the file name and says where the problem is (section and key, or line and column).
"""

from ._common import CURVATURE_LIMIT, WAVELENGTH_RANGE_NM, ConfigError, FileFormatError
from .config import (Config, default_config, load_config, read_fiber_section,
                     read_noise_section, read_rod_section, write_config)
from .estimates import (ESTIMATES_FORMAT_VERSION, estimate_columns, estimate_rows,
                        format_estimate_row, read_estimates, read_process,
                        write_estimates)
from .recordings import RecordingColumns, classify_columns, read_recording, write_recording
from .tip_track import TIP_TRACK_COLUMNS, write_tip_track
from .instrument import PeakMap, read_instrument, read_peak_map, write_instrument
from .peaklog import read_peak_log

__all__ = [
    "FileFormatError",
    "ConfigError",
    "Config",
    "default_config",
    "load_config",
    "write_config",
    "read_rod_section",
    "read_fiber_section",
    "read_noise_section",
    "RecordingColumns",
    "classify_columns",
    "read_recording",
    "write_recording",
    "estimate_columns",
    "estimate_rows",
    "format_estimate_row",
    "write_estimates",
    "read_estimates",
    "read_process",
    "ESTIMATES_FORMAT_VERSION",
    "write_tip_track",
    "TIP_TRACK_COLUMNS",
    "CURVATURE_LIMIT",
    "WAVELENGTH_RANGE_NM",
    "PeakMap",
    "read_instrument",
    "read_peak_map",
    "write_instrument",
    "read_peak_log",
]
