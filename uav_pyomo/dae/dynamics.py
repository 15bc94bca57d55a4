"""Point-mass flight dynamics in the vertical plane, flight-path frame.

States: distance x, altitude h, airspeed V, flight-path angle gamma, battery energy used E and,
for an aircraft that burns fuel, the mass m.
Controls: angle of attack alpha, throttle (through the aircraft's thrust and battery power).
Thrust acts along the body axis, at alpha to the airspeed::

    dx/dt     = V cos(gamma)
    dh/dt     = V sin(gamma)
    m dV/dt   = T cos(alpha) - D - m g sin(gamma)
    m V dgamma/dt = L + T sin(alpha) - m g cos(gamma)
    dE/dt     = P_batt
    dm/dt     = -fuel_flow            (only with the mass state)

Assumptions: flat non-rotating Earth, constant g, no wind, quasi-steady aerodynamics (no pitch
dynamics: alpha is a control); the mass is constant over a phase unless the aircraft burns fuel.

:func:`point_mass_rates` is written once for Pyomo expressions and numpy arrays alike (pass the
matching ``cos``/``sin``), so the collocation model and the re-simulation share one statement of
the physics.
"""

from __future__ import annotations

STANDARD_GRAVITY_M_PER_S2 = 9.80665

STATE_NAMES = ("distance", "altitude", "airspeed", "flight_path_angle", "battery_energy_used")
CONTROL_NAMES = ("angle_of_attack", "throttle")
#: The optional state of an aircraft that burns fuel (kg), after ``STATE_NAMES``.
MASS_STATE = "mass"


def state_names(burns_fuel: bool) -> tuple[str, ...]:
    """The states of a phase: ``STATE_NAMES``, then ``MASS_STATE`` if the aircraft burns fuel."""
    return STATE_NAMES + (MASS_STATE,) if burns_fuel else STATE_NAMES


def point_mass_rates(airspeed, flight_path_angle, angle_of_attack, lift, drag, thrust,
                     battery_power, mass, gravity, cos, sin, fuel_flow=None):
    """Time derivatives of the states, in the order of :func:`state_names`.

    ``mass`` is the aircraft's mass (constant, or the mass state at that time); with a
    ``fuel_flow`` (kg/s) the rate of the mass state, ``-fuel_flow``, follows the others.
    """
    rates = (
        airspeed * cos(flight_path_angle),
        airspeed * sin(flight_path_angle),
        (thrust * cos(angle_of_attack) - drag) / mass - gravity * sin(flight_path_angle),
        (lift + thrust * sin(angle_of_attack) - mass * gravity * cos(flight_path_angle))
        / (mass * airspeed),
        battery_power,
    )
    return rates if fuel_flow is None else rates + (-fuel_flow,)
