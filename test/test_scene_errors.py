"""Every bad scene input gets a SceneError that names the file and the key and says what is allowed."""
import copy

import pytest
import trimesh
import yaml

from sph_ros.scene import SceneError, build_scene, load_scene
from sph_ros.scene.loader import presets_dir

TANK = yaml.safe_load((presets_dir() / "tank.yaml").read_text())


def _write(tmp_path, scene, name="bad.yaml"):
    path = tmp_path / name
    path.write_text(scene if isinstance(scene, str) else yaml.safe_dump(scene, sort_keys=False))
    return path


def _tank(**changes):
    scene = copy.deepcopy(TANK)
    for dotted, value in changes.items():
        node = scene
        *parents, last = dotted.split("__")
        for part in parents:
            node = node[int(part)] if part.isdigit() else node[part]
        if value is _DELETE:
            del node[last]
        else:
            node[last] = value
    return scene


_DELETE = object()


def _error(tmp_path, scene, *, build=True, name="bad.yaml", overrides=None):
    path = _write(tmp_path, scene, name)
    with pytest.raises(SceneError) as info:
        (build_scene if build else load_scene)(str(path), overrides)
    message = str(info.value)
    assert name in message, message  # names the file
    return info.value, message


def test_example_message(tmp_path):
    """A bad value's error starts with the file and the key, says what is allowed and ends
    with its line."""
    error, message = _error(tmp_path, _tank(particle_spacing=-0.01), name="tank.yaml")
    assert message.startswith(f"{error.source}: key 'particle_spacing': must be > 0 (m), got -0.01")
    lines = (tmp_path / "tank.yaml").read_text().splitlines()
    assert error.key == "particle_spacing"
    assert lines[error.line - 1].startswith("particle_spacing: -0.01")
    assert message.endswith(f"(line {error.line})")
    assert isinstance(error, ValueError)


@pytest.mark.parametrize("changes, key, words", [
    ({"particle_spacing": 0.0}, "particle_spacing", ["must be > 0 (m), got 0.0"]),
    ({"rest_density": 0}, "rest_density", ["must be > 0 (kg/m^3), got 0"]),
    ({"rest_density": -1000.0}, "rest_density", ["must be > 0"]),
    ({"particle_spacing": "0.01"}, "particle_spacing", ["must be a number (m)", "string '0.01'"]),
    ({"gas_constant": "fifty"}, "gas_constant", ["must be a number", "'fifty'"]),
    ({"rest_density": True}, "rest_density", ["must be a number", "boolean true"]),
    ({"gravity": [0.0, -9.81]}, "gravity", ["list of 3 numbers", "got a list of 2 items"]),
    ({"gravity": [0, 0, "down"]}, "gravity", ["list of 3 numbers"]),
    ({"gravity": [0, 0, float("nan")]}, "gravity", ["list of 3 numbers"]),
    ({"container__size": [0.4, 0.2]}, "container.size", ["list of 3 numbers"]),
    ({"container__size": [0.4, -0.2, 0.3]}, "container.size", ["> 0"]),
    ({"restitution": 1.5}, "restitution", ["must be in [0, 1], got 1.5"]),
    ({"friction": -0.1}, "friction", ["must be in [0, 1]"]),
    ({"viscosity": -0.001}, "viscosity", ["must be >= 0 (m^2/s)"]),
    ({"time_step": 0}, "time_step", ["must be > 0 (s)"]),
    ({"max_particles": 0}, "max_particles", [">= 1"]),
    ({"max_particles": 2.5}, "max_particles", ["must be an integer"]),
    ({"solver": "pcisph"}, "solver", ["one of 'muller2003', 'wcsph', 'dfsph', 'pbf'",
                                      "got 'pcisph'"]),
    ({"dfsph": {"min_iterations": 200}}, "dfsph.min_iterations",
     ["must not exceed dfsph.max_iterations (100), got 200"]),
    ({"solver": "pbf", "pbf": {"min_iterations": 5, "max_iterations": 3}}, "pbf.min_iterations",
     ["must not exceed pbf.max_iterations (3), got 5"]),
    ({"solver": "pbf", "viscosity": 0.001}, "viscosity", ["solver pbf takes only 0.0"]),
    ({"solver": "pbf", "pbf": {"xsph": 2.0}}, "pbf.xsph", ["must be in [0, 1], got 2.0"]),
    ({"clamp_negative_pressure": "yes please"}, "clamp_negative_pressure", ["true or false"]),
    ({"terms": {"pressure": 1}}, "terms.pressure", ["true or false"]),
    ({"effective_radius": 0.01}, "effective_radius", ["must exceed particle_spacing (0.01 m)"]),
    ({"container__shape": "bowl"}, "container.shape", ["one of 'box', 'glass', 'mesh'"]),
    ({"container__wall_thickness": 0}, "container.wall_thickness", ["> 0"]),
    ({"container__sdf_cell_size": 0.01}, "container.sdf_cell_size",
     ["smaller than container.wall_thickness (0.01 m)"]),
    ({"fluid": []}, "fluid", ["at least one region"]),
    ({"fluid": {"box": {}}}, "fluid", ["must be a list"]),
    ({"fluid__0__box__max": [0.2, 0.1, -0.1]}, "fluid[0].box.max", ["must exceed min"]),
])
def test_bad_values(tmp_path, changes, key, words):
    """Each kind of bad value names its key and what that key allows."""
    error, message = _error(tmp_path, _tank(**changes), build=False)
    assert f"key '{key}'" in message, message
    assert error.key == key
    for word in words:
        assert word in message, message


