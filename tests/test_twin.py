"""The twin's physics, sensors and bad-input handling (needs the [sim] extra)."""
import json
import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from ecs_runtime.config import EcsConfig, load_config  # noqa: E402
from ecs_twin import experiments as ex  # noqa: E402
from ecs_runtime.spatula import SPATULA_DIR, SpatulaError, load_spatula, shipped_spatulas  # noqa: E402
from ecs_runtime.geometry import furthest_pair  # noqa: E402
from ecs_twin.twin import Twin, TwinError  # noqa: E402


@pytest.fixture(scope="module")
def twin():
    return Twin(load_config(EcsConfig))


def test_ships_three_training_spatulas_and_an_unseen_one():
    names = shipped_spatulas()
    assert [n for n in names if n.startswith("train")] == ["train_a", "train_b", "train_c"]
    assert "unseen" in names
    unseen, train = load_spatula("unseen"), [load_spatula(n) for n in names if n.startswith("train")]
    for s in train:
        assert (s.width_m, s.length_m) != (unseen.width_m, unseen.length_m)
        assert s.bend_stiffness_nm_per_rad != pytest.approx(unseen.bend_stiffness_nm_per_rad, rel=0.05)


def test_tool_reads_its_weight_at_rest(twin):
    twin.reset(0, "train_a", "empty")
    T = twin.T_target.copy()
    T[2, 3] += 0.05
    obs = twin.move_to(T)
    weight_in_sensor = obs.T_world_ee[:3, :3].T @ (twin.tool_mass_kg * np.array([0, 0, -9.81]))
    np.testing.assert_allclose(twin.true_wrench()[:3], weight_in_sensor, atol=0.02)
    assert twin.tool_mass_kg == pytest.approx(load_spatula("train_a").mass_kg)


@pytest.mark.parametrize("spatula", ["train_a", "unseen"])
def test_pressing_harder_bends_more_and_ft_matches_contact_force(twin, spatula):
    results = ex.press_series(twin, spatula, (3.0, 6.0, 10.0))
    deflections = [r.tip_deflection_m for r in results]
    assert all(b > a for a, b in zip(deflections, deflections[1:])), deflections
    assert deflections[0] > 0.5e-3
    for r in results:
        assert r.contact_force_n == pytest.approx(r.target_force_n, rel=0.1)
        assert r.ft_normal_force_n == pytest.approx(r.contact_force_n, rel=0.1)
        # The impedance controller is not exact: it stops short by about force / stiffness.
        expected = r.contact_force_n / twin.cell.arm.translational_stiffness_n_per_m
        assert 0.5 * expected < r.controller_error_m < 2.0 * expected
        assert r.max_penetration_m < 1e-3


def test_rolling_the_tool_shortens_the_contact_line(twin):
    sweep = ex.roll_sweep(twin, "train_a", (0.0, 6.0, 12.0))
    lengths = [length for _, _, length in sweep]
    assert all(f == pytest.approx(10.0, rel=0.15) for _, f, _ in sweep)
    assert lengths[0] == pytest.approx(load_spatula("train_a").width_m, abs=2e-3)
    assert lengths[0] > lengths[1] > lengths[2]


def test_random_contact_actions_are_healthy(twin):
    stats = ex.random_contact_actions(twin, "train_b", 150, seed=3)
    assert stats["nan_states"] == 0
    assert stats["warnings"] == 0
    assert stats["in_contact"] >= 100
    assert stats["max_static_penetration_m"] < 1e-3


def test_deterministic_under_a_seed(twin):
    def run(seed):
        twin.reset(seed, "train_c", "empty")
        obs = [twin.step(np.array([0.002, -0.001, 0.004, 0.01, 0.0, -0.02])) for _ in range(3)]
        return np.concatenate([o.wrench for o in obs] + [o.T_world_ee.ravel() for o in obs]), twin.camera_cloud()
    (a, ca), (b, cb), (c, _) = run(7), run(7), run(8)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ca, cb)
    assert not np.array_equal(a, c)


def test_camera_sees_the_table_plane_within_its_noise_model(twin):
    twin.reset(0, "train_a", "empty")
    fit = ex.camera_table_fit(twin)
    assert fit["points"] > 5000
    # Depth noise along the ray projects onto the plane normal; the fit must not be worse than the model.
    assert fit["residual_std_m"] < 1.2 * fit["model_std_m"]
    assert fit["normal_tilt_rad"] < 2e-3
    # Dropouts happen.
    assert fit["valid_points"] < (1 - 0.5 * twin.cfg.camera.dropout_fraction) * fit["pixels"]


def test_scanner_samples_the_blade_below_a_millimetre(twin):
    twin.reset(0, "train_a", "empty")
    spacing = ex.scanner_blade_spacing(twin)
    assert spacing["points_near_tip"] > 200
    assert spacing["median_spacing_m"] < 1e-3


