"""Declared templates (solver.templates, item 6): the same kernels and results as the automatic
walk and the flat path without walking every entry; wrong declarations fall back, malformed ones
are rejected with the field named."""

import sys
import warnings
from pathlib import Path

import numpy as np
import pyomo.environ as pyo
import pytest

import uav_pyomo  # noqa: F401
from uav_pyomo.solver.nlp import CasadiNLP
from uav_pyomo.solver.templates import (
    DECLARATION_ATTRIBUTE,
    DECLARATION_SAMPLES,
    TemplateDeclarationWarning,
    sample_positions,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_aero import WEIGHT_N, build_model as wing_and_tail  # noqa: E402
from bench_aerostruct import build_model as spar_mass_problem  # noqa: E402

N_ENTRIES = 80  # two groups of 40, above the default kernel size
#: IPOPT's options of the free-planform VLM solves (the same in test_templates.py, whose templated
#: solve is this file's declared one).
VLM_SOLVE_OPTIONS = {"tol": 1e-8}


def two_shape_model(n=N_ENTRIES, declare=True):
    """Entries of two shapes (even and odd index) built from named Expressions and two Vars, with
    the same numbers in every entry of a shape; declared with the parity as group label and the
    arguments in an order unlike the walk's."""
    m = pyo.ConcreteModel()
    m.i = pyo.RangeSet(0, n - 1)
    m.p = pyo.Var(initialize=0.8, bounds=(0.2, 3.0))
    m.q = pyo.Var(initialize=1.3, bounds=(0.2, 3.0))
    m.y = pyo.Var(m.i, initialize=lambda m, i: 0.1 * (i % 7) - 0.2)
    m.node = pyo.Expression(m.i, rule=lambda m, i: m.p * pyo.cos(0.1 * i) + m.q**2 * i / n)
    m.weight = pyo.Expression(m.i, rule=lambda m, i: 0.5 + 0.01 * i * m.p)
    m.kernel = pyo.Expression(m.i, rule=kernel)
    m.balance = pyo.Constraint(
        m.i, rule=lambda m, i: m.kernel[i] * m.y[i] + m.y[i] ** 3 == 0.01 * (i - n / 2),
        doc="kernel-weighted balance")
    m.obj = pyo.Objective(expr=sum(m.kernel[i] ** 2 + (m.y[i] - 0.1) ** 2 for i in m.i) / n
                          + (m.p - 1.1) ** 2 + (m.q - 0.9) ** 2)
    if declare:
        setattr(m.kernel, DECLARATION_ATTRIBUTE, {
            "groups": [i % 2 for i in m.i],
            "arguments": [[m.q, m.weight[i], m.node[(i + 1) % n], m.p, m.node[i]] for i in m.i]})
    return m


def kernel(m, i, offset=0.1):
    """Entry ``i`` of :func:`two_shape_model`; ``offset`` is one of its numbers."""
    here, there = m.node[i], m.node[(i + 1) % len(m.i)]
    damping = pyo.exp(-here * m.q) if i % 2 == 0 else pyo.exp(-here * m.q * m.p)
    return (damping / (1 + there**2) + pyo.sin(m.p * here) * m.weight[i]
            + pyo.atan(here * there) * pyo.sqrt(m.p**2 + m.q**2 + offset)
            + pyo.cos(m.q * there) / (2 + pyo.tanh(here - m.p) ** 2)
            + pyo.log(1 + here**2) * pyo.exp(-0.01 * m.q * m.weight[i]))


def declaration(component):
    return getattr(component, DECLARATION_ATTRIBUTE)


def without_declarations(model):
    """The model with every template declaration removed: the automatic walk's input."""
    for component in model.component_objects(pyo.Expression, descend_into=True):
        if hasattr(component, DECLARATION_ATTRIBUTE):
            delattr(component, DECLARATION_ATTRIBUTE)
    return model


def kernels(nlp):
    """What identifies the template blocks: component, entries, arguments, kernel size."""
    return sorted((b.name, b.n_entries, b.n_arguments, b.kernel.n_instructions())
                  for b in nlp.template_blocks)


def assert_same_functions(declared, automatic, n_points=2):
    """Declared and automatic paths: the same kernels, argument tables and patterns, hence the
    same f, g, grad f, Jacobian and Hessian values, bit for bit, at random points."""
    assert kernels(declared) == kernels(automatic)
    assert [v.name for v in declared.variables] == [v.name for v in automatic.variables]
    for attribute in ("jacobian_rows", "jacobian_cols", "hessian_rows", "hessian_cols"):
        assert np.array_equal(getattr(declared, attribute), getattr(automatic, attribute))
    rng = np.random.default_rng(11)
    for _ in range(n_points):
        x = automatic.initial_point() * (1 + 0.05 * rng.standard_normal(automatic.n))
        lam, sigma = rng.standard_normal(automatic.m), float(rng.uniform(0.5, 2.0))
        for nlp_values in (lambda nlp: nlp.objective_and_constraints(x)[1],
                           lambda nlp: nlp.objective_gradient(x), lambda nlp: nlp.jacobian_values(x),
                           lambda nlp: nlp.hessian_values(x, sigma, lam)):
            assert np.array_equal(nlp_values(declared).copy(), nlp_values(automatic).copy())
        assert declared.objective_and_constraints(x)[0] == automatic.objective_and_constraints(x)[0]


def test_declared_groups_equal_flat_with_a_sample_walked(compare_derivatives):
    _, declared = compare_derivatives(two_shape_model())
    assert declared.declaration_fallbacks == []
    assert [(b.name, b.n_entries) for b in declared.template_blocks] == [("kernel", N_ENTRIES // 2)] * 2
    assert declared.signature_walks["kernel"] == 2 * (DECLARATION_SAMPLES + 2)


def test_declared_groups_give_the_automatic_functions_and_iterations(solve_and_certify):
    assert_same_functions(CasadiNLP(two_shape_model()), CasadiNLP(two_shape_model(declare=False)))
    iterations, optima = [], []
    for model, templates in ((two_shape_model(), True), (two_shape_model(declare=False), True),
                             (two_shape_model(), False)):
        results = solve_and_certify(model, {"tol": 1e-9}, templates=templates).results
        iterations.append(results.solver.iterations)
        optima.append(pyo.value(model.obj))
    assert iterations[0] == iterations[1] == iterations[2]
    assert optima[0] == pytest.approx(optima[2], rel=1e-10) and optima[1] == pytest.approx(optima[2], rel=1e-10)


def test_vlm_declarations_equal_automatic_and_flat_with_a_sample_walked(kernel_mesh, compared_once):
    """The free-planform wing and tail: the declared aic and force influence give the automatic
    walk's kernels, flat-equal values and patterns, and only samples are walked (the comparison
    with the flat path is shared with test_templates.py)."""
    mesh, size = kernel_mesh[:2], kernel_mesh.min_template_size
    _, declared = compared_once(wing_and_tail, (*mesh, 2, "free"), n_points=2, min_template_size=size)
    assert declared.declaration_fallbacks == []
    automatic = CasadiNLP(without_declarations(wing_and_tail(*mesh, 2, "free")),
                          min_template_size=size)
    assert_same_functions(declared, automatic)
    for name in ("aero.surface[wing].aic", "aero.surface[wing].force_influence"):
        n_kernels = sum(b.name == name for b in declared.template_blocks)
        walked, walked_without = declared.signature_walks[name], automatic.signature_walks[name]
        assert 0 < walked <= n_kernels * (DECLARATION_SAMPLES + 2) < walked_without


def test_vlm_declared_solve_takes_the_automatic_iterations(kernel_mesh, solve_and_certify,
                                                           certified_once):
    """The declared and the automatic (declarations removed) templates: both optima fly, in as
    many iterations (the declared solve is shared with test_templates.py)."""
    mesh, size = kernel_mesh[:2], kernel_mesh.min_template_size
    declared = certified_once(wing_and_tail, (*mesh, 2, "free"), VLM_SOLVE_OPTIONS,
                              min_template_size=size)
    automatic_model = without_declarations(wing_and_tail(*mesh, 2, "free"))
    automatic = automatic_model, solve_and_certify(automatic_model, VLM_SOLVE_OPTIONS,
                                                   min_template_size=size)
    iterations = []
    for model, solved in (declared, automatic):
        for c in model.aero.conditions:  # the optimum flies: lift equals the weight
            assert pyo.value(model.aero.lift[c]) == pytest.approx(WEIGHT_N, rel=1e-8)
        iterations.append(solved.results.solver.iterations)
    assert iterations[0] == iterations[1]


@pytest.mark.parametrize("coupling, declared", [
    # the deformed wing with OpenAeroStruct's freestream wake: per-condition leg Expressions,
    # the angles of attack among their arguments
    ("nonlinear", ("aic", "force_influence", "collocation_wake_influence_from_wing",
                   "force_wake_influence_from_wing")),
    # panel rotations on the jig: vector collocation influence
    ("linear", ("collocation_influence", "force_influence"))])
def test_aerostructure_influence_is_declared(coupling, declared, kernel_mesh, compared_once):
    mesh, size = kernel_mesh[:2], kernel_mesh.min_template_size
    # the templated conversion of the comparison with the flat path (shared with test_templates.py)
    _, nlp = compared_once(spar_mass_problem, (*mesh, coupling), n_points=2, min_template_size=size)
    assert nlp.declaration_fallbacks == []
    for name in (f"aero.vlm.surface[wing].{local}" for local in declared):
        n_kernels = sum(b.name == name for b in nlp.template_blocks)
        assert 0 < nlp.signature_walks[name] <= n_kernels * (DECLARATION_SAMPLES + 2)
    automatic = CasadiNLP(without_declarations(spar_mass_problem(*mesh, coupling)),
                          min_template_size=size)
    assert_same_functions(nlp, automatic)


def _one_group(model):
    declaration(model.kernel)["groups"] = [0] * N_ENTRIES


def _swap_roles_of_last(model):
    arguments = declaration(model.kernel)["arguments"][-1]
    arguments[0], arguments[3] = arguments[3], arguments[0]


def _drop_argument(model):
    for arguments in declaration(model.kernel)["arguments"]:
        arguments.pop(1)


def _foreign_argument(model):
    declaration(model.kernel)["arguments"][0][1] = model.weight[1]


def _numbers_differ(model):
    """The last entry (always walked) has a number its group's first entry lacks."""
    model.kernel[N_ENTRIES - 1].set_value(kernel(model, N_ENTRIES - 1, offset=0.2))


def _root_differs_where_not_walked(model):
    """One even entry the verification does not walk gains a term at its root."""
    even = list(range(0, N_ENTRIES, 2))
    walked = {even[k] for k in sample_positions(len(even))}
    k = next(i for i in even if i not in walked)
    model.kernel[k].set_value(model.kernel[k].expr + model.p * model.q)


@pytest.mark.parametrize("corrupt", [_one_group, _swap_roles_of_last, _drop_argument, _foreign_argument,
                                     _numbers_differ, _root_differs_where_not_walked])
def test_wrong_declaration_falls_back_to_the_walk(corrupt, compare_derivatives):
    model = two_shape_model()
    corrupt(model)
    with pytest.warns(TemplateDeclarationWarning, match="kernel: template declaration not used"):
        _, templated = compare_derivatives(model, n_points=2)
    assert [name for name, _ in templated.declaration_fallbacks] == ["kernel"]
    automatic = CasadiNLP(without_declarations(model))
    assert kernels(templated) == kernels(automatic)


def test_fixed_declared_variable_falls_back_quietly(compare_derivatives):
    """A fixed Var is a number of the shape (an analysis at a fixed angle of attack): the walk
    decides, and the model is not at fault, so nothing is reported but the fallback."""
    model = two_shape_model()
    model.q.fix()
    with warnings.catch_warnings():
        warnings.simplefilter("error", TemplateDeclarationWarning)
        _, templated = compare_derivatives(model, n_points=2)
    assert templated.declaration_fallbacks == [("kernel", "declared argument q is fixed")]


def test_wrong_vlm_declaration_falls_back(kernel_mesh, compare_derivatives):
    """All force-influence entries declared alike: the sample walk sees the shapes differ."""
    model = wing_and_tail(kernel_mesh.num_x, kernel_mesh.num_y, 2, "free")
    force = model.aero.surface["wing"].force_influence
    declaration(force)["groups"] = [0] * len(force)
    with pytest.warns(TemplateDeclarationWarning):
        _, templated = compare_derivatives(model, n_points=1,
                                           min_template_size=kernel_mesh.min_template_size)
    assert [name for name, _ in templated.declaration_fallbacks] == ["aero.surface[wing].force_influence"]


def _not_a_mapping(model):
    setattr(model.kernel, DECLARATION_ATTRIBUTE, [[0] * N_ENTRIES, []])


def _missing_key(model):
    del declaration(model.kernel)["arguments"]


def _short_groups(model):
    declaration(model.kernel)["groups"].pop()


def _unhashable_label(model):
    declaration(model.kernel)["groups"][3] = [1]


def _uneven_arguments(model):
    declaration(model.kernel)["arguments"][4].append(model.p)


def _number_argument(model):
    declaration(model.kernel)["arguments"][5][2] = 0.5


@pytest.mark.parametrize("corrupt, field", [
    (_not_a_mapping, r"kernel\.template_declaration: must be a mapping"),
    (_missing_key, r"kernel\.template_declaration: must be a mapping with the keys"),
    (_short_groups, r"template_declaration\['groups'\]: must be a sequence with one item per entry"),
    (_unhashable_label, r"template_declaration\['groups'\]\[3\]: label \[1\] is not hashable"),
    (_uneven_arguments, r"template_declaration\['arguments'\]\[4\]: 6 arguments, the first entry of group 0 has 5"),
    (_number_argument, r"template_declaration\['arguments'\]\[5\]\[2\]: 0.5 is neither a Var nor"),
])
def test_malformed_declaration_names_the_field(corrupt, field):
    model = two_shape_model()
    corrupt(model)
    with pytest.raises(ValueError, match=field):
        CasadiNLP(model)


def test_sample_positions_hold_first_last_and_drawn_entries():
    positions = sample_positions(100)
    assert positions[0] == 0 and positions[-1] == 99
    assert len(positions) == DECLARATION_SAMPLES + 2 and positions == sorted(set(positions))
    assert sample_positions(1) == [0] and sample_positions(3) == [0, 1, 2]
    assert np.array_equal(sample_positions(100), positions)  # repeatable
