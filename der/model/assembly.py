"""The ring's topology and the assembly of its Hessian, written once.

The energy is a sum over stencils: vertex ``i`` couples node ``i - 1``, the twist of edge
``i - 1``, node ``i``, the twist of edge ``i`` and node ``i + 1`` (11 dofs), and edge ``j``
couples the positions of nodes ``j`` and ``j + 1`` (6 dofs), indices modulo ``N`` round the
closed loop. :class:`Stencils` holds those dof indices as integer arrays, built once per ring,
and the banded order that folds the loop's wrap-around into a narrow band
(:func:`folded_order`). Every assembler takes them from here: the banded Hessian
(:func:`banded`, LAPACK upper banded storage for Cholesky), the CSR matrix (:func:`csr`), the
continuation's bordered matrix (``der.kernels.banded.scatter_bordered`` with the same arrays),
and the rows added to a banded matrix (:func:`pin_gauge`, :func:`add_penalty_rows`).

A :class:`BandLayout` is a dof order ``pos`` (``pos[k]`` = banded row of dof ``k``) with its
half-bandwidth ``bw``: the stencils' folded order, or a reverse Cuthill-McKee order when
contact pairs couple nodes far apart along the ring (:meth:`BandLayout.with_pairs`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


def folded_order(n):
    """Position of each node in the order 0, N-1, 1, N-2, ...: neighbours stay within 2."""
    p = np.arange(n)
    return np.where(p < (n + 1) // 2, 2 * p, 2 * (n - 1 - p) + 1)


def node_layout(node_pos):
    """The dof order of a node order: node ``p``'s four dofs at rows ``4 node_pos[p] + a``."""
    return (4 * np.asarray(node_pos)[:, None] + np.arange(4)[None, :]).ravel()


