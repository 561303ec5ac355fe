"""The scrape target's paste (ecs_twin/material.py): what an edge cuts, leaves and pushes, and what it costs."""
import numpy as np
import pytest

from ecs_twin.material import NO_SCRAPE, Paste, PasteParams, scrape

PARAMS = PasteParams(cutting_pressure_pa=10_000.0, adhesion_n_per_m=10.0, pile_friction=0.0, lift_ratio=0.3,
                     density_kg_m3=1300.0, residue_m=0.0002, pile_depth_m=0.01)
THICK = 0.002


def patch():
    """2 x 2 cm of paste at the origin, 2 mm thick, on a 1 mm grid reaching 4 cm beyond it."""
    return Paste.patch((0.0, 0.0), (0.02, 0.02), THICK, 0.04, 0.001)


def edge(x, z=0.0, half_width=0.03):
    """A straight edge across y at x, height z."""
    return np.array([[x, -half_width, z], [x, 0.0, z], [x, half_width, z]])


def sweep(paste, x0, x1, z=0.0, step=0.0005, params=PARAMS):
    xs = np.arange(x0, x1 + step / 2, step)
    return [scrape(paste, edge(a, z), edge(b, z), params) for a, b in zip(xs[:-1], xs[1:])]


def test_a_patch_lies_where_it_is_put():
    p = patch()
    assert p.footprint0.sum() == 400  # 20 x 20 cells of 1 mm
    assert p.mass_kg(PARAMS) == pytest.approx(1300.0 * 0.02 * 0.02 * THICK)
    assert p.mask(PARAMS).sum() == 400 and not p.loose.any()


def test_an_edge_on_the_table_scrapes_the_footprint_clean_and_pushes_the_paste_ahead():
    p = patch()
    mass = p.mass_kg(PARAMS)
    sweep(p, -0.02, 0.02)
    assert not (p.mask(PARAMS) & p.footprint0).any()  # nothing left where the paste was
    assert p.mass_kg(PARAMS) == pytest.approx(mass, rel=1e-9)  # all of it moved, none lost on the grid
    ahead = p.height[:, p.origin_m[0] + (np.arange(p.height.shape[1]) + 0.5) * p.cell_m > 0.02]
    assert ahead.sum() * p.cell_m**2 * PARAMS.density_kg_m3 == pytest.approx(mass, rel=1e-9)


def test_an_edge_above_the_table_leaves_what_lies_below_it():
    p = patch()
    sweep(p, -0.02, 0.02, z=0.0005)
    left = p.stuck[p.footprint0]
    assert np.allclose(left, 0.0005)  # a raised blade leaves residue of its height
    assert p.mask(PARAMS)[p.footprint0].all()  # thicker than the residue threshold: still footprint


def test_an_edge_above_the_paste_does_nothing():
    p = patch()
    before = p.copy()
    results = sweep(p, -0.02, 0.02, z=THICK + 0.001)
    assert all(r is NO_SCRAPE for r in results)
    np.testing.assert_array_equal(p.stuck, before.stuck)


def test_the_reaction_opposes_the_motion_and_does_the_work_of_cutting_and_unsticking():
    """Force times distance over the sweep = cutting pressure x volume cut + adhesion x area scraped clean; the edge
    is pushed up by lift_ratio of the cutting force."""
    p = patch()
    step = 0.0005
    results = sweep(p, -0.02, 0.02, step=step)
    forces = np.array([r.force_n for r in results])
    assert np.all(forces[:, 0] <= 0) and np.allclose(forces[:, 1], 0)  # against +x, the motion
    volume = 0.02 * 0.02 * THICK
    work = -forces[:, 0].sum() * step
    assert work == pytest.approx(PARAMS.cutting_pressure_pa * volume + PARAMS.adhesion_n_per_m * 0.02 * 0.02, rel=0.02)
    cut_work = PARAMS.cutting_pressure_pa * sum(r.cut_m3 for r in results)
    assert forces[:, 2].sum() * step == pytest.approx(PARAMS.lift_ratio * cut_work, rel=1e-6)
    # Steady cutting: a 2 cm wide cut 2 mm deep at 10 kPa is 0.4 N.
    steady = -forces[len(forces) // 4:3 * len(forces) // 8, 0]
    assert np.median(steady) == pytest.approx(10_000.0 * 0.02 * THICK, rel=0.6)


def test_the_pile_costs_its_friction_on_the_table():
    params = PasteParams(**{**PARAMS.__dict__, "cutting_pressure_pa": 0.0, "adhesion_n_per_m": 0.0,
                            "pile_friction": 0.5, "lift_ratio": 0.0})
    p = patch()
    results = sweep(p, -0.02, 0.03, params=params)
    last = results[-1]
    mass = 1300.0 * 0.02 * 0.02 * THICK
    # Past the patch, the edge pushes the whole pile: its weight times the friction coefficient.
    assert -last.force_n[0] == pytest.approx(0.5 * mass * 9.81, rel=0.05)


def test_an_edge_away_from_the_grid_does_nothing():
    p = patch()
    assert scrape(p, edge(0.5), edge(0.51), PARAMS) is NO_SCRAPE
