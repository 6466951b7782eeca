"""Wrist calibration fit, quality, tare, YAML file (drivers/calibration.py) and load sets (drivers/loadsets.py)."""
from __future__ import annotations

import re

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from hybrid_hil.drivers.calibration import (_HEADER, AXES, DEFAULT_FULL_SCALE, AxisErrors, Calibration,
                                 CalibrationError, FitReport, check_load_set, check_quality, dumps, evaluate, fit, load,
                                 loads, nominal_calibration, save, tare, to_dict)
from hybrid_hil.drivers.loadsets import default_load_set, load_load_set, weight_wrench
from hybrid_hil.drivers.wrist_design import SPARSITY, nominal_sensitivity
from hybrid_hil.sim_node.wrist import WristParams, WristSensor

FS = np.array(DEFAULT_FULL_SCALE)
DATE = "2024-05-06T07:08:09+00:00"
SLOW = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def sample_set(sensor: WristSensor, wrenches: np.ndarray, n: int) -> np.ndarray:
    return np.stack([sensor.samples(w, n) for w in wrenches])


@pytest.fixture(scope="module")
def sim_fit():
    """Default simulated wrist, 48 fit loads + 16 validation loads, 30 samples each."""
    s = WristSensor(WristParams())
    ls = default_load_set(n_fit=48, n_validation=16, seed=5)
    cal = fit(sample_set(s, ls.fit, 30), ls.fit, validation_samples=sample_set(s, ls.validation, 30),
              validation_wrenches=ls.validation, sensor_id="sim", date=DATE)
    return s, ls, cal


def named_axes(msg: str) -> set[str]:
    return set(re.findall(r"\b(Fx|Fy|Fz|Mx|My|Mz)\b", msg))


# ------------------------------------------------------------------ accuracy on the simulated wrist
def test_default_sim_wrist_calibrates_within_half_percent(sim_fit):
    s, ls, cal = sim_fit
    r = cal.report
    assert r.n_loads == 48 and r.n_samples == 30
    assert max(r.validation.max_pct) < 0.5, r.validation.max_pct
    assert max(r.fit.max_pct) < 0.5
    ct = s.true_calibration()
    assert np.linalg.norm(cal.C - ct) / np.linalg.norm(ct) < 0.01
    # b absorbs the constant hand weight: it is the no-load reading
    assert np.max(np.abs(cal.b - s.true_no_load_counts())) < 0.5
    assert r.condition_number < 10 and r.outliers == () and r.dead_gauges == ()
    assert np.all(np.abs(np.array(r.sample_std_counts) - 1.5) < 0.2)
    assert check_quality(r) == []
    # fresh held-out loads, through both apply paths
    w = np.array([30.0, -45.0, 10.0, 2.0, -3.0, 1.0])
    est = cal.apply(s.samples(w, 30)).mean(axis=0)
    assert np.all(np.abs(est - w) / FS < 0.005)


def test_nominal_calibration_is_the_design():
    cal = nominal_calibration()
    np.testing.assert_allclose(cal.C, np.linalg.pinv(nominal_sensitivity()), rtol=1e-12)
    assert np.array_equal(cal.b, np.full(8, 2048.0))
    assert np.array_equal(np.abs(cal.C) > 1e-9 * np.abs(cal.C).max(), SPARSITY)
    assert check_quality(cal.report) == list(AXES)      # never fitted: fails the quality bar
    # usable before calibrating: a planar force reads within the wrist's few-% gain errors + bias
    s = WristSensor(WristParams(noise_rms=0.0, bias_range=0.0, hand_weight=False))
    fx, fy = cal.apply_planar(s.counts_from_planar(40.0, -20.0))
    assert abs(fx - 40.0) < 3.0 and abs(fy + 20.0) < 3.0


# ------------------------------------------------------------------ property tests: recovery
def _random_truth(seed: int):
    rng = np.random.default_rng(seed)
    s0 = nominal_sensitivity()
    s = s0 * (1 + 0.2 * rng.normal(size=s0.shape)) + 0.1 * rng.normal(size=s0.shape) * np.abs(s0).max(axis=0)
    b = 2048 + rng.uniform(-200, 200, 8)
    return rng, s, b