def test_unknown_keys_suggest_the_closest(tmp_path):
    """An unknown or misplaced key is named with the closest known one and the keys allowed
    there."""
    scene = _tank()
    scene["particle_spacng"] = scene.pop("particle_spacing")
    _, message = _error(tmp_path, scene, build=False)
    assert "key 'particle_spacng': unknown key (did you mean 'particle_spacing'?)" in message
    assert "allowed here:" in message and "rest_density" in message
    _, message = _error(tmp_path, _tank(container__wal_thickness=0.01), build=False)
    assert "key 'container.wal_thickness'" in message and "did you mean 'wall_thickness'" in message
    _, message = _error(tmp_path, _tank(container__inner_radius=0.03), build=False)
    assert "key 'container.inner_radius': does not apply to shape 'box'" in message
    _, message = _error(tmp_path, _tank(fluid=[{"sphere": {"radius": 1}}]), build=False)
    assert "key 'fluid[0].sphere': unknown key" in message and "box, cylinder, mesh" in message
    _, message = _error(tmp_path, _tank(fluid=[{"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
                                                 "cylinder": {}}]), build=False)
    assert "key 'fluid[0]'" in message and "exactly one" in message
    _, message = _error(tmp_path, _tank(fluid__0__box__centre=[0, 0, 0]), build=False)
    assert "key 'fluid[0].box.centre'" in message and "allowed here: min, max" in message


def test_missing_required_key(tmp_path):
    """A missing required key is named with what to give."""
    _, message = _error(tmp_path, _tank(solvers__muller2003__gas_constant=_DELETE,
                                        solver="muller2003"), build=False)
    assert "key 'gas_constant': missing" in message and "a number > 0 (m^2/s^2)" in message
    _, message = _error(tmp_path, _tank(container__size=_DELETE), build=False)
    assert "key 'container.size': missing" in message


