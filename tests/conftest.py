"""Shared test configuration: test kinds, worker groups, and fixtures used by several files.

Kinds (markers, one per test file, listed here so that each file's kind is stated once):

- ``unit``: functions and small blocks against closed forms or stored numbers, seconds in all;
- ``component``: one discipline block, the solver path or the trajectory layer on small models;
- ``integration``: scenarios, the command line and the installed package end to end.

``slow`` marks the long tests inside any kind (set in the files); ``pytest -m "not slow"`` builds
no full scenario. Tests run on one worker per core (pytest-xdist ``loadgroup``): a file's tests
stay on one worker, so that its session fixtures (solved scenarios) are shared as in a serial
run, except the scenario tests, whose climbs and cruises are two groups on two workers; files that
share a session fixture's results are one group (``SHARED_GROUPS``).

Fixtures (below the hook): the OpenAeroStruct wing aerostructure and its reference data
(``wing_aerostructure``, ``oas_aerostruct_cases``, ``oas_aerostruct_case``, ``oas_optimization``)
the derivative comparisons of the solver tests (``compare_derivatives``, ``dense_matrix``,
``row_scaled_difference``, and ``compared_once``, the comparisons that several template tests
read), the wing meshes of the template tests (``kernel_mesh``), and the solve of any test that
ends in an optimum (``solve_and_certify``: optimal termination and the independent KKT
certificate, asserted in one place; ``certified_once``, the same solve shared by several tests).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pyomo.environ as pyo
import pytest

from uav_pyomo.blocks.aerostructure import AerostructureConfig, build_aerostructure
from uav_pyomo.blocks.geometry import LiftingSurfaceConfig
from uav_pyomo.blocks.structures import SparMaterial, TubeSparConfig
from uav_pyomo.solver import KKTReport, assert_kkt, solve
from uav_pyomo.solver.nlp import CasadiNLP
from uav_pyomo.solver.templates import DEFAULT_MIN_TEMPLATE_SIZE

KINDS = {
    "unit": ("test_atmosphere.py", "test_config.py", "test_conventions.py", "test_geometry.py",
             "test_mass_balance.py", "test_propulsion.py", "test_evaluation.py",
             "test_section_polar.py", "test_standard_atmosphere.py", "test_interpolation.py"),
    "component": ("test_vlm.py", "test_vlm_rotation.py", "test_structures.py", "test_transfer.py",
                  "test_aerostruct_linear.py", "test_aerostruct_optimization.py",
                  "test_solver.py", "test_family_tape.py", "test_templates.py",
                  "test_row_templates.py",
                  "test_template_declarations.py", "test_jacobian.py", "test_diagnostics.py",
                  "test_dynamics.py", "test_sensitivity.py", "test_resimulation.py",
                  "test_trajectory.py", "test_mass_state.py", "test_results.py", "test_wing_case.py",
                  "test_tail_structure.py", "test_trajectory_interface.py"),
    "integration": ("test_scenarios.py", "test_cli.py", "test_interruption.py",
                    "test_packaging.py", "test_studies.py", "test_examples.py",
                    "test_requirements_check.py", "test_free_altitude_cruise.py",
                    "test_airframe_components.py", "test_level_leg.py",
                    "test_study_description.py", "test_objectives.py", "test_cli_components.py",
                    "test_mission_legs.py"),
}
KIND_OF_FILE = {name: kind for kind, names in KINDS.items() for name in names}
#: Files that share session fixtures (``compared_once``, ``certified_once``): one worker group, so
#: that what they share is computed once.
SHARED_GROUPS = {"test_templates.py": "templates", "test_template_declarations.py": "templates"}
#: The scenario tests of the cruise (range) objective: their own worker group.
CRUISE_WORDS = ("max_range", "cruise")


def pytest_collection_modifyitems(config, items):
    for item in items:
        name = item.path.name
        kind = KIND_OF_FILE.get(name)
        if kind is None:
            raise pytest.UsageError(f"{name}: add it to one of the kinds in tests/conftest.py")
        item.add_marker(getattr(pytest.mark, kind))
        group = SHARED_GROUPS.get(name, name)
        if name == "test_scenarios.py":
            group += "::cruise" if any(w in item.nodeid for w in CRUISE_WORDS) else "::climb"
        item.add_marker(pytest.mark.xdist_group(group))


# ---------------------------------------------------------------------------------------------
# Fixtures shared by several files
# ---------------------------------------------------------------------------------------------

DATA = Path(__file__).parent / "data"
#: OpenAeroStruct's analyses of wing (a) (``aerostruct.json``), one entry per case in "cases".
OAS_AEROSTRUCT_CASES = json.loads((DATA / "oas_aerostruct_cases.json").read_text())


@dataclass(frozen=True)
class WingAerostructure:
    """OpenAeroStruct's wing (a) aerostructure as the tests pose it (``wing_aerostructure``).

    The wing has 3 twist control points, the tube spar one radius and 3 wall-thickness control
    points and no limit on its radius (OpenAeroStruct's problems have none). ``data`` arguments
    are the reference files' dictionaries (``oas_aerostruct_cases.json``,
    ``oas_optimization.json``).

    Attributes
    ----------
    point : str
        The one flight condition of the models.
    """

    point: str = "point"

    @staticmethod
    def material(data) -> SparMaterial:
        """The spar material of a reference file (``material_al_oas``)."""
        m = data["material_al_oas"]
        return SparMaterial(m["E"], m["G"], m["mrho"], m["yield"], m["safety_factor"])

    def config(self, num_x, num_y, data, failure="ks", coupling="nonlinear"):
        """The aerostructure's options on a ``num_x`` x ``num_y`` wing mesh (``num_y`` the
        full-span node count); ``failure`` and ``coupling`` as in the block configs."""
        airfoil = data["airfoil"]
        spar = TubeSparConfig(num_nodes=(num_y + 1) // 2, material=self.material(data),
                              num_radius_cp=1, num_thickness_cp=3, failure=failure,
                              ks_rho=data["ks_rho"])
        return AerostructureConfig(
            wing=LiftingSurfaceConfig(num_x, num_y, num_twist_cp=3), spar=spar, coupling=coupling,
            k_lam=airfoil["k_lam"], c_max_t=airfoil["c_max_t"], spar_within_airfoil=False)

    def build(self, num_x, num_y, data, failure="ks", coupling="nonlinear", config=None):
        """One flight condition of the wing aerostructure with the lift requirement.

        Parameters
        ----------
        num_x, num_y, data, failure, coupling
            As in :meth:`config`.
        config : AerostructureConfig, optional
            Used instead of :meth:`config`'s.

        Returns
        -------
        pyomo ConcreteModel
            :func:`~uav_pyomo.blocks.aerostructure.build_aerostructure` in ``m.aero``;
            ``lift_balance`` (``L = n W``, ``W = (W0 + m_spar) g``, no weight relief) and a
            deactivated ``spar_mass_objective`` (kg). Every input Var but the spar's radius and
            wall-thickness control points is fixed at the reference values (twist 0, alpha
            5 deg, load factor 1); studies free what they design.
        """
        m = pyo.ConcreteModel()
        m.aero = pyo.Block()
        config = config or self.config(num_x, num_y, data, failure, coupling)
        a = build_aerostructure(m.aero, [self.point], config)
        w, s, v = a.wing, a.spar, a.vlm
        m.empty_mass = pyo.Var(units=pyo.units.kg, doc="Aircraft mass without the spar, W0")
        m.gravity = pyo.Param(initialize=data["g_m_s2"], units=pyo.units.m / pyo.units.s**2,
                              doc="Gravitational acceleration")
        m.weight = pyo.Expression(expr=(m.empty_mass + s.spar_mass) * m.gravity,
                                  doc="W = (W0 + m_spar) g (N)")
        m.lift_balance = pyo.Constraint(
            a.conditions, rule=lambda m, c: m.aero.vlm.lift[c] == m.aero.load_factor[c] * m.weight,
            doc="Lift equals the load factor times the weight")
        m.spar_mass_objective = pyo.Objective(expr=s.spar_mass / pyo.units.kg, doc="Spar mass (kg)")
        m.spar_mass_objective.deactivate()

        wing, airfoil = data["wing_a"], data["airfoil"]
        for var, value in ((w.span, wing["span"]), (w.root_chord, wing["root_chord"]),
                           (w.taper, wing["taper"]), (w.sweep, math.radians(wing["sweep"])),
                           (w.dihedral, math.radians(wing["dihedral"])),
                           (w.t_over_c, airfoil["t_over_c"]), (w.spar_position, data["fem_origin"]),
                           (w.x_offset, 0.0), (w.z_offset, 0.0), (v.cd0, airfoil["CD0"]),
                           (m.empty_mass, data["W0_kg"])):
            var.fix(value)
        w.twist_cp.fix(0.0)
        flight = data["flight_condition"]
        for var, value in ((v.alpha, math.radians(5.0)), (v.airspeed, flight["V_m_s"]),
                           (v.density, flight["rho_kg_m3"]),
                           (v.reynolds_per_length, flight["Re_per_m"]), (v.mach, flight["Mach"]),
                           (a.load_factor, 1.0)):
            var[self.point].fix(value)
        v.moment_reference.fix(0.0)
        s.max_radius.fix(1.0)
        return m


@pytest.fixture(scope="session")
def wing_aerostructure() -> WingAerostructure:
    """Builders of OpenAeroStruct's wing aerostructure (:class:`WingAerostructure`)."""
    return WingAerostructure()