@SLOW
@given(seed=st.integers(0, 2 ** 32 - 1), k=st.integers(12, 40), n=st.integers(1, 20),
       sigma=st.one_of(st.just(0.0), st.floats(0.01, 5.0)))
def test_fit_recovers_random_truth_within_noise_bounds(seed, k, n, sigma):
    rng, s, b = _random_truth(seed)
    ls = default_load_set(n_fit=k, n_validation=10, seed=seed)

    def counts(w):
        return b + (w @ s.T)[:, None, :] + sigma * rng.normal(size=(len(w), n, 8))

    cal = fit(counts(ls.fit), ls.fit, validation_samples=counts(ls.validation),
              validation_wrenches=ls.validation, date=DATE, counts_range=None)
    sn = s * FS
    cn = np.linalg.pinv(sn)
    a = np.hstack([ls.fit / FS, np.ones((k, 1))])
    ainv = np.linalg.inv(a.T @ a)
    # C: first-order error bound  ||Cn||^2 ||dSn||_F / ||Cn||_F,  E||dSn||_F^2 = 8 sigma^2/n tr(ainv)
    rel = np.linalg.norm(cal.C / FS[:, None] - cn) / np.linalg.norm(cn)
    bound = np.linalg.norm(cn, 2) ** 2 * np.sqrt(8 * sigma ** 2 / n * np.trace(ainv[:6, :6])) / np.linalg.norm(cn)
    assert rel <= 2 * bound + 1e-9
    # held-out loads: error std of axis j at load v is sigma/sqrt(n) sqrt(1 + h_v) ||Cn_j||
    vw = ls.validation
    av = np.hstack([vw / FS, np.ones((len(vw), 1))])
    h = np.einsum("ij,jk,ik->i", av, ainv, av)
    sd = sigma / np.sqrt(n) * np.sqrt(1 + h)[:, None] * np.linalg.norm(cn, axis=1)[None, :]
    err, _ = evaluate(cal, counts(vw), vw, counts_range=None)
    e = (cal.apply(counts(vw).mean(axis=1)) - vw) / FS
    assert np.all(np.abs(e) <= 6 * sd + 1e-9)
    assert np.all(np.array(err.max) / FS <= 6 * sd.max(axis=0) + 1e-9)


@SLOW
@given(seed=st.integers(0, 2 ** 31), crosstalk=st.floats(0, 0.05), gain=st.floats(0, 0.05),
       bias=st.floats(0, 100), noise=st.floats(0, 4), n=st.integers(2, 12))
def test_fit_recovers_simulated_wrist(seed, crosstalk, gain, bias, noise, n):
    s = WristSensor(WristParams(seed=seed, crosstalk=crosstalk, gain_error=gain, bias_range=bias,
                                noise_rms=noise))
    k = 24
    ls = default_load_set(n_fit=k, n_validation=0, seed=seed)
    cal = fit(sample_set(s, ls.fit, n), ls.fit, date=DATE)
    sn = s.true_sensitivity() * FS
    cn = np.linalg.pinv(sn)
    a = np.hstack([ls.fit / FS, np.ones((k, 1))])
    ainv = np.linalg.inv(a.T @ a)
    # per fitted coefficient (rows of [S diag(FS); b]): 6 sigma of the averaged noise plus the
    # worst case of the rounding (<= 0.5 count per reading, not averaged away without noise)
    coef = 6 * noise / np.sqrt(n) * np.sqrt(np.diag(ainv)) + 0.5 * np.abs(np.linalg.pinv(a)).sum(axis=1)
    assert np.all(np.abs(cal.b - s.true_no_load_counts()) <= coef[6])
    d_sn = np.sqrt(8 * np.sum(coef[:6] ** 2))          # bound on ||dSn||_F
    rel = np.linalg.norm(cal.C / FS[:, None] - cn) / np.linalg.norm(cn)
    assert rel <= 1.5 * np.linalg.norm(cn, 2) ** 2 * d_sn / np.linalg.norm(cn)


# ------------------------------------------------------------------ property tests: refusals
def _synthetic_counts(w: np.ndarray) -> np.ndarray:
    return 2048.0 + w @ nominal_sensitivity().T


