"""Configuration layer: the baseline data, overrides, and clear errors on bad input."""

import copy
import dataclasses
import math
import re
import shutil

import pytest
from scipy.integrate import quad

from uav_pyomo.blocks.atmosphere import ALTITUDE_DOMAIN, isa_troposphere
from uav_pyomo.blocks.block_tools import DomainError, field_domain
from uav_pyomo.blocks.geometry import (ROOT_CHORD_DOMAIN, SPAN_DOMAIN, TAPER_DOMAIN, THICKNESS_TO_CHORD_DOMAIN,
                                       TWIST_CP_COUNT_DOMAIN, LiftingSurfaceConfig)
from uav_pyomo.blocks.mass_balance import FLIGHT_MASS_DOMAIN, MassConfig
from uav_pyomo.blocks.propulsion import (INITIAL_STATE_OF_CHARGE_DOMAIN, BatteryConfig, EscConfig, MotorConfig,
                                         PropellerConfig)
from uav_pyomo.blocks.section_polar import STALL_MARGIN_DOMAIN, load_section_polar
from uav_pyomo.blocks.structures import SPAR_SIZE_DOMAIN, SparMaterial, TubeSparConfig
from uav_pyomo.config import (
    DATA_FILES,
    ClimbConfig,
    ConfigError,
    CruiseConfig,
    FlightWorthinessConfig,
    InitialStateConfig,
    SparConfig,
    SurfaceConfig,
    UavConfig,
    config_from_dict,
    default_data_dir,
    load_config,
    parse_override,
    read_data_files,
)
from uav_pyomo.dae.performance import ElectricPropulsion, PolarAircraft
from uav_pyomo.dae.phase import PathLimits


@pytest.fixture(scope="module")
def baseline() -> UavConfig:
    return load_config()


@pytest.fixture(scope="module")
def raw() -> dict:
    return read_data_files()


# --- the baseline as issue 5 states it ---------------------------------------------------------


def test_baseline_battery_energy_is_315_Wh(baseline):
    bat = baseline.battery
    assert bat.mass_kg == 1.5
    assert bat.specific_energy_Wh_per_kg == 210.0
    assert bat.energy_Wh == pytest.approx(315.0, rel=1e-12)
    assert bat.cells_in_series == 4
    assert bat.min_state_of_charge == 0.2


def test_capacity_delivers_the_pack_energy_over_a_full_open_circuit_discharge(baseline):
    bat = baseline.battery
    integral, _ = quad(lambda s: float(bat.cell_ocv_V(s)), 0.0, 1.0, epsabs=1e-13)
    energy_Wh = bat.capacity_Ah * bat.cells_in_series * integral
    assert energy_Wh == pytest.approx(315.0, rel=1e-10)
    # Chen & Rincon-Mora cell: about 4.10 V full and 3.7-3.8 V at 20 %.
    assert float(bat.cell_ocv_V(1.0)) == pytest.approx(4.1029, abs=1e-3)
    assert 3.70 < float(bat.cell_ocv_V(0.2)) < 3.75


def test_baseline_mass_breakdown(baseline):
    m = baseline.mass
    assert (m.mtow_kg, m.empty_mass_kg, m.payload_mass_kg) == (4.0, 1.2, 1.0)
    assert m.empty_cg_ahead_of_wing_trailing_edge_m == 0.2
    margin = m.mtow_kg - m.empty_mass_kg - baseline.battery.mass_kg - m.payload_mass_kg
    assert margin == pytest.approx(0.3)


def test_baseline_structure_and_materials(baseline):
    assert baseline.wing.spar.chord_fraction == 0.30
    carbon = baseline.spar_material
    assert baseline.wing.spar.material == "carbon_fibre"
    assert (carbon.youngs_modulus_Pa, carbon.shear_modulus_Pa) == (85e9, 25e9)
    assert (carbon.yield_stress_Pa, carbon.density_kg_per_m3) == (350e6, 1600.0)
    alu = baseline.materials["aluminium"]
    assert (alu.youngs_modulus_Pa, alu.shear_modulus_Pa, alu.yield_stress_Pa) == (70e9, 30e9, 500e6)
    assert (alu.density_kg_per_m3, alu.safety_factor) == (3000.0, 2.5)
    assert alu.allowable_stress_Pa == pytest.approx(200e6)


