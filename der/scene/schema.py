"""Every key a scene file may hold: its check and its default (docs/scenes.md documents each).

A check takes the raw TOML value and returns the normalised value or raises :class:`Bad` with
the problem. Checks that need other keys (lengths per side, corner radius against the edge
length, pattern against n) live in :mod:`der.scene.parse`.
"""
from __future__ import annotations

import math

REQUIRED = object()   # default of a key that must be given


class Bad(Exception):
    """A value's problem, e.g. ``must be > 0``; the parser adds source and key path."""


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def number(gt=None, ge=None, lt=None, le=None, integer=False):
    """A finite number (int accepted for floats, never bool) within the given bounds."""
    def check(v):
        if integer:
            if isinstance(v, bool) or not isinstance(v, int):
                raise Bad("must be an integer")
        elif not _is_number(v):
            raise Bad("must be a number")
        elif not math.isfinite(v):
            raise Bad("must be finite")
        for bound, ok, op in ((gt, lambda b: v > b, ">"), (ge, lambda b: v >= b, ">="),
                              (lt, lambda b: v < b, "<"), (le, lambda b: v <= b, "<=")):
            if bound is not None and not ok(bound):
                raise Bad(f"must be {op} {bound:g}")
        return v if integer else float(v)
    check.kind = "int" if integer else "float"
    check.bounds = {"exclusiveMinimum": gt, "minimum": ge, "exclusiveMaximum": lt, "maximum": le}
    return check


def boolean(v):
    if not isinstance(v, bool):
        raise Bad("must be true or false")
    return v


def choice(*options):
    def check(v):
        if v not in options or not isinstance(v, str):
            raise Bad("must be one of " + ", ".join(f'"{o}"' for o in options))
        return v
    check.options = options
    return check


def number_list(item, min_len=1):
    """A list of numbers each passing ``item``; the length against n is checked by the parser."""
    def check(v):
        if not isinstance(v, list) or len(v) < min_len:
            raise Bad(f"must be a list of at least {min_len} number(s)")
        try:
            return [item(x) for x in v]
        except Bad as e:
            raise Bad(f"every entry {e}") from None
    check.item, check.min_len = item, min_len
    return check


def choice_list(*options, min_len=1):
    """A list of distinct strings, each one of ``options``."""
    item = choice(*options)

    def check(v):
        if not isinstance(v, list) or len(v) < min_len:
            raise Bad(f"must be a list of at least {min_len} of " + ", ".join(
                f'"{o}"' for o in options))
        try:
            out = [item(x) for x in v]
        except Bad as e:
            raise Bad(f"every entry {e}") from None
        if len(set(out)) != len(out):
            raise Bad("must not repeat an entry")
        return out
    check.item, check.min_len = item, min_len
    return check


def _angle(v):
    return number(gt=0.0, lt=180.0)(v)


def slot_angles(v):
    """[theta_1, theta_2] in degrees, or a list of such pairs (one per joint)."""
    def pair(p):
        if not isinstance(p, list) or len(p) != 2:
            raise Bad("must be [theta_1, theta_2] in degrees or a list of n such pairs")
        try:
            return [_angle(x) for x in p]
        except Bad as e:
            raise Bad(f"every angle {e} degrees") from None
    if isinstance(v, list) and v and all(isinstance(p, list) for p in v):
        return [pair(p) for p in v]
    return pair(v)


def pattern(v):
    if isinstance(v, str):
        if v not in ("I", "II", "III"):
            raise Bad('must be "I", "II", "III" or a list of n signs (+1, -1 or 0)')
        return v
    if isinstance(v, list) and v and all(isinstance(s, int) and not isinstance(s, bool)
                                         and s in (-1, 0, 1) for s in v):
        return list(v)
    raise Bad('must be "I", "II", "III" or a list of n signs (+1, -1 or 0)')


def bend_points(v):
    if v == "auto":
        return v
    if (isinstance(v, list) and len(v) == 2
            and all(isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in v)
            and v[0] != v[1]):
        return list(v)
    raise Bad('must be "auto" or a list of two different indices >= 0')


def node_counts(v):
    if not isinstance(v, list) or len(v) < 2:
        raise Bad("must be a list of at least two node counts")
    try:
        out = [number(integer=True, ge=4)(x) for x in v]
    except Bad as e:
        raise Bad(f"every entry {e}") from None
    if len(set(out)) != len(out):
        raise Bad("must not repeat a node count")
    return out


def text(v):
    if not isinstance(v, str):
        raise Bad("must be a string")
    return v


def key_path(*allowed):
    """A scene key a study can continue in: one of ``allowed``."""
    def check(v):
        if v not in allowed:
            raise Bad("must be one of " + ", ".join(allowed) + " (the keys continuation is "
                      "implemented in)")
        return v
    check.options = allowed
    return check


# The keys the continuation solvers implement (der.solvers.paths, der.bvp): the validator
# accepts exactly these for path.param and bvp.param.
PATH_PARAMS = ("curvature.out_of_plane", "curvature.in_plane", "section.height", "section.width",
               "material.nu", "ring.edge_length")
BVP_PARAMS = ("curvature.out_of_plane",)

POS = number(gt=0.0)
# the smallest continuation step of [path] and [bending] by default; with [contact] smaller: the
# barrier makes a path's folds sharp on the scale of the gap (docs/contact.md)
DS_MIN, DS_MIN_CONTACT = 1e-6, 1e-9


def default_ds_min(with_contact: bool) -> float:
    """The smallest continuation step of [path] and [bending] when the scene does not set it."""
    return DS_MIN_CONTACT if with_contact else DS_MIN


NONNEG = number(ge=0.0)
FINITE = number()