@SLOW
@given(axes=st.sets(st.integers(0, 5), min_size=1, max_size=3), const=st.booleans(),
       seed=st.integers(0, 10 ** 6))
def test_unexcited_axes_are_refused_by_name(axes, const, seed):
    w = default_load_set(n_fit=30, n_validation=0, seed=seed).fit.copy()
    rng = np.random.default_rng(seed)
    for j in axes:
        w[:, j] = rng.uniform(-0.5, 0.5) * FS[j] if const else 0.0   # constant = indistinguishable from bias
    with pytest.raises(CalibrationError) as ei:
        fit(_synthetic_counts(w), w, date=DATE)
    msg = str(ei.value)
    assert "\n" not in msg and "does not excite" in msg
    assert named_axes(msg) == {AXES[j] for j in axes}


@SLOW
@given(pair=st.lists(st.integers(0, 5), min_size=2, max_size=2, unique=True),
       ratio=st.floats(0.1, 3.0) | st.floats(-3.0, -0.1), seed=st.integers(0, 10 ** 6))
def test_collinear_loads_are_refused_by_name(pair, ratio, seed):
    i, j = pair
    w = default_load_set(n_fit=30, n_validation=0, seed=seed).fit.copy()
    w[:, j] = ratio * w[:, i] * FS[j] / FS[i]
    with pytest.raises(CalibrationError, match="independently") as ei:
        fit(_synthetic_counts(w), w, date=DATE)
    assert named_axes(str(ei.value)) == {AXES[i], AXES[j]}


@given(k=st.integers(0, 11))
def test_fewer_than_12_loads_refused(k):
    w = default_load_set(n_fit=12, n_validation=0).fit[:k]
    with pytest.raises(CalibrationError, match=f"^load set has {k} loads; at least 12"):
        fit(_synthetic_counts(w), w, date=DATE)


def test_weakly_excited_axis_refused_and_good_set_accepted():
    w = default_load_set(n_fit=24, n_validation=0).fit.copy()
    assert check_load_set(w) < 10
    w[:, 5] *= 0.005                                   # Mz only to 0.3 % of full scale
    with pytest.raises(CalibrationError, match="does not excite Mz enough"):
        check_load_set(w)


def test_dead_gauges_that_lose_an_axis_are_refused():
    w = default_load_set(n_fit=24, n_validation=0).fit
    g = _synthetic_counts(w)
    g[:, [2, 6]] = 2000.0                               # both Fx gauges (3, 7) stuck
    with pytest.raises(CalibrationError, match="^gauges do not resolve Fx"):
        fit(g, w, date=DATE)


def test_saturated_samples_refused():
    s = WristSensor(WristParams())
    w = default_load_set(n_fit=24, n_validation=0).fit.copy()
    w[3] = [0, 0, 0, 0, 30.0, 0]                        # My 3x full scale: rails gauges 2, 6
    with pytest.raises(CalibrationError, match="^samples: load 3 saturates gauge"):
        fit(sample_set(s, w, 3), w, date=DATE)


# ------------------------------------------------------------------ quality report
def test_outlier_load_is_flagged(sim_fit):
    s, ls, _ = sim_fit
    g = sample_set(s, ls.fit[:24], 10).astype(float)
    clean = fit(g, ls.fit[:24], date=DATE)
    assert clean.report.outliers == ()
    g[7, :, 3] += 40.0                                  # a slipped weight / bumped rig on load 7
    bad = fit(g, ls.fit[:24], date=DATE)
    assert bad.report.outliers == (7,)


def test_check_quality_refuses_a_drifted_wrist(sim_fit):
    s, ls, cal = sim_fit
    assert check_quality(cal.report, 1.0) == []
    # validation taken after the gauges' gains drifted 4 %: the Fz, Mx, My gauges (even indices)
    drift = np.ones(8)
    drift[1::2] = 1.04
    vg = 2048 + (sample_set(s, ls.validation, 10) - 2048) * drift
    c2 = fit(sample_set(s, ls.fit[:24], 10), ls.fit[:24], validation_samples=vg,
             validation_wrenches=ls.validation, date=DATE)
    failing = check_quality(c2.report, 1.0)
    assert {"Fz", "Mx", "My"} <= set(failing) and not {"Fx", "Fy"} & set(failing)
    assert check_quality(c2.report, 50.0) == []


