"""The relaxation study (``[relax]``, with ``[stability]``): an equilibrium from the flat ring.

Writes ``final_nodes.csv`` (m) and ``final.*`` VTK (``last_iterate_*`` if Newton did not
converge), ``lowest_mode.csv`` with ``stability.export_mode``, and its summary entries.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from der.studies._base import Result, base_summary, contact_summary, log, new_axes

TABLES = ("relax", "stability")
FOLDER = ""


@dataclass(repr=False)
class Equilibrium(Result):
    """An equilibrium of a ring, with its stability if it was asked for.

    Energies in J and as U L/(G J); ``positions`` (N, 3) in metres. ``state`` is None unless
    Newton converged (``last_iterate`` is then what it stopped at: never an answer).
    ``eigenvalues``: the lowest Hessian eigenvalues off the six rigid-body modes (of
    U L/(G J) in the dofs x/L and the twist angles), None without stability."""

    scene: object
    ring: object
    model: object
    converged: bool
    status: str
    message: str
    iterations: int
    energy_UL_GJ: float | None
    energy_J: float | None
    grad_norm: float
    state: object
    last_iterate: object
    levels: list = field(default_factory=list)
    escapes: int = 0
    wall_time_s: float = 0.0
    stability: object = None        # der.analysis.stability result, or None
    contact: dict | None = None
    start: str = "flat"             # "flat" or where the start state came from
    study = "relax"

    tol_used: float = 0.0           # the gradient test applied (tol, or a round-off floor)

    @property
    def stability_ok(self) -> bool:
        """Stability was computed and gave a verdict (False: see ``stability.message``)."""
        return self.stability is not None and self.stability.ok

    @property
    def ok(self) -> bool:
        return self.converged and (self.stability is None or self.stability.ok)

    @property
    def stable(self) -> bool | None:
        return bool(self.stability.stable) if self.stability_ok else None

    @property
    def index(self) -> int | None:
        return int(self.stability.index) if self.stability_ok else None

    @property
    def eigenvalues(self):
        return np.asarray(self.stability.eigenvalues) if self.stability_ok else None

    @property
    def positions(self):
        """Node positions (N, 3) in metres, or None unless converged."""
        return None if self.state is None else self.state.x * self.ring.L

    def _line(self):
        if not self.converged:
            return f"NOT CONVERGED ({self.status}), {self.iterations} Newton iterations"
        return (f"U L/GJ = {self.energy_UL_GJ:.6f} ({self.energy_J:.4g} J){_stab(self)}, "
                f"{_iterations(self)}, {self.wall_time_s:.2f} s")

    def table(self) -> dict:
        """Node positions in metres (``x``, ``y``, ``z``) and arclength ``s`` (m)."""
        x = self.positions if self.state is not None else self.last_iterate.x * self.ring.L
        seg = np.linalg.norm(np.roll(x, -1, axis=0) - x, axis=1)
        return {"node": np.arange(len(x)), "s": np.concatenate([[0.0], np.cumsum(seg)[:-1]]),
                "x": x[:, 0], "y": x[:, 1], "z": x[:, 2]}

    def plot(self, ax=None):
        """The centreline in 3D (on a 3D Axes) or seen from above (on a 2D Axes)."""
        ax = new_axes(ax, projection="3d")
        t = self.table()
        x, y, z = (np.append(t[k], t[k][0]) * 1e3 for k in ("x", "y", "z"))
        if hasattr(ax, "zaxis"):
            ax.plot(x, y, z, lw=1.5)
            ax.set_zlabel("z (mm)")
            ax.set_box_aspect((np.ptp(x) or 1, np.ptp(y) or 1, max(np.ptp(z), 1e-3 * np.ptp(x))))
        else:
            ax.plot(x, y, lw=1.5)
            ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_title(f"{self.scene.name}: {self._line().split(',')[0]}")
        return ax

    def save_state(self, path) -> Path:
        """Write the full state (positions, twist angles, reference frames) to ``path``
        (.npz); ``der.load_state`` reads it and ``der.relax(scene, start=...)`` starts from it."""
        from der.output.state import save_state

        if self.state is None:
            raise ValueError(f"{self.scene.name}: the relaxation did not converge; there is no "
                             "equilibrium to save")
        meta = {"scene": self.scene.name, "scene_toml": self.scene.to_toml(),
                "energy_UL_GJ": self.energy_UL_GJ}
        return save_state(path, self.state, self.ring.L, meta)

    def compute_stability(self, n_eigs=8):
        """The stability of this equilibrium (computed now if it was not); returns self."""
        if self.stability is None and self.state is not None:
            from der.analysis.stability import stability

            self.stability = stability(self.model, self.state, n_eigs, want_vectors=True)
        return self


def _stab(eq) -> str:
    if eq.stability is None:
        return ""
    if not eq.stability_ok:
        return f", stability unknown ({eq.stability.status}: {eq.stability.message})"
    return ", stable (index 0)" if eq.stable else f", unstable (index {eq.index})"


def resolve_start(scene, ring, start):
    """A RodState of ``ring`` from ``start`` (an Equilibrium, a saved state, a state file path,
    a RodState) or from ``relax.start = "file"``; None for the scene's own start. Raises
    SceneError naming ``relax.state_file`` (or ValueError) when it does not fit the ring."""
    from der.scene import SceneError

    key = None
    if start is None and scene.relax is not None and scene.relax.start == "file":
        start, key = scene.relax.state_file, "relax.state_file"
    if start is None:
        return None, "flat"
    label = "given state"
    if isinstance(start, (str, Path)):
        from der.output.state import load_state

        label = str(start)
        try:
            start = load_state(start)[0]
        except ValueError as e:
            if key:
                raise SceneError(str(e), scene.source, key) from None
            raise
    elif hasattr(start, "state") and hasattr(start, "ring"):  # an Equilibrium
        if start.state is None:
            raise ValueError("the start equilibrium did not converge")
        start = start.state
    elif hasattr(start, "rod_state"):  # a der.SavedState
        label, start = start.path, start.rod_state
    if start.n != ring.n_nodes:
        msg = (f"the start state has {start.n} nodes, the scene's ring {ring.n_nodes} (set "
               f"mesh.nodes_per_edge as when it was saved)")
        if key:
            raise SceneError(msg, scene.source, key)
        raise ValueError(msg)
    return start.copy(), label


def compute(scene, progress=None, start=None, stability=None) -> Equilibrium:
    """Relax ``scene`` (its ``[relax]`` keys, defaults if it has none) from its start or from
    ``start``; stability as ``[stability]`` says (``stability=True`` forces it with 8
    eigenvalues, False skips it)."""
    from der.solvers.multilevel import build, relax_scene

    scene = scene.with_table("relax")
    ring, model = build(scene)
    rs, label = resolve_start(scene, ring, start)
    ring, model, r = relax_scene(scene, ring, model, start=rs)
    conv = bool(r.converged)
    eq = Equilibrium(scene=scene, ring=ring, model=model, converged=conv, status=r.status,
                     message=r.message, iterations=r.iterations,
                     energy_UL_GJ=r.energy if conv else None,
                     energy_J=r.energy * ring.energy_scale if conv else None,
                     grad_norm=r.grad_norm, state=r.state if conv else None,
                     last_iterate=r.state, levels=list(r.levels), escapes=r.escapes,
                     wall_time_s=r.wall_time_s, start=label,
                     tol_used=getattr(r, "tol_used", 0.0) or scene.relax.tol)
    eq.last_energy = r.energy
    want = stability if stability is not None else scene.stability is not None
    if conv and want:
        from der.analysis.stability import stability as stab

        spec = scene.stability
        eq.stability = stab(model, r.state, spec.n_eigs if spec else 8,
                            want_vectors=spec.export_mode if spec else True,
                            time_budget_s=spec.time_budget_s if spec else 600.0)
    if conv:
        eq.contact = contact_summary(scene, ring, r.state)
    log.info("%s", eq._line())
    return eq


def summary_entries(eq) -> dict:
    s = {"converged": eq.converged, "status": eq.status, "message": eq.message,
         "start": eq.start, "tol": eq.scene.relax.tol, "tol_used": eq.tol_used,
         "newton_iterations": eq.iterations, "saddle_escapes": eq.escapes,
         "gradient_norm": eq.grad_norm, "relax_wall_time_s": eq.wall_time_s,
         "relax_levels": eq.levels, "energy_UL_GJ": eq.energy_UL_GJ, "energy_J": eq.energy_J}
    if not eq.converged:
        s["last_iterate_energy_UL_GJ"] = eq.last_energy
    s.update(eq.contact or {})
    st = eq.stability
    if st is not None and not st.ok:
        s.update({"stable": None, "index": None, "stability_status": st.status,
                  "stability_message": st.message})
    elif st is not None:
        s.update({"stability_status": st.status,
            "stable": st.stable, "index": st.index,
            "index_is_lower_bound": st.index_is_lower_bound,
            "lowest_eigenvalues": st.eigenvalues.tolist(),
            "rigid_mode_eigenvalues": st.rigid_eigenvalues.tolist(),
            "rigid_mode_coupling": st.rigid_coupling,
            "eigenvalue_units": "Hessian of U L/(G J) in (x/L, theta), metric-free",
        })
    return s


def write(eq, out) -> dict:
    """final_nodes.csv, final.* VTK, lowest_mode.csv; returns the summary."""
    from der.studies._files import frame_fields, write_state

    summary = base_summary(eq.scene, eq.ring)
    summary.update(summary_entries(eq))
    name = "final" if eq.converged else "last_iterate"
    st = eq.state if eq.converged else eq.last_iterate
    out.write_csv(f"{name}_nodes.csv", ["x", "y", "z"], (st.x * eq.ring.L).tolist())
    modes = eq.stability.modes if eq.stability_ok else None
    if modes is not None and modes.ndim == 2 and modes.shape[1] > 0:
        v = modes[:, 0].reshape(-1, 4)
        out.write_csv("lowest_mode.csv", ["dx", "dy", "dz", "dtheta"], v.tolist())
    fields = frame_fields(eq.scene, eq.ring, "curvature.out_of_plane",
                          eq.scene.curvature.out_of_plane, eq.energy_UL_GJ, eq.stable, eq.index)
    f = write_state(out, eq.scene, eq.ring, eq.model, st, name, fields)
    if f:
        summary[f"{name}_file"] = f
    return summary


def line(eq) -> str:
    """The line the CLI prints."""
    if not eq.converged:
        return (f"{eq.scene.name}: NOT CONVERGED ({eq.status}: {eq.message}), "
                f"{eq.iterations} Newton iterations")
    stab = _stab(eq)
    loose = ""
    if eq.tol_used > eq.scene.relax.tol * (1 + 1e-12):
        loose = f", gradient to {eq.tol_used:.2g} (round-off floor above relax.tol)"
    return (f"{eq.scene.name}: U L/GJ = {eq.energy_UL_GJ:.6f}{stab}, {_iterations(eq)}{loose}, "
            f"{eq.wall_time_s:.2f} s")


def _iterations(eq) -> str:
    """'5 Newton iterations (+14 at 12 nodes per edge first)': the scene mesh's, then the
    multilevel start's levels before it (a level that did not converge, and the relaxation
    from the flat ring after it, said as such)."""
    before = eq.levels[:-1]
    coarse = " ".join(f"+{lv['iterations']} at {lv['nodes_per_edge']}" for lv in before)
    if not coarse:
        return f"{eq.iterations} Newton iterations"
    if all(lv["status"] == "converged" for lv in before):
        return f"{eq.iterations} Newton iterations ({coarse} nodes per edge first)"
    return (f"{eq.iterations} Newton iterations from the flat ring (the multilevel start "
            f"failed: {coarse} nodes per edge)")

