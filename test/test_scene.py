"""Scene presets, the schema, the fill and the resolved YAML (sph_ros/scene)."""
import time
import warnings

import numpy as np
import pytest
import trimesh
import yaml

from sph_ros.core import geometry
from sph_ros.core.boundary import count_outside
from sph_ros.scene import (SCHEMA, Scene, SceneWarning, build_scene, describe, list_presets,
                           load_scene, presets_dir)
from sph_ros.scene.fill import sample_inside, sample_phi
from sph_ros.scene.schema import COMPUTED, REQUIRED, SOLVERS, TOP_LEVEL, container_keys

PRESETS = ["tank", "dam_break", "glass", "l_tank", "sealed_tank", "bottle"]


@pytest.fixture(scope="module")
def scenes():
    built = {}
    for name in PRESETS:
        start = time.perf_counter()
        built[name] = build_scene(name)
        print(f"build_scene({name!r}): {time.perf_counter() - start:.3f} s, "
              f"{built[name].summary()}")
    return built


def _exact_signed(scene, points):
    """Signed distance to the container's walls, positive on the fluid side (exact, brute force)."""
    d = geometry.mesh_signed_distance(scene.container_vertices, scene.container_faces, points)
    return -d if scene.fluid_side == "inside" else d


def test_presets_listed():
    """The shipped presets are listed by name."""
    assert set(PRESETS) <= set(list_presets())