def test_stuck_gauge_reported_dead():
    s = WristSensor(WristParams())
    s.stuck(0, 2100)                                    # gauge 1: Fy, Mz still resolved by 3, 5, 7
    ls = default_load_set(n_fit=24, n_validation=8)
    cal = fit(sample_set(s, ls.fit, 8), ls.fit, validation_samples=sample_set(s, ls.validation, 8),
              validation_wrenches=ls.validation, date=DATE)
    assert cal.report.dead_gauges == (0,)
    assert "gauge 0 (no response)" in check_quality(cal.report)


def test_evaluate_matches_report(sim_fit):
    s, ls, cal = sim_fit
    rng_s = WristSensor(WristParams())
    err, outl = evaluate(cal, sample_set(rng_s, ls.validation, 30), ls.validation)
    assert max(err.max_pct) < 0.5 and outl == ()
    np.testing.assert_allclose(err.rms_pct, 100 * np.array(err.rms) / FS)


# ------------------------------------------------------------------ tare
def test_tare_removes_bias_and_hand_weight():
    s = WristSensor(WristParams())
    cal = nominal_calibration()
    before = cal.apply(s.samples(np.zeros(6), 50)).mean(axis=0)
    assert np.max(np.abs(before) / FS) > 0.02            # bias errors + hand weight, untared
    t = tare(cal, s.samples(np.zeros(6), 200), date=DATE)
    after = t.apply(s.samples(np.zeros(6), 200)).mean(axis=0)
    assert np.all(np.abs(after) / FS < 0.002)
    assert np.array_equal(t.C, cal.C) and t.date == DATE


def test_tare_with_known_wrench_and_drift(sim_fit):
    s, _, cal = sim_fit
    w0 = np.array([5.0, -3.0, 0.0, 0.0, 0.0, 0.2])
    drift = np.array([30, -20, 10, 0, 5, -40, 25, 15])   # bias drift since calibration, counts
    g0 = s.samples(w0, 100) + drift
    assert np.max(np.abs(cal.apply(g0).mean(0) - w0) / FS) > 0.02
    t = tare(cal, g0, known_wrench=w0, date=DATE)
    np.testing.assert_allclose(t.apply(g0.mean(0)), w0, atol=1e-9)
    w = np.array([40.0, 20.0, -10.0, 1.0, 1.0, -2.0])
    est = t.apply(s.samples(w, 30) + drift).mean(0)
    assert np.all(np.abs(est - w) / FS < 0.005)
    with pytest.raises(CalibrationError, match="^known_wrench"):
        tare(cal, g0, known_wrench=[1.0, 2.0])


# ------------------------------------------------------------------ apply paths
@settings(max_examples=50, deadline=None)
@given(st.lists(st.integers(0, 4095), min_size=8, max_size=8))
def test_apply_planar_matches_apply(counts):
    cal = nominal_calibration()
    full = cal.apply(counts)
    fx, fy = cal.apply_planar(*counts)
    assert isinstance(fx, float) and isinstance(fy, float)
    assert fx == pytest.approx(full[0], abs=1e-9) and fy == pytest.approx(full[1], abs=1e-9)
    assert cal.apply_planar(tuple(counts)) == (fx, fy)


def test_apply_rejects_wrong_sizes():
    cal = nominal_calibration()
    with pytest.raises(CalibrationError, match="^apply_planar"):
        cal.apply_planar(1, 2, 3)
    with pytest.raises(CalibrationError, match="^apply"):
        cal.apply(np.zeros(7))
    assert cal.apply(np.full((5, 8), 2048)).shape == (5, 6)


# ------------------------------------------------------------------ YAML round trip
finite = st.floats(allow_nan=False, allow_infinity=False)
moderate = st.floats(min_value=-1e150, max_value=1e150)     # C b must not overflow; subnormals, -0.0 kept
positive = st.floats(min_value=1e-300, max_value=1e300)


def _bits(x) -> bytes:
    return np.asarray(x, dtype=np.float64).tobytes()


