"""Scene documents fuzzed (hypothesis, derandomized): any mapping, YAML text or override either
loads (and builds) or fails with a SceneError that names the file and, for a bad key, the key;
never another exception."""
import math
import re
import warnings
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sph_ros.scene import SceneError, SceneWarning, build_scene, load_scene
from sph_ros.scene.schema import SCHEMA, TOP_LEVEL

# a small valid scene to mutate: the tank's box at 2 cm, dfsph, and a seed-model section
BASE = {
    "container": {"shape": "box", "size": [0.2, 0.1, 0.1], "wall_thickness": 0.01},
    "fluid": [{"box": {"min": [-0.1, -0.05, 0.0], "max": [0.1, 0.05, 0.04]}}],
    "particle_spacing": 0.02,
    "solver": "dfsph",
    "solvers": {"muller2003": {"gas_constant": 50.0, "time_step": 0.001, "viscosity": 0.002}},
}
def fuzz(examples):
    """Deterministic settings (fixed seed, no example database) with `examples` examples."""
    return settings(derandomize=True, database=None, deadline=None, max_examples=examples,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

scalars = (st.none() | st.booleans() | st.integers(-10**6, 10**6)
           | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12)
           | st.sampled_from(["box", "glass", "mesh", "inside", "dfsph", "muller2003", "wcsph",
                              "particles", "collision", "/no/such/file.stl", "../meshes/bottle.stl",
                              "", "1e-3", "nan"]))
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4)
                      | st.dictionaries(st.text(max_size=8) | st.sampled_from(list(SCHEMA)),
                                        inner, max_size=4), max_leaves=12)
# dotted keys the schema knows (with region indices), the solvers sections, and unknown ones
known = [name.replace("fluid.", "fluid[0].", 1) for name in SCHEMA]
keys = st.sampled_from(known + ["solvers.wcsph.time_step_max", "solvers.muller2003.viscosity",
                                "solvers.dfsph.dfsph.density_tolerance", "solvers.pcisph",
                                "fluid[1]", "fluid[0].sphere", "container.lid", "nonsense"]) \
    | st.text(min_size=1, max_size=10)


def _set(doc, dotted, value):
    """Set a dotted key in the document the way a hand-edited file would hold it (lists kept)."""
    from sph_ros.scene.loader import set_dotted

    try:
        set_dotted(doc, dotted, value)
    except SceneError:
        pass  # a path that does not fit this document: the mutation is a no-op


def _root(dotted):
    """The top-level part of a dotted key, as the loader parses it ('fluid[0].box' -> 'fluid')."""
    parts = re.findall(r"[^.\[\]]+", dotted)
    return parts[0] if parts else dotted


def _expect_scene_error(call, doc=None):
    """call()'s result, or the SceneError it raised: with a reason, and naming a key that is the
    schema's or one the document (or overrides) holds."""
    try:
        return call()
    except SceneError as error:
        assert str(error).strip() and error.reason
        if error.key is not None:
            names = list(TOP_LEVEL) + (list(map(str, doc)) if isinstance(doc, dict) else [])
            assert error.key in names or _root(error.key) in map(_root, names), error
        return error


@fuzz(400)
@given(st.lists(st.tuples(keys, values), min_size=1, max_size=4))
def test_any_mutated_scene_loads_or_names_its_fault(changes):
    """A valid scene with keys set to anything (wrong types, out of range, unknown keys, nested
    junk, bad mesh paths) loads or raises SceneError."""
    doc = yaml.safe_load(yaml.safe_dump(BASE))
    for dotted, value in changes:
        _set(doc, dotted, value)
    _expect_scene_error(lambda: load_scene(doc), doc)


@fuzz(300)
@given(values)
def test_any_document_loads_or_names_its_fault(doc):
    """Any YAML-like document at all (a mapping of junk, a list, a number) raises SceneError."""
    _expect_scene_error(lambda: load_scene(doc), doc)


@fuzz(200)
@given(st.text(max_size=200))
def test_any_text_loads_or_names_its_fault(tmp_path_factory, text):
    """Any text in a scene file (bad YAML included) raises SceneError naming the file."""
    path = tmp_path_factory.mktemp("fuzz") / "fuzzed.yaml"
    path.write_text(text, encoding="utf-8")
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError:
        doc = None
    result = _expect_scene_error(lambda: load_scene(str(path)), doc)
    if isinstance(result, SceneError):
        assert "fuzzed.yaml" in str(result)