@pytest.fixture(scope="session")
def oas_aerostruct_cases() -> dict:
    """The reference file ``oas_aerostruct_cases.json``: wing, spar, flight condition and cases."""
    return OAS_AEROSTRUCT_CASES


@pytest.fixture(params=sorted(OAS_AEROSTRUCT_CASES["cases"]))
def oas_aerostruct_case(request) -> tuple[str, dict]:
    """Each case of ``oas_aerostruct_cases.json`` in turn: its name and its reference numbers."""
    return request.param, OAS_AEROSTRUCT_CASES["cases"][request.param]


@pytest.fixture(scope="session")
def oas_optimization() -> dict:
    """The reference file ``oas_optimization.json``: OpenAeroStruct's spar-mass problem, optimum."""
    return json.loads((DATA / "oas_optimization.json").read_text())


def dense(rows, cols, values, shape) -> np.ndarray:
    """The dense matrix of coordinate entries (repeated entries add)."""
    matrix = np.zeros(shape)
    np.add.at(matrix, (rows, cols), values)
    return matrix


def scaled_difference(actual, expected, lower_triangle=False) -> float:
    """Largest ``|actual - expected|`` of an entry over the largest ``|expected|`` of its row.

    One matrix-wide scale would be blind to errors in small rows next to large ones (tube-spar
    stiffness ~1e10 beside aerodynamic coefficients ~1). ``lower_triangle``: the matrices hold
    the lower triangle of a symmetric one, and an entry's scale is the larger of its row's and
    its column's largest entry of the whole matrix. Rows of zeros compare absolutely.
    """
    magnitude = np.abs(expected)
    if lower_triangle:
        magnitude = np.maximum(magnitude, magnitude.T)
    row = magnitude.max(axis=1)
    scale = np.maximum(row[:, None], row[None, :]) if lower_triangle else row[:, None]
    return (np.abs(actual - expected) / np.where(scale > 0, scale, 1.0)).max()


