"""sim_node refuses bad parameters and scenes at start: a non-zero exit status and the reason,
naming the parameter, the value and what is allowed."""
import pytest

from conftest import start_sim_node

DOMAIN = 64


@pytest.mark.parametrize("args, words", [
    (("-p", "publish_rate:=-5"), ["publish_rate", "-5", "allowed: a number in [0.1, 1000]"]),
    (("-p", "publish_rate:=-5.0"), ["publish_rate", "out of range", "Min: 0.1"]),
    (("-p", "publish_rate:=fast"), ["publish_rate", "'fast'", "is a string"]),
    (("-p", "output_frame:=moon"), ["output_frame", "'moon'", "one of 'container', 'world'"]),
    (("-p", "reliability:=sometimes"), ["reliability", "'best_effort'"]),
    (("-p", "frame_id:=world"), ["frame_id and world_frame", "'world'"]),
    (("-p", "scene_overrides.particle_spacing:=-0.1"),
     ["scene_overrides.particle_spacing", "must be > 0 (m)", "-0.1"]),
    (("-p", "scene:=no_such_scene"), ["scene", "unknown scene preset 'no_such_scene'", "tank"]),
])
def test_bad_start_parameters_exit_with_the_reason(colcon_workspace, tmp_path, args, words):
    """A bad parameter or scene at start makes sim_node exit with status 2 and the reason."""
    process = start_sim_node(colcon_workspace, tmp_path, DOMAIN, *args)
    try:
        code = process.wait(120)
    finally:
        process.kill()
    output = process.output()
    assert code == 2, output
    assert "sim_node: cannot start" in output
    for word in words:
        assert word in output, (word, output)
