"""The grid of a sweep: its axes (``--grid``, ``--values``, checked against the scene's keys),
its points, the scene every point is made from and each point's task (its resolved scene and
the hash that names it)."""
from __future__ import annotations

import hashlib
import itertools
import json
import math

import numpy as np

SWEEP_OFF = {"output.vtk": False, "output.render": False, "output.gif": False}


def scene_hash(data: dict) -> str:
    """sha256 of the canonical JSON of a resolved scene's data, 12 hex digits."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _check_key(key, flag):
    from der.scene import SceneError
    from der.scene.schema import SCHEMA

    table, _, name = key.rpartition(".")
    if table not in SCHEMA or name not in SCHEMA[table] or not table:
        raise SceneError("not a scene key (docs/scenes.md lists them)", flag, key)
    return SCHEMA[table][name][0]


def parse_grid(text: str):
    """``"KEY=START:STOP:N"`` -> (KEY, N values from START to STOP, both included; integers
    for an integer key)."""
    from der.scene import SceneError

    key, eq, spec = text.partition("=")
    key = key.strip()
    parts = spec.split(":")
    if not eq or len(parts) != 3:
        raise SceneError("expected KEY=START:STOP:N, e.g. curvature.out_of_plane=0:2:11",
                         "--grid", None, text)
    check = _check_key(key, "--grid")
    try:
        a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise SceneError("START and STOP must be numbers, N an integer", "--grid", key,
                         spec) from None
    if n < 1 or (n == 1 and a != b) or not (math.isfinite(a) and math.isfinite(b)):
        raise SceneError("N must be >= 2 (or 1 with START = STOP), START and STOP finite",
                         "--grid", key, spec)
    values = [float(f"{v:.12g}") for v in np.linspace(a, b, n)]  # no 0.6000000000000001
    if getattr(check, "kind", None) == "int":
        ints = [int(round(v)) for v in values]
        if any(abs(i - v) > 1e-9 for i, v in zip(ints, values)):
            raise SceneError("is an integer key: START:STOP:N must give whole numbers",
                             "--grid", key, spec)
        values = ints
    return key, values


def parse_values(text: str):
    """``"KEY=a,b,c"`` -> (KEY, [a, b, c]), each value TOML (``0.5``, ``[90, 45]``, ``"II"``) or
    a bare string (``II``): the whole list is read as a TOML array first."""
    import tomllib

    from der.scene import SceneError
    from der.scene.overrides import parse_override

    key, eq, spec = text.partition("=")
    key = key.strip()
    if not eq or not spec.strip():
        raise SceneError("expected KEY=a,b,c, e.g. curvature.pattern=I,II", "--values", None, text)
    _check_key(key, "--values")
    try:
        values = tomllib.loads(f"v = [{spec}]")["v"]
    except tomllib.TOMLDecodeError:
        values = [parse_override(f"{key}={v}")[1] for v in spec.split(",")]
    if not values:
        raise SceneError("needs at least one value", "--values", key, spec)
    return key, values


def grid_axes(grid) -> dict:
    """``grid`` (a dict ``{key: values}`` or ``(key, values)`` pairs) as ``{key: [values]}``,
    every key a scene key (SceneError naming it otherwise)."""
    from der.scene import SceneError

    pairs = grid.items() if isinstance(grid, dict) else grid
    axes = {}
    for key, values in pairs:
        _check_key(key, "--grid")
        if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
            values = [values]
        vals = [v.item() if hasattr(v, "item") else v for v in values]
        if not vals:
            raise SceneError("an axis needs at least one value", "--grid", key)
        if key in axes:
            raise SceneError("given twice", "--grid", key)
        axes[key] = vals
    if not axes:
        raise SceneError("a sweep needs at least one axis (--grid KEY=START:STOP:N or "
                         "--values KEY=a,b,c)", "--grid")
    return axes


def points_of(axes: dict) -> list:
    """The grid's points (the product of its axes, the last axis fastest) as dicts."""
    keys = list(axes)
    return [dict(zip(keys, combo)) for combo in itertools.product(*axes.values())]


def _base_scene(scene, axes):
    """The scene every point is made from: ``scene`` with VTK and renders off, and, when the
    number of sides is an axis, without the default edge-length factors the resolved scene
    holds (one per side of the scene's own ring: all 1 fits every n)."""
    base = scene.with_values(SWEEP_OFF)
    factors = base.data["ring"].get("edge_length_factors")
    if ("ring.sides" in axes and "ring.edge_length_factors" not in axes and factors
            and all(f == 1.0 for f in factors)):
        import copy

        from der.scene.parse import scene_from_dict

        data = copy.deepcopy(base.data)
        del data["ring"]["edge_length_factors"]
        base = scene_from_dict(data, base.name, base.source)
        base.data["ring"].pop("edge_length_factors", None)
    return base


def _task(base, point, study):
    """The point's task (its resolved scene) or, for a bad combination, its failed record."""
    from der.scene import SceneError

    try:
        scene = base.with_values(point)
    except (SceneError, ValueError) as e:
        from der.scene.overrides import apply_overrides

        raw = apply_overrides(base.data, list(point.items()))
        h = scene_hash(raw)
        return h, None, {"hash": h, "study": study.name, "status": "invalid", "message": str(e),
                         "rows": [], "warnings": [], "seconds": 0.0}
    h = scene_hash(scene.data)
    return h, {"data": scene.data, "name": scene.name, "source": scene.source, "hash": h,
               "study": study.name, "target": study.target}, None