def test_baseline_planform_derived_quantities(baseline):
    wing = baseline.wing
    assert wing.area_m2 == pytest.approx(0.5 * 2.0 * (0.3 + 0.15))
    # MAC of a trapezoid: (2/3) c_r (1 + l + l^2) / (1 + l) = 0.2333 m for c_r = 0.3, l = 0.5.
    assert wing.mean_aerodynamic_chord_m == pytest.approx(0.7 / 3.0)
    assert baseline.tail.area_m2 == pytest.approx(0.09)


def test_baseline_motor_and_propeller(baseline):
    assert baseline.motor.kv_rad_per_s_per_V == pytest.approx(710.0 * 2 * math.pi / 60)
    assert baseline.propeller.diameter_m == pytest.approx(11 * 0.0254)
    assert baseline.propeller.pitch_m == pytest.approx(7 * 0.0254)
    assert baseline.mission.limits.load_factor == 3.0


def test_every_data_value_has_a_source_comment():
    """Each key = value line in data/ follows a comment line (its source or reason)."""
    for name in DATA_FILES:
        lines = (default_data_dir() / name).read_text().splitlines()
        for i, line in enumerate(lines):
            if "=" in line and not line.lstrip().startswith("#"):
                block_start = i
                while block_start > 0 and "=" in lines[block_start - 1] and not lines[
                        block_start - 1].lstrip().startswith("#"):
                    block_start -= 1
                above = lines[block_start - 1].lstrip() if block_start > 0 else ""
                assert above.startswith("#"), f"{name}:{i + 1} {line}: no source comment above"


# --- loading and overriding ------------------------------------------------------------------


def test_config_is_frozen(baseline):
    with pytest.raises(dataclasses.FrozenInstanceError):
        baseline.battery.mass_kg = 2.0


def test_dotted_and_keyword_overrides(baseline):
    a = load_config(overrides={"battery.mass_kg": 1.4, "wing.twist_cp_deg": [-3.0, 0.0]})
    b = load_config(battery__mass_kg=1.4, wing__twist_cp_deg=[-3.0, 0.0])
    c = baseline.with_overrides({"battery.mass_kg": 1.4, "wing.twist_cp_deg": (-3.0, 0.0)})
    for cfg in (a, b, c):
        assert cfg.battery.energy_Wh == pytest.approx(1.4 * 210.0)
        assert cfg.wing.twist_cp_deg == (-3.0, 0.0)
    assert baseline.battery.mass_kg == 1.5  # the original is untouched


def test_parse_override_reads_toml_values():
    assert parse_override("battery.mass_kg=1.4") == ("battery.mass_kg", 1.4)
    assert parse_override("wing.spar.material = aluminium") == ("wing.spar.material", "aluminium")
    assert parse_override("wing.twist_cp_deg=[-1, 0]") == ("wing.twist_cp_deg", [-1, 0])
    with pytest.raises(ConfigError, match="dotted.path=value"):
        parse_override("battery.mass_kg")


def test_user_data_dir(tmp_path):
    for name in DATA_FILES:
        shutil.copy(default_data_dir() / name, tmp_path / name)
    text = (tmp_path / "propulsion.toml").read_text().replace("mass_kg = 1.5", "mass_kg = 1.2")
    (tmp_path / "propulsion.toml").write_text(text)
    assert load_config(tmp_path).battery.energy_Wh == pytest.approx(1.2 * 210.0)


def test_missing_data_dir_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_config(tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match="baseline.toml"):
        load_config(tmp_path)


def test_to_dict_round_trip(baseline):
    assert config_from_dict(baseline.to_dict()) == baseline


# --- bad input: each error names the field ---------------------------------------------------