def test_target_scene_paste_is_measured_seen_and_scraped_off(twin):
    twin.reset(0, "train_a", "target")
    lay = twin.cfg.layout
    before = twin.material_state()
    assert before["mass_kg"] == pytest.approx(lay.material_density_kg_m3 * np.prod(lay.target_size_m)
                                              * lay.material_thickness_m, rel=0.02)
    assert before["footprint_m2"] == pytest.approx(np.prod(lay.target_size_m), rel=0.02)
    assert twin.material_removed() == pytest.approx({"mass_removed_pct": 0.0, "footprint_removed_pct": 0.0})
    lo = np.array(lay.target_center_m) - np.array(lay.target_size_m) / 2
    hi = lo + np.array(lay.target_size_m)
    scan = twin.scan()
    on_target = np.all((scan[:, :2] > lo + 0.002) & (scan[:, :2] < hi - 0.002), axis=1)
    assert np.median(scan[on_target, 2]) == pytest.approx(lay.material_thickness_m, abs=3e-4)  # the camera sees it
    # The tool starts behind the target; press the full edge on the table and sweep through it along +x.
    start = twin.T_target.copy()
    start[2, 3] -= 0.04
    twin.move_to(start)
    ex.press_to_force(twin, twin.T_target.copy(), 4.0, iterations=6)
    for _ in range(10):
        T = twin.T_target.copy()
        T[0, 3] += 0.02
        twin.move_to(T)
    removed = twin.material_removed()
    assert removed["mass_removed_pct"] > 95.0
    assert removed["footprint_removed_pct"] > 95.0
    T = twin.T_target.copy()
    T[1, 3] += 0.3  # out of the scanner's view of the target
    T[2, 3] += 0.1
    twin.move_to(T)
    scan = twin.scan()
    on_target = np.all((scan[:, :2] > lo + 0.002) & (scan[:, :2] < hi - 0.002), axis=1)
    assert np.median(scan[on_target, 2]) < 3e-4  # the table again


def test_obstacle_scene_has_the_configured_obstacles(twin):
    twin.reset(0, "train_a", "target_obstacles")
    assert len(twin.obstacle_geoms) == len(twin.cfg.layout.obstacle_centers_m) > 0
    for ob in twin.cfg.layout.obstacles():
        g = twin.model.geom(ob.name)
        np.testing.assert_allclose(twin.data.geom_xpos[g.id], ob.center_m)
        np.testing.assert_allclose(2 * twin.model.geom_size[g.id], ob.size_m)
    assert twin.ground_truth().obstacle_contacts == 0
    assert twin.obstacle_touches == 0 and twin.obstacle_peak_force_n == 0.0


def test_a_blade_pressed_on_the_obstacle_is_seen_touching_it(twin):
    twin.reset(0, "train_a", "target_obstacles")
    ob = twin.cfg.layout.obstacles()[0]
    T = twin.T_target.copy()
    T[:2, 3] += np.array(ob.center_m[:2]) - twin.cfg.layout.start_tip_position_m[:2]  # the tip over the obstacle
    twin.move_to(T)
    ex.press_to_force(twin, T, 3.0, iterations=6)
    assert twin.obstacle_touches > 0 and twin.obstacle_peak_force_n > 1.0


def test_furthest_pair():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0.5, 0.1, 0], [0.2, -0.1, 0], [3, 1, 0.0]])
    pair = furthest_pair(pts)
    assert {tuple(p) for p in pair} == {(0, 0, 0), (3, 1, 0)}
    line = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], float)
    assert {tuple(p) for p in furthest_pair(line)} == {(0, 0, 0), (3, 0, 0)}
    stack = np.array([[1, 2, 0], [1, 2, 0.001], [1, 2, 0.003], [1, 2, 0.002]], float)  # one xy: the z extremes
    assert {tuple(p) for p in furthest_pair(stack)} == {(1, 2, 0), (1, 2, 0.003)}
    rng = np.random.default_rng(7)
    for n in (4, 5, 20, 300):  # planar sets: the hull's diameter is every pair's largest distance
        pts = np.column_stack([rng.normal(size=(n, 2)), np.zeros(n)])
        a, b = furthest_pair(pts)
        assert np.linalg.norm(a - b) == pytest.approx(np.linalg.norm(pts[:, None] - pts[None], axis=2).max())


# ---------------------------------------------------------------------------------------------------------------
# Spatula files


def write_spatula(tmp_path, **changes):
    data = json.loads((SPATULA_DIR / "train_a.json").read_text())
    data.update(changes)
    for key in [k for k, v in changes.items() if v is None]:
        del data[key]
    path = tmp_path / "custom.json"
    path.write_text(json.dumps(data))
    return path


def test_any_well_formed_spatula_works(twin, tmp_path):
    path = write_spatula(tmp_path, name="custom", width_m=0.05, length_m=0.07, blade_rows=3, blade_cols=3,
                         bend_deg=0.0, youngs_modulus_pa=2.0e10)
    results = ex.press_series(twin, str(path), (4.0, 8.0))
    assert results[1].tip_deflection_m > results[0].tip_deflection_m
    assert results[0].line_length_m == pytest.approx(0.05, abs=2e-3)


@pytest.mark.parametrize("changes, message", [
    ({"stiffness": 3}, "unknown key 'stiffness'"),
    ({"width_m": None}, "missing key 'width_m'"),
    ({"youngs_modulus_pa": -1e9}, "youngs_modulus_pa must be a finite number > 0"),
    ({"blade_cols": 4}, "blade_cols must be odd"),
    ({"blade_rows": 1}, "blade_rows must be >= 2"),
    ({"mass_kg": 0.01}, "less than the blade"),
    ({"thickness_m": "thin"}, "thickness_m has the wrong type"),
    ({"bend_deg": 95}, "bend_deg must be in"),
])
def test_bad_spatula_files_name_the_problem(tmp_path, changes, message):
    with pytest.raises(SpatulaError, match=message):
        load_spatula(write_spatula(tmp_path, **changes))


def test_unknown_spatula_and_scene(twin):
    with pytest.raises(SpatulaError, match="not found"):
        load_spatula("no_such_spatula")
    with pytest.raises(TwinError, match="unknown scene"):
        twin.reset(0, "train_a", "kitchen")
    with pytest.raises(TwinError, match="6 finite numbers"):
        twin.step(np.array([0, 0, math.nan, 0, 0, 0]))
