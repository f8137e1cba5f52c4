"""``drilljax map --starts``: cells whose settled motion depends on the start (issue 30)."""

import numpy as np
import pytest
from helpers import preset_config

from drilljax import simulate
from drilljax._cli_map import AxisError, parse_starts
from drilljax.maps import stability_map
from drilljax.maps._grid import settled_motion, start_spread
from drilljax.maps._run import TWIN_KICK

WEIGHT, OMEGA = "operation.applied_weight_n", "operation.omega_rad_s"


@pytest.fixture(scope="module")
def lab_map():
    cfg = preset_config("lab-single-strong").replace({"numerics.duration_s": 0.6, "analysis.window_start_s": 0.3})
    # 0.01 is the configured kick itself: that start's run is the configured run, bit for bit.
    frame = stability_map(cfg, (WEIGHT, [1500.0, 2000.0]), (OMEGA, [25.0]), progress=False, starts=(0.01, 0.3))
    return cfg, frame


def test_columns_and_labels(lab_map):
    _, frame = lab_map
    assert list(frame.columns[-3:]) == ["start_spread", "twin_spread", "settled_motion"]
    assert set(frame.settled_motion) <= {"unique", "coexisting", "chaotic"}
    assert np.all(frame.start_spread >= 0) and np.all(frame.twin_spread >= 0)


def test_spread_is_that_of_the_runs_from_each_start(lab_map):
    """The cell's start_spread is the largest distance of the single runs' summaries from each start."""
    cfg, frame = lab_map
    row = frame.iloc[1]
    cell = cfg.replace({WEIGHT: float(row[WEIGHT]), OMEGA: float(row[OMEGA])})
    runs = [simulate(cell.params._replace(perturbation=k), cell.settings).summary for k in (0.01, 0.3)]
    twin = simulate(cell.params._replace(perturbation=0.01 * (1 + TWIN_KICK) + TWIN_KICK), cell.settings).summary
    assert float(start_spread(runs[0], runs[0])) == 0.0
    assert float(row.start_spread) == pytest.approx(float(start_spread(runs[0], runs[1])), rel=1e-9, abs=1e-15)
    assert float(row.twin_spread) == pytest.approx(float(start_spread(runs[0], twin)), rel=1e-6, abs=1e-12)


def test_settled_motion_thresholds():
    spread = np.array([0.0, 0.05, 0.05, 0.001])
    twin = np.array([0.0, 1e-5, 0.1, 0.01])
    assert list(settled_motion(spread, twin)) == ["unique", "coexisting", "chaotic", "chaotic"]


def test_parse_starts_refuses_bad_kicks():
    assert parse_starts("-0.5,0.1") == (-0.5, 0.1)
    assert parse_starts(None) == ()
    for bad in ("-1", "x", "nan", "0.1,,0.2", "-0.99", "0.9", "5"):  # beyond numerics.perturbation's range too
        with pytest.raises(AxisError):
            parse_starts(bad)