SCHEMA = {
    "": {"description": (text, None)},
    "ring": {
        "sides": (number(integer=True, ge=3, le=64), REQUIRED),
        "edge_length": (POS, REQUIRED),
        "edge_length_factors": (number_list(POS), None),
        "corners": (choice("rigid", "rounded"), "rigid"),
        "corner_radius": (POS, None),
        "slot_angles": (slot_angles, [90.0, 90.0]),
    },
    "section": {"width": (POS, REQUIRED), "height": (POS, REQUIRED)},
    "material": {
        "E": (POS, REQUIRED),
        "nu": (number(gt=-1.0, lt=0.5), REQUIRED),
        "density": (POS, 7850.0),
        "alpha": (POS, None),
        "beta": (POS, None),
    },
    "curvature": {"out_of_plane": (FINITE, 0.0), "in_plane": (FINITE, 0.0),
                  "pattern": (pattern, "I")},
    "contact": {"thickness": (POS, None), "activation": (POS, None), "stiffness": (POS, 1.0)},
    "mesh": {"nodes_per_edge": (number(integer=True, ge=4, le=100000), 50),
             "nodes_per_corner": (number(integer=True, ge=2, le=100000), 8)},
    "relax": {
        "method": (choice("newton", "dynamic"), "newton"),
        "tol": (POS, 1e-8),
        "max_iter": (number(integer=True, ge=1), 500),
        "seed": (number(integer=True, ge=0), 0),
        "perturbation": (NONNEG, 1e-3),
        "start": (choice("perturbed", "eigenvector", "natural", "file"), "perturbed"),
        "multilevel": (boolean, True),
        "coarse_corners": (choice("rigid", "rounded"), "rigid"),
        "state_file": (text, None),
    },
    "stability": {"n_eigs": (number(integer=True, ge=1), 8), "export_mode": (boolean, True),
                  "time_budget_s": (POS, 600.0)},
    "dynamics": {
        "end_time": (POS, 1.0),
        "dt": (POS, 1e-4),
        "dt_min": (POS, 1e-9),
        "dt_max": (POS, 1e-2),
        "damping": (NONNEG, 10.0),
        "ke_tol": (POS, 1e-12),
        "max_steps": (number(integer=True, ge=1), 100000),
        "frames": (number(integer=True, ge=1), 100),
        "scheme": (choice("implicit-midpoint", "backward-euler"), "implicit-midpoint"),
        "time_budget_s": (POS, 3600.0),
    },
    "path": {
        "param": (key_path(*PATH_PARAMS), "curvature.out_of_plane"),
        "from": (FINITE, 0.0),
        "to": (FINITE, 2.0),
        "ds": (POS, 0.01),
        "ds_min": (POS, None),  # None: DS_MIN, or DS_MIN_CONTACT with [contact]
        "ds_max": (POS, 0.05),
        "max_points": (number(integer=True, ge=2), 5000),
        "stability": (boolean, True),
        "animate": (boolean, True),
        "reference": (text, None),
    },
    "bending": {
        "from": (FINITE, 0.0),
        "to": (FINITE, 2 * math.pi),
        "at": (choice("auto", "edges", "corners"), "auto"),
        "points": (bend_points, "auto"),
        "ds": (POS, 0.02),
        "ds_min": (POS, None),  # None: DS_MIN, or DS_MIN_CONTACT with [contact]
        "ds_max": (POS, 0.1),
        "max_points": (number(integer=True, ge=2), 5000),
        "animate": (boolean, True),
    },
    "bvp": {
        "model": (choice("quarter", "half", "full", "auto"), "auto"),
        "tol": (POS, 1e-5),
        "nodes": (number(integer=True, ge=3), 50),
        "param": (key_path(*BVP_PARAMS), "curvature.out_of_plane"),
        "from": (FINITE, 0.0),
        "to": (FINITE, 2.0),
        "ds": (POS, 0.01),
        "ds_max": (POS, 0.05),
        "max_points": (number(integer=True, ge=2), 5000),
        "bending": (boolean, False),
        "time_budget_s": (POS, 900.0),
    },
    "compare": {"nodes_per_edge": (node_counts, [10, 20, 40, 80, 160]), "tol": (POS, 1e-10)},
    "states": {
        "budget_s": (POS, 120.0),
        "seeds": (number_list(number(integer=True, ge=0)), [0, 1, 2]),
        "start_modes": (choice_list("perturbed", "eigenvector", "natural"),
                        ["perturbed", "eigenvector", "natural"]),
        "searches": (choice_list("relax", "paths", "bending", "deflation"),
                     ["relax", "paths", "bending", "deflation"]),
        "load_points": (choice_list("edges", "corners"), ["edges", "corners"]),
        "search_nodes_per_edge": (number(integer=True, ge=0), 20),
        "path_to": (NONNEG, 0.0),
        "max_points": (number(integer=True, ge=2), 1000),
        "tol": (POS, 1e-8),
        "deflation_power": (POS, 2.0),
        "deflation_shift": (NONNEG, 1.0),
        "deflation_starts": (number(integer=True, ge=0), 8),
        "deflation_amplitudes": (number_list(POS), [0.05, 0.2]),
        "bvp": (boolean, True),
    },
    "output": {"vtk": (boolean, True), "strip": (boolean, True), "render": (boolean, False),
               "gif": (boolean, False)},
}

REQUIRED_TABLES = ("ring", "section", "material")
DEFAULTED_TABLES = ("curvature", "mesh", "output")   # absent: all defaults


def check_value(path: str, value):
    """Check ``value`` for the scene key ``path`` (e.g. ``"ring.sides"``); raises Bad."""
    table, _, key = path.rpartition(".")
    return SCHEMA[table][key][0](value)
