"""Template-aware derivatives must equal the flat path's: values, sparsity, iterations."""

import math
import sys
from pathlib import Path

import numpy as np
import pyomo.environ as pyo
import pytest
from pyomo.opt import check_optimal_termination

import uav_pyomo  # noqa: F401
from uav_pyomo.solver import assert_kkt, cyipopt_solver, solve
from uav_pyomo.solver.nlp import CasadiNLP
from uav_pyomo.solver.sparse_plan import (
    DenseColumnsPlan,
    PatternUnion,
    ProductPlan,
    number_keys,
    pattern,
    plan_product,
)
from uav_pyomo.solver.templates import DEFAULT_MIN_TEMPLATE_SIZE

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_aero import build_model as wing_and_tail  # noqa: E402
from bench_aerostruct import build_model as spar_mass_problem  # noqa: E402
from bench_solver import build_model as vortex_lattice_like  # noqa: E402
from uav_pyomo.config import load_config  # noqa: E402
from uav_pyomo.scenarios.airframe import AirframeOptions  # noqa: E402
from uav_pyomo.scenarios.problems import IPOPT_OPTIONS, ScenarioOptions  # noqa: E402
from uav_pyomo.scenarios.run import prepare  # noqa: E402


def curved_model(n=40):
    """Entries whose arguments are nonlinear named Expressions, used nonlinearly downstream.

    Exercises every chain-rule term: the argument Hessian d2(w'U)/dx2 (arguments nonlinear in
    x), L_aa (placeholders squared in the objective) and L_xa (placeholder times variable).
    """
    m = pyo.ConcreteModel()
    m.i = pyo.RangeSet(0, n - 1)
    m.p = pyo.Var(initialize=0.8, bounds=(0.2, 3.0))
    m.q = pyo.Var(initialize=1.3, bounds=(0.2, 3.0))
    m.y = pyo.Var(m.i, initialize=lambda m, i: 0.1 * (i % 7) - 0.2)
    m.node = pyo.Expression(m.i, rule=lambda m, i: m.p * pyo.cos(0.1 * i) + m.q**2 * i / n)
    m.kernel = pyo.Expression(
        m.i,
        rule=lambda m, i: pyo.exp(-m.node[i] * m.q) / (1 + m.node[(i + 1) % n] ** 2)
        + pyo.sin(m.p * m.node[i]) * (i + 1.0)
        + pyo.atan(m.node[i] * m.node[(i + 1) % n]) * pyo.sqrt(m.p**2 + m.q**2 + 0.1 * i)
        + pyo.cos(m.q * m.node[(i + 1) % n]) / (2 + pyo.tanh(m.node[i] - m.p) ** 2)
        + pyo.log(1 + m.node[i] ** 2) * pyo.exp(-0.01 * i * m.q),
    )
    m.balance = pyo.Constraint(
        m.i, rule=lambda m, i: m.kernel[i] * m.y[i] + m.y[i] ** 3 == 0.01 * (i - n / 2)
    )
    m.obj = pyo.Objective(
        expr=sum(m.kernel[i] ** 2 + (m.y[i] - 0.1) ** 2 for i in m.i) / n
        + (m.p - 1.1) ** 2 + (m.q - 0.9) ** 2
    )
    return m


