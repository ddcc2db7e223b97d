"""The state atlas's records and its identity rule (:mod:`der.solvers.atlas`): the stable states,
candidates, search reports and transitions, and the :class:`Atlas` that re-converges every
candidate on the scene's mesh, tells a new state from a known one (:mod:`der.analysis.identity`),
sorts states into configurations and closes each new configuration under the design's
symmetries."""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

from der.analysis.identity import (SAME_SHAPE, configuration_distance, design_symmetries,
                                   same_state, stacking)

log = logging.getLogger("der")


@dataclass
class AtlasState:
    """A stable state of the atlas (positions on the scene's mesh)."""

    id: int
    state: object            # RodState on the scene's mesh
    energy: float            # U L / (G J)
    min_eig: float
    stacking: str
    configuration: int
    symmetry: int            # index of the design symmetry mapping the configuration's first
    found_by: list           # state onto this one (0: it is the first)
    self_contact: bool = False
    min_edge_distance: float = math.nan  # / L
    coarse: object = None    # the same state on the search mesh (None until needed)
    bvp_energy: float | None = None
    bvp_status: str = "not run"


@dataclass
class Transition:
    """A snap seen along one bending path: from ``start`` under ``load`` in ``direction``, released
    at Theta ``theta`` (a zero-moment point or fold, ``kind``), landing in ``landing``."""

    start: int
    load: str
    direction: int           # +1: Theta 0 -> 2 pi, -1: 0 -> -2 pi
    theta: float             # rad
    kind: str                # "minimum" | "maximum" | "fold"
    landing: int
    barrier: float           # max U L/GJ along the path up to the release, minus the start's
    sites: tuple = ()        # the load sites, (kind, k) each
    by_symmetry: int = 0     # 0: a bending run made it; k: its image under design symmetry k


@dataclass
class SearchReport:
    name: str
    planned: int = 0         # runs planned (bending: load classes x directions x states)
    runs: int = 0            # runs done
    candidates: int = 0      # candidates handed to the identity rule
    converged: int = 0       # candidates that converged on the scene's mesh
    stable: int = 0          # ... with index 0
    new: int = 0             # new states
    failed: int = 0          # runs that did not complete (their points so far are used)
    wall_time_s: float = 0.0
    status: str = "not run"  # "done" | "budget" (stopped by the time budget) | "not run"
    note: str = ""


@dataclass
class Candidate:
    search: str
    detail: str
    status: str              # the fine relaxation's status, or "unstable"
    energy: float | None
    index: int | None
    state_id: int | None     # the atlas state it is (None: not kept)
    new: bool = False


