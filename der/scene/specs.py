"""Frozen dataclasses of a scene (docs/architecture.md; keys documented in docs/scenes.md).

Lengths in metres, moduli in pascals, angles in radians (fields named ``*_rad``; degrees in the
file, except the bending angle which the file gives in radians). Curvatures are dimensionless,
``kappa L / (2 pi)`` with ``L = ring.edge_length``.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RingSpec:
    sides: int                                   # n >= 3
    edge_length: float                           # L, nominal corner-to-corner length, m
    edge_length_factors: tuple[float, ...]       # len n; edge k has length L * factor[k]
    corners: str                                 # "rigid" | "rounded"
    corner_radius: float | None                  # m; None unless corners == "rounded"
    slot_angles_rad: tuple[tuple[float, float], ...]  # len n; joint k joins edge k-1 and edge k

    @property
    def edge_lengths(self) -> tuple[float, ...]:
        """Length of each edge, m (``edge_length * edge_length_factors``)."""
        return tuple(self.edge_length * f for f in self.edge_length_factors)


@dataclass(frozen=True)
class SectionSpec:
    width: float    # t, in the ring's plane, m
    height: float   # h, normal to the ring's plane, m


@dataclass(frozen=True)
class MaterialSpec:
    E: float                 # Young's modulus, Pa
    nu: float                # Poisson's ratio, -1 < nu < 0.5
    density: float           # kg/m^3, used only by dynamics
    alpha: float | None      # E I1 / (G J) stated directly, or None
    beta: float | None       # E I2 / (G J) stated directly, or None


@dataclass(frozen=True)
class CurvatureSpec:
    out_of_plane: float          # kappa_n L / (2 pi)
    in_plane: float              # kappa_0 L / (2 pi)
    signs: tuple[int, ...]       # len n, each -1, 0 or +1: edge k carries signs[k] * curvature
    pattern: str                 # "I" | "II" | "III" | "custom" (explicit list in the file)


@dataclass(frozen=True)
class MeshSpec:
    nodes_per_edge: int      # >= 4
    nodes_per_corner: int    # >= 2, used only if corners == "rounded"


@dataclass(frozen=True)
class ContactSpec:
    thickness: float     # d, diameter of the rod's contact capsules, m (default section.height)
    activation: float    # dhat, gap D - d below which the barrier acts, m (default d / 4)
    stiffness: float     # barrier line pressure at mid-activation / (G J / L^2)


@dataclass(frozen=True)
class RelaxSpec:
    method: str          # "newton" | "dynamic"
    tol: float           # gradient norm / (G J / L^2), dimensionless
    max_iter: int
    seed: int            # seed of the symmetry-breaking perturbation
    perturbation: float  # perturbation amplitude / L
    start: str           # "perturbed" | "eigenvector" | "file"
    multilevel: bool     # relax on coarser meshes first (der.solvers.multilevel.relax_scene)
    state_file: str | None = None  # with start = "file": a saved state (.npz), absolute path
    coarse_corners: str = "rigid"  # rounded corners' coarse levels: "rigid" | "rounded"


@dataclass(frozen=True)
class StabilitySpec:
    n_eigs: int          # lowest eigenvalues reported (rigid-body modes removed)
    export_mode: bool    # write the lowest mode shape
    time_budget_s: float = 600.0  # wall-clock seconds for the eigensolver, then status time_budget


@dataclass(frozen=True)
class DynamicsSpec:
    end_time: float      # s
    dt: float            # initial time step, s
    dt_min: float        # s
    dt_max: float        # s
    damping: float       # mass-proportional damping coefficient, 1/s
    ke_tol: float        # stop when kinetic energy < ke_tol * G J / L
    max_steps: int
    frames: int          # frames written over the run
    scheme: str          # "implicit-midpoint" | "backward-euler"
    time_budget_s: float = 3600.0  # wall-clock seconds for the time stepping, then time_budget


@dataclass(frozen=True)
class PathSpec:
    param: str           # scene key path continued in, e.g. "curvature.out_of_plane"
    start: float         # TOML "from", in the units of that key
    stop: float          # TOML "to"
    ds: float            # initial arclength step
    ds_min: float
    ds_max: float
    max_points: int
    stability: bool      # stability of every point
    animate: bool        # VTK frame per point
    reference: str | None = None  # CSV overlay of energy_path.png, absolute path


@dataclass(frozen=True)
class BendingSpec:
    start: float             # bending angle Theta at the start, rad (TOML "from")
    stop: float              # rad (TOML "to")
    at: str                  # "edges" (load at edge midpoints) | "corners"
    points: tuple[int, int]  # the two loaded edges or corners (resolved from "auto")
    ds: float
    ds_min: float
    ds_max: float
    max_points: int
    animate: bool


@dataclass(frozen=True)
class BvpSpec:
    model: str           # "quarter" | "half" | "full" | "auto"
    tol: float
    nodes: int           # initial collocation mesh nodes per segment
    param: str
    start: float         # TOML "from"
    stop: float          # TOML "to"
    ds: float
    ds_max: float
    max_points: int
    bending: bool = False  # continue in the bending angle (from/to in radians) instead of param
    time_budget_s: float = 900.0  # wall-clock seconds per traced path, then status 3 (time budget)


@dataclass(frozen=True)
class CompareSpec:
    nodes_per_edge: tuple[int, ...]  # meshes of the convergence study
    tol: float                       # relaxation tolerance at every mesh (as relax.tol)


@dataclass(frozen=True)
class StatesSpec:
    budget_s: float                 # wall-time budget of the whole search, s
    seeds: tuple[int, ...]          # seeds of the perturbed flat ring (relaxation search)
    start_modes: tuple[str, ...]    # "perturbed", "eigenvector", "natural"
    searches: tuple[str, ...]       # "relax", "paths", "bending", "deflation", in that order
    load_points: tuple[str, ...]    # "edges" and/or "corners": the bending search's load sites
    search_nodes_per_edge: int      # mesh of the path and bending searches (0: the scene's)
    path_to: float                  # the paths search runs 0 -> path_to (0: twice the value)
    max_points: int                 # point limit of each bending path of the search
    tol: float                      # gradient tolerance of every relaxation (as relax.tol)
    deflation_power: float          # p of M(u; u*) = 1 / ||u - u*||^p + shift
    deflation_shift: float
    deflation_starts: int           # deflated Newton starts per known state
    deflation_amplitudes: tuple     # sizes of their pushes along the lowest modes, / L
    bvp: bool                       # re-converge each state on the full-ring BVP


@dataclass(frozen=True)
class OutputSpec:
    vtk: bool      # VTK frames and .pvd
    strip: bool    # rods as ribbons of the true cross-section (else lines)
    render: bool   # PNG render of the final state
    gif: bool      # animation of the frames


STUDIES = ("relax", "stability", "dynamics", "path", "bending", "states", "bvp", "compare")