def _drawn_calibration(m, b, fs, sid, stats, loads6) -> Calibration:
    """A calibration (and its fit report) from hypothesis-drawn values: any matrix, any statistics."""
    ae = AxisErrors(*(tuple(stats[6 * i:6 * i + 6]) for i in range(4)))
    rep = FitReport(condition_number=stats[0], sensitivity_condition=stats[1], n_loads=13, n_samples=2,
                    fit=ae, validation=None if stats[2] > 0 else ae, outliers=(1, 2),
                    validation_outliers=(), gauge_rms_counts=tuple(stats[:8]),
                    sample_std_counts=tuple(stats[8:16]), dead_gauges=(4,))
    return Calibration(matrix=tuple(map(tuple, m)), bias=tuple(b), full_scale=tuple(fs), sensor_id=sid,
                       date=DATE, report=rep, fit_loads=tuple(map(tuple, loads6)), validation_loads=())


@settings(max_examples=60, deadline=None)
@given(m=st.lists(st.lists(moderate, min_size=8, max_size=8), min_size=6, max_size=6),
       b=st.lists(moderate, min_size=8, max_size=8), fs=st.lists(positive, min_size=6, max_size=6),
       sid=st.text(min_size=1, max_size=20), stats=st.lists(finite, min_size=24, max_size=24),
       loads6=st.lists(st.lists(finite, min_size=6, max_size=6), max_size=4))
def test_yaml_round_trip_is_bit_exact(tmp_path_factory, m, b, fs, sid, stats, loads6):
    cal = _drawn_calibration(m, b, fs, sid, stats, loads6)
    path = tmp_path_factory.mktemp("cal") / "calibration.yaml"
    save(cal, path)
    back = load(path, check=False)     # the file format, for any matrix; check_design is tested below
    assert back == cal
    assert _bits(back.matrix) == _bits(cal.matrix) and _bits(back.bias) == _bits(cal.bias)   # -0.0 too
    assert _bits(back.report.fit.rms) == _bits(cal.report.fit.rms)
    assert dumps(back) == dumps(cal)


@pytest.mark.skipif(not hasattr(yaml, "CSafeDumper"), reason="PyYAML without libyaml: dumps uses SafeDumper")
@settings(max_examples=60, deadline=None)
@given(m=st.lists(st.lists(moderate, min_size=8, max_size=8), min_size=6, max_size=6),
       b=st.lists(moderate, min_size=8, max_size=8), fs=st.lists(positive, min_size=6, max_size=6),
       sid=st.text(min_size=1, max_size=40), stats=st.lists(finite, min_size=24, max_size=24),
       loads6=st.lists(st.lists(finite, min_size=6, max_size=6), max_size=4))
def test_dumps_writes_what_the_pure_python_emitter_writes(m, b, fs, sid, stats, loads6):
    """dumps emits with libyaml (speed): the file is the one the pure-Python SafeDumper wrote before."""
    cal = _drawn_calibration(m, b, fs, sid, stats, loads6)
    python = _HEADER + yaml.safe_dump(to_dict(cal), sort_keys=False, default_flow_style=None, width=1000)
    assert dumps(cal) == python


def test_fitted_calibration_round_trips(sim_fit, tmp_path):
    _, ls, cal = sim_fit
    p = tmp_path / "calibration.yaml"
    save(cal, p)
    back = load(p)
    assert back == cal and _bits(back.C) == _bits(cal.C)
    assert np.array_equal(np.array(back.fit_loads), ls.fit)
    assert back.report.validation == cal.report.validation
    text = p.read_text()
    for key in ("matrix:", "bias:", "units:", "full_scale:", "sensor_id:", "date:", "fit:", "load_set:"):
        assert key in text


# ------------------------------------------------------------------ bad files
def _good_dict() -> dict:
    return yaml.safe_load(dumps(nominal_calibration()))