class Atlas:
    """The searches and their results; :func:`build_atlas` runs them."""

    def __init__(self, scene, deadline):
        from der.solvers.multilevel import build

        self.scene, self.spec, self.deadline = scene, scene.states, deadline
        self.ring, self.model = build(scene)
        self.syms = design_symmetries(self.ring, self.model)
        self.thick = max(scene.section.width, scene.section.height) / scene.ring.edge_length
        # how far apart crossing parts must be for their order to count (stacking signatures,
        # the identity rule): without contact the section's larger side (closer, they lie on
        # each other and the model cannot tell the order); with [contact] every gap stays
        # above the thickness d, so half of it reads every crossing's order
        c = self.model.contact
        self.order_thick = self.thick if c is None else 0.5 * c.d
        m = self.spec.search_nodes_per_edge
        if m and m < scene.mesh.nodes_per_edge:
            mc = max(2, scene.mesh.nodes_per_corner * m // scene.mesh.nodes_per_edge)
            from der.scene.parse import check_mesh

            # the search mesh must resolve the scene's curvature (the bending search runs at
            # it); the scene's own [path] range is not the search's: the paths search checks
            # its range itself (status under_resolved in the coverage report)
            self.cscene = scene.with_values({"mesh.nodes_per_edge": m,
                                             "mesh.nodes_per_corner": mc}, check_mesh=False)
            check_mesh(self.cscene, include_path=False)
            self.cring, self.cmodel = build(self.cscene)
        else:
            self.cscene, self.cring, self.cmodel = scene, self.ring, self.model
        self.states: list[AtlasState] = []
        self.saddles: list = []       # positions of unstable equilibria found (deflated too)
        self.candidates: list[Candidate] = []
        self.transitions: list[Transition] = []
        self.reports: dict[str, SearchReport] = {"symmetry": SearchReport("symmetry")}
        self._pending: list[int] = []   # new configurations whose images are still to add
        self._closing = False

    # ------------------------------------------------------------------ time
    def left(self) -> float:
        return self.deadline - time.perf_counter()

    # ------------------------------------------------------------------ meshes
    def to_fine(self, cstate):
        if self.cring is self.ring:
            return cstate
        from der.solvers.start import prolong

        return prolong(self.cring, cstate, self.ring)

    def to_coarse(self, st: AtlasState):
        """The state on the search mesh (interpolated and relaxed there), or None."""
        if st.coarse is None:
            from der.solvers.newton import relax
            from der.solvers.start import prolong

            if self.cring is self.ring:
                st.coarse = st.state
            else:
                r = relax(self.cmodel, prolong(self.ring, st.state, self.cring),
                          tol=self.spec.tol, homotopy=())
                st.coarse = r.state if r.converged else False
        return st.coarse or None

    # ------------------------------------------------------------------ identity
    def consider(self, start, search, detail, relaxed=None):
        """Relax ``start`` (a state on the scene's mesh) and keep it if it converges with index
        0 and is new; returns the atlas state id or None. ``relaxed``: a RelaxResult already
        run from it."""
        from der.analysis.stability import stability
        from der.solvers.newton import relax

        rep = self.reports[search]
        rep.candidates += 1
        r = relaxed or relax(self.model, start, tol=self.spec.tol, homotopy=())
        if not r.converged:
            self.candidates.append(Candidate(search, detail, r.status, None, None, None))
            return None
        rep.converged += 1
        known = self.known(r.state)
        if known is not None:  # a known (stable) state: no need for its stability again
            return self.matched(known, search, detail, r.energy)
        st = stability(self.model, r.state, 4)
        if not st.stable:
            self.candidates.append(Candidate(search, detail, "unstable", r.energy, st.index,
                                             None))
            self._saddle(r.state.x)
            return None
        rep.stable += 1
        sid, new = self._match(r.state, r.energy, float(st.eigenvalues[0]), search)
        rep.new += int(new)
        self.candidates.append(Candidate(search, detail, "converged", r.energy, 0, sid, new))
        self.close_under_symmetry()
        return sid

    def close_under_symmetry(self):
        """Add the images of each new configuration's first state under every design symmetry
        (each relaxed on the scene's mesh: 0 or 1 Newton iterations): every state of a
        configuration is then in the atlas, whichever search found the configuration."""
        if self._closing:
            return
        self._closing = True
        rep = self.reports["symmetry"]
        t = time.perf_counter()
        try:
            from der.analysis.identity import image_state

            while self._pending:
                a = self.states[self._pending.pop(0)]
                for k, sym in enumerate(self.syms[1:], start=1):
                    img = image_state(self.model, a.state, sym)
                    rep.runs += 1
                    if self.known(img) is None:  # not the state itself (a symmetric state)
                        self.consider(img, "symmetry",
                                      f"image of state {a.id} under symmetry {k}")
        finally:
            self._closing = False
            rep.wall_time_s += time.perf_counter() - t
            rep.planned = rep.runs
            rep.status = "done"

    def known(self, state, coarse=False):
        """The id of the atlas state ``state`` is (on the scene's mesh, or ``coarse``: on the
        search mesh, against each state's version there), or None."""
        ring = self.cring if coarse else self.ring
        for a in self.states:
            x = (self.to_coarse(a) if coarse else a.state)
            if x is not None and same_state(x.x, state.x, ring, self.order_thick):
                return a.id
        return None

    def matched(self, sid, search, detail, energy):
        """Record a candidate that is the known state ``sid``."""
        rep = self.reports[search]
        rep.stable += 1
        self._found_by(sid, search)
        self.candidates.append(Candidate(search, detail, "converged", energy, 0, sid, False))
        return sid

    def reject(self, search, detail, status, energy=None, index=None):
        """Record a candidate of ``search`` that is not kept (``status``: why)."""
        self.candidates.append(Candidate(search, detail, status, energy, index, None))
        self.reports[search].candidates += 1

    def stabiliser(self, st):
        """The design symmetries that map the state ``st`` onto itself."""
        from der.analysis.identity import shape_distance

        return [g for g in self.syms if shape_distance(g.image(st.state.x), st.state.x)
                < SAME_SHAPE]

    def _saddle(self, x):
        from der.analysis.identity import shape_distance

        if all(shape_distance(x, y) > SAME_SHAPE for y in self.saddles):
            self.saddles.append(x.copy())

    def _contact(self, x):
        """(flag, smallest distance / L) of ``self_contact``: without ``[contact]`` whether two
        parts are closer than the section's larger side (touching or passing through, which
        the model does not prevent); with it, whether a pair is within the barrier's reach
        ``d + dhat`` (touching: the contact model keeps every gap above ``d``)."""
        c = self.model.contact
        if c is None:
            from der.analysis.contact import self_contact

            hit, dmin, _ = self_contact(x, self.thick)
            return hit, dmin
        dmin = c.min_distance(x)[0]
        return dmin < c.d + c.dhat, dmin

    def _found_by(self, sid, search):
        a = self.states[sid]
        if search not in a.found_by:
            a.found_by.append(search)

    def _match(self, state, energy, min_eig, search):
        sid = self.known(state)
        if sid is not None:
            self._found_by(sid, search)
            return sid, False
        conf, sym, new_conf = len({a.configuration for a in self.states}), 0, True
        for a in self.states:
            if a.symmetry != 0:
                continue
            d, k = configuration_distance(a.state.x, state.x, self.syms)
            if d < SAME_SHAPE:
                conf, sym, new_conf = a.configuration, k, False
                break
        hit, dmin = self._contact(state.x)
        a = AtlasState(len(self.states), state, float(energy), min_eig,
                       stacking(self.ring, state.x, self.order_thick), conf, sym, [search],
                       bool(hit), float(dmin))
        self.states.append(a)
        if new_conf:
            self._pending.append(a.id)
        log.info("%s: state %d, U L/GJ = %.6f, configuration %d (%s)", self.scene.name, a.id,
                 energy, conf, search)
        return a.id, True

