"""TOML scene -> validated :class:`Scene` (the scene and its specs, which re-validate a scene
made from it with other values). Every problem is a :class:`SceneError` naming its key."""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from der.scene.errors import SceneError
from der.scene.mesh import mesh_problem
from der.scene.overrides import apply_overrides, parse_overrides
from der.scene.schema import (DEFAULTED_TABLES, REQUIRED, REQUIRED_TABLES, SCHEMA, Bad,
                              check_value, default_ds_min)
from der.scene.specs import (BendingSpec, BvpSpec, CompareSpec, ContactSpec, CurvatureSpec,
                             DynamicsSpec, MaterialSpec, MeshSpec, OutputSpec, PathSpec, RelaxSpec,
                             RingSpec, STUDIES, SectionSpec, StabilitySpec, StatesSpec)


SLENDER_MIN, SLENDER_MAX = 5.0, 1e6   # edge length over the section's larger side


def load_scene(path, overrides=(), check_mesh=True) -> Scene:
    """Read the scene file ``path`` (or TOML text: a string with a newline in it) and return it
    validated, with ``overrides`` applied.

    ``overrides``: a dict ``{"key.path": value}``, ``"key.path=VALUE"`` strings (VALUE parsed as
    TOML, else a bare string) or ``(key_path, value)`` pairs. The scene's name is the file's
    stem (for text: "scene"). ``check_mesh``: see :func:`scene_from_dict`.
    """
    if isinstance(path, str) and "\n" in path:
        try:
            raw = tomllib.loads(path)
        except tomllib.TOMLDecodeError as e:
            raise SceneError(f"TOML syntax error: {e}", "<text>") from None
        scene = scene_from_dict(raw, "scene", "<text>", overrides, check_mesh=check_mesh)
        if check_mesh:
            _raise_mesh_problem(scene, "<text>", parse_overrides(overrides), include_path=True)
        return scene
    source = str(path)
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"TOML syntax error: {e}", source) from None
    except UnicodeDecodeError:
        raise SceneError("cannot read file: not UTF-8 text", source) from None
    except ValueError as e:  # tomllib: e.g. an integer of thousands of digits
        raise SceneError(f"cannot read a value: {str(e).split(';')[0]}", source) from None
    except OSError as e:
        raise SceneError(f"cannot read file: {e.strerror or e}", source) from None
    scene = scene_from_dict(raw, Path(path).stem, source, overrides, check_mesh=check_mesh)
    if check_mesh:  # the user's scene: also at the largest curvature its path reaches
        _raise_mesh_problem(scene, source, parse_overrides(overrides), include_path=True)
    return scene


def scene_from_dict(d: dict, name: str, source: str, overrides=(), check_mesh=True) -> Scene:
    """Validate the scene dict ``d`` (as read from TOML) and build the :class:`Scene`.

    ``check_mesh``: refuse a mesh that cannot resolve the scene's natural curvature or would not
    fit in memory (:func:`mesh_problem`; :func:`load_scene` also checks the largest curvature
    of the scene's path, derived scenes such as the convergence ladder's rungs run no path).
    Off only for scenes derived internally on purpose coarser than the user's (the multilevel
    start's coarse levels)."""
    pairs = parse_overrides(overrides)
    if pairs:
        d = apply_overrides(d, pairs)
    scene = _Parser(source, {k for k, _ in pairs}).scene(d, name)
    if check_mesh:
        _raise_mesh_problem(scene, source, pairs, include_path=False)
    return scene


def check_mesh(scene, include_path=True) -> None:
    """Raise SceneError if ``scene``'s mesh cannot resolve its natural curvature (with
    ``include_path``: also the largest its path reaches) or would not fit in memory."""
    _raise_mesh_problem(scene, scene.source, (), include_path)


_check_scene_mesh = check_mesh  # for Scene's methods, whose check_mesh argument hides it


def _raise_mesh_problem(scene, source, pairs, include_path):
    problem = mesh_problem(scene, include_path)
    if problem is not None:
        key, text, involved = problem
        parser = _Parser(source, {k for k, _ in pairs})
        src = "--set" if any(parser.is_overridden(k) for k in involved) else source
        raise SceneError(text, src, key)


