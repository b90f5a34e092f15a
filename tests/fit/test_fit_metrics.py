"""Fitting four parameters of the hypertensive netlist (EMAX, EMIN, RS, CS) to hemodynamic
targets made by the same model at other values: recovered to 1e-4 from exact targets, and
within 3 reported SDs from targets with 1 % noise (their SDs given). The runs are the
netlist's own .TRAN from its start (the metrics of its second half), so the synthetic
targets are exactly what the model gives at the patient's values."""

from __future__ import annotations

import numpy as np
import pytest
from fit_helpers import BOUNDS, HYPERTENSION, PATIENT

import circsim
from circsim.inverse.model import outputs, prepare

KEYS = (
    "aortic_systolic_mmhg",
    "aortic_diastolic_mmhg",
    "stroke_volume_ml",
    "lv_edv_ml",
    "lv_esv_ml",
    "lv_edp_mmhg",
    "cardiac_output_l_min",
)
FREE = ("EMAX", "EMIN", "RS", "CS")


@pytest.fixture(scope="module")
def patient_metrics() -> dict[str, float]:
    problem = prepare(HYPERTENSION, metrics=KEYS)
    values = outputs(problem, {k.lower(): PATIENT[k.lower()] for k in FREE})
    return dict(zip(KEYS, values.tolist(), strict=True))


def test_exact_targets_recover_the_patient(patient_metrics):
    f = circsim.fit(HYPERTENSION, {k: BOUNDS[k] for k in FREE}, patient_metrics)
    assert f.success and not f.warnings, f.warnings
    for k in FREE:
        assert f.parameters[k.lower()] == pytest.approx(PATIENT[k.lower()], rel=1e-4), k
        assert f.start[k.lower()] != pytest.approx(PATIENT[k.lower()], rel=0.05)  # moved
    for key, r in f.residuals.items():
        assert abs(r) < 1e-5 * abs(patient_metrics[key]), key
    assert f.identifiability["rank"] == 4 and not f.identifiability["not_identifiable"]


def test_noisy_targets_within_their_sds(patient_metrics):
    rng = np.random.default_rng(0)
    rel = 0.01
    noisy = {k: (v * (1 + rel * rng.standard_normal()), rel * abs(v)) for k, v in
             patient_metrics.items()}  # fmt: skip
    f = circsim.fit(HYPERTENSION, {k: BOUNDS[k] for k in FREE}, noisy)
    assert f.residual_variance == 1.0  # every target has its SD: the covariance is absolute
    for k in FREE:
        got, want, sd = f.parameters[k.lower()], PATIENT[k.lower()], f.standard_errors[k.lower()]
        assert sd < 0.1 * want, k  # 1 % data determine each to a few %
        assert abs(got - want) < 3 * sd, (k, got, want, sd)
    c = f.correlations
    assert np.allclose(np.diag(c), 1.0) and np.allclose(c, c.T)
    assert np.all(np.linalg.eigvalsh(f.covariance) > 0)
