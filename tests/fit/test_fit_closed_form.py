"""Fits with closed forms, on a resistive divider with a `.MEAS` target: the fitted value
and its SD (σ / |∂vout/∂R1|), a parameter pair only whose ratio the target sees (not
identifiable: the warning names both), and a parameter without effect (named)."""

from __future__ import annotations

import pytest

import circsim

VIN, R2 = 10.0, 1e3
DIVIDER = f"""resistive divider, and a branch that nothing measured depends on
.PARAM R1=1k R2={R2:g} VIN={VIN:g} RX=5
V1 in 0 {{VIN}}
R1 in out {{R1}}
R2 out 0 {{R2}}
V2 x 0 1
RX x 0 {{RX}}
.TRAN 1m 2m
.MEAS TRAN vout AVG V(out)
.MEAS TRAN iin AVG I(V1)
.END
"""


@pytest.fixture
def divider(tmp_path):
    path = tmp_path / "divider.cir"
    path.write_text(DIVIDER)
    return path


def test_one_resistor_from_the_output(divider):
    f = circsim.fit(divider, {"R1": (100, 10e3)}, {"vout": (2.5, 0.01)})
    r1 = R2 * (VIN / 2.5 - 1)  # 3 kΩ
    assert f.parameters["r1"] == pytest.approx(r1, rel=1e-6)
    sd = 0.01 * (r1 + R2) ** 2 / (VIN * R2)  # σ / |∂vout/∂R1| = 16 Ω
    assert f.standard_errors["r1"] == pytest.approx(sd, rel=0.02)
    assert f.residuals["vout"] == pytest.approx(0.0, abs=1e-8)
    assert not f.warnings


def test_a_ratio_is_not_two_parameters(divider):
    f = circsim.fit(divider, {"R1": (100, 10e3), "R2": (100, 10e3)}, {"vout": 2.5})
    (group,) = f.identifiability["groups"]
    assert group["parameters"] == ["r1", "r2"]
    assert any("R1, R2 are not identifiable" in w for w in f.warnings), f.warnings
    assert f.covariance is None and f.to_dict()["covariance"] is None
    # the target itself is still met
    assert f.residuals["vout"] == pytest.approx(0.0, abs=1e-5)
    # with the input current as well both are determined: R1 + R2 = VIN / iin
    both = circsim.fit(
        divider, {"R1": (100, 10e3), "R2": (100, 10e3)}, {"vout": 2.5, "iin": -2.5e-3}
    )
    assert not both.identifiability["not_identifiable"], both.warnings
    assert both.parameters["r1"] == pytest.approx(3e3, rel=1e-5)
    assert both.parameters["r2"] == pytest.approx(1e3, rel=1e-5)


def test_a_parameter_without_effect_is_named(divider):
    f = circsim.fit(divider, {"R1": (100, 10e3), "RX": (1, 10)}, {"vout": (2.5, 0.01)})
    assert f.identifiability["not_identifiable"] == ["rx"]
    assert any("RX is not identifiable" in w and "no effect" in w for w in f.warnings)
    assert f.parameters["r1"] == pytest.approx(3e3, rel=1e-6)