def compare_at_random_points(model, n_points=3, min_template_size=DEFAULT_MIN_TEMPLATE_SIZE):
    """Templated and flat f, g, grad f, Jacobian and Hessian of ``model`` agree at ``n_points``
    random points near the initial point, and the derivative patterns are the same.

    The tolerance 1e-12 (about 5e3 machine epsilons of the row's scale) allows for the two
    paths summing the chain rule's terms in different orders.

    Returns
    -------
    flat, templated : CasadiNLP
        The two conversions of ``model``.
    """
    flat = CasadiNLP(model, templates=False)
    templated = CasadiNLP(model, templates=True, min_template_size=min_template_size)
    assert templated.template_blocks, "no template was detected"
    # The same variables and constraints; the variables may be ordered differently (templated
    # groups take their variables in group order): compare in the flat order.
    assert sorted(v.name for v in flat.variables) == sorted(v.name for v in templated.variables)
    assert [c.name for c in flat.constraints] == [c.name for c in templated.constraints]
    position = {id(v): k for k, v in enumerate(flat.variables)}
    to_flat = np.array([position[id(v)] for v in templated.variables])  # templated column -> flat

    def symmetric(rows, cols, values):
        lower = dense(to_flat[rows], to_flat[cols], values, (flat.n, flat.n))
        return lower + lower.T - np.diag(np.diag(lower))

    largest_hessian_entry = np.zeros((flat.n, flat.n))
    rng = np.random.default_rng(7)
    for _ in range(n_points):
        x = flat.initial_point() * (1 + 0.05 * rng.standard_normal(flat.n))
        x_templated = x[to_flat]
        lam = rng.standard_normal(flat.m)
        sigma = float(rng.uniform(0.5, 2.0))
        f_flat, g_flat = flat.objective_and_constraints(x)
        g_flat = g_flat.copy()
        f_tpl, g_tpl = templated.objective_and_constraints(x_templated)
        assert f_tpl == pytest.approx(f_flat, rel=1e-12)
        assert g_tpl == pytest.approx(g_flat, rel=1e-12, abs=1e-14 * np.abs(g_flat).max())
        grad_flat = flat.objective_gradient(x).copy()
        grad_tpl = np.empty(flat.n)
        grad_tpl[to_flat] = templated.objective_gradient(x_templated)
        assert np.abs(grad_tpl - grad_flat).max() <= 1e-12 * np.abs(grad_flat).max()
        shape_j = (flat.m, flat.n)
        jac_flat = dense(flat.jacobian_rows, flat.jacobian_cols, flat.jacobian_values(x), shape_j)
        jac_tpl = dense(templated.jacobian_rows, to_flat[templated.jacobian_cols],
                        templated.jacobian_values(x_templated), shape_j)
        assert scaled_difference(jac_tpl, jac_flat) <= 1e-12
        lower_flat = dense(flat.hessian_rows, flat.hessian_cols, flat.hessian_values(x, sigma, lam),
                           (flat.n, flat.n))
        hess_flat = lower_flat + lower_flat.T - np.diag(np.diag(lower_flat))
        hess_tpl = symmetric(templated.hessian_rows, templated.hessian_cols,
                             templated.hessian_values(x_templated, sigma, lam))
        assert scaled_difference(hess_tpl, hess_flat) <= 1e-12
        largest_hessian_entry = np.maximum(largest_hessian_entry,
                                           np.maximum(np.abs(hess_flat), np.abs(hess_tpl)))
    # Same sparsity: the templated patterns hold exactly the flat structural nonzeros.
    assert set(zip(flat.jacobian_rows, flat.jacobian_cols)) == set(
        zip(templated.jacobian_rows, to_flat[templated.jacobian_cols]))
    # The Hessian patterns: the same but for entries zero at every sampled point in both paths
    # (seen since the templated conversion orders the variables differently: a few structural
    # zeros are kept by one path's symbolic sparsity and not the other's; not investigated).
    flat_hessian = {tuple(sorted(entry)) for entry in zip(flat.hessian_rows, flat.hessian_cols)}
    templated_hessian = {tuple(sorted(entry)) for entry in zip(to_flat[templated.hessian_rows],
                                                                to_flat[templated.hessian_cols])}
    for row, col in flat_hessian ^ templated_hessian:
        assert largest_hessian_entry[row, col] == 0.0, (row, col)
    return flat, templated


