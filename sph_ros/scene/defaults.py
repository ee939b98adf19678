"""The scene keys whose default is a formula of other keys: one function each, with the words that
the schema shows for it (`Key.formula`), so that the description of a default is read off the code
that computes it. Defaults that are one value per solver are on the Key itself (`Key.per_solver`).
"""
import numpy as np


def formula(words):
    """Decorator: attach `words` (how the default is computed, for the schema's texts)."""
    def attach(function):
        function.words = words
        return function
    return attach


@formula("the scene file's name without .yaml ('scene' for a mapping)")
def scene_name(stem):
    return stem


@formula("container.wall_thickness")
def base_thickness(container):
    return container["wall_thickness"]


@formula("0.5 x the container's height (0 for a closed container: a closed box, or a mesh with "
         "fluid_side inside)")
def headroom(height, fluid_side="outside"):
    """Headroom above a container `height` m tall (box: inner height + floor; glass: inner height +
    base; mesh: the mesh's extent in z); none for a container that encloses the fluid (fluid_side
    inside: a closed box, or a mesh that encloses it), from which nothing can rise."""
    if fluid_side == "inside":
        return 0.0
    return 0.5 * height


@formula("min(particle_spacing, wall_thickness, base_thickness) / 2")
def sdf_cell_size(spacing, wall_thicknesses):
    """Half the finest length the field must resolve: the lattice pitch or the thinnest wall."""
    return min([0.5 * spacing] + [0.5 * thickness for thickness in wall_thicknesses])


@formula("2 x particle_spacing")
def effective_radius(spacing):
    return 2.0 * spacing


@formula("rest_density x particle_spacing^3 for muller2003; for wcsph and dfsph rest_density / "
         "(the kernel's sum over the particle lattice), so that the initial lattice has exactly "
         "rest_density")
def particle_mass(config):
    from ..core.kernels import KERNELS, lattice_sum  # numba: imported where a scene is resolved

    spacing = config["particle_spacing"]
    if config["solver"] == "muller2003":
        return config["rest_density"] * spacing ** 3
    return config["rest_density"] / lattice_sum(KERNELS[config["kernel"]],
                                                config["effective_radius"], spacing)


@formula("1 at the default support; smaller for wider supports, so that the Jacobi update is as "
         "stable on the rest lattice as at 2 spacings with the cubic spline")
def relaxation(config):
    from ..core.kernels import KERNELS
    from ..core.solvers.dfsph import default_relaxation

    return default_relaxation(KERNELS[config["kernel"]],
                              config["effective_radius"] / config["particle_spacing"])


@formula("sqrt(2 x gravity's norm x H), H the height of the initial fluid")
def expected_max_speed(config, positions):
    """The free-fall speed over the height of the initial fluid (its lattice plus one spacing)."""
    height = float(positions[:, 2].max() - positions[:, 2].min()) + config["particle_spacing"]
    g = float(np.linalg.norm(config["gravity"]))
    return max(float(np.sqrt(2.0 * g * height)), 1e-3)


@formula("10 x expected_max_speed")
def speed_of_sound(config):
    """Ten times the fastest expected flow keeps the density variation of wcsph near 1%
    (Monaghan 1994: (v / c0)^2)."""
    return 10.0 * config["expected_max_speed"]