BAD_OVERRIDES = [
    ({"battery.mass_kg": -1.0}, "battery.mass_kg", "allowed range"),  # negative
    ({"battery.mass_kg": 0.0}, "battery.mass_kg", "allowed range"),  # zero
    ({"battery.specific_energy_Wh_per_kg": math.nan}, "battery.specific_energy_Wh_per_kg", "finite"),
    ({"motor.kv_rpm_per_V": math.inf}, "motor.kv_rpm_per_V", "finite"),
    ({"motor.resistance_ohm": "0.02"}, "motor.resistance_ohm", "must be a number"),  # wrong type
    ({"battery.cells_in_series": 4.5}, "battery.cells_in_series", "integer"),
    ({"battery.cells_in_parallel": True}, "battery.cells_in_parallel", "integer"),
    ({"battery.min_state_of_charge": 1.2}, "battery.min_state_of_charge", "allowed range"),
    ({"esc.efficiency": 1.05}, "esc.efficiency", "allowed range"),
    ({"propeller.induced_power_factor": 0.9}, "propeller.induced_power_factor", "allowed range"),
    ({"propeller.thrust_coefficients": [0.1, 0.0]}, "propeller.thrust_coefficients", "exactly 3"),
    ({"propeller.thrust_coefficients": [-0.1, 0.0, 0.0]}, "propeller.thrust_coefficients[0]", "static"),
    ({"motor.no_load_current_A": 70.0}, "motor.no_load_current_A", "max_current_A"),
    ({"design_bounds.wing_span_m.lower": 3.5}, "design_bounds.wing_span_m.lower", "upper"),  # lb > ub
    ({"wing.span_m": 3.5}, "wing.span_m", "design bounds"),  # initial outside bounds
    ({"wing.twist_cp_deg": [-12.0, 0.0]}, "wing.twist_cp_deg[0]", "design bounds"),
    ({"mass.payload_mass_kg": 1.5}, "mass.mtow_kg", "empty + battery + payload"),  # masses vs MTOW
    ({"wing.spar.radius_cp_m": [0.010, 0.012]}, "wing.spar.radius_cp_m[0]", "airfoil"),
    ({"wing.spar.thickness_cp_m": [0.007, 0.001]}, "wing.spar.thickness_cp_m[0]", "radius_cp_m[0]"),
    ({"wing.spar.thickness_cp_m": [0.001]}, "wing.spar.thickness_cp_m", "as many"),
    ({"wing.spar.material": "steel"}, "wing.spar.material", "unknown material"),
    ({"mission.objective": "max_endurance"}, "mission.objective", "unknown objective"),
    ({"mission.problem": "XP"}, "mission.problem", "unknown problem"),
    ({"mission.limits.alpha_min_deg": 15.0}, "mission.limits.alpha_min_deg", "alpha_max_deg"),
    ({"mission.initial_state.airspeed_m_per_s": 40.0}, "mission.initial_state.airspeed_m_per_s",
     "airspeed limits"),
    ({"mission.initial_state.state_of_charge": 0.1}, "mission.initial_state.state_of_charge",
     "min_state_of_charge"),
    ({"materials.aluminium.density_kg_per_m3": -3000.0}, "materials.aluminium.density_kg_per_m3",
     "allowed range"),
    ({"battery.ocv_polynomial_V": [3.7, -1.0]}, "battery.ocv_polynomial_V", "increase"),
    ({"wing.taper": "half"}, "wing.taper", "must be a number"),
    ({"battery.mass_kgs": 1.0}, "battery.mass_kgs", "unknown override path"),
    ({"batery.mass_kg": 1.0}, "batery.mass_kg", "no section 'batery'"),
    ({"wing.spar": 0.3}, "wing.spar", "is a section"),
    # the spar material's domain is the block's: E, G, rho, yield in open ranges, SF in [1, 10]
    ({"materials.aluminium.yield_stress_Pa": 1e11}, "materials.aluminium.yield_stress_Pa",
     "allowed range (100000, 1e+11) Pa"),
    ({"materials.carbon_fibre.safety_factor": 0.9}, "materials.carbon_fibre.safety_factor", "allowed range [1, 10]"),
    # design bounds inside the physical domain of the value they bound
    ({"design_bounds.spar_thickness_cp_m.lower": -0.001}, "design_bounds.spar_thickness_cp_m.lower",
     "allowed range (0, inf) m"),
    ({"design_bounds.spar_radius_cp_m.lower": 0.0}, "design_bounds.spar_radius_cp_m.lower", "allowed range (0, inf) m"),
    ({"design_bounds.wing_span_m.lower": -1.0}, "design_bounds.wing_span_m.lower", "allowed range [0.001, inf) m"),
    ({"design_bounds.tail_root_chord_m.lower": -0.05}, "design_bounds.tail_root_chord_m.lower",
     "allowed range [0.0001, inf) m"),
    ({"design_bounds.wing_taper.lower": 0.0}, "design_bounds.wing_taper.lower", "allowed range [0.001, 2]"),
    ({"design_bounds.wing_twist_cp_deg.upper": 40.0}, "design_bounds.wing_twist_cp_deg.upper",
     "allowed range [-30, 30] deg"),
    # planform values below the geometry block's bounds
    ({"wing.span_m": 0.0005}, "wing.span_m", "allowed range [0.001, inf) m"),
    ({"tail.taper": 0.0005}, "tail.taper", "allowed range [0.001, 2]"),
    ({"wing.thickness_to_chord": 0.0005}, "wing.thickness_to_chord", "allowed range [0.001, 0.4)"),
    ({"wing.spar.thickness_cp_m": [0.0, 0.001]}, "wing.spar.thickness_cp_m[0]", "allowed range (0, inf) m"),
    # positions within two length scales (the baseline's largest dimension: wing span 2 m) of the wing root LE
    ({"mass.battery_cg_x_m": 1e6}, "mass.battery_cg_x_m", "allowed range [-4, 4] m"),
    ({"mass.payload_cg_x_m": -4.5}, "mass.payload_cg_x_m", "allowed range [-4, 4] m"),
    ({"mass.empty_cg_ahead_of_wing_trailing_edge_m": 10.0}, "mass.empty_cg_ahead_of_wing_trailing_edge_m",
     "allowed range [-4, 4] m"),
    ({"tail.root_leading_edge_z_m": 5.0}, "tail.root_leading_edge_z_m", "allowed range [-4, 4] m"),
    ({"design_bounds.tail_root_leading_edge_x_m.upper": 9.0}, "design_bounds.tail_root_leading_edge_x_m.upper",
     "allowed range [-4, 4] m"),
    # altitudes: the atmosphere model's range
    ({"mission.climb.target_altitude_m": 11500.0}, "mission.climb.target_altitude_m", "allowed range [-500, 11000] m"),
    ({"mission.cruise.altitude_m": -600.0}, "mission.cruise.altitude_m", "allowed range [-500, 11000] m"),
    ({"mission.initial_state.altitude_m": 12000.0}, "mission.initial_state.altitude_m",
     "allowed range [-500, 11000] m"),
]


