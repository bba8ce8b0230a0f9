"""Pneumatic model: chamber law, orifice flow, relief valves, force limits of the paper."""
from __future__ import annotations

import numpy as np
import pytest

from pam_pogo_core.geometry import N_CYL, load_geometry
from pam_pogo_core.pneumatics import (CylinderBank, PneumaticParams, mass_flow, max_flow_in,
                                      net_force, signed_flow, valve_flow_in)

DT = 0.002


@pytest.fixture(scope='module')
def geom():
    return load_geometry()


@pytest.fixture(scope='module')
def params(geom):
    return PneumaticParams.from_geometry(geom)


def _mid_stroke(geom):
    return 0.5 * (geom.min_length_m + geom.max_length_m)


def test_closed_chamber_follows_adiabatic_law(geom):
    """Valves closed, piston moving: P V^gamma stays constant in both chambers."""
    bank = CylinderBank(geom, initial_pressure_pa=250000.0)
    gamma = bank.params.gamma
    length = _mid_stroke(geom) - 0.05
    velocity = np.full(N_CYL, 0.05)       # 0.1 m of extension in 2 s
    closed = np.zeros(N_CYL)
    va, vb = bank.volumes(length)
    inv0 = bank.p * np.vstack([va, vb]) ** gamma
    for _ in range(1000):
        bank.step(length, velocity, closed, closed, False, DT)
        length = length + velocity * DT
    va, vb = bank.volumes(length)
    inv = bank.p * np.vstack([va, vb]) ** gamma
    np.testing.assert_allclose(inv, inv0, rtol=5e-3)
    # and the pressures really moved: the cap side expanded, the rod side compressed
    assert np.all(bank.p_a < 0.8 * 250000.0)
    assert np.all(bank.p_b > 1.2 * 250000.0)


def test_choked_flow_matches_closed_form_and_ignores_downstream(params):
    g, rt, cd = params.gamma, params.rt, params.discharge_coefficient
    area = 2.0e-6
    p_up = 400000.0
    closed_form = cd * area * p_up * np.sqrt(g / rt) * (2.0 / (g + 1.0)) ** ((g + 1.0) / (2.0 * (g - 1.0)))
    downstream = np.array([0.05, 0.2, 0.35, 0.5, 0.52]) * p_up
    flow = mass_flow(p_up, downstream, area, params)
    np.testing.assert_allclose(flow, closed_form, rtol=1e-12)
    assert params.critical_ratio == pytest.approx(0.5283, abs=1e-4)
    # Above the critical ratio the flow falls monotonically to zero at equal pressures.
    sub = mass_flow(p_up, np.linspace(0.53, 1.0, 40) * p_up, area, params)
    assert np.all(np.diff(sub) < 0) and sub[0] < closed_form and sub[-1] == 0.0
    # Continuity at the critical ratio (the two branches meet).
    b = params.critical_ratio
    assert mass_flow(p_up, (b + 1e-9) * p_up, area, params) == pytest.approx(closed_form, rel=1e-5)
    # Reverse direction: signed flow flips sign, mass_flow gives nothing uphill.
    assert mass_flow(100000.0, 200000.0, area, params) == 0.0
    assert signed_flow(100000.0, 200000.0, area, params) < 0.0


def test_valve_helpers_agree_with_mass_flow(params):
    p = np.array([150000.0, 300000.0])
    fill, dump = max_flow_in(p, params)
    np.testing.assert_allclose(fill, mass_flow(params.supply_pa, p, params.valve_area_m2, params))
    np.testing.assert_allclose(valve_flow_in(np.array([1.0, -1.0]), p, params), [fill[0], dump[1]])
    np.testing.assert_allclose(valve_flow_in(np.array([0.5, -0.5]), p, params),
                               [0.5 * fill[0], 0.5 * dump[1]])


