"""Scenes: TOML files parsed and validated into frozen dataclasses (docs/scenes.md).

    from der.scene import load_scene
    scene = load_scene("scenes/square-I.toml", ["curvature.out_of_plane=0.3"])
    scene.ring.sides, scene.curvature.signs, scene.relax.tol
"""
from der.scene.errors import SceneError
from der.scene.overrides import apply_overrides, parse_override
from der.scene.parse import Scene, load_scene, scene_from_dict
from der.scene.specs import (STUDIES, BendingSpec, StatesSpec, BvpSpec, CompareSpec, CurvatureSpec,
                             DynamicsSpec, MaterialSpec, MeshSpec, OutputSpec, PathSpec, RelaxSpec,
                             RingSpec, SectionSpec, StabilitySpec)

__all__ = ["SceneError", "load_scene", "scene_from_dict", "parse_override", "apply_overrides",
           "Scene", "RingSpec", "SectionSpec", "MaterialSpec", "CurvatureSpec", "MeshSpec",
           "OutputSpec", "RelaxSpec", "StabilitySpec", "DynamicsSpec", "PathSpec", "BendingSpec",
           "StatesSpec",
           "BvpSpec", "CompareSpec", "STUDIES"]