@pytest.mark.parametrize(("override", "field", "reason"), BAD_OVERRIDES,
                         ids=[next(iter(o)) + f"-{i}" for i, (o, _, _) in enumerate(BAD_OVERRIDES)])
def test_bad_override_names_field_value_and_range(baseline, override, field, reason):
    with pytest.raises(ConfigError) as info:
        baseline.with_overrides(override)
    message = str(info.value)
    assert info.value.field == field
    assert message.startswith(f"{field} = ")
    assert reason in message
    assert isinstance(info.value, ValueError)


def _without(data: dict, path: str) -> dict:
    out = copy.deepcopy(data)
    *parents, last = path.split(".")
    node = out
    for part in parents:
        node = node[part]
    del node[last]
    return out


def _with_extra(data: dict, path: str, value) -> dict:
    out = copy.deepcopy(data)
    *parents, last = path.split(".")
    node = out
    for part in parents:
        node = node[part]
    node[last] = value
    return out


@pytest.mark.parametrize("path", ["battery.mass_kg", "wing.spar.material", "mission.climb",
                                  "design_bounds.tail_span_m.upper", "esc"])
def test_missing_key_is_named(raw, path):
    with pytest.raises(ConfigError, match="missing") as info:
        config_from_dict(_without(raw, path))
    assert info.value.field == path


@pytest.mark.parametrize("path", ["battery.voltage_V", "wing.spar.colour", "mission.limits.g_max",
                                  "fuselage"])
def test_unknown_key_in_data_is_named(raw, path):
    with pytest.raises(ConfigError, match="unknown key") as info:
        config_from_dict(_with_extra(raw, path, 1.0))
    assert info.value.field == path


