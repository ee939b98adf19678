"""The liquid's surface reconstructed with splashsurf: the surface of the tank's liquid brought to
rest by the solver is closed, wound outwards, encloses the particles' volume (N spacing^3) within
10% and has its top within one spacing of the still depth (the liquid's volume over the floor's
area); PLY and OBJ files read back (trimesh) as the same mesh; `render --surface` writes a mesh
per frame."""
import numpy as np
import pytest

from sph_ros.io.surface import (mesh_volume, reconstruct_surface, volume_radius,
                                write_surface)

SPACING = 0.02
FLOOR_AREA = 0.4 * 0.2          # the tank preset's inner floor, m^2


@pytest.fixture(scope="module")
def resting_tank():
    """Particle positions (N, 3) m of the coarse tank after its liquid has settled."""
    from sph_ros.simulation import Simulation

    sim = Simulation.from_scene("tank", {"particle_spacing": SPACING})
    sim.advance(1.5)
    state = sim.state
    assert sim.spilled_count == 0 and sim.leaked_count == 0
    # at rest: no bulk motion, and the particles' jitter small against the spacing per second
    assert np.linalg.norm(state.velocity.mean(axis=0)) < 0.02
    assert np.median(np.linalg.norm(state.velocity, axis=1)) < 0.05
    return state.position


def test_the_resting_liquids_surface_holds_its_volume_and_lies_at_the_still_depth(resting_tank):
    import trimesh

    vertices, triangles = reconstruct_surface(resting_tank, SPACING)
    assert vertices.dtype == np.float64 and vertices.shape[1] == 3
    assert triangles.dtype == np.int64 and triangles.shape[1] == 3
    assert triangles.min() >= 0 and triangles.max() < len(vertices)
    mesh = trimesh.Trimesh(vertices, triangles, process=False)
    assert mesh.is_watertight
    liquid = len(resting_tank) * SPACING ** 3
    assert mesh.volume > 0                            # outward normals
    assert mesh.volume == pytest.approx(liquid, rel=0.10)
    assert mesh_volume(vertices, triangles) == pytest.approx(mesh.volume, rel=1e-9)
    still_depth = liquid / FLOOR_AREA
    assert abs(vertices[:, 2].max() - still_depth) < SPACING
    # the liquid fills the floor: the surface reaches (about) the inner walls
    assert vertices[:, 0].min() < -0.2 + SPACING and vertices[:, 0].max() > 0.2 - SPACING


def test_a_lone_drop_is_a_closed_blob_about_its_particle_and_no_particles_give_an_empty_mesh():
    import trimesh

    vertices, triangles = reconstruct_surface(np.array([[0.1, 0.2, 0.3]]), SPACING)
    mesh = trimesh.Trimesh(vertices, triangles, process=False)
    assert mesh.is_watertight and mesh.volume > 0
    # a single particle's surface stays within its kernel's reach
    assert np.linalg.norm(vertices - [0.1, 0.2, 0.3], axis=1).max() < 4 * volume_radius(SPACING)
    empty_v, empty_t = reconstruct_surface(np.full((3, 3), np.nan), SPACING)
    assert empty_v.shape == (0, 3) and empty_t.shape == (0, 3)


@pytest.mark.parametrize("suffix", ["ply", "obj"])
def test_surface_files_read_back_as_the_same_mesh(resting_tank, tmp_path, suffix):
    import trimesh

    vertices, triangles = reconstruct_surface(resting_tank, SPACING)
    path = write_surface(tmp_path / f"surface.{suffix}", vertices, triangles)
    loaded = trimesh.load(path, file_type=suffix, force="mesh", process=False)
    assert len(loaded.faces) == len(triangles)
    assert loaded.volume == pytest.approx(mesh_volume(vertices, triangles), rel=1e-5)
    with pytest.raises(ValueError, match="ply, obj"):
        write_surface(tmp_path / "surface.stl", vertices, triangles)


def test_render_surface_writes_a_mesh_per_frame(tmp_path, capsys):
    import trimesh

    from sph_ros.nodes.render import main
    from sph_ros.scene import build_scene
    from test_render import block_frames, write_bag

    scene = build_scene("tank", {"particle_spacing": SPACING})
    frames = block_frames(scene)
    bag = write_bag(tmp_path / "blocks", scene, frames)
    out = tmp_path / "surfaces"
    assert main(["--surface", str(bag), "--out", str(out), "--format", "obj"]) == 0
    assert "3 surfaces (OBJ) written" in capsys.readouterr().out
    for k, (position, _) in enumerate(frames):
        mesh = trimesh.load(out / f"frame_{k:05d}.obj", force="mesh", process=False)
        assert mesh.volume == pytest.approx(len(position) * SPACING ** 3, rel=0.10)
        centre = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
        assert centre[0] == pytest.approx(0.5 * (position[:, 0].min() + position[:, 0].max()),
                                          abs=SPACING)