def dense_system_model(n=12):
    """Rows ``sum_j K_ij(p, q) y_j`` of nonlinear kernel entries times variables (the shape of a
    circulation system), mixed with ordinary terms and a fixed variable, and the same sums
    squared in the objective: exercises the bilinear-sum bridge with ``L_ss``, ``L_xs`` and
    the second-derivative term ``E + E'`` all nonzero."""
    m = pyo.ConcreteModel()
    m.i = pyo.RangeSet(0, n - 1)
    m.p = pyo.Var(initialize=0.8, bounds=(0.2, 3.0))
    m.q = pyo.Var(initialize=1.3, bounds=(0.2, 3.0))
    m.y = pyo.Var(m.i, initialize=lambda m, i: 0.1 * (i % 5) - 0.15)
    m.y[n - 1].fix(0.05)  # a fixed variable's term is a constant coefficient, not bilinear
    m.entry = pyo.Expression(
        m.i, m.i,
        # every number differs from 0 and 1, so Pyomo simplifies no entry into another shape
        rule=lambda m, i, j: pyo.exp(-m.p * (abs(i - j) + 2) / n) * pyo.cos(m.q * (i + 2))
        / (1 + m.q**2 * (i - j + 0.5) ** 2) + pyo.sin(m.p * m.q * (j + 2)) / n
        + pyo.atan(m.p * (i - j + 0.5) / n) * pyo.sqrt(m.p**2 + m.q**2 + 0.1 * (j + 2))
        + pyo.log(1 + (m.q * (i + j + 2) / n) ** 2) * pyo.exp(-0.01 * (i + 2) * m.q)
        / (2 + pyo.tanh(m.p - m.q) ** 2),
    )
    m.system = pyo.Constraint(
        # diagonally dominant: a well-posed system, so the solve path does not hinge on rounding
        m.i, rule=lambda m, i: sum(m.entry[i, j] * m.y[j] for j in m.i) / n + (2 + m.p) * m.y[i]
        + m.p * m.y[i] ** 2 == 0.02 * (i - n / 3))
    m.obj = pyo.Objective(
        expr=sum((sum(m.y[j] * m.entry[i, j] for j in m.i) - m.q * m.y[i]) ** 2 for i in m.i)
        + (m.p - 1.1) ** 2 + (m.q - 0.9) ** 2 + sum(m.y[i] ** 2 for i in m.i)
    )
    return m


#: IPOPT's options of the free-planform VLM solves (the same in test_template_declarations.py, whose
#: declared solve is this file's templated one).
VLM_SOLVE_OPTIONS = {"tol": 1e-8}


def _objective_value(model):
    return pyo.value(next(model.component_data_objects(pyo.Objective, active=True)))


def _solve_both_ways(flat_model, templated_model, options, solve_and_certify,
                     min_template_size=DEFAULT_MIN_TEMPLATE_SIZE):
    """Solve two copies of one initialised model, flat and templated: both end optimal, pass
    the KKT certificate (``solve_and_certify``) and take as many iterations.

    Parameters
    ----------
    flat_model, templated_model : pyomo ConcreteModel
        Two separately built, identical models.
    options : dict
        IPOPT options of both solves.
    solve_and_certify : callable
        The fixture of ``tests/conftest.py``.
    min_template_size : int
        Smallest group of same-shaped entries that becomes a kernel in the templated solve.

    Returns
    -------
    flat, templated : float
        The active objective at each optimum.
    """
    objectives, iterations = [], []
    for model, templates in ((flat_model, False), (templated_model, True)):
        results = solve_and_certify(model, options, templates=templates,
                                    min_template_size=min_template_size).results
        objectives.append(_objective_value(model))
        iterations.append(results.solver.iterations)
    assert iterations[1] == iterations[0]
    return tuple(objectives)


def test_vortex_lattice_like_derivatives_equal_flat(compare_derivatives):
    _, templated = compare_derivatives(vortex_lattice_like(12, 3))
    block = templated.template_blocks[0]
    assert block.n_entries == 144 and block.name == "aic"
    assert block.n_arguments == 2  # span and chord, each occurrence deduplicated


def test_nonlinear_arguments_and_placeholders_equal_flat(compare_derivatives):
    _, templated = compare_derivatives(curved_model())
    assert [b.name for b in templated.template_blocks] == ["kernel"]