def test_section_of_wrong_type_is_named(raw):
    with pytest.raises(ConfigError, match="must be a table") as info:
        config_from_dict(_with_extra(raw, "motor", 3.0))
    assert info.value.field == "motor"


def test_direct_construction_validates_too(baseline):
    """Sections that are block configurations (the battery) raise the block's DomainError."""
    with pytest.raises(DomainError, match="mass_kg = -2.0: out of range; allowed range"):
        dataclasses.replace(baseline.battery, mass_kg=-2.0)
    with pytest.raises(ConfigError, match="fuselage_cd0"):
        dataclasses.replace(baseline.drag, fuselage_cd0=-0.1)


# --- one domain for the configuration and the blocks it feeds -------------------------------------


def test_material_domain_is_the_spar_blocks(baseline):
    """A material value just inside the block's domain passes the configuration and the spar
    block's configuration; the configuration's materials are the block's own dataclass."""
    config = baseline.with_overrides({"materials.aluminium.yield_stress_Pa": 9.9e10,
                                      "wing.spar.material": "aluminium"})
    assert isinstance(config.spar_material, SparMaterial)
    spar = TubeSparConfig(num_nodes=6, material=config.spar_material)
    assert spar.material.allowable_stress_Pa == pytest.approx(9.9e10 / 2.5, rel=1e-15)


def test_shared_domains_are_one_object():
    """The configuration's altitude, spar size and airfoil fields use the blocks' domain objects."""
    for section, name in ((InitialStateConfig, "altitude_m"), (ClimbConfig, "target_altitude_m"),
                          (CruiseConfig, "altitude_m")):
        assert field_domain(section, name) is ALTITUDE_DOMAIN
    assert field_domain(SparConfig, "thickness_cp_m") is SPAR_SIZE_DOMAIN
    assert field_domain(SparConfig, "radius_cp_m") is SPAR_SIZE_DOMAIN
    assert field_domain(SurfaceConfig, "span_m") is SPAN_DOMAIN
    assert field_domain(SurfaceConfig, "root_chord_m") is ROOT_CHORD_DOMAIN
    # narrowed, never widened: every t/c and taper the configuration accepts fits the geometry's bounds
    assert field_domain(SurfaceConfig, "thickness_to_chord").low == THICKNESS_TO_CHORD_DOMAIN.low
    assert field_domain(SurfaceConfig, "thickness_to_chord").high <= THICKNESS_TO_CHORD_DOMAIN.high
    assert field_domain(SurfaceConfig, "taper").low == TAPER_DOMAIN.low


def test_altitudes_the_configuration_accepts_are_within_the_trajectory_and_atmosphere(baseline):
    """Target altitude 5000 m (issue 20): accepted by the configuration and inside the default path
    limits of a phase (the ceiling was 3000 m), and the ISA model evaluates the whole range."""
    config = baseline.with_overrides({"mission.climb.target_altitude_m": 5000.0})
    limits = PathLimits()
    assert limits.altitude_max_m == 11000.0
    assert limits.altitude_min_m <= config.mission.climb.target_altitude_m <= limits.altitude_max_m
    # ISA: T = 288.15 - 0.0065 h, 216.65 K at the tropopause (ICAO Doc 7488)
    assert float(isa_troposphere(11000.0).temperature_K) == pytest.approx(216.65, abs=1e-9)
    with pytest.raises(ValueError, match="ISA troposphere"):
        isa_troposphere(11000.5)


def test_block_option_errors_name_the_field_and_range():
    """The blocks' own options fail with the same kind of message (a DomainError, a ValueError)."""
    with pytest.raises(DomainError, match=re.escape("yield_stress_Pa = 100000000000.0: out of range; "
                                                    "allowed range (100000, 1e+11) Pa")):
        SparMaterial(70e9, 30e9, 3000.0, 1e11, 2.5)
    assert issubclass(ConfigError, DomainError) and issubclass(DomainError, ValueError)


