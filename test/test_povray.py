"""POV-Ray scenes of a frame: the text holds the parts the renderer needs (version, camera, lights,
the container as mesh2 with every vertex and face, the liquid as a blob of a sphere per particle),
the real `povray` parses and renders them (small and fast) to PNGs in which the liquid changes the
pixels on the side of the tank where its particles are, a scene povray cannot parse is a
PovrayError naming it, and without povray on PATH the library raises PovrayNotFound and
`render --povray --png` prints one error line and exits with status 2."""
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from sph_ros.io.povray import (PovrayError, PovrayNotFound, povray_scene, render_povray,
                               write_povray_scene)
from sph_ros.nodes.render import main
from test_render import FRONT, SPACING, block_frames, write_bag

needs_povray = pytest.mark.skipif(shutil.which("povray") is None,
                                  reason="povray is not installed (Debian package povray)")
SIZE = (160, 120)


@pytest.fixture(scope="module")
def scene():
    from sph_ros.scene import build_scene

    return build_scene("tank", {"particle_spacing": SPACING})


def test_the_scene_holds_the_container_mesh_and_a_blob_sphere_per_particle(scene):
    position = np.asarray(scene.positions)
    position_with_spilled = np.vstack([position, [[np.nan, np.nan, np.nan]]])
    text = povray_scene(position_with_spilled, scene.container_vertices, scene.container_faces,
                        SPACING, width=320, height=240, sim_time=1.5)
    assert text.startswith("//") and "#version 3.7;" in text
    for part in ("global_settings", "camera", "light_source", "mesh2", "blob", "threshold",
                 "ior 1.5", "ior 1.33", "fade_color"):
        assert part in text, part
    vertex_block = re.search(r"vertex_vectors \{ (\d+),(.*?)\}", text, re.S)
    face_block = re.search(r"face_indices \{ (\d+),(.*?)\}", text, re.S)
    assert int(vertex_block.group(1)) == len(scene.container_vertices)
    assert vertex_block.group(2).count("<") == len(scene.container_vertices)
    assert int(face_block.group(1)) == len(scene.container_faces)
    assert face_block.group(2).count("<") == len(scene.container_faces)
    spheres = re.findall(r"sphere \{ <([^>]*)>, ([0-9.e-]+), 1 \}", text)
    assert len(spheres) == len(position)             # the NaN row (a spilled particle) is left out
    # written <x, z, y>: POV-Ray's y is up
    first = np.array([float(v) for v in spheres[0][0].split(",")])
    np.testing.assert_allclose(first, position[0][[0, 2, 1]], atol=1e-5)
    assert float(spheres[0][1]) > SPACING          # blob spheres overlap their neighbours
    assert "right <1.33333" in text                 # the image's aspect


@needs_povray
def test_povray_renders_the_liquid_where_the_particles_are(scene, tmp_path, capsys):
    import imageio.v3 as iio

    bag = write_bag(tmp_path / "blocks", scene, block_frames(scene))
    out = tmp_path / "pov"
    # the first two frames: the block in the left, then in the right half of the tank
    assert main(["--povray", str(bag), "--out", str(out), "--png", "--end", "0.15",
                 "--size", f"{SIZE[0]}x{SIZE[1]}", *FRONT, "--jobs", "2"]) == 0
    printed = capsys.readouterr().out
    assert "2 POV-Ray scenes written" in printed and "povray rendered 2 PNGs" in printed
    assert sorted(p.name for p in out.iterdir()) == [
        "frame_00000.png", "frame_00000.pov", "frame_00001.png", "frame_00001.pov", "frames.csv"]
    # the same container and camera without liquid
    empty = write_povray_scene(tmp_path / "empty.pov", np.zeros((0, 3)), scene.container_vertices,
                               scene.container_faces, SPACING, width=SIZE[0], height=SIZE[1],
                               elevation=10, azimuth=-90)
    [empty_png] = render_povray([empty], *SIZE)
    background = iio.imread(empty_png)[:, :, :3].astype(float)
    left, right = (iio.imread(out / f"frame_0000{k}.png")[:, :, :3].astype(float) for k in (0, 1))
    assert left.shape == background.shape == (SIZE[1], SIZE[0], 3)
    columns = np.arange(SIZE[0])
    # the camera looks at the container's centre (x = 0) from -y: x = 0 is the middle column
    for image, side in ((left, columns < SIZE[0] / 2), (right, columns >= SIZE[0] / 2)):
        changed = np.abs(image - background).max(axis=-1) > 25
        assert changed.sum() > 300
        assert changed[:, side].sum() / changed.sum() > 0.9
        # the liquid lies on the floor: in the lower half of the image
        rows = np.nonzero(changed)[0]
        assert np.median(rows) > SIZE[1] / 2


@needs_povray
def test_a_scene_povray_cannot_parse_is_an_error_naming_it(tmp_path):
    broken = tmp_path / "broken.pov"
    broken.write_text("#version 3.7;\nsphere { <0, 0, 0>, \n")
    with pytest.raises(PovrayError) as raised:
        render_povray([broken], *SIZE)
    assert not isinstance(raised.value, PovrayNotFound)
    message = str(raised.value)
    assert str(broken) in message and "exit status" in message
    assert "error" in message.lower()


def test_without_povray_on_path_the_library_and_the_cli_say_so(scene, tmp_path, monkeypatch):
    bag = write_bag(tmp_path / "blocks", scene, block_frames(scene)[:1])
    no_povray = os.path.dirname(sys.executable)        # the venv's bin: python, no povray
    assert shutil.which("povray", path=no_povray) is None
    env = dict(os.environ, PATH=no_povray)
    result = subprocess.run([sys.executable, "-m", "sph_ros.nodes.render", "--povray", str(bag),
                             "--out", str(tmp_path / "pov"), "--png"], capture_output=True,
                            text=True, env=env, timeout=120)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert "--png" in lines[0] and "povray not found: install the Debian package povray" in lines[0]
    # nothing was written before the check
    assert not (tmp_path / "pov").exists()
    monkeypatch.setenv("PATH", no_povray)
    pov = write_povray_scene(tmp_path / "one.pov", scene.positions, scene.container_vertices,
                             scene.container_faces, SPACING)
    with pytest.raises(PovrayNotFound, match="povray not found: install the Debian package povray"):
        render_povray([pov], *SIZE)