@pytest.mark.parametrize("name", PRESETS)
def test_preset_builds_with_particles_inside(name, scenes):
    """Each preset builds a watertight container, a field around it and distinct particles at least
    half a spacing inside its walls."""
    scene = scenes[name]
    assert isinstance(scene, Scene) and scene.name == name and scene.path.endswith(f"{name}.yaml")
    s = scene.config["particle_spacing"]
    p = scene.positions
    assert p.dtype == np.float64 and p.ndim == 2 and p.shape[1] == 3 and p.flags.c_contiguous
    assert len(np.unique(np.round(p / s, 6), axis=0)) == len(p)  # no duplicates
    mesh = trimesh.Trimesh(scene.container_vertices, scene.container_faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert scene.container_faces.dtype == np.int64 and scene.container_vertices.dtype == np.float64
    field = scene.distance_field
    assert sample_inside(field, p).all()
    assert np.all(sample_phi(field, p) > 0.0)
    assert np.all(_exact_signed(scene, p) >= 0.5 * s * (1 - 1e-6))
    assert count_outside(np.ascontiguousarray(p.T), field.phi, field.inside, field.origin,
                         field.cell_size) == 0
    # the field covers the container with 2 cells of margin and the headroom above
    lo, hi = scene.container_vertices.min(axis=0), scene.container_vertices.max(axis=0)
    c = field.cell_size
    assert np.all(field.origin <= lo - 2 * c + 1e-12)
    assert np.all(field.upper >= hi + 2 * c + [0, 0, scene.config["container"]["headroom"]] - 1e-12)


@pytest.mark.parametrize("name, count", [("tank", 8000), ("dam_break", 16 * 4 * 16),
                                         ("l_tank", 1500)])
def test_preset_particle_counts(name, count, scenes):
    """Each preset makes its documented number of particles."""
    assert scenes[name].positions.shape == (count, 3)


def test_tank_fills_the_floor_a_third_full(scenes):
    """The tank's fluid covers the whole floor to 0.1 m, with the kernel-matched particle mass."""
    p = scenes["tank"].positions
    np.testing.assert_allclose(p.min(axis=0), [-0.195, -0.095, 0.005], atol=1e-12)
    np.testing.assert_allclose(p.max(axis=0), [0.195, 0.095, 0.095], atol=1e-12)
    # rho_0 / (the cubic spline's lattice sum), 2.8e-5 above rho_0 s^3
    assert scenes["tank"].config["particle_mass"] == pytest.approx(1000 * 0.01 ** 3, rel=1e-4)
    assert scenes["tank"].config["effective_radius"] == pytest.approx(0.02)


def test_dam_break_column(scenes):
    """The dam break's column is the a x a block of Martin & Moyce against its wall, at spacing
    a/16."""
    scene = scenes["dam_break"]
    a = 0.05715
    s = a / 16
    p = scene.positions
    assert scene.config["particle_spacing"] == pytest.approx(s)
    np.testing.assert_allclose(p.min(axis=0), [-3 * a + s / 2, -1.5 * s, s / 2], atol=1e-12)
    np.testing.assert_allclose(p.max(axis=0), [-2 * a - s / 2, 1.5 * s, a - s / 2], atol=1e-12)
    assert scene.config["container"]["size"] == pytest.approx([6 * a, 4 * s, 2 * a])
    assert scene.config["restitution"] == 0 and scene.config["friction"] == 0


def test_glass_fill_is_every_lattice_point_in_the_cavity(scenes):
    """The glass holds exactly the lattice points of its cylinder region that lie in the cavity at
    least half a spacing from the walls."""
    scene = scenes["glass"]
    s = 0.004
    axis = s * (np.arange(17) - 8)  # the lattice is symmetric about the glass's axis
    zs = s * (np.arange(19) + 0.5)
    lattice = np.array(np.meshgrid(axis, axis, zs, indexing="ij")).reshape(3, -1).T
    r = np.hypot(lattice[:, 0], lattice[:, 1])
    candidates = lattice[(r <= 0.035) & (lattice[:, 2] <= 0.11 * 2 / 3) & (r < 0.035)]
    clear = _exact_signed(scene, candidates) >= 0.5 * s * (1 - 1e-6)
    expected = candidates[clear]
    assert len(expected) > 3000
    got = scene.positions
    key = lambda q: set(map(tuple, np.round(q / s * 2).astype(np.int64)))  # noqa: E731
    assert key(got) == key(expected) and len(got) == len(expected)
    assert got[:, 2].max() <= 0.11 * 2 / 3
    np.testing.assert_allclose(got[:, :2].mean(axis=0), [0.0, 0.0], atol=1e-12)


def test_glass_inside_mask(scenes):
    """The glass's field tells the cavity from the wall, the base, the outside and the air above."""
    field = scenes["glass"].distance_field
    points = np.array([
        [0.0, 0.0, 0.05],     # in the cavity
        [0.037, 0.0, 0.05],   # in the wall
        [0.042, 0.0, 0.05],   # beside the glass, outside its outer radius
        [0.0, 0.0, 0.13],     # above the opening
        [0.0, 0.0, -0.005],   # in the base
        [0.042, 0.0, 0.13],   # above, but beside the glass
    ])
    inside = sample_inside(field, points)
    phi = sample_phi(field, points)
    assert inside.tolist() == [True, False, False, True, False, False]
    assert phi[1] < 0 and phi[4] < 0
    assert phi[2] > 0  # fluid side, yet not inside the container


def test_l_tank_notch_is_outside(scenes):
    """The L-shaped cavity's missing quadrant (x > 0, y > 0) is outside the container."""
    field = scenes["l_tank"].distance_field
    assert sample_inside(field, [[0.07, 0.07, 0.03]]).tolist() == [False]
    assert sample_inside(field, [[-0.07, 0.07, 0.03], [0.07, -0.07, 0.03]]).tolist() == [True, True]
    p = scenes["l_tank"].positions
    assert not np.any((p[:, 0] > 0) & (p[:, 1] > 0))


@pytest.mark.parametrize("name", ["sealed_tank", "bottle"])
def test_closed_presets_enclose_their_fluid(name, scenes):
    """The closed presets have no headroom and no interior node above their top, hold a third to
    half of their volume as fluid, and are walled all round: wall particles under the floor and above
    the top."""
    scene = scenes[name]
    field = scene.distance_field
    assert field.closed and scene.config["container"]["headroom"] == 0.0
    top = scene.container_vertices[:, 2].max()
    above = field.origin[2] + np.arange(field.dims[2]) * field.cell_size > top + 1e-9
    assert not field.inside[:, :, above].any()
    volume = trimesh.Trimesh(scene.container_vertices, scene.container_faces).volume
    fluid = scene.particle_count * scene.config["particle_mass"] / scene.config["rest_density"]
    assert 1 / 3 <= fluid / volume <= 1 / 2
    walls = scene.boundary_positions
    s = scene.config["particle_spacing"]
    assert walls[:, 2].min() < -0.25 * s and walls[:, 2].max() > top + 0.25 * s


def test_bottle_neck_is_narrower_than_its_body(scenes):
    """The bottle is not convex: beside the neck, above the shoulder, is wall; the neck and the
    body are cavity."""
    field = scenes["bottle"].distance_field
    points = [[0.0, 0.0, 0.18], [0.0, 0.0, 0.05], [0.03, 0.0, 0.05], [0.03, 0.0, 0.18]]
    assert sample_inside(field, points).tolist() == [True, True, True, False]
    assert scenes["sealed_tank"].config["container"]["closed"] is True


def test_resolved_config_has_every_key(scenes):
    """A resolved scene holds every key of the schema with its default filled."""
    config = scenes["tank"].config
    assert set(config) == set(TOP_LEVEL)
    assert set(config["container"]) == set(container_keys("box"))
    assert set(config["terms"]) == {"pressure", "viscosity", "gravity"}
    # the seed model's keys stay unset: the tank gives them for muller2003 only; no surface tension
    assert [k for k, v in config.items() if v is None] == ["gas_constant", "surface_tension",
                                                           "time_step"]
    assert config["solvers"]["muller2003"]["gas_constant"] == 50.0
    assert all(v is not None for k, v in config["container"].items())
    assert config["solver"] == "dfsph" and config["max_particles"] == 2_000_000
    assert config["clamp_negative_pressure"] is False
    assert config["container"]["sdf_cell_size"] == pytest.approx(0.005)
    assert config["container"]["headroom"] == pytest.approx(0.5 * 0.31)
    glass = scenes["glass"].config["container"]
    assert set(glass) == set(container_keys("glass")) and glass["sdf_cell_size"] == 0.002
    l_tank = scenes["l_tank"].config["container"]
    assert l_tank["headroom"] == pytest.approx(0.5 * (0.125 + 1 / 64))  # from the mesh's height


def test_to_yaml_round_trip(scenes, tmp_path):
    """A scene written with to_yaml builds again into the same scene."""
    scene = scenes["glass"]
    text = scene.to_yaml()
    assert text.startswith("# sph_ros scene 'glass'")
    again = build_scene(yaml.safe_load(text))
    assert again.config == scene.config
    assert np.array_equal(again.positions, scene.positions)
    path = tmp_path / "resolved.yaml"
    path.write_text(text)
    assert build_scene(str(path)).positions.shape == scene.positions.shape


def test_overrides():
    """Dotted-key overrides change the scene before it is checked and built."""
    scene = build_scene("tank", {"particle_spacing": 0.02, "terms.viscosity": False,
                                 "fluid[0].box.max": [0.2, 0.1, 0.1]})
    assert scene.positions.shape == (20 * 10 * 5, 3)
    assert scene.config["effective_radius"] == pytest.approx(0.04)
    assert scene.config["particle_mass"] == pytest.approx(1000 * 0.02 ** 3, rel=1e-4)
    assert scene.config["terms"] == {"pressure": True, "viscosity": False, "gravity": True}
    assert load_scene("tank", {"container.headroom": 0.05})["container"]["headroom"] == 0.05


def test_overlapping_regions_fill_once(tmp_path):
    """Overlapping fluid regions fill their union once, with a warning that names the region, the
    one it overlaps and the particles they share."""
    config = load_scene("tank")
    config["fluid"] = [{"box": {"min": [-0.2, -0.1, 0.0], "max": [0.0, 0.1, 0.1]}},
                       {"box": {"min": [-0.1, -0.1, 0.0], "max": [0.2, 0.1, 0.05]}}]
    with pytest.warns(SceneWarning, match=r"key 'fluid\[1\]': overlaps fluid\[0\]: their 1,000 "
                                          "common particles are filled once"):
        scene = build_scene(config)
    assert len(scene.warnings) == 1 and scene.warnings[0].key == "fluid[1]"
    # union: 20 x 20 x 10 plus the 20 x 20 x 5 part of the second box right of x = 0
    assert scene.positions.shape == (20 * 20 * 10 + 20 * 20 * 5, 3)
    assert len(np.unique(np.round(scene.positions, 9), axis=0)) == len(scene.positions)
    assert scene.region_counts == (4000, 30 * 20 * 5)


def test_a_region_through_a_wall_is_clipped_with_a_warning():
    """A region that reaches through the tank's side wall into the air beside it keeps the points in
    the cavity (each once, at least half a spacing from the wall) and warns with the counts of those
    dropped in the wall and outside; one drawn up to a wall's surface (the presets') warns of
    nothing."""
    through = {"box": {"min": [0.1, -0.1, 0.0], "max": [0.3, 0.1, 0.05]}}
    with pytest.warns(SceneWarning) as caught:
        scene = build_scene("tank", {"particle_spacing": 0.02, "fluid": [through]})
    [warning] = scene.warnings
    assert [str(w.message) for w in caught] == [str(warning)]
    assert warning.key == "fluid[0]" and "crosses the container's walls" in warning.reason
    # x lattice 0.11 .. 0.29: 0.11-0.19 in the cavity, 0.21 within the wall by 0.01 (half a
    # spacing: dropped, no repair), 0.23 outside on the field's grid, the rest beyond it;
    # 5 x 10 x 3 points in the cavity
    assert "30 of its lattice points lie outside the container" in warning.reason
    assert "reaches beyond the container's distance field" in warning.reason
    assert "keeps 150 particles" in warning.reason and scene.particle_count == 150
    assert scene.positions[:, 0].max() == pytest.approx(0.19)
    thick = {"box": {"min": [-0.05, -0.05, -0.1], "max": [0.05, 0.05, 0.05]}}  # through the floor
    with pytest.warns(SceneWarning, match="lie more than particle_spacing/2 inside wall material"):
        build_scene("sealed_tank", {"particle_spacing": 0.02, "fluid": [thick]})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in list_presets():
            assert build_scene(name).warnings == (), name


def test_cylinder_and_mesh_regions(tmp_path):
    """Cylinder and mesh fluid regions fill their volumes, the mesh path resolved against the
    scene's folder."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.06)
    sphere.export(str(tmp_path / "blob.stl"))
    (tmp_path / "scene.yaml").write_text(yaml.safe_dump({
        "container": {"shape": "box", "size": [0.4, 0.2, 0.3], "wall_thickness": 0.01},
        "fluid": [{"mesh": {"file": "blob.stl", "translation": [-0.1, 0.0, 0.15]}},
                  {"cylinder": {"center": [0.1, 0.0], "radius": 0.05, "z_min": 0.0, "z_max": 0.1}}],
        "particle_spacing": 0.01, "gas_constant": 50.0, "viscosity": 0.001, "time_step": 0.0005,
    }))
    scene = build_scene(str(tmp_path / "scene.yaml"))
    p = scene.positions
    blob = p[:, 0] < 0
    assert np.all(np.linalg.norm(p[blob] - [-0.1, 0.0, 0.15], axis=1) <= 0.06)
    assert abs(blob.sum() - sphere.volume / 0.01 ** 3) < 0.1 * sphere.volume / 0.01 ** 3
    cyl = p[~blob]
    assert np.all(np.hypot(cyl[:, 0] - 0.1, cyl[:, 1]) <= 0.05)
    assert abs(len(cyl) - np.pi * 0.05 ** 2 * 0.1 / 0.01 ** 3) < 0.1 * len(cyl)
    assert scene.config["name"] == "scene"
    assert scene.config["fluid"][0]["mesh"]["file"] == str(tmp_path / "blob.stl")


def test_mesh_container_with_fluid_inside(tmp_path):
    """A closed mesh that encloses the fluid domain (fluid_side inside) is filled within it."""
    box = trimesh.creation.box(extents=[0.2, 0.1, 0.2])
    box.apply_translation([0.0, 0.0, 0.1])
    box.export(str(tmp_path / "domain.obj"))
    with pytest.warns(SceneWarning, match="crosses the container's walls"):  # y beyond +-0.05
        scene = build_scene({
            "container": {"shape": "mesh", "file": str(tmp_path / "domain.obj"),
                          "fluid_side": "inside"},
            "fluid": [{"box": {"min": [-0.2, -0.2, 0.0], "max": [0.2, 0.2, 0.1]}}],
            "particle_spacing": 0.01, "gas_constant": 50.0, "viscosity": 0.001, "time_step": 0.0005,
        })
    field = scene.distance_field
    assert np.array_equal(field.inside == 1, field.phi > 0)
    assert scene.config["container"]["headroom"] == 0.0
    assert scene.positions.shape == (20 * 10 * 10, 3)  # clipped to the domain


def test_schema_table():
    """Every schema key has a description, a rule and a one-line description of itself."""
    for name, key in SCHEMA.items():
        assert key.name == name and key.description, name
        text = describe(name)
        assert text.startswith(name + ": ") and key.rule_text() in text
    assert SCHEMA["particle_spacing"].default is REQUIRED
    assert SCHEMA["effective_radius"].default is COMPUTED
    assert SCHEMA["solver"].choices == SOLVERS == ("muller2003", "wcsph", "dfsph", "pbf")
    assert "wall" in SCHEMA["container.sdf_cell_size"].description
    assert describe("restitution").endswith("[a number in [0, 1]; default 0]")
    assert "> 0 (m)" in describe("particle_spacing")


def test_a_preset_built_again_is_the_same_scene(scenes):
    """Building a preset twice gives the same particles and the same distance field, bit for bit."""
    for name in ("tank", "glass"):
        first, again = scenes[name], build_scene(name)
        np.testing.assert_array_equal(first.positions, again.positions)
        np.testing.assert_array_equal(first.distance_field.phi, again.distance_field.phi)
        np.testing.assert_array_equal(first.distance_field.inside, again.distance_field.inside)


def test_config_dir_source_tree_then_share(tmp_path, monkeypatch):
    """Presets come from the source tree's config/ if it has one, else from the share folder."""
    from pathlib import Path

    import ament_index_python.packages as ament

    from sph_ros.scene import loader

    repo = Path(loader.__file__).resolve().parents[2]
    assert loader.config_dir() == repo / "config"
    assert (loader.presets_dir() / "tank.yaml").is_file()
    # no source tree: the colcon install's share folder
    share = tmp_path / "install" / "share" / "sph_ros"
    (share / "config" / "scenes").mkdir(parents=True)
    monkeypatch.setattr(ament, "get_package_share_directory",
                        lambda name: str(share) if name == "sph_ros" else None)
    assert loader.find_config_dir(tmp_path / "site-packages") == share / "config"

    def missing(name):
        raise ament.PackageNotFoundError(name)

    monkeypatch.setattr(ament, "get_package_share_directory", missing)
    with pytest.raises(loader.SceneError, match="cannot find the scene presets"):
        loader.find_config_dir(tmp_path / "site-packages")


def test_yaml_exponent_floats_and_parse_override(tmp_path):
    """Exponent floats without a dot (5e-4) read as numbers, in files and in key=value overrides."""
    from sph_ros.scene import parse_override

    text = tmp_path / "s.yaml"
    scene = yaml.safe_load((presets_dir() / "tank.yaml").read_text())
    scene["time_step"] = 0.0005
    raw = yaml.safe_dump(scene, sort_keys=False).replace("time_step: 0.0005", "time_step: 5e-4")
    assert "5e-4" in raw
    text.write_text(raw)
    assert load_scene(str(text))["time_step"] == 5e-4
    assert parse_override("gravity=[0, 0, -5]") == ("gravity", [0, 0, -5])
    assert parse_override("time_step=1e-4") == ("time_step", 1e-4)
    assert load_scene("tank", dict([parse_override("particle_spacing=0.02")]))["particle_spacing"] == 0.02


def test_set_dotted_sets_nested_keys_and_names_a_bad_path():
    """set_dotted sets 'a.b' and 'fluid[0].x' keys in place and refuses paths that do not fit."""
    from sph_ros.scene import SceneError
    from sph_ros.scene.loader import set_dotted

    config = {"fluid": [{"mesh": {"file": "a.stl"}}]}
    assert set_dotted(config, "fluid[0].mesh.file", "/tmp/b.stl") == ("fluid", 0, "mesh", "file")
    assert set_dotted(config, "container.headroom", np.float64(0.1)) == ("container", "headroom")
    assert config == {"fluid": [{"mesh": {"file": "/tmp/b.stl"}}], "container": {"headroom": 0.1}}
    assert type(config["container"]["headroom"]) is float
    with pytest.raises(SceneError, match=r"bag.mcap: key 'fluid\[2\].box': 'fluid\[2\]' is not an item"):
        set_dotted(config, "fluid[2].box", 1, "bag.mcap")
    with pytest.raises(SceneError, match="lies inside a value that is not a mapping"):
        set_dotted(config, "fluid.mesh", 1)
