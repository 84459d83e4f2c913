"""Physics a scene does not use is not traced: the single-phase dam-break step has no rheology,
no two-phase forms and no gate, and its program is smaller than the lab-case step's."""
import collections

import jax
import jax.extend  # noqa: F401

from sphjax import case, rollout
from sphjax.neighbors import without_sublists
from sphjax.step import make_step, neighbor_search


def _jaxpr(name, *overrides):
    cfg = case.load(f"cases/{name}.toml", ["dp=0.05", *overrides])
    scene, particles, params = case.build(cfg)
    state = rollout.initial_state(scene, particles)
    nbrs = neighbor_search(scene).allocate(state.position)
    # without the wall sub-lists (which a coarse lab case does not get): compare physics only
    nbrs = without_sublists(nbrs)
    step = make_step(scene, particles)
    jaxpr = jax.make_jaxpr(lambda s, p: step(s, p, nbrs)[0])(state, params)
    prims = collections.Counter()

    def walk(jp):
        for eqn in jp.eqns:
            prims[eqn.primitive.name] += 1
            for scope in ("rheology", "density_diffusion"):
                if scope in str(eqn.source_info.name_stack):
                    prims[f"scope:{scope}"] += 1
            for sub in jax.extend.core.jaxprs_in_params(eqn.params):
                walk(sub)

    walk(jaxpr.jaxpr)
    return prims


def test_single_phase_step_traces_no_two_phase_physics():
    dam = _jaxpr("dam_break")
    lab = _jaxpr("lab_gate")
    # the rheology (velocity gradient, mu_eff) is traced in the lab case only
    assert dam["scope:rheology"] == 0 < lab["scope:rheology"]
    assert sum(dam.values()) < 0.9 * sum(lab.values()), (sum(dam.values()), sum(lab.values()))
    # the unused parameters of the dam break (mu_B, tau_B, gate_speed, ...) are never read:
    # changing them leaves the program identical
    assert _jaxpr("dam_break", "sediment.mu_B=5.0", "sediment.tau_B=1.0") == dam


def test_switching_a_term_off_removes_it():
    full = _jaxpr("dam_break")
    bare = _jaxpr("dam_break", "physics.xsph=false", "physics.laminar_viscosity=false",
                  "physics.artificial_viscosity=false")
    assert sum(bare.values()) < sum(full.values())


def test_density_diffusion_is_traced_only_when_asked():
    assert _jaxpr("dam_break", 'physics.density_diffusion="none"')["scope:density_diffusion"] == 0
    for form in ("molteni", "fourtakas"):
        on = _jaxpr("dam_break", f'physics.density_diffusion="{form}"')
        assert on["scope:density_diffusion"] > 0


def test_priming_a_list_just_allocated_compiles_no_rebuild():
    """A one-evaluation scheme's first rates (`step.prime`) from a list allocated at those
    positions: with fresh=True the list's update, which would rebuild nothing, is left out of
    the program (no sort of the cell fill), and the rates are the same."""
    cfg = case.load("cases/lab_gate.toml", ["dp=0.04", 'integrator="verlet"'])
    scene, particles, params = case.build(cfg)
    state = rollout.initial_state(scene, particles)
    nbrs = neighbor_search(scene).allocate(state.position)
    step = make_step(scene, particles)
    programs = {fresh: jax.jit(lambda s, p, nb, fresh=fresh: step.prime(s, p, nb, fresh=fresh))
                for fresh in (False, True)}
    hlo = {f: fn.lower(state, params, nbrs).as_text() for f, fn in programs.items()}
    assert "stablehlo.sort" in hlo[False] and "stablehlo.sort" not in hlo[True]
    primed = {f: fn(state, params, nbrs).rates for f, fn in programs.items()}
    for a, b in zip(jax.tree.leaves(primed[False]), jax.tree.leaves(primed[True])):
        assert (a == b).all()