def test_entries_reading_one_argument_in_two_roles_equal_flat(compare_derivatives):
    """Two named Expressions that are the same variable give an entry two slots of one distinct
    argument: the kernel's mixed second derivative of the two slots lands on the diagonal of the
    argument-space Hessian, which is assembled from the kernels' lower triangles."""
    n = 40
    m = pyo.ConcreteModel()
    m.i = pyo.RangeSet(0, n - 1)
    m.p = pyo.Var(initialize=0.8, bounds=(0.2, 3.0))
    m.q = pyo.Var(initialize=1.3, bounds=(0.2, 3.0))
    m.left = pyo.Expression(m.i, rule=lambda m, i: m.q)
    m.right = pyo.Expression(m.i, rule=lambda m, i: m.q)
    m.node = pyo.Expression(m.i, rule=lambda m, i: m.p * (1 + 0.01 * i))
    m.kernel = pyo.Expression(
        m.i,
        rule=lambda m, i: pyo.exp(-m.left[i] * m.right[i] * m.node[i]) * pyo.sin(m.left[i] + 0.1 * i)
        + (m.right[i] - m.node[i]) ** 3 * pyo.cos(m.left[i] * m.node[i])
        + pyo.atan(m.left[i] / (1 + m.right[i] ** 2)) * pyo.sqrt(m.node[i] ** 2 + m.right[i] ** 2)
        + pyo.log(1 + m.left[i] ** 2 * m.node[i] ** 2) / (2 + pyo.tanh(m.right[i] - m.node[i]) ** 2),
    )
    m.y = pyo.Var(m.i, initialize=lambda m, i: 0.1 * (i % 7) - 0.2)
    m.balance = pyo.Constraint(
        m.i, rule=lambda m, i: m.kernel[i] * m.y[i] + m.y[i] ** 3 == 0.01 * (i - n / 2))
    m.obj = pyo.Objective(expr=sum(m.kernel[i] ** 2 for i in m.i) / n + (m.p - 1.1) ** 2)
    _, templated = compare_derivatives(m)
    bridge = templated.templated_derivatives
    assert [b.name for b in templated.template_blocks] == ["kernel"]
    # three slots per entry: its node, and q as the left and as the right argument
    assert bridge.nu == 3 * (bridge.nv - 1)


def test_free_planform_wing_and_tail_vlm_equals_flat(kernel_mesh, compared_once):
    """The vortex-lattice block with the wing planform free (span, chord, taper, sweep, twist)
    and a tail, two conditions sharing the body-fixed wake: AIC . n and force influence of
    both surfaces (mutual interference) become kernels; everything else stays flat."""
    _, templated = compared_once(wing_and_tail, (kernel_mesh.num_x, kernel_mesh.num_y, 2, "free"),
                                 n_points=2, min_template_size=kernel_mesh.min_template_size)
    names = {b.name for b in templated.template_blocks}
    assert names == {"aero.surface[wing].aic", "aero.surface[wing].force_influence"}


@pytest.mark.slow
def test_free_planform_vlm_kernels_hold_most_influence_entries():
    """On the 3 x 11 wing and its tail, kernels of the default size hold most influence
    entries (the conversion only; its derivatives in the test above)."""
    templated = CasadiNLP(wing_and_tail(3, 11, 2, "free"))
    # 10 wing collocation / force points, 12 rings (tail rings included), 3 force components;
    # the tail's 2 x 12 entries per component are too few for a kernel; shapes met fewer than
    # 32 times (rings next to the plane of symmetry, own bound segments) stay flat
    assert sum(b.n_entries for b in templated.template_blocks) >= 0.6 * 10 * 12 * 4


