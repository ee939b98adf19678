"""Probes (scene key `probes`, core/probes.py): elevation on a still lattice and a settled column,
pressure against rho g (H - z), and the scene errors of bad probes."""
import numpy as np
import pytest

from sph_ros.scene.errors import SceneError
from sph_ros.simulation import Simulation

G = 9.81
DEPTH = 0.1  # the hydrostatic scene's fill, m
LINES = {"middle": [0.0, 0.0], "by_the_wall": [0.048, 0.0], "in_the_corner": [0.047, 0.047]}


def column(spacing, extra=()):
    probes = [{"name": name, "elevation": xy} for name, xy in LINES.items()] + list(extra)
    return Simulation.from_scene("hydrostatic", {"solver": "dfsph", "particle_spacing": spacing,
                                                 "probes": probes})


def test_elevation_probes_read_the_lattice_depth_anywhere_on_the_floor():
    sim = column(0.005)
    assert [p.name for p in sim.probes] == list(LINES)
    assert all(p.kind == "elevation" and p.unit == "m" and p.point[2] == pytest.approx(0.0, abs=1e-9)
               for p in sim.probes)
    for name, value in sim.probe_values().items():
        assert value == pytest.approx(DEPTH, abs=1e-9), name


def test_probes_on_a_settled_column_read_its_depth_and_hydrostatic_pressure():
    spacing = 0.01
    sim = column(spacing, [{"name": "mid_depth", "pressure": [0.0, 0.0, 0.05]},
                           {"name": "wall_mid_depth", "pressure": [0.05, 0.0, 0.05]},
                           {"name": "dry", "pressure": [0.0, 0.0, 0.14]}])
    sim.advance(0.8)
    values = sim.probe_values()
    surface = sim.state.position[:, 2].max() + 0.5 * spacing
    for name in LINES:
        assert values[name] == pytest.approx(surface, abs=0.5 * spacing), name
    hydrostatic = 1000.0 * G * (DEPTH - 0.05)
    assert values["mid_depth"] == pytest.approx(hydrostatic, rel=0.1)
    assert values["wall_mid_depth"] == pytest.approx(hydrostatic, rel=0.1)
    assert values["dry"] == 0.0


@pytest.mark.parametrize("probes, key, words", [
    ([{"name": "a"}], "probes[0]", "exactly one of pressure, elevation"),
    ([{"name": "a", "pressure": [0.0, 0.0]}], "probes[0].pressure", "list of 3 numbers"),
    ([{"name": "a b", "elevation": [0.0, 0.0]}], "probes[0].name", "letters, digits and _"),
    ([{"name": "a", "elevation": [0, 0]}, {"name": "a", "elevation": [0, 0]}], "probes[1].name",
     "given twice"),
    ([{"elevation": [0.0, 0.0]}], "probes[0].name", "missing"),
    ([{"name": "a", "elevation": [0.0, 0.0], "radius": 1}], "probes[0].radius", "unknown key"),
])
def test_a_bad_probe_is_refused_naming_its_key(probes, key, words):
    with pytest.raises(SceneError) as caught:
        Simulation.from_scene("hydrostatic", {"probes": probes})
    assert key in str(caught.value) and words in str(caught.value)


def test_a_probe_off_the_container_is_refused_naming_it():
    with pytest.raises(ValueError, match="probe 'far'.*outside the container's grid"):
        Simulation.from_scene("hydrostatic", {"probes": [{"name": "far", "pressure": [5, 0, 0]}]})
    with pytest.raises(ValueError, match="probe 'beside'.*does not pass through the container"):
        Simulation.from_scene("hydrostatic", {"probes": [{"name": "beside",
                                                          "elevation": [0.058, 0.0]}]})