@dataclass(frozen=True)
class BandLayout:
    """A dof order ``pos`` (``pos[k]`` = row of dof ``k``) and the half-bandwidth ``bw`` of a
    banded matrix in it."""

    pos: np.ndarray
    bw: int

    def to_band(self, v):
        """``v`` (dof order) in this layout's row order."""
        out = np.empty_like(v)
        out[self.pos] = v
        return out

    def from_band(self, y):
        """``y`` (row order) back in dof order."""
        return y[self.pos]

    def quad(self, ab, p):
        """``p . H p`` for the banded matrix ``ab`` in this layout and ``p`` in dof order."""
        from der.kernels.banded import quad

        return float(quad(ab, self.to_band(p)))

    @classmethod
    def with_pairs(cls, stencils, nodes):
        """Reverse Cuthill-McKee order of the ring's node graph (stencils: nodes up to 2 apart)
        with the contact pairs' nodes (M, 4) joined, and the band it needs. The same pairs give
        the same layout object (the last ``PAIR_LAYOUTS`` are kept): a solver may keep what it
        derived from it."""
        nodes = np.ascontiguousarray(nodes, dtype=np.int64)
        key = (stencils.n, nodes.tobytes())
        lay = _pair_layouts.get(key)
        if lay is None:
            lay = cls._rcm(stencils, nodes)
            if len(_pair_layouts) >= PAIR_LAYOUTS:
                _pair_layouts.pop(next(iter(_pair_layouts)))
            _pair_layouts[key] = lay
        return lay

    @classmethod
    def _rcm(cls, stencils, nodes):
        import scipy.sparse as sp
        from scipy.sparse.csgraph import reverse_cuthill_mckee

        n = stencils.n
        i = np.arange(n)
        a, b = np.triu_indices(4, 1)
        rows = np.concatenate([i, i, nodes[:, a].ravel()])
        cols = np.concatenate([(i + 1) % n, (i + 2) % n, nodes[:, b].ravel()])
        # the symmetric graph's canonical CSR (sorted, no duplicates: what (g + g.T).tocsr()
        # gives), made directly
        keys = np.unique(np.concatenate([rows * n + cols, cols * n + rows]))
        indptr = np.concatenate([[0], np.cumsum(np.bincount(keys // n, minlength=n))])
        g = sp.csr_matrix((np.ones(len(keys)), (keys % n).astype(np.int32),
                           indptr.astype(np.int32)), shape=(n, n))
        order = reverse_cuthill_mckee(g, symmetric_mode=True)
        node_pos = np.empty(n, np.int64)
        node_pos[order] = np.arange(n)
        pos = node_layout(node_pos)
        return cls(pos, max(stencils.span(pos), pair_span(pos, nodes)))


PAIR_LAYOUTS = 16  # contact layouts kept by BandLayout.with_pairs, keyed by their pairs
_pair_layouts = {}


def pair_span(perm, nodes):
    """The band the contact pairs' position dofs need in the order ``perm`` (0 without pairs)."""
    if not len(nodes):
        return 0
    qp = perm[(4 * nodes[:, :, None] + np.arange(3)[None, None, :]).reshape(len(nodes), -1)]
    return int((qp.max(1) - qp.min(1)).max())


@dataclass(frozen=True, eq=False)
class Stencils:
    """The dofs of every stencil of a closed ring of ``n`` nodes, and its folded layout."""

    n: int
    vertex: np.ndarray   # (N, 11) int64: dofs of vertex stencil i, from 4 (i - 1)
    edge: np.ndarray     # (N, 6) int64: position dofs of nodes j and j + 1
    layout: BandLayout   # the folded order and its band

    @classmethod
    def of_ring(cls, n):
        nd = 4 * n
        i = np.arange(n)[:, None]
        vertex = ((4 * ((i - 1) % n) + np.arange(11)[None, :]) % nd).astype(np.int64)
        a = np.arange(6)[None, :]
        edge = (4 * ((i + a // 3) % n) + a % 3).astype(np.int64)
        pos = node_layout(folded_order(n))
        bw = int((pos[vertex].max(1) - pos[vertex].min(1)).max())
        return cls(n, vertex, edge, BandLayout(pos, bw))

    def span(self, perm):
        """The half-bandwidth of the stencils in the dof order ``perm`` (index -> row)."""
        pv = perm[self.vertex]
        return int((pv.max(1) - pv.min(1)).max())

    @cached_property
    def csr_index(self):
        """(rows, cols) of every local Hessian entry, vertex stencils then edges."""
        v, e = self.vertex, self.edge
        return (np.concatenate([np.repeat(v, 11, axis=1).ravel(), np.repeat(e, 6, axis=1).ravel()]),
                np.concatenate([np.tile(v, (1, 11)).ravel(), np.tile(e, (1, 6)).ravel()]))


def banded(stencils, hv, hs, layout=None, blocks=None):
    """Upper banded storage (bw + 1, 4N) of the Hessian from the local Hessians ``hv``, ``hs``
    and contact blocks ``blocks`` = ((M, 12, 12), nodes (M, 4)) if any, in ``layout`` (default
    the stencils' folded one)."""
    from der.kernels.banded import scatter_banded, scatter_position_blocks

    lay = stencils.layout if layout is None else layout
    ab = np.zeros((lay.bw + 1, 4 * stencils.n), order="F")  # LAPACK's layout: no copy there
    scatter_banded(hv, hs, stencils.vertex, stencils.edge, lay.pos, lay.bw, ab)
    if blocks is not None:
        H, nodes = blocks
        scatter_position_blocks(np.ascontiguousarray(H), nodes, lay.pos, lay.bw, ab)
    return ab


def csr(stencils, hv, hs):
    """The Hessian as a scipy CSR matrix in the natural dof order."""
    import scipy.sparse as sp

    r, c = stencils.csr_index
    nd = 4 * stencils.n
    return sp.coo_matrix((np.concatenate([hv.ravel(), hs.ravel()]), (r, c)),
                         shape=(nd, nd)).tocsr()


def pin_gauge(layout, t0, ab):
    """Add to the banded Hessian ``ab`` a stiff spring on the six rigid-body motions: node 0's
    position, node 1's motion normal to edge 0 (tangent ``t0``), and edge 0's twist angle (the
    local gauge of the continuation). Energy is invariant under rigid motions, so at an
    equilibrium the Hessian is singular along them, and away from one its rotational part is
    indefinite by about the gradient times the ring's size: either would make Cholesky fail or
    need a shift that damps every Newton step."""
    from der.kernels.banded import add_gauge_springs

    add_gauge_springs(ab, layout.bw, layout.pos, np.asarray(t0, dtype=float))


def add_penalty_rows(layout, ab, rows, sigma):
    """Add ``sigma c c^T`` for each constraint row ``c`` (its ``idx`` and ``val``) to the banded
    matrix ``ab`` (the rows' entries summed first); ValueError if a row reaches outside the
    band."""
    import scipy.sparse as sp

    nd = ab.shape[1]
    P = sp.coo_matrix((np.concatenate([sigma * np.outer(r.val, r.val).ravel() for r in rows]),
                       (np.concatenate([np.repeat(r.idx, len(r.idx)) for r in rows]),
                        np.concatenate([np.tile(r.idx, len(r.idx)) for r in rows]))),
                      shape=(nd, nd)).tocsr().tocoo()
    i, j = layout.pos[P.row], layout.pos[P.col]
    keep = i <= j
    if np.any(j[keep] - i[keep] > layout.bw):
        raise ValueError("constraint rows reach outside the Hessian's band")
    np.add.at(ab, (layout.bw + i[keep] - j[keep], j[keep]), P.data[keep])


@dataclass(frozen=True)
class ConstraintRow:
    """One linear constraint row ``val . q[idx] = c(lam)`` of a continuation or a constrained
    stability problem: its dof indices and coefficients, the residual ``rhs = c(lam) - C q`` at
    the state it was made at, ``clam = dc/dlam``, and the node it is attached to in the banded
    ordering of the bordered matrix."""

    idx: np.ndarray
    val: np.ndarray
    rhs: float = 0.0
    clam: float = 0.0
    node: int = 0


def dense_rows(rows, nd):
    """The rows' coefficients as a dense matrix (len(rows), nd)."""
    C = np.zeros((len(rows), nd))
    for r, row in enumerate(rows):
        C[r, row.idx] += row.val
    return C
