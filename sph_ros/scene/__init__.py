"""Scenes: the schema of scene keys, loading and checking scene files, and building a scene's arrays.

    from sph_ros.scene import build_scene
    scene = build_scene("tank", {"particle_spacing": 0.02})
"""
from .builder import Scene, build_scene
from .errors import SceneError
from .loader import config_dir, list_presets, load_scene, parse_override, presets_dir
from .schema import SCHEMA, SOLVERS, Key, describe

__all__ = ["SCHEMA", "SOLVERS", "Key", "Scene", "SceneError", "build_scene", "config_dir", "describe",
           "list_presets", "load_scene", "parse_override", "presets_dir"]
