"""Single beams against closed forms (docs/model.md §7.1, §3.2): cantilever, guided beam, 1/n² chain law."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as spla

import warpfibre as wf
from warpfibre.geometry.network import BOTTOM, INTERIOR, TOP, Network
from warpfibre.model import BeamOptions, build_model
from warpfibre.solve.direct import assemble_stiffness
from warpfibre.solve.operator import StiffnessOperator


def vertical_beam(length: float, n_nodes: int = 2, top_wall: bool = True) -> Network:
    y = np.linspace(0.0, length, n_nodes)
    nodes = np.stack([np.full(n_nodes, 0.5), y], axis=1)
    seg = np.stack([np.arange(n_nodes - 1), np.arange(1, n_nodes)], axis=1)
    wall = np.full(n_nodes, INTERIOR, dtype=np.int8)
    wall[0] = BOTTOM
    if top_wall:
        wall[-1] = TOP
    m = n_nodes - 1
    return Network(
        nodes=nodes, segments=seg, image=np.zeros((m, 2), np.int8), family=np.zeros(m, np.int8),
        fibre=np.zeros(m, np.int64), wall=wall, width=1.0, height=length, periodic=(False, False),
    )


ELEMENT_CASES = [("b21", 1), ("b21", 2), ("b21", 4), ("b21", 8), ("timoshenko", 4), ("euler_bernoulli", 4), ("abaqus_b21", 4)]


def bending_factor(element, n, kind):
    """Multiplier of the bending compliance (Pℓ³/3κ cantilever, Pℓ³/12κ guided)."""
    if element in ("timoshenko", "euler_bernoulli"):
        return 1.0
    q = {"b21": 1.0, "abaqus_b21": 0.5}[element] / n**2
    return 1.0 - (q / 4.0 if kind == "cantilever" else q)


def shear_compliance(element, n, ell, mu, kappa):
    gs = 0.5 * mu
    if element == "euler_bernoulli":
        return 0.0
    return ell / gs


@pytest.mark.parametrize("element,n", ELEMENT_CASES)
@pytest.mark.parametrize("l_b", [1e-1, 1e-3])
def test_guided_beam(element, n, l_b):
    ell, mu = 2.0, 1.0
    kappa = mu * l_b**2
    gamma = 1e-3
    res = wf.shear(vertical_beam(ell), gamma=gamma, mu=mu, kappa=kappa, element=element,
                   elements_per_segment=n, solver="direct")
    delta = gamma * ell
    compliance = ell**3 / (12 * kappa) * bending_factor(element, n, "guided") + shear_compliance(element, n, ell, mu, kappa)
    P = delta / compliance
    assert res.energy.total == pytest.approx(0.5 * P * delta, rel=1e-10)
    # wall reaction equals the closed-form force
    assert res.G_wall == pytest.approx(P / (gamma * 1.0), rel=1e-10)


@pytest.mark.parametrize("element,n", ELEMENT_CASES)
def test_cantilever(element, n):
    ell, mu, kappa, P = 1.5, 2.0, 3e-4, 1e-3
    cantilever = vertical_beam(ell, top_wall=False)
    # a separate wall-to-wall strut gives the network its load path; it does not touch the cantilever
    nodes = np.vstack([cantilever.nodes, [[0.9, 0.0], [0.9, ell + 1.0]]])
    net = cantilever.replace(
        nodes=nodes, segments=np.array([[0, 1], [2, 3]]), image=np.zeros((2, 2), np.int8),
        family=np.zeros(2, np.int8), fibre=np.array([0, 1]), wall=np.array([BOTTOM, INTERIOR, BOTTOM, TOP], np.int8),
        height=ell + 1.0,
    )
    model = build_model(net, mu, kappa, boundary="walls", beam=BeamOptions(element, n))
    op = StiffnessOperator(model)
    K = assemble_stiffness(model, op.element_matrices())
    f = np.zeros(model.n_dof)
    f[model.dofs.node_dofs[1, 0]] = P  # transverse (x) load at the free tip
    u = spla.spsolve(K.tocsc(), f)
    delta = u[model.dofs.node_dofs[1, 0]]
    expect = P * ell**3 / (3 * kappa) * bending_factor(element, n, "cantilever")
    expect += P * shear_compliance(element, n, ell, mu, kappa)
    assert delta == pytest.approx(expect, rel=1e-12)


def test_chain_law_one_over_n_squared():
    """The n-element chain's bending compliance deficit is exactly C_b/n² (guided beam)."""
    ell, mu, kappa, gamma = 1.0, 1.0, 1e-4, 1e-4
    delta = gamma * ell

    def compliance(**kw):
        e = wf.shear(vertical_beam(ell), gamma=gamma, mu=mu, kappa=kappa, solver="direct", **kw).energy.total
        return delta**2 / (2.0 * e)

    c_exact = compliance(element="timoshenko")
    c_bend = ell**3 / (12.0 * kappa)
    for n in (1, 2, 4, 8, 16):
        deficit = (c_exact - compliance(elements_per_segment=n)) / c_bend
        assert deficit == pytest.approx(1.0 / n**2, rel=1e-9)