class _Parser:
    def __init__(self, source: str, overridden: set[str]):
        self.source, self.overridden = source, overridden

    def is_overridden(self, key: str) -> bool:
        return any(key == k or key.startswith(k + ".") for k in self.overridden)

    def error(self, key: str, problem: str, *got):
        src = "--set" if self.is_overridden(key) else self.source
        return SceneError(problem, src, key, *got)

    def table(self, d: dict, name: str) -> dict:
        """The table ``name`` with every key checked and defaults filled in (None: absent)."""
        raw = d if name == "" else d.get(name, {})
        if not isinstance(raw, dict):
            raise self.error(name, "must be a table", raw)
        out = {}
        for key, value in raw.items():
            path = f"{name}.{key}" if name else key
            if name == "" and key and key in SCHEMA:
                continue  # a table, read on its own
            if key not in SCHEMA[name]:
                if name == "":
                    what = "table" if isinstance(value, dict) else "key"
                    known = ", ".join(t for t in SCHEMA if t) + "; top-level key: description"
                    raise self.error(path, f"unknown {what} (known tables: {known})")
                raise self.error(path, f"unknown key (known in [{name}]: "
                                 + ", ".join(SCHEMA[name]) + ")")
            try:
                out[key] = SCHEMA[name][key][0](value)
            except Bad as e:
                raise self.error(path, str(e), value) from None
        for key, (_, default) in SCHEMA[name].items():
            if key in out:
                continue
            if default is REQUIRED:
                raise self.error(f"{name}.{key}", "required key missing")
            out[key] = list(default) if isinstance(default, list) else default
        return out

    def scene(self, d: dict, name: str) -> Scene:
        if not isinstance(d, dict):
            raise SceneError("a scene must be a TOML table", self.source)
        top = self.table(d, "")
        for t in REQUIRED_TABLES:
            if t not in d:
                raise self.error(t, "required table missing")
        data = {k: v for k, v in top.items() if v is not None}
        tables = {}
        for t in SCHEMA:
            if t and (t in d or t in DEFAULTED_TABLES):
                tables[t] = self.table(d, t)
                data[t] = {k: v for k, v in tables[t].items() if v is not None}
        for t in ("path", "bending"):  # the smallest step: its default depends on [contact]
            if t in tables and tables[t]["ds_min"] is None:  # (kept out of data, so that a
                # scene derived from this one with [contact] added or removed resolves it anew)
                tables[t]["ds_min"] = default_ds_min("contact" in tables)
        ring = self.ring(tables["ring"])
        self.slenderness(ring, tables["section"])
        data["ring"]["edge_length_factors"] = list(ring.edge_length_factors)
        n = ring.sides
        studies = {t: getattr(self, t)(tables[t], ring) for t in STUDIES if t in tables}
        return Scene(name=name, source=self.source, data=data, ring=ring,
                     section=SectionSpec(**tables["section"]),
                     material=MaterialSpec(**tables["material"]),
                     curvature=self.curvature(tables["curvature"], n),
                     mesh=MeshSpec(**tables["mesh"]), output=OutputSpec(**tables["output"]),
                     contact=self.contact(tables.get("contact"), tables["section"]), **studies)

    # -- model tables ------------------------------------------------------------------------
    def ring(self, r: dict) -> RingSpec:
        n, L = r["sides"], r["edge_length"]
        factors = r["edge_length_factors"] or [1.0] * n
        if len(factors) != n:
            raise self.error("ring.edge_length_factors",
                             f"must have one factor per side, {n} entries", factors)
        # an equiangular polygon closes iff sum L_k exp(i k 2 pi / n) = 0
        gap = abs(sum(f * complex(math.cos(2 * math.pi * k / n), math.sin(2 * math.pi * k / n))
                      for k, f in enumerate(factors)))
        if gap > 1e-9 * n:
            raise self.error("ring.edge_length_factors",
                             f"the equiangular polygon does not close (gap {gap:.3g} L): "
                             "opposite-edge pairs must change together", factors)
        slots = r["slot_angles"]
        if not isinstance(slots[0], list):
            slots = [slots] * n
        elif len(slots) != n:
            raise self.error("ring.slot_angles",
                             f"must be one [theta_1, theta_2] pair or {n} pairs (one per joint)",
                             r["slot_angles"])
        radius = None
        if r["corners"] == "rounded":
            radius = r["corner_radius"]
            if radius is None:
                raise self.error("ring.corner_radius", 'required when ring.corners = "rounded"')
            straight = L * min(factors) - 2.0 * radius * math.tan(math.pi / n)
            if straight <= 1e-9 * L:
                raise self.error("ring.corner_radius",
                                 f"too large: leaves no straight part on the shortest edge "
                                 f"(L - 2 r tan(pi/n) = {straight:.4g} m)", radius)
            if any(s != [90.0, 90.0] for s in slots):
                raise self.error("ring.slot_angles",
                                 'only the standard [90, 90] is defined with '
                                 'ring.corners = "rounded"',
                                 r["slot_angles"])
        return RingSpec(sides=n, edge_length=L, edge_length_factors=tuple(factors),
                        corners=r["corners"], corner_radius=radius,
                        slot_angles_rad=tuple((math.radians(a), math.radians(b)) for a, b in slots))

    def slenderness(self, ring, section):
        """A rod: the edge length over the section's larger side within [SLENDER_MIN,
        SLENDER_MAX] (beyond, the stretching stiffness E A L^2 / (G J) leaves double precision)."""
        ratio = ring.edge_length / max(section["width"], section["height"])
        if not SLENDER_MIN <= ratio <= SLENDER_MAX:
            raise self.error("ring.edge_length",
                             f"ring.edge_length / max(section.width, section.height) = "
                             f"{ratio:.3g} is outside [{SLENDER_MIN:g}, {SLENDER_MAX:g}]: "
                             "the rod model needs a slender rod", ring.edge_length)

    def curvature(self, c: dict, n: int) -> CurvatureSpec:
        p = c["pattern"]
        if isinstance(p, list):
            if len(p) != n:
                raise self.error("curvature.pattern",
                                 f"must have one sign per side, {n} entries", p)
            return CurvatureSpec(c["out_of_plane"], c["in_plane"], tuple(p), "custom")
        if p == "I":
            signs = [1] * n
        elif p == "II":
            if n % 2:
                raise self.error("curvature.pattern", '"II" (alternating) needs an even number '
                                 f'of sides, ring.sides = {n}', p)
            signs = [(-1) ** k for k in range(n)]
        else:
            known = {4: [1, 1, -1, -1], 6: [1, -1, -1, 1, -1, -1]}
            if n not in known:
                raise self.error("curvature.pattern",
                                 '"III" is defined for squares and hexagons only, ring.sides = '
                                 f'{n}; give a list of signs', p)
            signs = known[n]
        return CurvatureSpec(c["out_of_plane"], c["in_plane"], tuple(signs), p)

    # -- studies -----------------------------------------------------------------------------
    def _file(self, key, value):
        """A file named by a scene key, relative to the scene file's folder."""
        p = Path(value).expanduser()
        if not p.is_absolute() and self.source not in ("<text>", "<dict>"):
            p = Path(self.source).resolve().parent / p
        return str(p)

    def contact(self, t, section):
        """The ``[contact]`` table (None if absent): thickness default the section's height h,
        activation default a quarter of the thickness."""
        if t is None:
            return None
        d = section["height"] if t["thickness"] is None else t["thickness"]
        dhat = 0.25 * d if t["activation"] is None else t["activation"]
        return ContactSpec(thickness=d, activation=dhat, stiffness=t["stiffness"])

    def relax(self, t, ring):
        if t["start"] == "file":
            if t["state_file"] is None:
                raise self.error("relax.state_file", 'required when relax.start = "file"')
            t = dict(t, state_file=self._file("relax.state_file", t["state_file"]))
            if not Path(t["state_file"]).is_file():
                raise self.error("relax.state_file", "no such file", t["state_file"])
        return RelaxSpec(**t)

    def stability(self, t, ring):
        return StabilitySpec(**t)

    def dynamics(self, t, ring):
        if not t["dt_min"] <= t["dt"] <= t["dt_max"]:
            raise self.error("dynamics.dt", "must satisfy dynamics.dt_min <= dt <= dynamics.dt_max",
                             t["dt"])
        return DynamicsSpec(**t)

    def _steps(self, table, t):
        if not t["ds_min"] <= t["ds"] <= t["ds_max"]:
            raise self.error(f"{table}.ds",
                             f"must satisfy {table}.ds_min <= ds <= {table}.ds_max", t["ds"])

    def _range(self, table, t):
        if t["from"] == t["to"]:
            raise self.error(f"{table}.to", f"must differ from {table}.from", t["to"])
        if "param" in t:
            for end in ("from", "to"):
                try:
                    check_value(t["param"], t[end])
                except Bad as e:
                    raise self.error(f"{table}.{end}", f"{e}, as a value of {t['param']}",
                                     t[end]) from None

    def path(self, t, ring):
        self._steps("path", t)
        self._range("path", t)
        ref = t["reference"]
        if ref is not None:
            ref = self._file("path.reference", ref)
            if not Path(ref).is_file():
                raise self.error("path.reference", "no such file", t["reference"])
        return PathSpec(param=t["param"], start=t["from"], stop=t["to"], ds=t["ds"],
                        ds_min=t["ds_min"], ds_max=t["ds_max"], max_points=t["max_points"],
                        stability=t["stability"], animate=t["animate"], reference=ref)

    def bending(self, t, ring):
        self._steps("bending", t)
        self._range("bending", t)
        n, at, points = ring.sides, t["at"], t["points"]
        if at == "auto":
            at = "edges" if n % 4 == 0 else "corners"
        if points == "auto":
            if n % 2:
                raise self.error("bending.points", '"auto" needs an even number of sides, '
                                 f'ring.sides = {n}; give two indices', points)
            points = [0, n // 2]
        if max(points) >= n:
            raise self.error("bending.points", f"indices must be < ring.sides = {n}", points)
        return BendingSpec(start=t["from"], stop=t["to"], at=at, points=tuple(points), ds=t["ds"],
                           ds_min=t["ds_min"], ds_max=t["ds_max"], max_points=t["max_points"],
                           animate=t["animate"])

    def states(self, t, ring):
        order = ("relax", "paths", "bending", "deflation")
        searches = tuple(s for s in order if s in t["searches"])
        return StatesSpec(**dict(t, seeds=tuple(t["seeds"]), start_modes=tuple(t["start_modes"]),
                                 searches=searches, load_points=tuple(t["load_points"]),
                                 deflation_amplitudes=tuple(t["deflation_amplitudes"])))

    def bvp(self, t, ring):
        if t["ds"] > t["ds_max"]:
            raise self.error("bvp.ds", "must be <= bvp.ds_max", t["ds"])
        if not t["bending"]:  # with bending, from/to are the angle Theta in radians
            self._range("bvp", t)
        return BvpSpec(model=t["model"], tol=t["tol"], nodes=t["nodes"], param=t["param"],
                       start=t["from"], stop=t["to"], ds=t["ds"], ds_max=t["ds_max"],
                       max_points=t["max_points"], bending=t["bending"],
                       time_budget_s=t["time_budget_s"])

    def compare(self, t, ring):
        return CompareSpec(nodes_per_edge=tuple(t["nodes_per_edge"]), tol=t["tol"])


@dataclass(frozen=True)
class Scene:
    name: str
    source: str
    data: dict           # resolved scene: overrides applied, defaults filled in, file units
    ring: RingSpec
    section: SectionSpec
    material: MaterialSpec
    curvature: CurvatureSpec
    mesh: MeshSpec
    output: OutputSpec
    relax: RelaxSpec | None = None
    stability: StabilitySpec | None = None
    dynamics: DynamicsSpec | None = None
    path: PathSpec | None = None
    bending: BendingSpec | None = None
    states: StatesSpec | None = None
    bvp: BvpSpec | None = None
    compare: CompareSpec | None = None
    contact: ContactSpec | None = None  # self-contact barrier; None: the rod passes through itself

    @property
    def studies(self) -> tuple[str, ...]:
        """Names of the studies this scene asks for, in run order."""
        return tuple(s for s in STUDIES if getattr(self, s) is not None)

    @property
    def n_nodes(self) -> int:
        """Nodes (= discrete edges) of the built ring: n per side plus, with rounded corners,
        ``mesh.nodes_per_corner`` per corner (der.model.ring.build_ring builds exactly these)."""
        per_side = self.mesh.nodes_per_edge
        if self.ring.corners == "rounded":
            per_side += self.mesh.nodes_per_corner
        return self.ring.sides * per_side

    @property
    def kappa_n(self) -> float:
        """Out-of-plane natural curvature magnitude, 1/m."""
        return 2 * math.pi * self.curvature.out_of_plane / self.ring.edge_length

    @property
    def kappa_0(self) -> float:
        """In-plane natural curvature magnitude, 1/m."""
        return 2 * math.pi * self.curvature.in_plane / self.ring.edge_length

    def with_values(self, values: dict, check_mesh: bool = True) -> "Scene":
        """A new validated scene with each ``key: value`` of ``values`` set. ``check_mesh``:
        refuse a mesh that cannot resolve the natural curvature, also the largest the scene's
        path reaches (off only for scenes made coarser on purpose, such as the multilevel
        start's coarse levels, which only start the next level)."""
        from der.scene.overrides import apply_overrides
        scene = scene_from_dict(apply_overrides(self.data, list(values.items())), self.name,
                                self.source, check_mesh=False)
        if check_mesh:
            _check_scene_mesh(scene)
        return scene

    def with_table(self, table: str, check_mesh: bool = True) -> "Scene":
        """This scene, or with the study table ``table`` at its defaults if it has none (the
        mesh checked against the new table's range unless ``check_mesh`` is False: for a
        caller that sets the range next)."""
        if getattr(self, table) is not None:
            return self
        scene = scene_from_dict(dict(self.data, **{table: {}}), self.name, self.source,
                                check_mesh=False)
        if check_mesh:
            _check_scene_mesh(scene)
        return scene

    def to_toml(self) -> str:
        """The resolved scene (defaults filled in, overrides applied) as TOML text, which
        :func:`der.load_scene` reads back to the same scene."""
        import tomli_w

        head = f"# {self.name}: resolved by der from {self.source}\n"
        return head + tomli_w.dumps(self.data)

    def with_value(self, key: str, value) -> "Scene":
        """A new validated scene with ``key`` (a path such as ``curvature.out_of_plane``) set:
        :meth:`with_values` with one key."""
        return self.with_values({key: value})
