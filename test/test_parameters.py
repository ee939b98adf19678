"""sim_node's parameter table is the one source of the node's defaults and rules: the shipped params
file and docs/parameters.md match it, and its checks are the scene schema's."""
import math
from pathlib import Path

import pytest
import yaml

from sph_ros.nodes.parameters import (NODE_PARAMETERS, check_value, descriptor, markdown,
                                      scene_override_specs)
from sph_ros.scene.schema import SCHEMA, Key

REPOSITORY = Path(__file__).resolve().parents[1]
SPECS = {spec.name: spec for spec in NODE_PARAMETERS}
OVERRIDES = {spec.name: spec for spec in scene_override_specs()}


def test_params_file_sets_every_parameter_to_its_default():
    """config/sim_node.yaml gives every node parameter, each at the table's default and type."""
    document = yaml.safe_load((REPOSITORY / "config" / "sim_node.yaml").read_text(encoding="utf-8"))
    values = document["/**"]["ros__parameters"]
    assert set(values) == set(SPECS)
    for name, spec in SPECS.items():
        assert values[name] == spec.default and type(values[name]) is type(spec.default), name


def test_docs_parameters_is_the_generated_reference():
    """docs/parameters.md is exactly what `python -m sph_ros.nodes.parameters --markdown` prints,
    and the README points to it and names every parameter."""
    committed = (REPOSITORY / "docs" / "parameters.md").read_text(encoding="utf-8")
    assert committed == markdown(), \
        "regenerate: python -m sph_ros.nodes.parameters --markdown > docs/parameters.md"
    readme = (REPOSITORY / "README.md").read_text(encoding="utf-8")
    assert "docs/parameters.md" in readme
    for spec in NODE_PARAMETERS:
        assert f"`{spec.name}`" in readme, spec.name


def test_every_parameter_is_a_schema_key_with_a_valid_default():
    """Node parameters are Keys, and each default passes its own check."""
    for spec in NODE_PARAMETERS:
        assert isinstance(spec.key, Key) and spec.key.description
        assert check_value(spec, spec.default) == spec.default
    for spec in OVERRIDES.values():
        assert spec.optional and not spec.read_only and spec.default is None


@pytest.mark.parametrize("name, value, words", [
    ("publish_rate", -1.0, ["-1.0 is below the minimum", "allowed: a number in [0.1, 1000] (Hz)"]),
    ("publish_rate", "fast", ["'fast' is a string", "must be a number (Hz)"]),
    ("real_time_factor", math.inf, ["inf is not finite"]),
    ("output_frame", "moon", ["'moon' is not a choice", "one of 'container', 'world'"]),
    ("world_frame", "my world", ["is not a valid frame id", "no spaces"]),
    ("record", 3, ["3 is an integer", "a string (may be empty)"]),
])
def test_refusals_name_the_parameter_the_value_and_the_rule(name, value, words):
    """A refused value's message names the parameter, quotes the value, says the fault and what is allowed."""
    with pytest.raises(ValueError) as info:
        check_value(SPECS[name], value)
    message = str(info.value)
    assert message.startswith(f"parameter {name}: ")
    for word in words:
        assert word in message, message


def test_scene_overrides_are_checked_by_the_scene_keys():
    """A scene override accepts and normalises exactly what its scene key does, and says so when not."""
    spacing = OVERRIDES["scene_overrides.particle_spacing"]
    assert check_value(spacing, 1) == SCHEMA["particle_spacing"].check(1) == 1.0
    with pytest.raises(ValueError, match="-0.1 is below the minimum .must be > 0 .m..; allowed: "
                                         "a number > 0 .m.; not set: the scene file's value"):
        check_value(spacing, -0.1)
    assert check_value(OVERRIDES["scene_overrides.gravity"], (0, 0, -5)) == [0.0, 0.0, -5.0]
    assert "scene_overrides.fluid.box.min" not in OVERRIDES and "scene_overrides.name" not in OVERRIDES


def test_descriptor_carries_the_rule():
    """Descriptors state the rule and, for a closed range, the range itself."""
    d = descriptor(SPECS["record_flush_s"])
    assert d.additional_constraints == "allowed: a number in [0.05, 60] (s)"
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (0.05, 60.0)
    assert descriptor(SPECS["scene"]).read_only
    assert not descriptor(OVERRIDES["scene_overrides.particle_spacing"]).floating_point_range
