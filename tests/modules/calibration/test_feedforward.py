"""The feed-forward model: evaluation, derivatives vs finite differences, files, PLC export."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pneutrunk.modules.calibration.feedforward import (
    FeedForwardFileError,
    FeedForwardModel,
    Validity,
    fit_coefficient_polynomials,
    load_default_model,
)
from pneutrunk.modules.errors import InvalidInputError

VALIDITY = Validity((3.6, 14.4), (-10.0, 10.0), (-10.0, 10.0))


@pytest.fixture(scope="module")
def model() -> FeedForwardModel:
    rng = np.random.default_rng(5)
    coeffs = rng.normal(0, 1, (3, 6, 8)) * np.array([1, 0.1, 0.1, 0.003, 0.003, 0.003])[None, :,
                                                                                        None]
    return FeedForwardModel(coeffs, 9.0, 5.4, VALIDITY, {"note": "random test model"})


POINTS = [(0.0, 0.0, 9.0), (5.0, -3.0, 6.0), (-9.5, 9.5, 14.0), (2.5, 7.0, 3.6)]


@pytest.mark.parametrize(("ax", "ay", "pa"), POINTS)
def test_jacobian_matches_finite_differences(model, ax, ay, pa):
    jac = model.jacobian(ax, ay, pa)
    h = 1e-5
    d_ax = (model.pressures_bar(ax + h, ay, pa) - model.pressures_bar(ax - h, ay, pa)) / (2 * h)
    d_ay = (model.pressures_bar(ax, ay + h, pa) - model.pressures_bar(ax, ay - h, pa)) / (2 * h)
    d_pa = (model.pressures_bar(ax, ay, pa + h) - model.pressures_bar(ax, ay, pa - h)) / (2 * h)
    np.testing.assert_allclose(jac.dp_dalpha_bar_per_deg[:, 0], d_ax, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(jac.dp_dalpha_bar_per_deg[:, 1], d_ay, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(jac.dp_dagr, d_pa, rtol=1e-6, atol=1e-8)


def test_batched_equals_scalar(model):
    ax, ay, pa = (np.array(v) for v in zip(*POINTS, strict=True))
    batch = model.pressures_bar(ax, ay, pa)
    jac = model.jacobian(ax, ay, pa)
    assert batch.shape == (4, 3) and jac.dp_dalpha_bar_per_deg.shape == (4, 3, 2)
    for i, p in enumerate(POINTS):
        np.testing.assert_allclose(batch[i], model.pressures_bar(*p), rtol=1e-13)
        np.testing.assert_allclose(jac.dp_dagr[i], model.jacobian(*p).dp_dagr, rtol=1e-13)


def test_save_load_evaluate_identical(model, tmp_path):
    path = tmp_path / "m.json"
    model.save(path)
    again = FeedForwardModel.load(path)
    ax = np.linspace(-10, 10, 7)
    pa = np.linspace(3.6, 14.4, 7)
    np.testing.assert_array_equal(again.pressures_bar(ax, ax[::-1], pa),
                                  model.pressures_bar(ax, ax[::-1], pa))
    assert again.validity == model.validity and again.provenance == model.provenance


def test_plc_coefficients_are_plain_powers(model):
    plc = model.plc_coefficients()
    assert plc.shape == (3, 6, 8)
    for pa in (3.6, 9.0, 14.4):
        direct = np.array([[np.polyval(plc[b, j, ::-1], pa) for j in range(6)]
                           for b in range(3)])
        np.testing.assert_allclose(direct, model.surface_coefficients(pa), rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize(
    ("mutate", "needle"),
    [(lambda d: d.update(format="other"), "not a feed-forward model"),
     (lambda d: d.update(version=99), "unsupported version"),
     (lambda d: d.pop("coefficients"), "malformed")],
)
def test_bad_files(model, tmp_path, mutate, needle):
    data = model.to_dict()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(FeedForwardFileError, match=needle):
        FeedForwardModel.load(path)


def test_second_step_weights():
    levels = np.linspace(3.6, 15.0, 20)
    truth = np.einsum("l,bj->lbj", 1 + 0.1 * levels - 0.002 * levels ** 3,
                      np.arange(18.0).reshape(3, 6))
    spoiled = truth.copy()
    spoiled[0] += 5.0  # one garbage level
    weights = np.ones(20)
    weights[0] = 0.0
    fit = fit_coefficient_polynomials(levels, spoiled, VALIDITY, {}, weights=weights)
    np.testing.assert_allclose(fit.surface_coefficients(levels[1:]), truth[1:], atol=1e-9)
    plain = fit_coefficient_polynomials(levels, spoiled, VALIDITY, {})
    assert np.abs(plain.surface_coefficients(levels[1:]) - truth[1:]).max() > 0.1
    with pytest.raises(InvalidInputError):
        fit_coefficient_polynomials(levels, truth, VALIDITY, {}, weights=np.ones(3))


def test_default_model_loads_with_provenance():
    model = load_default_model("pneutrunk")
    assert model.provenance["source_sha256"]
    lo, hi = model.validity.p_agr_range_bar
    assert 3.6 <= lo < hi <= 15.0


def test_pressures_match_the_numpy_reference_of_equation_10(model):
    """Reference: powers of s, coefficients by einsum, the six surface terms by a dot."""
    rng = np.random.default_rng(5)
    ax, ay = rng.uniform(-10, 10, size=(2, 9))
    pa = rng.uniform(4.0, 14.0, size=9)
    s = (pa - model.p_agr_centre_bar) / model.p_agr_half_span_bar
    surface = np.einsum("bjk,qk->qbj", model.coefficients, s[:, None] ** np.arange(8))
    terms = np.stack([np.ones_like(ax), ax, ay, ax * ax, ax * ay, ay * ay], axis=-1)
    expected = np.einsum("qbj,qj->qb", surface, terms)
    np.testing.assert_allclose(model.pressures_bar(ax, ay, pa), expected, rtol=1e-12,
                               atol=1e-12)
