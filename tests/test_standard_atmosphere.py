"""1976 US Standard Atmosphere (numpy twin and Pyomo block) against the ``ambiance`` package.

``ambiance`` implements the 1976 standard independently; the altitudes include the layer
boundaries (11 and 20 km) and points a few metres either side of them.
"""

import numpy as np
import pyomo.environ as pyo
import pytest
from pyomo.util.check_units import assert_units_consistent

from uav_pyomo.blocks.atmosphere import (AtmosphereConfig, build_atmosphere, isa_troposphere,
                                         us_standard_atmosphere)
from uav_pyomo.blocks.block_tools import DomainError, OutOfDomainError

ambiance = pytest.importorskip("ambiance")
ALTITUDES_M = np.array([-500.0, 0.0, 1500.0, 8000.0, 10995.0, 11000.0, 11005.0, 15000.0, 19995.0,
                        20000.0, 20005.0, 26000.0, 32000.0])
FIELDS = (("temperature_K", "temperature"), ("pressure_Pa", "pressure"), ("density_kg_m3", "density"),
          ("speed_of_sound_m_s", "speed_of_sound"), ("dynamic_viscosity_Pa_s", "dynamic_viscosity"))


def test_exact_standard_matches_ambiance():
    """Temperature, speed of sound, viscosity to 1e-12; pressure and density to 1e-5 (the two
    implementations' base pressures differ in the seventh digit: 1.8e-6 at most)."""
    ours, reference = us_standard_atmosphere(ALTITUDES_M), ambiance.Atmosphere(ALTITUDES_M)
    for field, name in FIELDS:
        tolerance = 1e-5 if name in ("pressure", "density") else 1e-12
        np.testing.assert_allclose(getattr(ours, field), getattr(reference, name), rtol=tolerance, err_msg=name)


def test_troposphere_agrees_with_the_default_model_below_11_km():
    """Same laws below 11 km; the default model takes geometric altitude as geopotential (0.05 %
    in density at 3 km), so the two agree to the geopotential correction only."""
    h = np.array([0.0, 3000.0])
    np.testing.assert_allclose(us_standard_atmosphere(h).density_kg_m3, isa_troposphere(h).density_kg_m3, rtol=6e-4)


def test_pyomo_block_equals_its_numpy_twin_and_the_standard():
    m = pyo.ConcreteModel()
    m.atmosphere = pyo.Block()
    build_atmosphere(m.atmosphere, pyo.Set(initialize=range(len(ALTITUDES_M))),
                     config=AtmosphereConfig(model="us1976", layer_blend_m=50.0))
    for i, h in enumerate(ALTITUDES_M):
        m.atmosphere.altitude[i].fix(h)
    assert_units_consistent(m)
    blended, reference = us_standard_atmosphere(ALTITUDES_M, 50.0), ambiance.Atmosphere(ALTITUDES_M)
    for field, name in FIELDS:
        block = np.array([pyo.value(getattr(m.atmosphere, name)[i]) for i in range(len(ALTITUDES_M))])
        np.testing.assert_allclose(block, getattr(blended, field), rtol=1e-13, err_msg=name)
        # the blend: exact at the boundaries, within 0.03 % a few metres from them
        np.testing.assert_allclose(block, getattr(reference, name), rtol=3e-4, err_msg=name)
        exact_rows = [i for i, h in enumerate(ALTITUDES_M) if abs(h - 11000.0) > 400.0 and abs(h - 20000.0) > 400.0]
        np.testing.assert_allclose(block[exact_rows], getattr(reference, name)[exact_rows], rtol=1e-5, err_msg=name)


def test_block_is_smooth_across_the_tropopause():
    """dT/dh of the block (central differences, 0.5 m steps) goes from -6.5 to 0 K/km without a jump."""
    m = pyo.ConcreteModel()
    m.atmosphere = pyo.Block()
    build_atmosphere(m.atmosphere, pyo.Set(initialize=[0]), config=AtmosphereConfig(model="us1976"))

    def temperature(h):
        m.atmosphere.altitude[0].set_value(h)
        return pyo.value(m.atmosphere.temperature[0])

    slopes = [temperature(h + 0.5) - temperature(h - 0.5) for h in np.linspace(10700.0, 11300.0, 61)]
    assert slopes[0] == pytest.approx(-0.0065, rel=4e-3)  # per geometric metre: dH/dh = 0.9965 and abs(slopes[-1]) < 1e-5
    assert np.max(np.abs(np.diff(slopes))) < 0.0065 / 5  # no jump: spread over several 10 m steps


def test_domains_are_checked():
    with pytest.raises(OutOfDomainError, match="32000"):
        us_standard_atmosphere(33000.0)
    with pytest.raises(DomainError, match="model"):
        AtmosphereConfig(model="isa")
    with pytest.raises(DomainError, match="layer_blend_m"):
        AtmosphereConfig(model="us1976", layer_blend_m=0.0)