def _mutations():
    def shape(d):
        d["matrix"][2] = d["matrix"][2][:7]
    def shape_all(d):
        d["matrix"] = [r[:7] for r in d["matrix"]]
    def rows(d):
        d["matrix"] = d["matrix"][:5]
    def bias_len(d):
        d["bias"] = d["bias"][:7]
    def nan(d):
        d["matrix"][1][3] = float("nan")
    def inf(d):
        d["bias"][0] = float("inf")
    def missing(d):
        del d["bias"]
    def unknown(d):
        d["colour"] = "red"
    def units(d):
        d["units"]["force"] = "lbf"
    def text_num(d):
        d["full_scale"][0] = "100"
    def bad_date(d):
        d["date"] = "yesterday"
    def fit_unknown(d):
        cal = fit(_synthetic_counts(default_load_set().fit), default_load_set().fit, date=DATE)
        d.update(yaml.safe_load(dumps(cal)))
        d["fit"]["extra"] = 1
    def fit_missing(d):
        cal = fit(_synthetic_counts(default_load_set().fit), default_load_set().fit, date=DATE)
        d.update(yaml.safe_load(dumps(cal)))
        del d["fit"]["fit_errors"]["rms"]
    def load_shape(d):
        d["load_set"]["fit"] = [[1.0, 2.0]]
    return [
        (shape, "matrix: expected 6x8, got 6 rows of unequal length"),
        (shape_all, "matrix: expected 6x8, got 6x7"),
        (rows, "matrix: expected 6x8, got 5x8"),
        (bias_len, "bias: expected 8 numbers, got a list of 7"),
        (nan, r"matrix\[1\]\[3\]: not finite"),
        (inf, r"bias\[0\]: not finite"),
        (missing, "bias: missing"),
        (unknown, "colour: unknown key"),
        (units, "units: expected"),
        (text_num, r"full_scale\[0\]: expected a number"),
        (bad_date, "date: not an ISO 8601 date"),
        (fit_unknown, r"fit\.extra: unknown key"),
        (fit_missing, r"fit\.fit_errors\.rms: missing"),
        (load_shape, r"load_set\.fit: expected K x 6, got 1x2"),
    ]


@pytest.mark.parametrize("mutate,expect", _mutations(), ids=lambda x: getattr(x, "__name__", ""))
def test_bad_file_gives_one_line_error_naming_the_key(tmp_path, mutate, expect):
    d = _good_dict()
    mutate(d)
    p = tmp_path / "calibration.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    with pytest.raises(CalibrationError) as ei:
        load(p)
    msg = str(ei.value)
    assert "\n" not in msg
    assert re.match(re.escape(str(p)) + ": " + expect, msg), msg


def test_unreadable_and_invalid_yaml(tmp_path):
    with pytest.raises(CalibrationError, match="cannot read"):
        load(tmp_path / "nope.yaml")
    p = tmp_path / "c.yaml"
    p.write_text("matrix: [1, 2\nbias: ]\n")
    with pytest.raises(CalibrationError, match="invalid YAML") as ei:
        load(p)
    assert "\n" not in str(ei.value)
    with pytest.raises(CalibrationError, match="expected a mapping"):
        loads("- 1\n- 2\n")


def test_hand_written_file_with_ints_and_unquoted_date_loads():
    d = to_dict(nominal_calibration())
    d["bias"] = [2048] * 8
    text = yaml.safe_dump(d, sort_keys=False).replace("'1970-01-01'", "1970-01-01")
    cal = loads(text)
    assert cal.bias == (2048.0,) * 8 and cal.date == "1970-01-01"


# ------------------------------------------------------------------ load sets
def test_default_load_set_shape_range_and_excitation():
    ls = default_load_set(n_fit=36, n_validation=10, seed=2)
    assert ls.fit.shape == (36, 6) and ls.validation.shape == (10, 6)
    assert np.all(np.abs(ls.fit) <= 0.6 * FS + 1e-12) and np.all(np.abs(ls.validation) <= 0.6 * FS)
    assert check_load_set(ls.fit) < 10
    assert check_load_set(default_load_set(n_fit=12).fit) < 10          # +/- 60 % singles only
    assert np.array_equal(default_load_set(seed=2).fit, default_load_set(seed=2).fit)
    assert not np.array_equal(default_load_set(seed=2).validation, default_load_set(seed=3).validation)
    with pytest.raises(ValueError, match="^n_fit"):
        default_load_set(n_fit=11)


