"""The scene schema is the one source of every default: the loader fills what it declares, and its
words and the key reference are generated from it."""
from pathlib import Path

import pytest

from sph_ros.scene import load_scene
from sph_ros.scene.schema import COMPUTED, GROUPS, REQUIRED, SCHEMA, SOLVERS, value_text, markdown

REPOSITORY = Path(__file__).resolve().parents[1]
SEED_KEYS = {"gas_constant": 50.0, "time_step": 0.001, "viscosity": 0.002}


def test_docs_scene_keys_is_the_generated_reference():
    """docs/scene_keys.md is exactly what `python -m sph_ros.scene --markdown` prints."""
    committed = (REPOSITORY / "docs" / "scene_keys.md").read_text(encoding="utf-8")
    assert committed == markdown(), "regenerate: python -m sph_ros.scene --markdown > docs/scene_keys.md"


def test_every_computed_default_says_how_it_is_computed():
    """A COMPUTED key has one value per solver, a formula, or is a group of keys with their own defaults."""
    for name, key in SCHEMA.items():
        if key.default is COMPUTED:
            assert (key.per_solver is not None) + (key.formula is not None) + (name in GROUPS) == 1, name
        if key.formula is not None:
            assert key.formula.words in key.default_words(), name


@pytest.mark.parametrize("solver", SOLVERS)
def test_per_solver_defaults_are_the_loaded_values(solver):
    """A scene that leaves a per-solver key out gets the schema's value for its solver."""
    raw = load_scene("tank")
    for key in SCHEMA.values():
        if key.per_solver is not None:
            raw.pop(key.name)
    raw.pop("solvers")
    raw.update({name: value for name, value in SEED_KEYS.items()
                if SCHEMA[name].per_solver is None or SCHEMA[name].per_solver[solver] is REQUIRED},
               solver=solver)
    config = load_scene(raw)
    for key in SCHEMA.values():
        if key.per_solver is not None:
            assert set(key.per_solver) == set(SOLVERS) and set(key.fixed_for) <= set(SOLVERS)
            if key.per_solver[solver] is REQUIRED:  # given by SEED_KEYS
                assert key.name in SEED_KEYS and f"required for {solver}" in key.default_words()
                continue
            assert config[key.name] == key.per_solver[solver], key.name
            assert f"{value_text(key.per_solver[solver])} for" in key.default_words()


def test_per_solver_words_group_the_solvers():
    """The words of a per-solver default name each value once, with its solvers."""
    assert SCHEMA["neighbour_skin"].default_words() == (
        "default 0 for muller2003 and dfsph and pbf, 0.1 for wcsph")
    assert SCHEMA["boundary"].default_words().startswith(
        "default collision for muller2003, particles for wcsph and dfsph and pbf")


def test_fixed_values_are_refused_with_the_reason():
    """A solver that takes only its own value of a key refuses another, naming the value it needs."""
    with pytest.raises(ValueError, match="solver muller2003 takes only 'muller2003' here"):
        load_scene("tank", {**SEED_KEYS, "solver": "muller2003", "kernel": "cubic_spline"})
    with pytest.raises(ValueError, match="key 'gas_constant': missing; solver muller2003 needs it"):
        load_scene("tank", {"solver": "muller2003", "time_step": 0.001, "gas_constant": None})
