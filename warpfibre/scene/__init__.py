"""Scenes: a whole study in one TOML file (schema, validation with did-you-mean, sweep expansion).

    from warpfibre.scene import load_scene
    scene = load_scene("examples/voronoi.toml")   # raises SceneError listing every problem
    scene.points        # one {"inclusion.angle_deg": 45.0, ...} per sweep point
    scene.point_config(3)
"""

from .schema import NETWORK_KINDS, OUTPUT_NAMES, SCHEMA, Param, scalar_paths
from .scene import (
    Scene,
    SceneError,
    default_scene,
    default_scene_text,
    delta_theta_edges,
    device_problems,
    inclusion_angle,
    inclusion_length,
    load_scene,
    nominal_lc,
    override_scene,
    resolve_network,
    to_toml,
)

__all__ = [
    "NETWORK_KINDS",
    "OUTPUT_NAMES",
    "SCHEMA",
    "Param",
    "Scene",
    "SceneError",
    "default_scene",
    "default_scene_text",
    "delta_theta_edges",
    "device_problems",
    "inclusion_angle",
    "inclusion_length",
    "load_scene",
    "nominal_lc",
    "override_scene",
    "resolve_network",
    "scalar_paths",
    "to_toml",
]
