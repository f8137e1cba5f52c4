"""Loaders for the lab data formats of SPEC §5, with complete validation.

Three formats (SI units inside, field units only where a column suffix names them):

* drill-off summary CSV, one row per test -> :func:`load_drilloff_summary`
  (a ``pandas.DataFrame``, the input of :func:`identification.regression.regress`);
* drill-off time series: a manifest CSV naming one file per test ->
  :func:`load_drilloff_series` (a :class:`DrilloffDataset`: the raw series for the
  simulator-based fit, and each test reduced to its steady-state averages);
* drop tests: a manifest CSV naming one file per drop -> :func:`load_drop_tests`.

The CSV reader behind them, :func:`read_table` (a :class:`Table` of checked cells), reads the
other formats too (:mod:`identification.cuttings`).

Every file is read and checked completely before anything is returned. A refusal
is a :class:`DataError` (a ``ValueError``) whose message starts with
``FILE, line N, column 'NAME':`` -- N counted as a text editor shows it (the header
is line 1, the first data row line 2; blank lines count). The checks, and the
thresholds behind the "evidently wrong unit" ones (module constants, SI):

* what is accepted (SPEC §5, as lab files commonly are): ``#`` comment lines
  anywhere, CRLF line ends, a UTF-8 BOM, a ``,``, ``;`` or tab delimiter (detected
  from the header line), ``omega_rpm`` in place of ``omega_rad_s`` (converted), and
  extra columns: ignored, and named in one :class:`DataWarning` with the closest
  known column (a misspelt ``tool_deflection_mm`` is therefore not silent); a known
  column in other letter case (``weight_N``) is refused, as ignoring it would
  change the result;
* header: no empty, duplicate or missing column (every missing column in one message, with
  the aliases accepted and each one's likely match among the file's columns, ``'Time (s)' →
  time_s?``, by :func:`normalise_column_name`); no units row under it (``s,N,rad/s,m``: a
  ``#`` prefix makes it a comment; units come from the column names); at least one data row
  (:data:`MIN_SAMPLES` rows in a time series); every row with as many fields as the header;
* cells: numeric where a number is expected, and finite (no NaN/inf), of magnitude at most
  :data:`MAGNITUDE_MAX` (1e15) and, for the columns of :data:`COLUMN_MAX` (WOB and weights
  10 MN, TOB 1 MN m, sieve sizes 1 m, sieved masses 1 t), their bound; text cells without control
  or invisible characters (NUL, ESC, zero-width space...); ``test_id`` non-empty and unique;
  ``tool`` one of :data:`drilljax.TOOLS`; drop ``kind`` one of ``head``, ``string``; a drop's ``weight_n`` > 0;
  referenced files exist;
* time: strictly increasing and uniform to within DAQ jitter: every step within
  :data:`TIME_STEP_REL_TOL` (10 %) of the median step; jittered time stamps are
  used as recorded; isolated gaps, a step of 2 to :data:`GAP_MAX_SAMPLES` + 1 median steps
  (dropped samples), are accepted in at most :data:`GAP_MAX_FRACTION` (1 %) of the steps,
  named in a :class:`DataWarning`: a drill-off record's filled on its uniform grid by linear
  interpolation (the fit takes sample k at k dt), a drop record's used as recorded;
* a drop record's pre-trigger (samples before t = 0, the rig at rest in them) is accepted and
  not used, named in a warning;
* signs: weights, speeds, ROP, depth of cut, pressure and flow are >= 0 (imposed
  and mean speeds > 0); in a time series a sample may dip below zero by sensor
  noise, up to :data:`NEGATIVE_NOISE_FRACTION` (5 %) of the column's largest value;
* units: Ω above :data:`OMEGA_MAX_RAD_S` (100 rad/s, 955 rpm: above any PDC
  drilling speed, lab rig 25-31 rad/s) is taken for rpm; a position column spanning
  more than :data:`POSITION_SPAN_MAX_M` (1 m; the lab holes are 40 mm deep) or a
  tool deflection spanning more than :data:`DEFLECTION_SPAN_MAX_M` (0.1 m) for mm;
  a depth of cut above :data:`DEPTH_OF_CUT_MAX_M` (50 mm per revolution) for a
  wrong unit (µm, or positions in mm); a ``depth_of_cut_mm`` (or the d that
  ``rop_mm_s`` and ``omega_rad_s`` give) below :data:`DEPTH_OF_CUT_MIN_MM`
  (0.01 mm) in every row while the WOB reaches :data:`WOB_CONTACT_N` (100 N) for
  metres (m/s); a motor current with median magnitude above
  :data:`CURRENT_MAX_A` (100 A; the calibration spans 1-2 A) for mA. When a
  summary gives both ``depth_of_cut_mm`` and ``rop_mm_s, omega_rad_s`` they must
  agree within :data:`DEPTH_CONSISTENCY_REL_TOL` (5 %); ``time_s`` in ms, per record: more than
  :data:`TIME_UNITS_TURNS_PER_SAMPLE` turns per sample with d below
  :data:`TIME_UNITS_RECORD_DEPTH_MM`, or a step :data:`TIME_UNITS_STEP_RATIO` times the finest
  record's with d :data:`TIME_UNITS_DEPTH_RATIO` times below the others', and over the
  dataset, d below :data:`TIME_UNITS_DEPTH_MM` in every test;
* a record with both ``tob_nm`` and ``motor_current_a``: TOB from ``tob_nm``, named in a
  :class:`DataWarning` with the TOB that eq. B.4 gives from the current.
"""