def test_free_planform_vlm_same_iterations_as_flat(kernel_mesh, solve_and_certify, certified_once):
    """Flat and templated solves of the free-planform wing and tail: as many iterations, the
    same optimum (the templated solve is shared with test_template_declarations.py)."""
    arguments, size = (kernel_mesh.num_x, kernel_mesh.num_y, 2, "free"), kernel_mesh.min_template_size
    flat_model = wing_and_tail(*arguments)
    flat = solve_and_certify(flat_model, VLM_SOLVE_OPTIONS, templates=False, min_template_size=size)
    templated_model, templated = certified_once(wing_and_tail, arguments, VLM_SOLVE_OPTIONS,
                                                min_template_size=size)
    assert templated.results.solver.iterations == flat.results.solver.iterations
    assert _objective_value(templated_model) == pytest.approx(_objective_value(flat_model), rel=1e-10)


def test_bilinear_sums_equal_flat(compare_derivatives):
    n = 12
    _, templated = compare_derivatives(dense_system_model(n))
    sums = templated.bilinear_sums
    # one sum per constraint row and one per objective term, each over the n - 1 free y
    assert sums.n_sums == 2 * n and sums.n_terms == 2 * n * (n - 1)


def test_bilinear_sums_same_iterations_and_kkt():
    flat_model, templated_model = dense_system_model(), dense_system_model()
    flat = solve(flat_model, options={"tol": 1e-9}, templates=False)
    templated = solve(templated_model, options={"tol": 1e-9})
    assert check_optimal_termination(flat) and check_optimal_termination(templated)
    assert templated.solver.iterations == flat.solver.iterations
    assert pyo.value(templated_model.obj) == pytest.approx(pyo.value(flat_model.obj), rel=1e-10)
    assert_kkt(templated_model, templated)


def test_small_groups_stay_flat():
    nlp = CasadiNLP(curved_model(n=10))
    assert nlp.template_blocks == []


def test_solve_takes_min_template_size(monkeypatch):
    """``solve`` and the solver plugin pass ``min_template_size`` to the conversion: the 40
    kernel entries of the curved model make a kernel with 8, none with 41."""
    built = []
    original = cyipopt_solver.CasadiNLP

    def recording(*args, **kwargs):
        built.append(original(*args, **kwargs))
        return built[-1]

    monkeypatch.setattr(cyipopt_solver, "CasadiNLP", recording)
    for size, kernels in ((8, ["kernel"]), (41, [])):
        assert check_optimal_termination(solve(curved_model(), min_template_size=size))
        assert [b.name for b in built[-1].template_blocks] == kernels
    plugin = pyo.SolverFactory("cyipopt_casadi")
    assert check_optimal_termination(plugin.solve(curved_model(), min_template_size=41))
    assert built[-1].template_blocks == []


@pytest.mark.parametrize("size", [0, -3, 2.5, True, "8"])
def test_min_template_size_is_validated(size):
    model = curved_model(n=10)
    with pytest.raises(ValueError, match="min_template_size must be a positive integer"):
        solve(model, min_template_size=size)
    with pytest.raises(ValueError, match="min_template_size must be a positive integer"):
        CasadiNLP(model, min_template_size=size)


# The (12, 3) case: the (16, 2) path crosses a near-singular stretch (step 1.3e-4, dual
# infeasibility 1e8) where derivative rounding at 1e-16 moves the iterates at 1e-9 after seven
# iterations, so its iteration count is a property of the rounding, not of the derivatives.
@pytest.mark.parametrize("build", [lambda: vortex_lattice_like(12, 3), curved_model])
def test_same_iterations_and_optimum_as_flat(build, solve_and_certify):
    flat, templated = _solve_both_ways(build(), build(), {"tol": 1e-9}, solve_and_certify)
    assert templated == pytest.approx(flat, rel=1e-10)


#: The coarsest mesh of the spar-mass problem with kernels of the default size: at 3 x 9 nodes
#: the influence-coefficient groups have at most 24 entries, at 2 x 11 (one chordwise panel)
#: none reaches 32 (the slow solves below; ``kernel_mesh`` for the derivatives).
AEROSTRUCTURE_MESH = (3, 11)
#: Kernels of each coupling: influence coefficients on the deformed mesh ('nonlinear', with the
#: freestream wake of OpenAeroStruct, whose legs follow alpha) or of the jig mesh's collocation
#: points ('linear', body-fixed wake), and the force influence in both.
AEROSTRUCTURE_KERNELS = {"nonlinear": {"aic", "force_influence", "collocation_wake_influence_from_wing",
                                       "force_wake_influence_from_wing"},
                         "linear": {"collocation_influence", "force_influence"}}


