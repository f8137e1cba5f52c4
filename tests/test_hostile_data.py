"""Hostile input (issue 36): loaders, regression, cuttings and simulate's parameters refuse, naming what is wrong.

Each case was a silent wrong answer or a refusal that named no file, line, column or field.
"""

from __future__ import annotations

import json
import math
import tempfile
import warnings
from pathlib import Path

import jax
import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import drilljax
from drilljax import cli
from identification import regress, run_regression
from identification.cuttings import analyse, load_samples, load_sieves
from identification.data import DataError, DataWarning, load_drilloff_series, load_drilloff_summary, load_drop_tests
from identification.regression import STRENGTH_MAX_PA

TWO_PI = 2 * math.pi
FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
MANIFEST = "test_id,file,applied_weight_n,omega_rad_s,bhp_psi,flow_gpm,tool\n"
A, L = 0.0375, 0.01  # bit radius and wearflat length [m]


# --------------------------------------------------------------------------- helpers


def record(*, n=400, dt=1e-3, omega=25.0, depth_mm=0.5, wob=1500.0, seed=0, torque=("tob_nm",)) -> dict:
    """A steady record cutting ``depth_mm`` per revolution (columns name -> array)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    rop = depth_mm * 1e-3 * omega / TWO_PI
    cols = {"time_s": t, "wob_n": wob + rng.normal(0, 5.0, n), "omega_rad_s": omega + rng.normal(0, 0.1, n),
            "bit_position_m": 0.3 + rop * t + rng.normal(0, 1e-7, n)}
    if "tob_nm" in torque:
        cols["tob_nm"] = 18.0 + rng.normal(0, 0.2, n)
    if "motor_current_a" in torque:
        cols["motor_current_a"] = 1.6 + rng.normal(0, 0.02, n)
    return cols


def write_record(path: Path, cols: dict) -> Path:
    names = list(cols)
    lines = [",".join(names)] + [",".join(repr(float(v)) for v in row) for row in zip(*cols.values(), strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_dataset(folder: Path, records: list) -> Path:
    rows = []
    for k, cols in enumerate(records):
        write_record(folder / f"t{k}.csv", cols)
        rows.append(f"T{k},t{k}.csv,{1400 + 300 * k},25,120,23.95,rigid\n")
    (folder / "m.csv").write_text(MANIFEST + "".join(rows))
    return folder / "m.csv"


def refusal(load, *args, **kwargs) -> DataError:
    with pytest.raises(DataError) as info:
        load(*args, **kwargs)
    return info.value


def in_ms(cols: dict) -> dict:
    return {**cols, "time_s": cols["time_s"] * 1e3}


# --------------------------------------------------------------------------- 1. time_s in ms, per record


@FAST
@given(st.integers(2, 4), st.data())
def test_one_record_in_ms_among_good_ones_is_refused_naming_its_file(n_tests, data):
    # One record's ms stamps cut regress's epsilon from 106 to 64.8 MPa; fit refused the mixed rates.
    bad = data.draw(st.integers(0, n_tests - 1))
    # 50 kHz in ms: 0.08 turn per sample (the mixed-rate rule); 1-10 kHz: 4-0.4 turns (the per-record rule)
    dt = data.draw(st.sampled_from([2e-5, 1e-4, 1e-3, 2e-3]))
    depths = [data.draw(st.floats(0.2, 3.0)) for _ in range(n_tests)]
    records = [record(dt=dt, depth_mm=d, seed=k, wob=1200 + 300 * k) for k, d in enumerate(depths)]
    records[bad] = in_ms(records[bad])
    with tempfile.TemporaryDirectory() as tmp:
        err = refusal(load_drilloff_series, write_dataset(Path(tmp), records))
    assert err.file.name == f"t{bad}.csv" and err.column == "time_s" and err.line == 3, str(err)
    assert "in ms" in str(err) and f"t{bad}.csv" in str(err)


@pytest.mark.parametrize("dt, depth_mm", [(1e-3, 0.5), (1e-3, 2.5), (1e-4, 2.5)])
def test_every_record_in_ms_is_refused_even_where_the_dataset_rule_misses(tmp_path, dt, depth_mm):
    # A rig cutting 2.5 mm per turn gives 2.5 um in ms: above the dataset-wide 1 um rule, which let
    # epsilon come out 8.8e10 Pa and E0 negative with no warning.
    records = [in_ms(record(dt=dt, depth_mm=depth_mm * (1 + 0.3 * k), seed=k)) for k in range(3)]
    err = refusal(load_drilloff_series, write_dataset(tmp_path, records))
    assert err.column == "time_s" and "in ms" in str(err) and err.file.name == "t0.csv"


@FAST
@given(st.lists(st.tuples(st.sampled_from([1e-4, 5e-4, 1e-3, 2e-3, 1e-2]), st.floats(0.05, 3.0)),
                min_size=1, max_size=3))
def test_records_in_seconds_at_any_rate_and_depth_are_accepted(specs):
    # Rates up to 100x apart (a 10 kHz and a 100 Hz DAQ) and slow cutting are not ms.
    records = [record(dt=dt, depth_mm=d, seed=k) for k, (dt, d) in enumerate(specs)]
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # steady-state notes on short records
        data = load_drilloff_series(write_dataset(Path(tmp), records))
    for test, (_, d) in zip(data, specs, strict=True):
        assert test.averages.depth_of_cut_m == pytest.approx(d * 1e-3, rel=0.05)


def test_regress_refuses_a_manifest_with_one_record_in_ms(tmp_path, capsys):
    records = [record(seed=k, depth_mm=0.3 + 0.2 * k, wob=1200 + 300 * k) for k in range(4)]
    records[2] = in_ms(records[2])
    manifest = write_dataset(tmp_path, records)
    code = cli.main(["regress", str(manifest), "--config", str(rig_toml(tmp_path)), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "t2.csv, line 3, column 'time_s'" in err and "in ms" in err
    assert not (tmp_path / "o").exists()


def rig_toml(folder: Path) -> Path:
    (folder / "rig.toml").write_text('preset = "lab-rigid"\n')
    return folder / "rig.toml"


# --------------------------------------------------------------------------- 2. two torque channels


def test_a_record_with_both_torque_channels_is_named_in_a_warning(tmp_path):
    records = [record(seed=k, torque=("tob_nm", "motor_current_a")) if k == 1 else record(seed=k) for k in range(2)]
    with pytest.warns(DataWarning) as caught:
        data = load_drilloff_series(write_dataset(tmp_path, records))
    notes = [str(w.message) for w in caught if issubclass(w.category, DataWarning)]
    assert len(notes) == 1, notes
    note = notes[0]
    assert "t1.csv" in note and "'T1'" in note and "'tob_nm'" in note and "'motor_current_a'" in note
    assert "eq. B.4" in note and "apart" in note
    assert data["T1"].averages.torque_source == "tob_nm"  # SPEC §5's order, now said


# --------------------------------------------------------------------------- 3. control characters in ids

hidden = st.characters(categories=["Cc", "Cf", "Zl", "Zp"], exclude_characters="\r\n\"',;\t")


@FAST
@given(hidden, st.integers(0, 2), st.sampled_from(["", "a", "T"]))
def test_control_characters_in_a_test_id_are_refused_naming_file_and_line(char, row, prefix):
    rows = [f"{prefix}{char}x" if k == row else f"t{k}" for k in range(3)]
    text = "test_id,wob_n,tob_nm,depth_of_cut_mm\n" + "".join(
        f"{tid},{1200 + 300 * k},{14 + 3 * k},{0.35 + 0.14 * k}\n" for k, tid in enumerate(rows))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.csv"
        path.write_text(text, encoding="utf-8")
        err = refusal(load_drilloff_summary, path)
    assert err.line == row + 2 and err.column == "test_id" and f"U+{ord(char):04X}" in str(err), str(err)


def test_a_nul_in_an_id_never_reaches_regression_json(tmp_path, capsys):
    path = tmp_path / "s.csv"
    path.write_text("test_id,wob_n,tob_nm,depth_of_cut_mm\na\x00b,1200,14,0.35\nb,1500,17.5,0.49\nc,1800,20.1,0.62\n")
    code = cli.main(["regress", str(path), "--config", str(rig_toml(tmp_path)), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "s.csv, line 2, column 'test_id'" in err and "U+0000" in err
    assert not (tmp_path / "o").exists()


def test_control_characters_are_refused_in_drop_and_sieve_ids(tmp_path):
    (tmp_path / "d.csv").write_text("time_s,position_m\n0,0\n0.001,0\n")
    (tmp_path / "drops.csv").write_text("test_id,file,kind\nD\x1b1,d.csv,head\n")
    err = refusal(load_drop_tests, tmp_path / "drops.csv")
    assert err.line == 2 and err.column == "test_id" and "U+001B" in str(err)
    (tmp_path / "sieves.csv").write_text("sample_id,mesh_um,retained_g\nS\u200b1,1000,5\nS\u200b1,0,5\n")
    err = refusal(load_sieves, tmp_path / "sieves.csv")
    assert err.line == 2 and err.column == "sample_id" and "ZERO WIDTH SPACE" in str(err)


def test_printable_ids_in_any_script_are_kept(tmp_path):
    path = tmp_path / "s.csv"
    ids = ["Bohrung 1", "ensayo ñ", "試験", "T\u00a02"]  # a no-break space is printable text
    path.write_text("test_id,wob_n,tob_nm,depth_of_cut_mm\n" + "".join(
        f"{tid},{1200 + 300 * k},{14 + 3 * k},{0.35 + 0.14 * k}\n" for k, tid in enumerate(ids)), encoding="utf-8")
    assert list(load_drilloff_summary(path)["test_id"]) == ids


# --------------------------------------------------------------------------- 4. absurd and non-finite values

absurd = st.one_of(st.floats(1e15, 1.7e308, exclude_min=True), st.floats(-1.7e308, -1e15, exclude_max=True),
                   st.sampled_from(["1e308", "-1e308", "inf", "-inf", "nan", "1e400"]))


def summary_text(column: str, row: int, value) -> str:
    cells = {"wob_n": [1200, 1500, 1800], "tob_nm": [14, 17.5, 20.1], "depth_of_cut_mm": [0.35, 0.49, 0.62]}
    cells[column][row] = value
    return "test_id,wob_n,tob_nm,depth_of_cut_mm\n" + "".join(
        f"t{k},{cells['wob_n'][k]!r},{cells['tob_nm'][k]!r},{cells['depth_of_cut_mm'][k]!r}\n".replace("'", "")
        for k in range(3))


@FAST
@given(st.sampled_from(["wob_n", "tob_nm", "depth_of_cut_mm"]), st.integers(0, 2), absurd)
def test_absurd_or_nonfinite_summary_cells_are_refused_naming_line_and_column(column, row, value):
    # 1e308 WOB gave "WOB does not grow with the depth of cut (slope -inf)", naming no file or line.
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.csv"
        path.write_text(summary_text(column, row, value))
        err = refusal(load_drilloff_summary, path)
    assert err.line == row + 2 and err.column == column and str(path) in str(err), str(err)


@pytest.mark.parametrize("column, value, fragment", [("wob_n", 2e7, "weight on bit"), ("tob_nm", -5e6, "torque"),
                                                     ("wob_n", 1e300, "beyond any value")])
def test_loads_beyond_any_rig_are_refused(tmp_path, column, value, fragment):
    path = tmp_path / "s.csv"
    path.write_text(summary_text(column, 1, value))
    err = refusal(load_drilloff_summary, path)
    assert err.line == 3 and err.column == column and fragment in str(err)


def test_an_absurd_sample_in_a_series_is_refused_naming_its_line(tmp_path):
    cols = record()
    cols["wob_n"][57] = 1e308
    err = refusal(load_drilloff_series, write_dataset(tmp_path, [cols]))
    assert err.file.name == "t0.csv" and err.line == 59 and err.column == "wob_n"


# --------------------------------------------------------------------------- 5. unphysical regressions


def law_frame(d, eps=1.0e8, zeta=0.85, sigma=1.2e7, gamma_mu=2.0):
    return pd.DataFrame({"test_id": [f"t{k}" for k in range(len(d))], "depth_of_cut_m": d,
                         "wob_n": zeta * eps * A * d + A * L * sigma,
                         "tob_nm": eps * A**2 / 2 * d + A**2 * gamma_mu * L * sigma / 2})


def test_a_clean_regression_with_beta_above_one_is_not_flagged():
    # Table 5.1's rock has beta = gamma_mu zeta > 1, so E0 = (1 - beta) eps < 0: not a fault of the data.
    result = regress(law_frame(np.linspace(0.2e-3, 1e-3, 6)), A, L)
    assert result.value("E0_pa") < 0 and result.unphysical == () and result.warnings == ()
    assert result.to_json_dict()["unphysical"] == []


def test_an_unphysical_regression_is_flagged_in_its_json_and_its_message(tmp_path):
    # time_s in ms in a summary's rop: epsilon ~1e11 Pa, beyond any rock.
    result = regress(law_frame(np.linspace(0.2e-6, 1e-6, 6), eps=1e11), A, L)
    assert "epsilon_pa" in result.unphysical and result.value("epsilon_pa") > STRENGTH_MAX_PA
    assert any("unphysical" in w and "epsilon_pa" in w for w in result.warnings)
    signs = law_frame(np.linspace(0.2e-3, 1e-3, 5))
    signs["wob_n"] -= 6000.0  # b1 < 0: sigma < 0
    assert "sigma_pa" in regress(signs, A, L).unphysical
    path = tmp_path / "s.csv"  # depths in range (the loader refuses um under a _mm column): eps alone absurd
    frame = law_frame(np.linspace(0.2e-3, 1e-3, 6), eps=1e11)
    pd.DataFrame({"test_id": frame.test_id, "wob_n": frame.wob_n, "tob_nm": frame.tob_nm,
                  "depth_of_cut_mm": frame.depth_of_cut_m * 1e3}).to_csv(path, index=False)
    cfg = drilljax.load_config({"preset": "lab-rigid", "bit": {"radius_m": A, "wearflat_length_m": L}})
    run_regression(path, cfg, tmp_path / "o", figure=False)
    out = json.loads((tmp_path / "o" / "regression.json").read_text())
    assert "epsilon_pa" in out["unphysical"] and any("unphysical" in w for w in out["warnings"])


# --------------------------------------------------------------------------- 6. cuttings overflow

SIEVES = [(2360, 1.04), (1180, 10.15), (850, 10.9), (425, 28.79), (300, 12.58), (0, 12.25)]


def sieve_text(row: int, column: str, value) -> str:
    rows = [list(r) for r in SIEVES]
    rows[row][0 if column == "mesh_um" else 1] = value
    return "sample_id,mesh_um,retained_g\n" + "".join(f"S1,{m},{g}\n" for m, g in rows)


@FAST
@given(st.integers(0, len(SIEVES) - 1), st.sampled_from(["mesh_um", "retained_g"]),
       st.one_of(st.floats(1e6, 1.7e308, exclude_min=True), st.sampled_from(["1e308", "1.7e308", "inf", "nan"])))
def test_sieve_sizes_or_masses_near_overflow_are_refused_naming_line_and_column(row, column, value):
    # They gave inf, empty rows or d' = 5.8e124 um, with only numpy's overflow warnings.
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "sieves.csv"
        path.write_text(sieve_text(row, column, value))
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no numpy overflow warning on the way
            err = refusal(analyse, path)
    assert err.line == row + 2 and err.column == column and str(path) in str(err), str(err)


def test_samples_file_cells_near_overflow_are_refused(tmp_path):
    (tmp_path / "samples.csv").write_text("sample_id,depth_m,wob_n,rop_m_h,rpm\nS1,40,45000,9,1e308\n")
    err = refusal(load_samples, tmp_path / "samples.csv")
    assert err.line == 2 and err.column == "rpm"


# --------------------------------------------------------------------------- 7. simulate's parameters


@pytest.fixture(scope="module")
def field():
    return drilljax.load_config({"preset": "table4.1-sim2"}, overrides={"numerics.duration_s": 0.02})


@pytest.fixture(scope="module")
def rig():
    return drilljax.load_config({"preset": "lab-single-strong"}, overrides={"numerics.duration_s": 0.02})


@pytest.mark.parametrize("name, value, fragment", [
    ("mass_kg", math.inf, "not a finite number"),  # returned "steady"
    ("mass_kg", -25000.0, "must be > 0"),  # returned ROP -0.046 m/s
    ("inertia_kgm2", 0.0, "must be > 0"),
    ("torsional_stiffness_nm_rad", -1.0, "must be > 0"),
    ("epsilon_pa", math.nan, "not a finite number"),  # these four said "reduce numerics.dt_s"
    ("omega_rad_s", math.nan, "not a finite number"),
    ("wob_n", math.nan, "not a finite number"),
    ("omega_rad_s", 0.0, "must be >= 0.01"),
    ("omega_rad_s", 1e-300, "must be >= 0.01"),  # ran to d = -3e295 m, exit 0
    ("wob_n", None, "is None"),
    ("zeta", np.array([1.0, 1.1]), "has shape (2,)"),
    ("sigma_pa", "big", "not a real number"),
])
def test_impossible_field_string_parameters_are_refused_naming_the_field(field, name, value, fragment):
    with pytest.raises(ValueError) as info:
        drilljax.simulate(field.params._replace(**{name: value}), field.settings)
    message = str(info.value)
    assert f"params.{name} (" in message and fragment in message, message
    assert "dt_s" not in message


@pytest.mark.parametrize("name, value, fragment", [
    ("mass_top_kg", -1.0, "must be > 0"), ("mass_bottom_kg", math.inf, "finite"),
    ("tool_stiffness_n_m", 0.0, "must be > 0"), ("tool_damping_ns_m", -5.0, "must be >= 0"),
    ("rack_pinion_ns_m", -1.0, "must be >= 0"), ("seal_ns_m", math.nan, "finite"),
    ("parasitic_stiffness_nm_rad", 0.0, "must be > 0"), ("parasitic_damping_nms_rad", -1e-3, "must be >= 0"),
])
def test_impossible_lab_rig_parameters_are_refused_naming_the_field(rig, name, value, fragment):
    with pytest.raises(ValueError, match=rf"params\.{name} \(rig\.{name}, .*{fragment}"):
        drilljax.simulate(rig.params._replace(**{name: value}), rig.settings)


def test_traced_parameters_are_checked_by_throw_under_jit(field):
    p, s = field.params, field.settings

    def rop(mass, throw):
        return drilljax.simulate(p._replace(mass_kg=mass), s, throw=throw).summary.rop_m_s

    checked = jax.jit(lambda m: rop(m, True))
    with pytest.raises(Exception, match=r"params\.mass_kg \(string\.mass_kg.*= -25000 must be > 0"):
        checked(-25000.0).block_until_ready()
    assert float(checked(p.mass_kg)) == float(jax.jit(lambda m: rop(m, False))(p.mass_kg))  # no other change
    # A concrete bad field beside traced ones is refused while tracing, throw or not.
    with pytest.raises(ValueError, match=r"params\.wob_n .* is not a finite number"):
        jax.jit(lambda m: drilljax.simulate(p._replace(mass_kg=m, wob_n=math.nan), s).summary.rop_m_s)(p.mass_kg)


def test_a_control_character_in_a_file_name_is_refused_naming_the_manifest_line(tmp_path):
    # A NUL in a path raised "embedded null byte" from the file system, naming no line.
    write_record(tmp_path / "t0.csv", record())
    (tmp_path / "m.csv").write_text(MANIFEST + "T0,t0\x00.csv,1400,25,120,23.95,rigid\n")
    err = refusal(load_drilloff_series, tmp_path / "m.csv")
    assert err.file.name == "m.csv" and err.line == 2 and err.column == "file" and "U+0000" in str(err)


def test_a_dprime_far_outside_the_sieves_is_warned_of(tmp_path):
    path = tmp_path / "sieves.csv"
    path.write_text(sieve_text(0, "retained_g", 999999.0))  # nearly all on 2360 um: d' ~ km
    with pytest.warns(UserWarning, match=r"sample 'S1': d' = .* outside its sieves \(300-2360 µm\)"):
        result = analyse(path)
    assert result["S1"].rosin_rammler.dprime_um > 10 * 2360
