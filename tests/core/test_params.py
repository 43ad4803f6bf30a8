import math

import pytest
from numpy.testing import assert_allclose

from gantry_core import GantryParams, ParameterError


def test_derived_quantities_are_computed():
    p = GantryParams()
    assert_allclose(p.M_c, 1.0731, rtol=1e-4)
    assert_allclose(p.I_p, 7.88e-3, rtol=1e-3)
    assert_allclose(p.J_p, p.I_p + p.M_p * p.l_p**2)
    heavier = p.with_overrides(M_w=0.5)
    assert_allclose(heavier.M_c - p.M_c, 0.13, rtol=1e-9)  # follows the override, never stale


@pytest.mark.parametrize(("pendulum", "weight", "M_p", "B_eq", "I_p"),
                         [("long", True, 0.230, 5.4, 7.88e-3), ("medium", True, 0.127, 5.4, 1.20e-3),
                          ("long", False, 0.230, 4.3, 7.88e-3), ("medium", False, 0.127, 4.3, 1.20e-3)],
                         ids=["long+weight", "medium+weight", "long", "medium"])
def test_presets(pendulum, weight, M_p, B_eq, I_p):
    p = GantryParams.preset(pendulum, cart_weight=weight)
    assert (p.M_p, p.B_eq) == (M_p, B_eq)
    assert p.M_w == (0.37 if weight else 0.0)
    assert_allclose(p.I_p, I_p, rtol=5e-3)


def test_preset_overrides_by_name():
    assert GantryParams.preset("medium", B_p=0.0).B_p == 0.0


@pytest.mark.parametrize(("overrides", "match"), [
    ({"M_p": -0.1}, "M_p must be > 0"),
    ({"L_p": 0.0}, "L_p must be > 0"),
    ({"B_eq": math.nan}, "B_eq must be finite"),
    ({"eta_g": 1.5}, "eta_g is an efficiency"),
    ({"l_p": 0.9}, "must not exceed L_p"),
    ({"M_c": 1.0}, "M_c derived, not settable"),
    ({"mass": 1.0}, "unknown parameter"),
], ids=["negative mass", "zero length", "nan", "efficiency", "com beyond tip", "derived", "unknown"])
def test_invalid_values_raise_clear_errors(overrides, match):
    with pytest.raises(ParameterError, match=match):
        GantryParams().with_overrides(**overrides)


def test_unknown_preset():
    with pytest.raises(ParameterError, match="'long' or 'medium'"):
        GantryParams.preset("short")  # type: ignore[arg-type]
