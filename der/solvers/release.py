"""Free equilibria released from the extrema of a bending path.

Along a bending path the reaction moment vanishes where U(Theta) has a minimum or a maximum:
there the loaded state is also a free equilibrium. :func:`release_extrema` releases each such
point from its loads, relaxes it by Newton and checks its stability; :func:`distinct_stable`
keeps the stable ones that differ, telling symmetry images apart as the paper does (two states
with the same energy whose sides lie on top in a different order are two states).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ReleasedState:
    """A bending extremum released from its loads and relaxed."""

    theta: float                 # bending angle of the extremum, rad
    kind: str                    # "minimum" | "maximum" of U along the bending path
    energy_loaded: float         # U L / (G J) at the extremum, under the loads
    converged: bool              # Newton converged after the release
    energy: float | None         # U L / (G J) of the free equilibrium (None unless converged)
    stable: bool | None
    index: int | None
    on_top: str                  # which sides lie on top, e.g. "+-+-" (see :func:`signature`)
    state: object                # the free RodState (the last iterate if not converged)

    @property
    def theta_pi(self) -> float:
        return self.theta / np.pi


@dataclass
class DistinctState:
    """A stable free state, distinct by energy and stacking from the others of its list."""

    energy: float                # U L / (G J)
    on_top: str
    theta: float                 # the bending angle it was released from, rad
    image_of: int | None         # index of the first state it is a symmetry image of, or None
    group: int                   # that index, or its own
    source: ReleasedState

    @property
    def theta_pi(self) -> float:
        return self.theta / np.pi


def signature(ring, state) -> str:
    """Which side lies on top: the sign of each side midpoint's height above the ring's mean
    plane, as a string like "+-+-": along the normal of the state's own frame
    (:func:`der.analysis.identity.ring_frame`, the axis of least spread through the centroid),
    turned to +z. Not along z itself: a released state may come out tilted, and its heights
    along z then read another pattern (the alternating state of square-I read "-+--")."""
    from der.analysis.identity import ring_frame

    c, E = ring_frame(state.x)
    normal = E[:, 2] if E[2, 2] >= 0 else -E[:, 2]
    sig = ""
    for k in range(ring.sides):
        j = ring.side_start[k] + ring.edges_per_side // 2
        z = float((state.x[j] - c) @ normal)
        sig += "+" if z > 1e-6 else ("-" if z < -1e-6 else "0")
    return sig


def release_extrema(ring, model, extrema, tol=1e-8, max_iter=100):
    """Release each extremum of :func:`der.solvers.paths.bending_extrema` and relax it;
    returns a list of :class:`ReleasedState`."""
    from der.analysis.stability import stability
    from der.solvers.newton import relax

    out = []
    for e in extrema:
        r = relax(model, e["point"].state, tol=tol, max_iter=max_iter, homotopy=())
        st = stability(model, r.state, 4) if r.converged else None
        out.append(ReleasedState(
            theta=e["theta"], kind=e["kind"], energy_loaded=e["U_L_GJ"], converged=r.converged,
            energy=r.energy if r.converged else None,
            stable=None if st is None else st.stable, index=None if st is None else st.index,
            on_top=signature(ring, r.state), state=r.state))
    return out


def distinct_stable(states, rtol=1e-6):
    """The stable states of ``states`` (ReleasedState), told apart by energy and by which sides
    lie on top (as the paper does: +-+- and -+-+ are listed both). Each gets ``image_of``: the
    index in this list of the first state it is a symmetry image of (same energy, congruent:
    see :func:`congruent`), or None; and ``group``: that index, or its own."""
    out: list[DistinctState] = []

    def same(a, b):
        return abs(a - b) <= rtol * abs(b)

    for s in states:
        if not s.stable:
            continue
        if any(same(d.energy, s.energy) and d.on_top == s.on_top for d in out):
            continue
        image = next((i for i, d in enumerate(out)
                      if d.image_of is None and same(d.energy, s.energy)
                      and congruent(d.source.state.x, s.state.x)), None)
        out.append(DistinctState(s.energy, s.on_top, s.theta, image,
                                 len(out) if image is None else image, s))
    return out


def group_of(distinct, s, rtol=1e-6):
    """The symmetry group (index into ``distinct``) of the released state ``s``, or None."""
    if not s.stable:
        return None
    d = next((d for d in distinct if d.on_top == s.on_top
              and abs(d.energy - s.energy) <= rtol * abs(s.energy)), None)
    return None if d is None else d.group


def congruent(xa, xb, tol=1e-5) -> bool:
    """Whether two states (node positions / L) are images of each other under a rigid motion, a
    mirror reflection and a relabelling of the nodes (a rotation or reversal of the ring): their
    sorted pairwise node distances agree to ``tol``. The test is necessary; with equal energies
    it tells symmetry images from different states in practice (these differ by 1e-2 or more,
    relaxed states are accurate to ~1e-8)."""
    from scipy.spatial.distance import pdist

    if len(xa) != len(xb):
        return False
    return float(np.abs(np.sort(pdist(xa)) - np.sort(pdist(xb))).max()) < tol