def test_bad_yaml_syntax_names_the_line(tmp_path):
    """Bad YAML, a key given twice, a non-mapping and an empty file are refused with the
    line where known."""
    text = (presets_dir() / "tank.yaml").read_text().replace("gas_constant: 50.0", "gas_constant: [50.0")
    error, message = _error(tmp_path, text, build=False)
    assert "bad YAML syntax" in message and error.line is not None and "(line" in message
    lines = text.splitlines()
    assert abs(error.line - ([line.strip() for line in lines].index("gas_constant: [50.0") + 1)) <= 2
    error, message = _error(tmp_path, "particle_spacing: 0.01\nparticle_spacing: 0.02\n", build=False)
    assert "key 'particle_spacing': given twice" in message and error.line == 2
    _, message = _error(tmp_path, "- just\n- a list\n", build=False)
    assert "must be a mapping" in message
    _, message = _error(tmp_path, "", build=False)
    assert "empty" in message


def test_line_numbers_of_nested_keys(tmp_path):
    """An error in a nested key names the line of that key."""
    error, message = _error(tmp_path, _tank(container__wall_thickness=-1.0), build=False)
    text = (tmp_path / "bad.yaml").read_text().splitlines()
    assert text[error.line - 1].strip().startswith("wall_thickness:")


def test_unknown_preset_lists_the_presets():
    """An unknown preset name suggests the closest and lists them all."""
    with pytest.raises(SceneError) as info:
        build_scene("tnak")
    message = str(info.value)
    assert "unknown scene preset 'tnak'" in message and "did you mean 'tank'" in message
    for name in ("tank", "dam_break", "glass"):
        assert name in message


def test_missing_scene_file(tmp_path):
    """A scene path that does not exist is refused by name."""
    with pytest.raises(SceneError, match="nowhere.yaml: scene file not found"):
        build_scene(str(tmp_path / "nowhere.yaml"))


def _mesh_scene(file, **container):
    scene = _tank()
    scene["container"] = dict({"shape": "mesh", "file": file}, **container)
    return scene


def test_mesh_file_missing(tmp_path):
    """A mesh file that does not exist is refused under its key."""
    error, message = _error(tmp_path, _mesh_scene("no_such.stl"), build=False)
    assert "key 'container.file': file not found" in message and "no_such.stl" in message
    error, message = _error(tmp_path, _tank(fluid=[{"mesh": {"file": "blob.ply"}}]), build=False)
    assert "key 'fluid[0].mesh.file': file not found" in message


def test_mesh_file_unreadable(tmp_path):
    """A mesh file that cannot be read is refused under its key."""
    (tmp_path / "garbage.stl").write_bytes(b"\x00\x01 this is not a mesh \xff" * 3)
    _, message = _error(tmp_path, _mesh_scene("garbage.stl"))
    assert "key 'container.file'" in message and "cannot read" in message


def test_mesh_file_not_watertight(tmp_path):
    """A mesh that is not watertight is refused, as container and as fluid region."""
    box = trimesh.creation.box(extents=[0.5, 0.3, 0.3])
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)
    open_box.export(str(tmp_path / "open.stl"))
    _, message = _error(tmp_path, _mesh_scene("open.stl"))
    assert "key 'container.file'" in message and "not watertight" in message
    _, message = _error(tmp_path, _tank(fluid=[{"mesh": {"file": "open.stl"}}]))
    assert "key 'fluid[0].mesh.file'" in message and "not watertight" in message


def test_mesh_only_keys(tmp_path):
    """Mesh-only container keys are refused on a box and checked on a mesh."""
    _, message = _error(tmp_path, _tank(container__fluid_side="inside"), build=False)
    assert "key 'container.fluid_side': does not apply to shape 'box'" in message
    box = trimesh.creation.box(extents=[0.5, 0.3, 0.3])
    box.export(str(tmp_path / "closed.stl"))
    _, message = _error(tmp_path, _mesh_scene("closed.stl", fluid_side="above"), build=False)
    assert "key 'container.fluid_side': must be one of 'outside', 'inside'" in message