@pytest.fixture(scope="session")
def dense_matrix():
    """:func:`dense`: coordinate entries to a dense matrix."""
    return dense


@pytest.fixture(scope="session")
def row_scaled_difference():
    """:func:`scaled_difference`: the largest entry difference relative to its row's scale."""
    return scaled_difference


@pytest.fixture(scope="session")
def compare_derivatives():
    """:func:`compare_at_random_points`: templated against flat derivatives of a model."""
    return compare_at_random_points


def _call_key(build, arguments, options=None, **keywords) -> tuple:
    """A hashable key of one call ``build(*arguments)`` and its options (module-level builders)."""
    return (build.__module__, build.__qualname__, tuple(arguments),
            tuple(sorted((options or {}).items())), tuple(sorted(keywords.items())))


@pytest.fixture(scope="session")
def compared_once():
    """:func:`compare_at_random_points` of a built model, done once per worker for every test
    that compares the same model the same way (the template test files, one worker group).

    ``compared_once(build, arguments, n_points=..., min_template_size=...)`` builds
    ``build(*arguments)``, compares it (the comparison's assertions run on the first call) and
    returns its ``(flat, templated)`` conversions; later calls with the same builder, arguments
    and settings return the same conversions. Callers read them, never change them.
    """
    comparisons = {}

    def compared(build, arguments, n_points=3, min_template_size=DEFAULT_MIN_TEMPLATE_SIZE):
        key = _call_key(build, arguments, n_points=n_points, min_template_size=min_template_size)
        if key not in comparisons:
            comparisons[key] = compare_at_random_points(build(*arguments), n_points=n_points,
                                                        min_template_size=min_template_size)
        return comparisons[key]

    return compared


