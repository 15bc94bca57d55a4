"""Objectives beyond the built-in ones: a weighted sum of energy and time, or any state at the end.

An :class:`ObjectiveSpec` states the figure of merit of a scenario; the built-in objective name
the scenario is built with (``min_energy``, ...) still states the mission flown (phase, boundary
conditions, initialization), the spec only replaces what is minimised or maximised
(``ScenarioOptions(objective_spec=...)``; in a study description the ``objective`` table).

``kind = "weighted"``: ``J = w_E E / E_ref + w_t t / t_ref`` with E the battery energy used over
the phase (J) and t its duration (s), dimensionless, minimised. The reference scales make the
weights comparable: with the defaults (10 kJ, 60 s, the order of the default climb's optima)
equal weights trade a tenth of the energy against a tenth of the time (see the README for the
default climb's optima). The same objective times
``E_ref / w_E`` is ``E + P t`` with ``P = (w_t / t_ref) / (w_E / E_ref)`` (W), the power one second
of flight is worth: the weights state that price of time. A weighted form is kept rather than
``E + P t`` because ``w_E = 0`` reaches the minimum-time end, which no finite P does; as the
weights go from energy to time the optima trace the energy-time Pareto front of the mission.

``kind = "final"``: a state at the phase's end (tau = 1), one of :data:`FINAL_QUANTITIES`, or
the phase's duration, minimised or maximised in its own SI units.

A mission of several legs (:class:`~uav_pyomo.scenarios.mission.MissionScenario`) takes a spec
too (:meth:`ObjectiveSpec.mission_expression`): the weighted sum is over the whole mission (E the
battery energy of every leg, t the sum of the legs' durations); a final quantity is the state at
the end of the leg ``leg`` names (its phase name, ``leg1_climb``, or its index from 0; None: the
last leg), ``duration`` that leg's duration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import pyomo.environ as pyo

from uav_pyomo.config import ConfigError

u = pyo.units

#: What ``kind = "final"`` may take at the phase's end, with the units it is reported in.
FINAL_QUANTITIES = {"battery_energy_used": "J", "distance": "m", "altitude": "m", "airspeed": "m/s",
                    "flight_path_angle": "rad", "duration": "s"}
#: Reference scales of the weighted sum when none are given: the order of the default climb's
#: optima (TP, default data: about 9.6-10.1 kJ and 15-19 s).
DEFAULT_ENERGY_REF_J = 1.0e4
DEFAULT_TIME_REF_S = 60.0
OBJECTIVE_KINDS = ("weighted", "final")
SENSES = ("minimize", "maximize")
#: The terms of a weighted sum in its text form (:meth:`ObjectiveSpec.from_text`) and the fields
#: they set.
WEIGHTED_TERMS = {"energy": "energy_weight", "time": "time_weight", "energy_ref_J": "energy_ref_J",
                  "time_ref_s": "time_ref_s"}


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class ObjectiveSpec:
    """A scenario's figure of merit (see the module docstring).

    Attributes
    ----------
    kind : str
        ``'weighted'`` (energy and time) or ``'final'`` (a quantity at the phase's end).
    sense : str
        ``'minimize'`` or ``'maximize'``; a weighted sum is minimised only.
    quantity : str or None
        ``kind = 'final'`` only: one of :data:`FINAL_QUANTITIES`.
    energy_weight, time_weight : float or None
        ``kind = 'weighted'`` only: w_E, w_t >= 0, not both zero.
    energy_ref_J : float or None
        ``kind = 'weighted'`` only: E_ref (J), > 0; None: :data:`DEFAULT_ENERGY_REF_J`.
    time_ref_s : float or None
        ``kind = 'weighted'`` only: t_ref (s), > 0; None: :data:`DEFAULT_TIME_REF_S`.
    leg : str, int or None
        ``kind = 'final'`` of a mission of legs only: the leg at whose end the quantity is
        taken, its phase name (``'leg1_climb'``) or its index from 0 (checked against the legs
        by the mission); None: the last leg.

    Raises
    ------
    ConfigError
        Naming ``objective.<field>`` and what it allows.
    """

    kind: str
    sense: str = "minimize"
    quantity: str | None = None
    energy_weight: float | None = None
    time_weight: float | None = None
    energy_ref_J: float | None = None
    time_ref_s: float | None = None
    leg: str | int | None = None

    def __post_init__(self):
        if self.kind not in OBJECTIVE_KINDS:
            raise ConfigError("objective.kind", self.kind, f"allowed: {', '.join(OBJECTIVE_KINDS)}")
        if self.sense not in SENSES:
            raise ConfigError("objective.sense", self.sense, f"allowed: {', '.join(SENSES)}")
        if self.kind == "final":
            if not isinstance(self.quantity, str) or self.quantity not in FINAL_QUANTITIES:
                raise ConfigError("objective.quantity", self.quantity,
                                  f"required with kind 'final'; allowed: {', '.join(FINAL_QUANTITIES)}")
            for name in ("energy_weight", "time_weight", "energy_ref_J", "time_ref_s"):
                if getattr(self, name) is not None:
                    raise ConfigError(f"objective.{name}", getattr(self, name), "only with kind 'weighted'")
            if self.leg is not None and not (isinstance(self.leg, str) or
                                             (isinstance(self.leg, int) and not isinstance(self.leg, bool)
                                              and self.leg >= 0)):
                raise ConfigError("objective.leg", self.leg, "a leg's phase name (leg1_climb) or its index >= 0")
            return
        if self.quantity is not None:
            raise ConfigError("objective.quantity", self.quantity, "only with kind 'final'")
        if self.leg is not None:
            raise ConfigError("objective.leg", self.leg,
                              "only with kind 'final' (a weighted sum of a mission is over all its legs)")
        if self.sense != "minimize":
            raise ConfigError("objective.sense", self.sense, "a weighted sum of energy and time is "
                              "minimised: allowed: minimize")
        weights = (self.energy_weight, self.time_weight)
        for name, weight in zip(("energy_weight", "time_weight"), weights):
            if not (_number(weight) and weight >= 0):
                raise ConfigError(f"objective.{name}", weight,
                                  "required with kind 'weighted': a finite number >= 0")
        for name, default in (("energy_ref_J", DEFAULT_ENERGY_REF_J), ("time_ref_s", DEFAULT_TIME_REF_S)):
            value = getattr(self, name)
            if value is None:
                object.__setattr__(self, name, default)
            elif not (_number(value) and value > 0):
                raise ConfigError(f"objective.{name}", value, "None or a finite number > 0")
        if not any(weights):
            raise ConfigError("objective.energy_weight", self.energy_weight,
                              "energy_weight and time_weight may not both be 0")

    @property
    def units(self) -> str:
        """Units of the objective's value as ``summary.json`` writes them (``''``: the
        dimensionless weighted sum)."""
        return "" if self.kind == "weighted" else FINAL_QUANTITIES[self.quantity]

    def expression(self, phase):
        """The objective's Pyomo expression on ``phase`` (:class:`uav_pyomo.dae.phase.Phase`) and
        its sense (a spec naming a leg is refused by ``ScenarioOptions``)."""
        return self._expression(phase.final("battery_energy_used"), phase.block.duration, phase)

    def mission_expression(self, phases, leg_phase: str):
        """The objective's Pyomo expression over a mission and its sense.

        Parameters
        ----------
        phases : dict of str to Phase
            The mission's phases in flight order, the first starting at zero energy used.
        leg_phase : str
            The phase of the leg a final quantity is taken at
            (:func:`~uav_pyomo.scenarios.mission.objective_leg`).
        """
        mission_time = sum(phase.block.duration for phase in phases.values())
        last = list(phases.values())[-1]
        return self._expression(last.final("battery_energy_used"), mission_time, phases[leg_phase])

    def _expression(self, energy, time, phase):
        """The weighted sum of ``energy`` (J) and ``time`` (s), or the final quantity of ``phase``."""
        if self.kind == "weighted":
            return (self.energy_weight * energy / (self.energy_ref_J * u.J)
                    + self.time_weight * time / (self.time_ref_s * u.s)), self.sense
        if self.quantity == "duration":
            return phase.block.duration, self.sense
        return phase.final(self.quantity), self.sense

    def describe(self) -> str:
        """The objective in words, e.g. ``'maximize final airspeed (m/s)'``."""
        if self.kind == "weighted":
            return (f"minimize {self.energy_weight:g} E / {self.energy_ref_J:g} J + "
                    f"{self.time_weight:g} t / {self.time_ref_s:g} s")
        what = "duration" if self.quantity == "duration" else f"final {self.quantity}"
        of = "" if self.leg is None else f" of leg {self.leg}"
        return f"{self.sense} {what}{of} ({self.units})"

    def to_dict(self) -> dict:
        """The fields that apply to the kind, resolved (the form :meth:`from_dict` reads back)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}

    @classmethod
    def from_text(cls, text: str, sense: str = "minimize") -> "ObjectiveSpec":
        """The spec of its text form (the command line's ``--minimize`` / ``--maximize``).

        Parameters
        ----------
        text : str
            A quantity of :data:`FINAL_QUANTITIES` (``"airspeed"``: that state at the phase's
            end), or a weighted sum as comma-separated ``term=number`` pairs of
            :data:`WEIGHTED_TERMS` (``"energy=0.5,time=0.5"``, optionally ``energy_ref_J=``,
            ``time_ref_s=``); a weight left out is 0.
        sense : str
            ``'minimize'`` or ``'maximize'``.

        Raises
        ------
        ConfigError
            Naming ``objective.<field>``: an unknown quantity or term, a term given twice, a
            value that is not a number, or what the spec itself rejects.
        """
        if "=" not in text:
            return cls(kind="final", quantity=text.strip(), sense=sense)
        values = {"energy_weight": 0.0, "time_weight": 0.0}
        given = set()
        for term in text.split(","):
            name, _, number = (part.strip() for part in term.partition("="))
            if name not in WEIGHTED_TERMS:
                raise ConfigError(f"objective.{name}", term.strip(),
                                  f"unknown term of a weighted sum; allowed: {', '.join(WEIGHTED_TERMS)}")
            if name in given:
                raise ConfigError(f"objective.{WEIGHTED_TERMS[name]}", text, f"{name} given twice")
            given.add(name)
            try:
                values[WEIGHTED_TERMS[name]] = float(number)
            except ValueError:
                raise ConfigError(f"objective.{WEIGHTED_TERMS[name]}", number, "must be a number") from None
        return cls(kind="weighted", sense=sense, **values)

    @classmethod
    def from_dict(cls, data) -> "ObjectiveSpec":
        """The spec of a table of its fields.

        Raises
        ------
        ConfigError
            Naming ``objective.<key>`` for an unknown key or a bad value.
        """
        allowed = [f.name for f in fields(cls)]
        for key in data:
            if key not in allowed:
                raise ConfigError(f"objective.{key}", data[key], f"unknown key; allowed: {', '.join(allowed)}")
        if "kind" not in data:
            raise ConfigError("objective.kind", None, f"required; allowed: {', '.join(OBJECTIVE_KINDS)}")
        return cls(**data)
