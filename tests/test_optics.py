"""Thin-lens optics against hand-computed values and properties."""

from __future__ import annotations

import json
import math

import casadi as ca
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cinepilot.cli import main
from cinepilot.core import optics


@pytest.mark.parametrize(
    ("f_mm", "n", "focus_m", "near_m", "far_m"),
    [
        (35.0, 2.8, 5.0, 3.730, 7.581),
        (35.0, 2.8, 2.0, 1.762, 2.312),
        (85.0, 1.8, 5.0, 4.823, 5.191),
    ],
)
def test_depth_of_field_hand_values(f_mm, n, focus_m, near_m, far_m):
    dof = optics.depth_of_field(f_mm, n, focus_m)
    assert dof.near_m == pytest.approx(near_m, abs=1e-3)
    assert dof.far_m == pytest.approx(far_m, abs=1e-3)


def test_hyperfocal_hand_value():
    # H = 35^2 / (2.8 * 0.03) + 35 mm = 14618.3 mm
    assert optics.hyperfocal_m(35.0, 2.8, 0.03) == pytest.approx(14.618, abs=1e-3)


def test_far_is_explicitly_infinite_beyond_hyperfocal():
    h = optics.hyperfocal_m(35.0, 2.8)
    assert math.isinf(optics.far_limit_m(35.0, 2.8, h))
    assert math.isinf(optics.far_limit_m(35.0, 2.8, 100.0))
    assert math.isfinite(optics.far_limit_m(35.0, 2.8, h * 0.99))
    # The smooth inverse form the MPC uses crosses zero there instead of dividing by it.
    assert optics.inverse_far_limit_per_m(35.0, 2.8, h) == pytest.approx(0.0, abs=1e-12)
    assert optics.inverse_far_limit_per_m(35.0, 2.8, 100.0) < 0.0


def test_near_is_half_hyperfocal_at_hyperfocal_and_tends_to_h_minus_f():
    h = optics.hyperfocal_m(50.0, 4.0)
    assert optics.near_limit_m(50.0, 4.0, h) == pytest.approx(h / 2.0, rel=1e-12)
    assert optics.near_limit_m(50.0, 4.0, 1e9) == pytest.approx(h - 0.05, rel=1e-6)


def test_invalid_lens_raises_named_error():
    with pytest.raises(optics.OpticsError):
        optics.depth_of_field(35.0, 0.0, 5.0)
    with pytest.raises(optics.OpticsError):
        optics.depth_of_field(35.0, 2.8, math.nan)
    with pytest.raises(optics.OpticsError):
        optics.depth_of_field(50.0, 2.8, 0.04)  # closer than the focal length


lens = st.tuples(
    st.floats(10.0, 300.0),  # focal length mm
    st.floats(1.0, 32.0),  # f-number
    st.floats(1.0, 500.0),  # focus distance m
    st.floats(0.005, 0.05),  # circle of confusion mm
)


@given(lens)
def test_near_le_focus_le_far(args):
    f_mm, n, focus_m, coc = args
    dof = optics.depth_of_field(f_mm, n, focus_m, coc)
    assert dof.near_m <= focus_m * (1 + 1e-12)
    assert focus_m <= dof.far_m * (1 + 1e-12)
    if focus_m < dof.hyperfocal_m * (1 - 1e-9):
        assert not dof.far_is_infinite
    elif focus_m > dof.hyperfocal_m * (1 + 1e-9):
        assert dof.far_is_infinite


@given(lens)
def test_blur_zero_at_focus_and_coc_at_limits(args):
    f_mm, n, focus_m, coc = args
    assert optics.blur_diameter_mm(f_mm, n, focus_m, focus_m) == pytest.approx(0.0, abs=1e-15)
    dof = optics.depth_of_field(f_mm, n, focus_m, coc)
    assert optics.blur_diameter_mm(f_mm, n, focus_m, dof.near_m) == pytest.approx(coc, rel=1e-6)
    if not dof.far_is_infinite:
        assert optics.blur_diameter_mm(f_mm, n, focus_m, dof.far_m) == pytest.approx(coc, rel=1e-6)


def test_same_definition_serves_casadi_symbols():
    f, a, d = ca.SX.sym("f"), ca.SX.sym("a"), ca.SX.sym("d")
    fn = ca.Function("dn", [f, a, d], [optics.near_limit_m(f, a, d)])
    assert float(fn(35.0, 2.8, 5.0)) == pytest.approx(optics.near_limit_m(35.0, 2.8, 5.0))


def test_field_of_view():
    # 23.76 mm wide sensor at 35 mm: 2 atan(11.88 / 35) = 37.50 degrees.
    assert math.degrees(optics.field_of_view_rad(35.0, 23.76)) == pytest.approx(37.50, abs=0.01)


def test_dof_command_json(capsys):
    assert main(["dof", "--focal-length-mm", "35", "--f-number", "2.8",
                 "--focus-distance-m", "5", "--json"]) == 0  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert out["hyperfocal_m"] == pytest.approx(14.618, abs=1e-3)
    assert out["near_m"] == pytest.approx(3.730, abs=1e-3)
    assert out["far_m"] == pytest.approx(7.581, abs=1e-3)


def test_dof_command_prints_inf_beyond_hyperfocal(capsys):
    assert main(["dof", "--focal-length-mm", "35", "--f-number", "2.8",
                 "--focus-distance-m", "20", "--json"]) == 0  # fmt: skip
    assert json.loads(capsys.readouterr().out)["far_m"] == "inf"
    assert main(["dof", "--focal-length-mm", "35", "--f-number", "2.8",
                 "--focus-distance-m", "20"]) == 0  # fmt: skip
    assert "far         inf m" in capsys.readouterr().out


def test_dof_command_rejects_bad_lens(capsys):
    assert main(["dof", "--focal-length-mm", "35", "--f-number", "-1",
                 "--focus-distance-m", "5"]) == 2  # fmt: skip
    assert "f_number" in capsys.readouterr().out