class KernelMesh(NamedTuple):
    """A wing mesh of the template tests and the smallest group that becomes a kernel on it."""

    num_x: int
    num_y: int
    min_template_size: int


@pytest.fixture(params=[
    pytest.param(KernelMesh(2, 9, 8), id="coarse 2x9"),
    pytest.param(KernelMesh(3, 11, DEFAULT_MIN_TEMPLATE_SIZE), id="3x11", marks=pytest.mark.slow)])
def kernel_mesh(request) -> KernelMesh:
    """Each wing mesh of the template tests: 2 x 9 nodes, whose influence groups (8 to 12
    same-shaped entries) become kernels from 8 entries, quick; 3 x 11, the coarsest mesh with
    kernels of the default size, slow."""
    return request.param


class CertifiedSolve(NamedTuple):
    """What :func:`solve_and_certify` returns.

    Attributes
    ----------
    results : CyipoptCasadiResults
        IPOPT's results (termination, iterations, multipliers).
    certificate : KKTReport
        The independent KKT certificate of the optimum, within the tolerances asked for.
    report : object
        What the problem's own ``solve`` returned: a trajectory problem's ``SolveReport``
        (objective value, message); for a Pyomo model or a scenario, ``results`` again.
    """

    results: Any
    certificate: KKTReport
    report: Any


def certified_solve(problem, options: dict | None = None, *, feasibility_tol: float = 1e-6,
                    stationarity_tol: float = 1e-6, complementarity_tol: float = 1e-6,
                    **solve_arguments) -> CertifiedSolve:
    """Solve ``problem`` and assert that IPOPT ended optimal and that the optimum passes the
    independent KKT certificate (:func:`uav_pyomo.solver.assert_kkt`).

    Parameters
    ----------
    problem : pyomo Block, Scenario or trajectory problem
        A Pyomo model, solved with :func:`uav_pyomo.solver.solve`; or any object with a
        ``model`` and a ``solve(options=...)`` method (a :class:`~uav_pyomo.scenarios.problems.
        Scenario`, initialised; a problem of :mod:`uav_pyomo.dae.trajectory`, whose report must
        also say ``optimal``).
    options : dict, optional
        IPOPT options of the solve (None: the solve's own defaults).
    feasibility_tol, stationarity_tol, complementarity_tol : float
        The certificate's tolerances (:func:`~uav_pyomo.solver.assert_kkt`'s defaults, 1e-6).
    **solve_arguments
        Further arguments of :func:`uav_pyomo.solver.solve` (``templates``,
        ``min_template_size``, ...); for a Pyomo model only.

    Returns
    -------
    CertifiedSolve
        The results, the certificate and the solve's own report.
    """
    if isinstance(problem, pyo.Block):
        model = problem
        report = results = solve(model, options=options, **solve_arguments)
    else:
        if solve_arguments:
            raise TypeError(f"solve arguments {sorted(solve_arguments)} apply to a Pyomo model only")
        model = problem.model
        report = problem.solve(options=options)
        results = getattr(report, "results", report)
        if hasattr(report, "optimal"):
            assert report.optimal, report.message
    assert pyo.check_optimal_termination(results), results.solver.termination_condition
    certificate = assert_kkt(model, results, feasibility_tol=feasibility_tol,
                             stationarity_tol=stationarity_tol,
                             complementarity_tol=complementarity_tol)
    return CertifiedSolve(results, certificate, report)


@pytest.fixture(scope="session")
def solve_and_certify():
    """:func:`certified_solve`: solve, assert optimal termination and the KKT certificate."""
    return certified_solve


@pytest.fixture(scope="session")
def certified_once():
    """:func:`certified_solve` of a built Pyomo model, done once per worker for every test that
    solves the same model at the same settings (the template test files, one worker group).

    ``certified_once(build, arguments, options, **solve_arguments)`` builds ``build(*arguments)``,
    solves and certifies it on the first call and returns ``(model, CertifiedSolve)``; later calls
    with the same builder, arguments, options and solve arguments return the same pair. Callers
    read the optimum, never change the model.
    """
    solves = {}

    def certified(build, arguments, options=None, **solve_arguments):
        key = _call_key(build, arguments, options, **solve_arguments)
        if key not in solves:
            model = build(*arguments)
            solves[key] = model, certified_solve(model, options, **solve_arguments)
        return solves[key]

    return certified