@pytest.mark.parametrize("coupling", sorted(AEROSTRUCTURE_KERNELS))
def test_aerostructure_derivatives_equal_flat(coupling, kernel_mesh, compared_once):
    """The spar-mass problem of the coupled wing (VLM, tube-spar FEM, load and displacement
    transfer, lift balance): only the wing's influence coefficients become kernels."""
    _, templated = compared_once(spar_mass_problem, (kernel_mesh.num_x, kernel_mesh.num_y, coupling),
                                 n_points=2, min_template_size=kernel_mesh.min_template_size)
    assert {b.name for b in templated.template_blocks} == {
        f"aero.vlm.surface[wing].{name}" for name in AEROSTRUCTURE_KERNELS[coupling]}
    assert all(b.n_entries >= kernel_mesh.min_template_size for b in templated.template_blocks)


@pytest.mark.slow
@pytest.mark.parametrize("coupling", sorted(AEROSTRUCTURE_KERNELS))
def test_aerostructure_same_iterations_and_optimum_as_flat(coupling, solve_and_certify):
    # tol 1e-9 bounds each optimum's scaled KKT error, so the masses agree to 1e-8 whatever the
    # rounding of the two derivative paths does to the iterates
    models = (spar_mass_problem(*AEROSTRUCTURE_MESH, coupling) for _ in range(2))
    flat, templated = _solve_both_ways(*models, {"tol": 1e-9}, solve_and_certify)
    assert templated == pytest.approx(flat, rel=1e-8)


#: The VLM surfaces of the scenario's airframe.
DTP_SURFACES = "airframe.aero.vlm.surface"


def small_dtp(nfe):
    """The minimum-energy DTP (design and trajectory free) on the tests' coarse mesh (wing 2 x 7
    nodes), ``nfe`` Radau elements, after the staged initialization."""
    options = ScenarioOptions(nfe=nfe, airframe=AirframeOptions(wing_mesh=(2, 7)))
    return prepare(load_config(), "DTP", "min_energy", options).model


@pytest.mark.slow
def test_small_dtp_derivatives_equal_flat(compare_derivatives):
    """The whole DTP NLP (dynamics, electric chain, mass, aerostructure at 3 nfe + 1 = 13 flight
    conditions, the steady start, the sizing pull-up and their static-margin twins) around its
    initialized point. At this size no group reaches the default kernel size, so kernels start at
    8 entries: the sectional lift coefficient of each surface (one entry per condition and strip,
    which the section polars read) and the wing's collocation influence become kernels."""
    _, templated = compare_derivatives(small_dtp(4), n_points=2, min_template_size=8)
    assert {b.name for b in templated.template_blocks} == {
        f"{DTP_SURFACES}[wing].sectional_cl", f"{DTP_SURFACES}[tail].sectional_cl",
        f"{DTP_SURFACES}[wing].collocation_influence"}


@pytest.mark.slow
def test_small_dtp_same_iterations_and_optimum_as_flat(solve_and_certify):
    """With 11 elements the flight conditions reach the default kernel size: each surface's
    sectional lift coefficient is a kernel in the solve."""
    templated_model = small_dtp(11)
    detected = CasadiNLP(templated_model, exact_hessian=False).template_blocks
    assert {b.name for b in detected} == {f"{DTP_SURFACES}[{s}].sectional_cl" for s in ("wing", "tail")}
    # the scenarios' tol 1e-8 bounds each optimum's scaled KKT error: the energies agree to 1e-7
    flat, templated = _solve_both_ways(small_dtp(11), templated_model, IPOPT_OPTIONS,
                                       solve_and_certify)
    assert templated == pytest.approx(flat, rel=1e-7)