@fuzz(200)
@given(st.dictionaries(keys, values, max_size=3))
def test_any_overrides_load_or_name_their_fault(overrides):
    """Overrides of any key to any value (as `-p scene_overrides.<key>:=...` or --set give them)
    load or raise SceneError."""
    _expect_scene_error(lambda: load_scene(BASE, overrides), {**BASE, **overrides})


numbers = st.floats(-0.3, 0.3) | st.sampled_from([0.0, 1e-9, -1e-9, 0.1, 1e3, -1e3])


@fuzz(60)
@given(st.lists(st.tuples(st.sampled_from(["min", "max"]), st.integers(0, 2), numbers),
                max_size=4),
       st.sampled_from([0.02, 0.03, 0.05]), st.booleans(), st.sampled_from(["box", "cylinder"]))
def test_built_scenes_with_odd_regions_build_or_name_their_fault(corners, spacing, closed, kind):
    """Scenes built with regions moved anywhere (inside walls, outside, inverted, tiny, huge),
    open or closed, build (at most warning) or raise SceneError; a built one has particles and
    finite positions."""
    doc = yaml.safe_load(yaml.safe_dump(BASE))
    doc["particle_spacing"] = spacing
    doc["container"]["closed"] = closed
    box = doc["fluid"][0]["box"]
    for corner, axis, value in corners:
        box[corner][axis] = value
    if kind == "cylinder":
        low, high = box["min"], box["max"]
        doc["fluid"] = [{"cylinder": {"center": low[:2], "radius": abs(high[0] - low[0]) / 2,
                                      "z_min": low[2], "z_max": high[2]}}]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)  # regions that cross walls warn, by design
        result = _expect_scene_error(lambda: build_scene(doc))
    if not isinstance(result, SceneError):
        assert result.particle_count > 0
        assert all(math.isfinite(x) for x in result.positions.ravel())



@pytest.fixture(scope="module")
def mesh_files(tmp_path_factory):
    """Files a scene may name as a mesh: good (closed) ones and every kind of bad one."""
    import trimesh

    folder = tmp_path_factory.mktemp("meshes")
    box = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    box.apply_translation([0.0, 0.0, 0.05])
    box.export(str(folder / "box.stl"))
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2])  # two triangles short: not closed
    open_box.export(str(folder / "open.stl"))
    (folder / "text.stl").write_text("solid nothing\nthis is not a mesh\n")
    (folder / "empty.obj").write_bytes(b"")
    (folder / "binary.ply").write_bytes(bytes(range(256)) * 4)
    (folder / "folder.stl").mkdir()
    bottle = Path(__file__).resolve().parents[1] / "config" / "meshes" / "bottle.stl"
    names = ["box.stl", "open.stl", "text.stl", "empty.obj", "binary.ply", "folder.stl", "none.stl"]
    return [str(folder / name) for name in names] + [str(bottle), ""]


@fuzz(60)
@given(data=st.data())
def test_scenes_naming_any_mesh_file_build_or_name_their_fault(mesh_files, data):
    """A mesh container or mesh fluid region naming any file (missing, empty, a folder, not a
    mesh, not closed, a real one), either side, any scale, builds or raises SceneError naming the
    key."""
    container = {"shape": "mesh", "file": data.draw(st.sampled_from(mesh_files)),
                 "fluid_side": data.draw(st.sampled_from(["inside", "outside"])),
                 "scale": data.draw(st.sampled_from([1.0, 0.5, [1.0, 1.0, 0.5], -1.0, 0.0, 1e-6]))}
    fluid = {"mesh": {"file": data.draw(st.sampled_from(mesh_files)), "scale": 0.5,
                      "translation": [0.0, 0.0, 0.01]}}
    doc = {**BASE, "container": container, "fluid": [fluid], "particle_spacing": 0.01,
           "max_particles": 20_000}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        result = _expect_scene_error(lambda: build_scene(doc), doc)
    if isinstance(result, SceneError):
        assert result.key is not None and result.key.startswith(("container", "fluid", "max_particles"))
    else:
        assert result.particle_count > 0
