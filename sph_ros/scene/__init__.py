"""Scenes: the schema of scene keys, loading and checking scene files, and building a scene's arrays.

    from sph_ros.scene import build_scene
    scene = build_scene("tank", {"particle_spacing": 0.02})
"""
import importlib

# Where each public name lives. The package imports them on first use, so that a module needing
# only the schema (the node's parameter table, imported before rclpy starts) does not pull in
# numba and trimesh.
_PUBLIC = {"Scene": "builder", "build_scene": "builder", "SceneError": "errors",
           "SceneWarning": "errors", "config_dir": "loader", "list_presets": "loader", "load_scene": "loader",
           "parse_override": "loader", "presets_dir": "loader", "SCHEMA": "schema",
           "SOLVERS": "schema", "Key": "schema", "describe": "schema"}

__all__ = sorted(_PUBLIC)


def __getattr__(name):
    if name not in _PUBLIC:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f".{_PUBLIC[name]}", __name__), name)