def test_bank_filling_rate_matches_chamber_law(geom, params):
    """One step from atmosphere with the valve wide open: dP = gamma R T mdot dt / V."""
    bank = CylinderBank(geom)
    length = _mid_stroke(geom)
    still = np.zeros(N_CYL)
    ones = np.ones(N_CYL)
    bank.spool[:] = 1.0                         # spool already open (no lag in this step)
    p0 = bank.p.copy()
    bank.step(length, still, ones, ones, False, DT)
    va, vb = bank.volumes(length)
    mdot = mass_flow(params.supply_pa, p0, params.valve_area_m2, params)
    expected = p0 + params.gamma * params.rt * mdot * DT / np.vstack([va, vb])
    np.testing.assert_allclose(bank.p, expected, rtol=2e-3)


def test_vented_chambers_reach_atmosphere_within_a_few_steps(geom, params):
    bank = CylinderBank(geom, initial_pressure_pa=params.supply_pa)
    length = _mid_stroke(geom)
    still = np.zeros(N_CYL)
    full = np.ones(N_CYL)
    assert np.all(np.abs(bank.force()) > 10.0)
    for _ in range(6):                           # 12 ms, while the controller still asks for supply
        bank.step(length, still, full, full, True, DT)
    np.testing.assert_allclose(bank.p, params.atmosphere_pa, atol=200.0)
    assert np.all(np.abs(bank.force()) < 0.5)
    # A moving piston does not pump a vented cylinder: it breathes through the relief valve.
    velocity = np.full(N_CYL, 0.3)
    length = geom.min_length_m + 0.02
    worst = 0.0
    for _ in range(250):                         # 0.15 m of travel at 0.3 m/s
        bank.step(length, velocity, full, full, True, DT)
        length = length + velocity * DT
        worst = max(worst, float(np.max(np.abs(bank.force()))))
    assert np.max(np.abs(bank.p - params.atmosphere_pa)) < 1000.0
    assert worst < 2.0


def test_bad_valve_commands_close_the_valve(geom):
    bank = CylinderBank(geom, initial_pressure_pa=200000.0)
    length = _mid_stroke(geom)
    bad = np.full(N_CYL, np.nan)
    bad[0] = np.inf
    for _ in range(20):
        bank.step(length, np.zeros(N_CYL), bad, bad, False, DT)
    assert np.all(np.isfinite(bank.p))
    np.testing.assert_allclose(bank.p, 200000.0)


def test_force_sign_and_saturation(geom, params):
    a_a, a_b = geom.area_a_m2, geom.area_b_m2
    ps, pa = params.supply_pa, params.atmosphere_pa
    f_max = net_force(ps, pa, a_a, a_b, pa)
    f_min = net_force(pa, ps, a_a, a_b, pa)
    np.testing.assert_allclose(f_max, (ps - pa) * a_a)
    np.testing.assert_allclose(f_min, -(ps - pa) * a_b)
    # The PAM cylinder (1.25 in bore) pushes about 240 N and pulls about 200 N at 300 kPa.
    assert 200.0 < f_max[0] < 280.0 and -240.0 < f_min[0] < -160.0


def test_pam_force_capability_near_paper(geom):
    """Section II.A.1: roughly 600 N in the horizontal plane and 300 N vertically at 300 kPa."""
    from pam_pogo_sim.physics import pam_force_capability
    up = pam_force_capability(geom, [0.0, 0.0, 1.0])
    down = pam_force_capability(geom, [0.0, 0.0, -1.0])
    angles = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    horizontal = np.array([pam_force_capability(geom, [np.cos(a), np.sin(a), 0.0]) for a in angles])
    assert 250.0 < up < 450.0 and 250.0 < down < 450.0
    assert 450.0 < horizontal.mean() < 800.0
    assert horizontal.min() > 300.0              # every horizontal direction gets a real force
    # Capability scales with supply pressure (LP bounds are linear in it).
    half = pam_force_capability(geom, [0.0, 0.0, 1.0], supply_gauge_pa=150000.0)
    assert half == pytest.approx(0.5 * up, rel=1e-6)