def test_weight_wrench_sign_convention():
    # 2 kg hanging along -z with its CoM 0.1 m out along +x: the wrist holds it up (+Fz) and
    # resists its tipping moment
    w = weight_wrench(2.0, [0, 0, -1], [0.1, 0.0, 0.0], gravity=10.0)
    np.testing.assert_allclose(w, [0, 0, 20.0, 0, -2.0, 0], atol=1e-12)


def _rig_yaml() -> str:
    loads_ = []
    for d in ([1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]):
        for arm in ([0.0, 0.0, 0.08], [0.08, 0.05, 0.02]):
            loads_.append({"mass": 4.0, "gravity_dir": d, "lever_arm": arm})
            loads_.append({"mass": 1.5, "gravity_dir": d, "lever_arm": [-a for a in arm]})
    return yaml.safe_dump({"gravity": 9.81, "loads": loads_,
                           "validation": [{"wrench": [1, 2, 3, 0.1, 0.2, 0.3], "name": "direct"}]})


def test_rig_load_set_file(tmp_path):
    p = tmp_path / "loads.yaml"
    p.write_text(_rig_yaml())
    ls = load_load_set(p)
    assert ls.fit.shape == (24, 6) and ls.validation.shape == (1, 6)
    np.testing.assert_allclose(ls.fit[0], weight_wrench(4.0, [1, 0, 0], [0, 0, 0.08], 9.81))
    np.testing.assert_allclose(ls.validation[0], [1, 2, 3, 0.1, 0.2, 0.3])
    assert check_load_set(ls.fit) < 100                 # dead weights at 6 orientations excite all axes
    # the simulated wrist calibrates from it
    s = WristSensor(WristParams())
    cal = fit(sample_set(s, ls.fit, 20), ls.fit, date=DATE)
    assert np.linalg.norm(cal.C - s.true_calibration()) / np.linalg.norm(s.true_calibration()) < 0.02


@pytest.mark.parametrize("text,expect", [
    ("loads: [{mass: 1.0, gravity_dir: [0, 0, -1]}]", r"loads\[0\]\.lever_arm: missing"),
    ("loads: [{mass: -1.0, gravity_dir: [0, 0, -1], lever_arm: [0, 0, 0]}]", r"loads\[0\]\.mass: must be > 0"),
    ("loads: [{mass: 1.0, gravity_dir: [0, 0], lever_arm: [0, 0, 0]}]", r"loads\[0\]\.gravity_dir: expected a list of 3"),
    ("loads: [{mass: 1.0, gravity_dir: [0, 0, 0], lever_arm: [0, 0, 0]}]", r"loads\[0\]\.gravity_dir: must not be zero"),
    ("loads: [{wrench: [0, 0, 0, 0, 0, .nan]}]", r"loads\[0\]\.wrench\[5\]: expected a finite number"),
    ("loads: [{wrench: [0, 0, 0, 0, 0, 1], colour: red}]", r"loads\[0\]\.colour: unknown key"),
    ("loads: [{wrench: [0, 0, 0, 0, 0, 1], mass: 1}]", r"loads\[0\]: give either"),
    ("validation: []", "loads: missing"),
    ("loads: []\n", "loads: expected a non-empty list"),
    ("loads: [{wrench: [0, 0, 0, 0, 0, 1]}]\nextra: 1", "extra: unknown key"),
])
def test_bad_load_set_file(tmp_path, text, expect):
    p = tmp_path / "loads.yaml"
    p.write_text(text)
    with pytest.raises(CalibrationError) as ei:
        load_load_set(p)
    msg = str(ei.value)
    assert "\n" not in msg and re.match(re.escape(str(p)) + ": " + expect, msg), msg


def test_the_simulated_wrist_is_built_on_the_shared_design():
    """One source for the wrist's design (drivers/wrist_design.py): the simulator's defaults are its numbers."""
    from hybrid_hil.drivers.wrist_design import DESIGN
    p = WristParams()
    for name in ("adc_bits", "full_scale", "range_use", "hub_radius", "bias_range", "hand_com"):
        assert getattr(p, name) == getattr(DESIGN, name), name
    assert nominal_calibration() == nominal_calibration(p)
    np.testing.assert_array_equal(nominal_sensitivity(DESIGN), nominal_sensitivity(p))