#: Every configuration value that feeds a block option with a domain of its own: (dotted key, a
#: value outside the block's domain, the configuration section and field, the block's domain,
#: the block-side check of the value).
SHARED_DOMAIN_PAIRS = [
    ("materials.aluminium.yield_stress_Pa", 1e11, SparMaterial, "yield_stress_Pa",
     field_domain(SparMaterial, "yield_stress_Pa"), None),
    ("materials.carbon_fibre.safety_factor", 0.5, SparMaterial, "safety_factor",
     field_domain(SparMaterial, "safety_factor"), None),
    ("battery.specific_energy_Wh_per_kg", 2000.0, BatteryConfig, "specific_energy_Wh_per_kg",
     field_domain(BatteryConfig, "specific_energy_Wh_per_kg"), None),
    ("esc.efficiency", 1.2, EscConfig, "efficiency", field_domain(EscConfig, "efficiency"), None),
    ("motor.kv_rpm_per_V", 0.0, MotorConfig, "kv_rpm_per_V", field_domain(MotorConfig, "kv_rpm_per_V"), None),
    ("propeller.induced_power_factor", 0.9, PropellerConfig, "induced_power_factor",
     field_domain(PropellerConfig, "induced_power_factor"), None),
    ("mass.mtow_kg", 1000.0, MassConfig, "mtow_kg", FLIGHT_MASS_DOMAIN,
     lambda value: PolarAircraft(mass_kg=value)),
    ("mission.initial_state.state_of_charge", 0.0, InitialStateConfig, "state_of_charge",
     INITIAL_STATE_OF_CHARGE_DOMAIN, lambda value: ElectricPropulsion(None, None, None, None, value)),
    ("mission.climb.target_altitude_m", 12000.0, ClimbConfig, "target_altitude_m", ALTITUDE_DOMAIN,
     isa_troposphere),
    ("mission.flight_worthiness.section_stall_cl_margin", 0.6, FlightWorthinessConfig,
     "section_stall_cl_margin", STALL_MARGIN_DOMAIN,
     lambda value: load_section_polar(default_data_dir() / "airfoils" / "sd7037.toml", stall_margin=value)),
    ("wing.span_m", 0.0, SurfaceConfig, "span_m", SPAN_DOMAIN, None),
    ("wing.spar.thickness_cp_m", [0.0, 0.001], SparConfig, "thickness_cp_m", SPAR_SIZE_DOMAIN, None),
]


@pytest.mark.parametrize(("key", "value", "section", "name", "domain", "block_check"), SHARED_DOMAIN_PAIRS,
                         ids=[pair[0] for pair in SHARED_DOMAIN_PAIRS])
def test_a_value_the_block_rejects_fails_in_the_configuration(baseline, key, value, section, name, domain,
                                                              block_check):
    """One domain (issue 26, item 3): the configuration field is the block's domain object, the
    block rejects the value, and the configuration rejects it first with a ConfigError naming
    the dotted key and the block's allowed range."""
    assert field_domain(section, name) is domain
    with pytest.raises(ValueError):
        (block_check or (lambda v: domain.check(name, v[0] if isinstance(v, list) else v)))(value)
    with pytest.raises(ConfigError) as caught:
        baseline.with_overrides({key: value})
    assert caught.value.field.startswith(key)
    assert domain.describe() in str(caught.value)


def test_twist_control_point_count_is_the_geometry_blocks(baseline):
    """The geometry block needs >= 2 twist control points; the configuration's lists too."""
    with pytest.raises(DomainError, match="num_twist_cp"):
        LiftingSurfaceConfig(num_twist_cp=int(TWIST_CP_COUNT_DOMAIN.low) - 1)
    for surface in ("wing", "tail"):
        with pytest.raises(ConfigError, match=re.escape(f"{surface}.twist_cp_deg = [1.0]: needs at least 2")):
            baseline.with_overrides({f"{surface}.twist_cp_deg": [1.0]})


def test_an_airfoil_without_a_section_polar_fails_in_the_configuration(baseline):
    """The section polar is read (and checked by the polar's own rules) when the configuration
    is validated, not when the airframe is built."""
    with pytest.raises(ConfigError, match=r"tail\.airfoil = 'naca9999': no section polar .*shipped: naca0009, sd7037"):
        baseline.with_overrides({"tail.airfoil": "naca9999"})
    assert baseline.section_polar("wing").airfoil.lower().startswith("sd7037")