def test_fluid_region_outside_the_container(tmp_path):
    """A fluid region that keeps no particle is refused by its index, with the reason."""
    far = _tank(fluid=[{"box": {"min": [-0.2, -0.1, 0.0], "max": [0.2, 0.1, 0.1]}},
                       {"box": {"min": [1.0, 1.0, 1.0], "max": [1.2, 1.2, 1.2]}}])
    _, message = _error(tmp_path, far)
    assert "key 'fluid[1]': the region keeps no particle" in message and "outside the container" in message
    in_wall = _tank(fluid=[{"box": {"min": [0.2, -0.1, 0.0], "max": [0.21, 0.1, 0.1]}}])
    _, message = _error(tmp_path, in_wall)
    assert "key 'fluid[0]'" in message and "keeps no particle" in message
    tiny = _tank(fluid=[{"cylinder": {"center": [0, 0], "radius": 0.001, "z_min": 0.0, "z_max": 0.1}}])
    _, message = _error(tmp_path, tiny)
    assert "key 'fluid[0]'" in message and "smaller than particle_spacing" in message
    beside = _tank(fluid=[{"box": {"min": [0.22, -0.1, 0.0], "max": [0.3, 0.1, 0.1]}}])
    _, message = _error(tmp_path, beside)  # on the grid, beside the tank, not in it
    assert "key 'fluid[0]'" in message and "keeps no particle" in message


def test_too_many_particles(tmp_path):
    """A scene over max_particles is refused, far over it on an estimate before anything is
    allocated."""
    _, message = _error(tmp_path, _tank(max_particles=5000))
    assert "key 'max_particles'" in message
    assert "makes 8,000 particles, more than max_particles = 5,000" in message
    # far over: refused on the estimate, before the distance field or any lattice is allocated
    _, message = _error(tmp_path, _tank(particle_spacing=0.0002, container__sdf_cell_size=0.005))
    assert "key 'max_particles'" in message and "about 1,000,000,000 particles" in message


def test_distance_field_too_large(tmp_path):
    """A distance field with too many nodes is refused under sdf_cell_size."""
    _, message = _error(tmp_path, _tank(container__sdf_cell_size=0.0002))
    assert "key 'container.sdf_cell_size'" in message and "nodes" in message


def test_override_errors_name_the_overrides():
    """An error in an override names the overrides rather than a line of the file."""
    with pytest.raises(SceneError) as info:
        build_scene("tank", {"particle_spacing": -1.0})
    message = str(info.value)
    assert "tank.yaml (overrides): key 'particle_spacing': must be > 0 (m), got -1.0" in message
    with pytest.raises(SceneError, match="key 'particle_spacng': unknown key"):
        load_scene("tank", {"particle_spacng": 0.02})
    with pytest.raises(SceneError, match=r"key 'fluid\[3\].box.max'"):
        load_scene("tank", {"fluid[3].box.max": [1, 1, 1]})


def test_nothing_is_built_from_a_bad_dict():
    """A mapping scene with a missing key is refused before anything is built."""
    with pytest.raises(SceneError, match="<scene>: key 'container': missing"):
        build_scene({"particle_spacing": 0.01, "fluid": []})


def test_vessel_without_cavity(tmp_path):
    """A closed solid given as an open vessel (fluid_side outside) has no interior to fill."""
    trimesh.creation.box(extents=[0.5, 0.3, 0.3]).export(str(tmp_path / "solid.stl"))
    _, message = _error(tmp_path, _mesh_scene("solid.stl"))
    assert "key 'container': has no interior" in message and "fluid_side" in message


def test_odd_keys_are_named_as_written(tmp_path):
    """A YAML key that is not a string (0:, null:) is named as a key, not as a list index; an
    override that starts with an index, or overrides that are not a mapping, are refused."""
    _, message = _error(tmp_path, "0: 1\n", build=False)
    assert "key '0': unknown key" in message
    with pytest.raises(SceneError, match="key '0': must start with a scene key"):
        load_scene("tank", {"0": 1})
    with pytest.raises(SceneError, match="overrides must be a mapping"):
        load_scene("tank", [("particle_spacing", 0.02)])
    with pytest.raises(SceneError, match="a scene must be a mapping"):
        load_scene(None)