def test_scaled_difference_sees_errors_in_small_rows(row_scaled_difference):
    expected = np.array([[1e10, 0.0], [3.0, 1.0]])
    actual = expected + np.array([[0.0, 0.0], [0.0, 1e-6]])
    assert row_scaled_difference(actual, expected) == pytest.approx(1e-6 / 3.0)
    # as the lower triangle of [[1e10, 3], [3, 1]]: the (1, 1) entry's scale is its row's 3, the
    # (1, 0) entry's the larger of rows 1 and 0, 1e10
    assert row_scaled_difference(actual, expected, lower_triangle=True) == pytest.approx(1e-6 / 3.0)
    assert row_scaled_difference(expected + np.array([[0.0, 0.0], [1.0, 0.0]]), expected,
                              lower_triangle=True) == pytest.approx(1e-10)


@pytest.mark.parametrize("density, kind", [(0.5, DenseColumnsPlan), (0.05, ProductPlan)],
                         ids=["dense columns", "pairs"])
def test_product_plans_match_dense_product(density, kind, dense_matrix):
    """Both kinds of plan: the product's values and exactly its structural pattern, a repeated
    entry of the left factor adding."""
    rng = np.random.default_rng(3)
    a = (rng.random((30, 20)) < 0.3) * rng.standard_normal((30, 20))
    b = (rng.random((20, 40)) < density) * rng.standard_normal((20, 40))
    ar, ac = np.nonzero(a)
    br, bc = np.nonzero(b)
    left_values = np.append(a[ar, ac], 0.5)
    ar, ac = np.append(ar, ar[0]), np.append(ac, ac[0])
    a[ar[0], ac[0]] += 0.5
    plan = plan_product(pattern(ar, ac, a.shape), pattern(br, bc, b.shape))
    assert isinstance(plan, kind)
    product = dense_matrix(plan.result.rows, plan.result.cols, plan(left_values, b[br, bc]),
                           (30, 40))
    assert product == pytest.approx(a @ b, abs=1e-14)
    structural = np.nonzero((a != 0).astype(int) @ (b != 0).astype(int))
    assert sorted(zip(plan.result.rows, plan.result.cols)) == sorted(zip(*structural))
    empty = plan_product(pattern([], [], a.shape), pattern(br, bc, b.shape))
    assert empty.result.nnz == 0 and empty(np.zeros(0), b[br, bc]).size == 0


@pytest.mark.parametrize("key_range", [50, 10**9])  # numbered by a table, by sorting
def test_key_numbering_equals_numpy_unique(key_range):
    keys = np.random.default_rng(5).integers(0, key_range, 400)
    distinct, positions = number_keys(keys, key_range)
    expected, inverse = np.unique(keys, return_inverse=True)
    assert np.array_equal(distinct, expected) and np.array_equal(positions, inverse.ravel())


def test_pattern_union_builds_lower_triangles(dense_matrix):
    full = pattern([0, 1, 2, 0], [1, 0, 2, 2], (3, 3))
    union = PatternUnion((3, 3), lower=True)
    union.add_term(full, "plus_transpose")
    union.add_term(pattern([2, 0], [0, 0], (3, 3)), "lower")
    target, (scatter_c, scatter_l) = union.finalize()
    values = np.zeros(target.nnz)
    scatter_c.add_into(values, np.array([1.0, 2.0, 3.0, 4.0]))
    scatter_l.add_into(values, np.array([5.0, 6.0]))
    dense = dense_matrix(target.rows, target.cols, values, (3, 3))
    expected = np.array([[6.0, 0, 0], [3.0, 0, 0], [9.0, 0, 6.0]])
    assert dense == pytest.approx(expected)
    assert math.isclose(dense.sum(), expected.sum())
