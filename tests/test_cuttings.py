"""Tests of identification.cuttings and ``drilljax cuttings`` (SPEC §7, thesis Appendix D)."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drilljax.cli import main as cli_main
from identification.cuttings import (
    CuttingsWarning,
    analyse,
    analyse_sample,
    fit_rosin_rammler,
    load_samples,
    load_sieves,
    normalised_rop,
    rosin_rammler_retained,
)
from identification.data import DataError

ROOT = Path(__file__).resolve().parents[1]
TABLE_1 = ROOT / "data" / "thesis" / "appendix_d_table1.csv"
EXAMPLE = ROOT / "data" / "examples" / "cuttings"
SIEVES_UM = (2360.0, 1180.0, 850.0, 425.0, 300.0, 100.0)  # Appendix D §4.1 (2.36 mm as Table 1)
FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
OUTPUTS = ("cuttings.csv", "cuttings.json", "psd.png", "rosin_rammler.png", "bar_psd.png", "trends.png")


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def sieve_text(samples: dict) -> str:
    lines = ["sample_id,mesh_um,retained_g"]
    for sample, rows in samples.items():
        lines += [f"{sample},{mesh!r},{mass!r}" for mesh, mass in rows]
    return "\n".join(lines) + "\n"


def rr_masses(dprime, m, sieves=SIEVES_UM, total=100.0):
    r = rosin_rammler_retained(np.asarray(sieves), dprime, m)
    return total * np.diff(np.concatenate([[0.0], r, [1.0]]))


GOOD = {"A": [(2360, 5.0), (1180, 20.0), (850, 15.0), (425, 25.0), (300, 10.0), (0, 25.0)],
        "B": [(2360, 2.0), (1180, 10.0), (850, 18.0), (425, 30.0), (300, 15.0), (0, 25.0)]}


# --------------------------------------------------------------------------- Table 1, sample #36


def test_table1_sample36_coarseness_index():
    table = pd.read_csv(TABLE_1, comment="#")
    result = analyse_sample(table.mesh_um, table.weight_pct, "36")
    assert result.coarseness_index == pytest.approx(335.15, abs=5e-3)
    np.testing.assert_allclose(result.cumulative_retained_pct, table.cumulative_weight_pct, atol=5e-3)
    np.testing.assert_allclose(result.weight_pct.sum(), 100.0)
    # as grams of a 100 g portion through the loader: the same numbers
    sieves = pd.DataFrame({"sample_id": "36", "mesh_um": table.mesh_um, "retained_g": table.weight_pct})
    assert analyse(sieves)["36"].coarseness_index == pytest.approx(335.15, abs=5e-3)


# --------------------------------------------------------------------------- Rosin-Rammler


@pytest.mark.parametrize("dprime, m", [(600.0, 1.15), (1000.0, 0.9), (350.0, 1.6)])
def test_rosin_rammler_exact(dprime, m):
    s = analyse_sample((*SIEVES_UM, 0.0), rr_masses(dprime, m))
    rr = s.rosin_rammler
    assert rr.dprime_um == pytest.approx(dprime, rel=1e-9)
    assert rr.m == pytest.approx(m, rel=1e-9)
    assert rr.r2 == pytest.approx(1.0)
    assert rr.dprime_um_stderr < 1e-6 * dprime and rr.m_stderr < 1e-6
    assert rr.retained(dprime) == pytest.approx(math.exp(-1))  # 36.79 % coarser than d'


def _noisy_fit(dprime, m, rng, sd_g=0.3):
    mass = np.maximum(rr_masses(dprime, m) + rng.normal(0.0, sd_g, len(SIEVES_UM) + 1), 0.0)
    return analyse_sample((*SIEVES_UM, 0.0), mass).rosin_rammler


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rosin_rammler_noisy_truth_within_two_stderr(seed):
    rr = _noisy_fit(800.0, 1.15, np.random.default_rng(seed))
    assert abs(rr.dprime_um - 800.0) < 2 * rr.dprime_um_stderr
    assert abs(rr.m - 1.15) < 2 * rr.m_stderr
    assert rr.dprime_um_stderr > 0 and rr.m_stderr > 0


def test_rosin_rammler_stderr_coverage():
    # The standard errors account for the cumulative sums' correlated errors: over many noisy
    # samples the truth lies within 2 SE as often as a t with n - 2 = 4 dof says (88 %); the
    # textbook OLS covariance holds it only about half the time.
    rng = np.random.default_rng(2024)
    fits = [_noisy_fit(700.0, 1.1, rng) for _ in range(300)]
    z_d = np.array([(f.dprime_um - 700.0) / f.dprime_um_stderr for f in fits])
    z_m = np.array([(f.m - 1.1) / f.m_stderr for f in fits])
    for z in (z_d, z_m):
        assert 0.80 < np.mean(np.abs(z) < 2) < 0.96
    z_ols = np.array([(f.dprime_um - 700.0) / f.ols_dprime_um_stderr for f in fits])
    assert np.mean(np.abs(z_ols) < 2) < 0.75


def test_rosin_rammler_points_and_independent_errors():
    # Only 0 < R < 1 enter the line; "independent" gives the textbook covariance.
    x = np.array([4000.0, 2360.0, 1180.0, 425.0, 100.0])
    r = np.array([0.0, 0.1, 0.4, 0.75, 1.0])
    rr = fit_rosin_rammler(x, r, errors="independent")
    assert rr.n_points == 3
    assert rr.dprime_um_stderr == rr.ols_dprime_um_stderr
    few = fit_rosin_rammler([1000.0, 500.0], [0.3, 0.6])
    assert math.isfinite(few.dprime_um) and math.isnan(few.dprime_um_stderr)
    assert math.isnan(fit_rosin_rammler([1000.0], [0.3]).dprime_um)
    with pytest.raises(ValueError):
        fit_rosin_rammler(x, r, errors="bogus")


# --------------------------------------------------------------------------- sums and the loader


@st.composite
def sieve_sets(draw):
    n_samples = draw(st.integers(1, 5))
    sieves = sorted(draw(st.sets(st.sampled_from([4750, 2360, 1180, 850, 600, 425, 300, 150, 100, 75]),
                                 min_size=1, max_size=7)), reverse=True)
    samples = {}
    for k in range(n_samples):
        masses = draw(st.lists(st.floats(0.0, 500.0, allow_nan=False), min_size=len(sieves) + 1,
                               max_size=len(sieves) + 1))
        if sum(masses) <= 0:
            masses[-1] = 1.0
        rows = list(zip([*sieves, 0], masses, strict=True))
        rows = draw(st.permutations(rows))
        samples[f"s{k}-{draw(st.integers(0, 99))}"] = rows
    return samples


@FAST
@given(sieve_sets())
def test_loader_round_trip_and_sums_close(tmp_path_factory, samples):
    path = write(tmp_path_factory.mktemp("sieves") / "sieves.csv", sieve_text(samples))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CuttingsWarning)
        result = analyse(path)
    assert [s.sample_id for s in result.samples] == list(samples)
    for s in result.samples:
        assert s.weight_pct.sum() == pytest.approx(100.0, abs=1e-9)
        assert s.cumulative_retained_pct[-1] == 100.0
        np.testing.assert_allclose(s.cumulative_retained_pct + s.cumulative_passing_pct, 100.0)
        assert np.all(np.diff(s.cumulative_retained_pct) >= -1e-9)
        assert s.mesh_um[-1] == 0 and np.all(np.diff(s.mesh_um[:-1]) < 0)
        assert s.coarseness_index == pytest.approx(s.cumulative_retained_pct.sum())
        assert s.total_g == pytest.approx(sum(g for _, g in samples[s.sample_id]))


@FAST
@given(sieve_sets(), st.data())
def test_loader_refuses_a_broken_cell_naming_line_and_column(tmp_path_factory, samples, data):
    text = sieve_text(samples).splitlines()
    line = data.draw(st.integers(2, len(text)))  # editor line of a data row (header = 1)
    column = data.draw(st.sampled_from(["mesh_um", "retained_g"]))
    bad = data.draw(st.sampled_from(["abc", "", "nan", "inf", "-5"]))
    cells = text[line - 1].split(",")
    cells[1 if column == "mesh_um" else 2] = bad
    text[line - 1] = ",".join(cells)
    path = write(tmp_path_factory.mktemp("bad") / "sieves.csv", "\n".join(text) + "\n")
    with pytest.raises(DataError) as info:
        load_sieves(path)
    assert info.value.file == path and info.value.line == line and info.value.column == column
    assert f"line {line}" in str(info.value) and str(path) in str(info.value)


def _table(rows):
    return "sample_id,mesh_um,retained_g\n" + "\n".join(rows) + "\n"


SIEVE_REFUSALS = [
    ("missing column", "sample_id,mesh_um\nA,0\n", 1, "retained_g"),
    ("duplicate column", "sample_id,mesh_um,retained_g,mesh_um\nA,0,1,0\n", 1, "mesh_um"),
    ("empty file", "", 1, None),
    ("header only", "sample_id,mesh_um,retained_g\n", 1, None),
    ("non-numeric", _table(["A,1180,1", "A,0,abc"]), 3, "retained_g"),
    ("NaN", _table(["A,1180,nan", "A,0,1"]), 2, "retained_g"),
    ("negative mass", _table(["A,1180,-1", "A,0,1"]), 2, "retained_g"),
    ("negative mesh", _table(["A,-1180,1", "A,0,1"]), 2, "mesh_um"),
    ("duplicate sieve", _table(["A,1180,1", "A,850,2", "A,1180,3", "A,0,1"]), 4, "mesh_um"),
    ("duplicate pan", _table(["A,1180,1", "A,0,2", "A,0,3"]), 4, "mesh_um"),
    ("no mass", _table(["A,1180,0", "A,0,0", "B,1180,1", "B,0,1"]), 2, "retained_g"),
    ("no pan", _table(["A,1180,1", "A,850,2"]), 2, "mesh_um"),
    ("pan only", _table(["A,0,2"]), 2, "mesh_um"),
    ("empty sample id", _table(["A,1180,1", ",0,2"]), 3, "sample_id"),
    ("sizes in mm", _table(["A,2.36,1", "A,1.18,2", "A,0,1"]), 2, "mesh_um"),
    ("ragged row", _table(["A,1180", "A,0,1"]), 2, "retained_g"),
]


@pytest.mark.parametrize("case", SIEVE_REFUSALS, ids=[c[0] for c in SIEVE_REFUSALS])
def test_sieve_refusals(tmp_path, case):
    _, text, line, column = case
    path = write(tmp_path / "sieves.csv", text)
    with pytest.raises(DataError) as info:
        load_sieves(path)
    assert info.value.file == path and info.value.line == line
    if column is not None:
        assert info.value.column == column


SAMPLE_REFUSALS = [
    ("duplicate id", "sample_id,wob_n\nA,50000\nA,60000\n", 3, "sample_id"),
    ("non-numeric", "sample_id,wob_n\nA,50000\nB,heavy\n", 3, "wob_n"),
    ("negative depth", "sample_id,depth_m\nA,-3\nB,4\n", 2, "depth_m"),
    ("zero rpm", "sample_id,rop_m_h,rpm\nA,10,100\nB,12,0\n", 3, "rpm"),
    ("tiny rpm", "sample_id,rop_m_h,rpm\nA,10,1e-300\nB,12,90\n", 2, "rpm"),  # ROP_n overflowed to 8.9e302
    ("rpm beyond any drill", "sample_id,rop_m_h,rpm\nA,10,100\nB,12,5000\n", 3, "rpm"),
    ("wob in kN", "sample_id,wob_n\nA,45\nB,60\n", 3, "wob_n"),
    ("rop in m/s", "sample_id,rop_m_h\nA,0.002\nB,0.003\n", 3, "rop_m_h"),
    ("duplicate column", "sample_id,wob_n,wob_n\nA,1,1\n", 1, "wob_n"),
]


@pytest.mark.parametrize("case", SAMPLE_REFUSALS, ids=[c[0] for c in SAMPLE_REFUSALS])
def test_samples_refusals(tmp_path, case):
    _, text, line, column = case
    path = write(tmp_path / "samples.csv", text)
    with pytest.raises(DataError) as info:
        load_samples(path)
    assert (info.value.file, info.value.line, info.value.column) == (path, line, column)


def test_sample_missing_from_samples_file(tmp_path):
    sieves = write(tmp_path / "sieves.csv", sieve_text(GOOD))
    samples = write(tmp_path / "samples.csv", "sample_id,wob_n\nA,50000\n")
    with pytest.raises(DataError) as info:
        analyse(sieves, samples)
    assert info.value.file == sieves and info.value.column == "sample_id"
    assert info.value.line == 1 + len(GOOD["A"]) + 1  # B's first row
    assert "'B'" in str(info.value)


def test_extra_columns_and_unused_samples_warn(tmp_path):
    header, *rows = sieve_text(GOOD).splitlines()
    sieves = write(tmp_path / "sieves.csv", "\n".join([header + ",note", *(r + ",x" for r in rows)]) + "\n")
    samples = write(tmp_path / "samples.csv", "sample_id,wob_n,rop_m_h,rpm,wob_kn\nA,50000,10,80,50\n"
                    "B,60000,12,120,60\nC,70000,14,100,70\n")
    with pytest.warns(CuttingsWarning) as record:
        result = analyse(sieves, samples)
    messages = " | ".join(str(r.message) for r in record)
    assert "'note'" in messages and "'wob_kn' (did you mean 'wob_n'?)" in messages and "'C'" in messages
    table = result.table()
    assert list(table.columns[:6]) == ["sample_id", "coarseness_index", "rr_dprime_um", "rr_dprime_um_stderr",
                                       "rr_m", "rr_m_stderr"]
    np.testing.assert_allclose(table.rop_n_m_h, [10 * 100 / 80, 12 * 100 / 120])
    assert "wob_kn" not in table and list(table.wob_n) == [50000, 60000]


def test_normalised_rop():
    assert normalised_rop(12.0, 80.0) == pytest.approx(15.0)  # eq. 1: the ROP at 100 rpm
    np.testing.assert_allclose(normalised_rop([10.0, 10.0], [100.0, 50.0]), [10.0, 20.0])


# --------------------------------------------------------------------------- shipped example and the CLI


def test_example_recovers_its_truth():
    truth = pd.read_csv(EXAMPLE / "truth.csv")
    table = analyse(EXAMPLE / "sieves.csv", EXAMPLE / "samples.csv").table()
    assert list(table.sample_id) == list(truth.sample_id)
    # 0.3 g weighing noise on ~100 g: d' within 3 %, m within 0.05 (the standard errors, with
    # 4 residual degrees of freedom per sample, have t-like tails; see the coverage test)
    np.testing.assert_allclose(table.rr_dprime_um, truth.dprime_um, rtol=0.03)
    np.testing.assert_allclose(table.rr_m, truth.m, atol=0.05)
    np.testing.assert_allclose(table.rop_n_m_h, truth.rop_n_m_h, rtol=2e-3)
    # Appendix D §4.3.1: coarser with WOB up to the threshold (72 kN here), finer above it.
    peak = table.wob_n[table.coarseness_index.idxmax()]
    assert 65e3 < peak < 80e3 and table.wob_n[table.rr_dprime_um.idxmax()] == peak


def test_regrinding_threshold_is_found_where_the_sizes_turn_and_marked_on_the_trends_against_wob():
    # The trends were plotted against depth only, so the WOB threshold they show was not marked.
    import matplotlib.pyplot as plt

    from identification.cuttings import regrinding_threshold
    from identification.cuttings_plots import plot_trends

    result = analyse(EXAMPLE / "sieves.csv", EXAMPLE / "samples.csv")
    table = result.table()
    for column in ("rr_dprime_um", "coarseness_index"):
        th = regrinding_threshold(table.wob_n, table[column])
        assert th.detected and th.reason == ""
        assert abs(th.wob_n - 72e3) < 2e3  # made with a break at 72 kN
        assert th.slope_below > 0 > th.slope_above and th.ssr_ratio < 0.05
        np.testing.assert_allclose(th.line(table.wob_n), table[column], rtol=0.05)
    # ROP rises throughout, so it has no threshold; 4 WOBs are too few to place one
    rising = regrinding_threshold(table.wob_n, table.rop_m_h)
    assert not rising.detected and "rise and then fall" in rising.reason
    assert "4 distinct WOBs" in regrinding_threshold(table.wob_n[:4], table.rr_dprime_um[:4]).reason
    fig = plot_trends(result)
    by_wob = [ax for ax in fig.axes if ax.get_xlabel().startswith("WOB (kN)")]
    assert by_wob, [ax.get_xlabel() for ax in fig.axes]
    d_axis = next(ax for ax in fig.axes if ax.get_ylabel().startswith("RR mean size") and
                  ax.get_shared_x_axes().joined(ax, by_wob[0]))
    expected = regrinding_threshold(table.wob_n, table.rr_dprime_um).wob_n / 1e3
    vertical = [line.get_xdata()[0] for line in d_axis.get_lines() if len(set(line.get_xdata())) == 1]
    assert any(abs(x - expected) < 1e-9 for x in vertical)
    assert any(t.get_text().startswith("regrinding threshold") and "kN (d′)" in t.get_text() for t in d_axis.texts)
    plt.close(fig)


def test_cli_end_to_end(tmp_path, capsys):
    out = tmp_path / "out"
    code = cli_main(["cuttings", str(EXAMPLE / "sieves.csv"), "--samples", str(EXAMPLE / "samples.csv"),
                     "--out", str(out)])
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == sorted((".drilljax-set", *OUTPUTS))
    for name in OUTPUTS:
        if name.endswith(".png"):
            assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = pd.read_csv(out / "cuttings.csv")
    assert len(table) == 8 and {"rop_n_m_h", "depth_m", "wob_n", "formation"} <= set(table.columns)
    payload = json.loads((out / "cuttings.json").read_text())
    assert payload["sieves_um"][-1] == 0 and len(payload["samples"]) == 8
    first = payload["samples"][0]
    assert first["rosin_rammler"]["dprime_um"]["value"] == pytest.approx(table.rr_dprime_um[0])
    assert sum(row["weight_pct"] for row in first["sieves"]) == pytest.approx(100.0)
    assert "S12" in capsys.readouterr().out
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folder left


def test_cli_bad_file_exit_2_nothing_written(tmp_path, capsys):
    bad = write(tmp_path / "sieves.csv", _table(["A,1180,1", "A,0,-2"]))
    out = tmp_path / "out"
    assert cli_main(["cuttings", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}, line 3, column 'retained_g'" in err and "Nothing was written" in err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sieves.csv"]
    # an existing output folder keeps its files untouched
    out.mkdir()
    (out / "cuttings.csv").write_text("old\n")
    good = write(tmp_path / "good.csv", sieve_text(GOOD))
    samples = write(tmp_path / "samples.csv", "sample_id,wob_n\nA,50000\n")
    assert cli_main(["cuttings", str(good), "--samples", str(samples), "--out", str(out)]) == 2
    assert [p.name for p in out.iterdir()] == ["cuttings.csv"] and (out / "cuttings.csv").read_text() == "old\n"


def test_cli_quiet_no_samples_warning_is_one_line(tmp_path, capsys):
    # --quiet, no samples file: CI and d' only; a sample with no point for the line warns in one line.
    samples = {**GOOD, "flat": [(1180, 0.0), (850, 0.0), (0, 1.0)]}
    sieves = write(tmp_path / "sieves.csv", sieve_text(samples))
    assert cli_main(["cuttings", str(sieves), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    captured = capsys.readouterr()
    assert captured.out.splitlines() == [f"wrote {tmp_path / 'o'}/" + ", ".join(OUTPUTS)]  # --quiet: one line
    lines = captured.err.strip().splitlines()
    assert lines and all(line.startswith("drilljax cuttings: warning: ") for line in lines)
    assert any("'flat'" in line for line in lines)  # and the two sieve sets differ
    table = pd.read_csv(tmp_path / "o" / "cuttings.csv")
    assert "rop_n_m_h" not in table and table.rr_dprime_um.isna().tolist() == [False, False, True]


def test_output_folder_busy_or_a_file_exit_2(tmp_path, capsys):
    # One writer per output folder (drilljax.outputs.output_set's lock): a second is refused, exit 2,
    # nothing written; an --out that is a file is refused by name.
    import os

    sieves = write(tmp_path / "sieves.csv", sieve_text(GOOD))
    out = tmp_path / "out"
    out.mkdir()
    (out / ".drilljax.lock").write_text(str(os.getpid()))  # a live writer holds it
    assert cli_main(["cuttings", str(sieves), "--out", str(out), "--quiet"]) == 2
    assert "another drilljax process" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == [".drilljax.lock"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "sieves.csv"]
    assert cli_main(["cuttings", str(sieves), "--out", str(sieves), "--quiet"]) == 2
    assert "is not a folder" in capsys.readouterr().err