from identification.data._calibration import TorqueCalibration
from identification.data._dataset import (
    CURRENT_MAX_A,
    DEFLECTION_SPAN_MAX_M,
    DEPTH_CONSISTENCY_REL_TOL,
    DEPTH_OF_CUT_MAX_M,
    DEPTH_OF_CUT_MIN_MM,
    DROP_KINDS,
    DROP_MANIFEST_COLUMNS,
    DROP_RELEASE_POSITION_TOL_M,
    DROP_SERIES_COLUMNS,
    GAP_MAX_FRACTION,
    GAP_MAX_SAMPLES,
    MANIFEST_COLUMNS,
    NEGATIVE_NOISE_FRACTION,
    OMEGA_MAX_RAD_S,
    POSITION_SPAN_MAX_M,
    SERIES_COLUMNS,
    SUMMARY_COLUMNS,
    TIME_STEP_REL_TOL,
    TIME_UNITS_DEPTH_MM,
    TIME_UNITS_DEPTH_RATIO,
    TIME_UNITS_RECORD_DEPTH_MM,
    TIME_UNITS_STEP_RATIO,
    TIME_UNITS_TURNS_PER_SAMPLE,
    UNSTEADY_SPREAD,
    WOB_CONTACT_N,
    DrilloffDataset,
    DrilloffTest,
    DropTest,
    SteadyAverages,
    SteadyStateWarning,
    SteadyWindow,
    load_drilloff_series,
    load_drilloff_summary,
    load_drop_tests,
)
from identification.data._files import (
    COLUMN_MAX,
    MAGNITUDE_MAX,
    DataError,
    DataWarning,
    Table,
    is_series_manifest,
    normalise_column_name,
    read_header,
    read_table,
)
from identification.data._steady import MIN_SAMPLES, SteadyDetection, detect_steady_start, steady_state_check

__all__ = [
    "DataError",
    "TorqueCalibration",
    "SteadyDetection",
    "SteadyWindow",
    "SteadyAverages",
    "DrilloffTest",
    "DrilloffDataset",
    "DropTest",
    "load_drilloff_summary",
    "load_drilloff_series",
    "load_drop_tests",
    "detect_steady_start",
    "steady_state_check",
    "SteadyStateWarning",
    "DataWarning",
    "read_header",
    "read_table",
    "Table",
    "is_series_manifest",
    "SUMMARY_COLUMNS",
    "MANIFEST_COLUMNS",
    "SERIES_COLUMNS",
    "DROP_MANIFEST_COLUMNS",
    "DROP_SERIES_COLUMNS",
    "DROP_KINDS",
    "MIN_SAMPLES",
    "TIME_STEP_REL_TOL",
    "GAP_MAX_SAMPLES",
    "GAP_MAX_FRACTION",
    "normalise_column_name",
    "NEGATIVE_NOISE_FRACTION",
    "OMEGA_MAX_RAD_S",
    "POSITION_SPAN_MAX_M",
    "DEFLECTION_SPAN_MAX_M",
    "DEPTH_OF_CUT_MAX_M",
    "DEPTH_OF_CUT_MIN_MM",
    "TIME_UNITS_DEPTH_MM",
    "TIME_UNITS_TURNS_PER_SAMPLE",
    "TIME_UNITS_RECORD_DEPTH_MM",
    "TIME_UNITS_STEP_RATIO",
    "TIME_UNITS_DEPTH_RATIO",
    "MAGNITUDE_MAX",
    "COLUMN_MAX",
    "WOB_CONTACT_N",
    "CURRENT_MAX_A",
    "DEPTH_CONSISTENCY_REL_TOL",
    "DROP_RELEASE_POSITION_TOL_M",
    "UNSTEADY_SPREAD",
]
