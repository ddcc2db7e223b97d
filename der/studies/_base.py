"""What every study shares: result objects, provenance, progress bars, summaries.

A study module has ``compute(scene, progress=None, ...) -> Result`` (no files) and
``write(result, out) -> dict`` (its files into the folder ``out``, its summary entries back).
``Result.save(folder)`` writes the results folder the CLI writes: the study's files, a
``summary.json`` and, if the scene asks, the renders, atomically.
"""
from __future__ import annotations

import logging
import warnings
from pathlib import Path

import numpy as np

from der.studies._provenance import provenance, set_command  # noqa: F401  (re-exported)

log = logging.getLogger("der")

def base_summary(scene, ring) -> dict:
    """The entries every summary.json starts with."""
    return {
        **provenance(),
        "scene": scene.data,
        "edge_length": scene.ring.edge_length,
        "alpha": ring.alpha,
        "beta": ring.beta,
        "kappa_n_L_2pi": scene.curvature.out_of_plane,
        "kappa_0_L_2pi": scene.curvature.in_plane,
        "n_nodes": ring.n_nodes,
        "GJ_Nm2": ring.stiff.GJ,
        "energy_scale_J": ring.energy_scale,
    }


class DerWarning(UserWarning):
    """A result that is computed but needs the user's attention (e.g. self-contact)."""


def warn(message: str) -> None:
    warnings.warn(message, DerWarning, stacklevel=3)


# ------------------------------------------------------------------------------ progress

class Progress:
    """A tqdm bar (``tqdm.auto``: a widget in notebooks) over a parameter range, in the
    parameter's own units. ``enabled=False`` shows nothing; otherwise ``TQDM_DISABLE`` is
    respected. Call it with a path point (``.lam``, ``.branch``); ``close()`` at the end."""

    def __init__(self, enabled, start, stop, label, unit, desc):
        self.bar = None
        self.lo, self.hi = float(start), float(stop)
        self.label, self.unit, self.desc = label, unit, desc
        self.branch = 0
        self.enabled = bool(enabled)
        if self.enabled:
            self.desc = desc = f"{desc} ({label} {start:g} → {stop:g})"
            self._open(desc)

    def _open(self, desc):
        from tqdm.auto import tqdm

        total = abs(self.hi - self.lo) or 1.0
        self.bar = tqdm(total=total, desc=desc, unit=self.unit, leave=False,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| {postfix} [{elapsed}]")
        self.best = 0.0

    def __call__(self, pt):
        if self.bar is None:
            return
        branch = getattr(pt, "branch", 0) or 0
        if branch != self.branch:  # a followed branch: a bar of its own
            self.branch = branch
            self.bar.close()
            self._open(f"{self.desc.split(' (')[0]}, branch {branch} ({self.label} from "
                       f"{pt.lam:.4g})")
        done = min(abs(self.hi - self.lo),
                   max(0.0, (pt.lam - self.lo) * np.sign(self.hi - self.lo)))
        if done > self.best:
            self.bar.update(done - self.best)
            self.best = done
        self.bar.set_postfix_str(f"{self.label} = {pt.lam:.4g}", refresh=False)

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def progress_enabled(progress) -> bool:
    """``progress``: None or True shows a bar (unless TQDM_DISABLE is set), False none."""
    return progress is None or bool(progress)


def counter(progress, total, desc, unit):
    """A plain tqdm counter (meshes of a comparison, frames of a render), or None."""
    if not progress_enabled(progress):
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit=unit, leave=False)


def param_label(param: str) -> str:
    """The parameter's symbol in the paper's quantities (der.output.plots.PARAM_SYMBOLS)."""
    from der.output.plots import param_symbol

    return param_symbol(param)


# ------------------------------------------------------------------------------ results

class Result:
    """Base of the result objects: one-line repr, ``table()``, ``to_pandas()``, ``plot(ax)``,
    ``save(folder)``. Subclasses set ``study`` (the study module's name in der.studies) and
    implement ``_line()``, ``table()`` and ``plot()``."""

    study = ""

    def __repr__(self) -> str:
        scene = getattr(self, "scene", None)
        text = f"<{type(self).__name__} {scene.name if scene else ''}: {self._line()}>"
        return text if len(text) < 200 else text[:196] + "...>"

    def _line(self) -> str:  # pragma: no cover - overridden
        return self.status

    def table(self) -> dict:
        """The result's table as columns: a dict of equal-length numpy arrays."""
        raise NotImplementedError

    def to_pandas(self):
        """The table as a pandas DataFrame (needs pandas: ``pip install 'der[tables]'``)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("to_pandas needs pandas: pip install 'der[tables]' "
                              "(or use .table(), a dict of numpy arrays)") from None
        return pd.DataFrame(self.table())

    @property
    def ok(self) -> bool:
        """Whether the study reached its answer (converged, completed)."""
        return self.status in ("converged", "completed", "ok", "returned")

    def save(self, folder) -> Path:
        """Write the results folder the CLI writes for this study (atomically); returns it."""
        from der.output.results import ResultsWriter
        from der.studies import registry

        mod = registry()[self.study]
        with ResultsWriter(folder) as out:
            write_folder(mod, self, out)
        return Path(folder)


def write_folder(mod, result, out) -> dict:
    """One study's files, summary.json and renders into the open folder ``out``."""
    summary = mod.write(result, out)
    out.write_json("summary.json", summary)
    scene = result.scene
    if scene.output.render or scene.output.gif:
        from der.output.render import render_results

        render_results(out.path)
    return summary


def study_scene(scene, table, values):
    """``scene`` with the study table ``table`` (its defaults if absent) and each ``key: value``
    of ``values`` that is not None set; the mesh is checked once, against the final range."""
    over = {k: v for k, v in values.items() if v is not None}
    scene = scene.with_table(table, check_mesh=not over)
    return scene.with_values(over) if over else scene


def column(values, dtype=float) -> np.ndarray:
    """A table column: None becomes NaN (floats) or -1 (ints)."""
    if dtype is float:
        return np.array([np.nan if v is None else v for v in values], dtype=float)
    if dtype is int:
        return np.array([-1 if v is None else v for v in values], dtype=int)
    return np.array(values, dtype=dtype)


def new_axes(ax, projection=None):
    """``ax`` or a new figure's Axes."""
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(7.0, 4.8))
    return fig.add_subplot(projection=projection)


CONTACT_SLACK = 1e-3  # with contact, a distance below (1 - this) thickness passes through


def contact_summary(scene, ring, state, where="") -> dict:
    """Whether the state passes through itself: without ``[contact]`` (such a state is not
    physical), the smallest distance between edges that are not neighbours against max(t, h);
    with it, against ``(1 - CONTACT_SLACK)`` times the contact thickness (the barrier keeps
    every distance above the thickness; ``in_contact``: a pair within the barrier's reach).
    Warns (:class:`DerWarning`) when it does."""
    from der.analysis.contact import self_contact

    if scene.contact is not None:
        return _contact_model_summary(scene, ring, state, where)

    thick = max(scene.section.width, scene.section.height)
    hit, dmin, pair = self_contact(state.x * ring.L, thick)
    if hit:
        warn(f"{scene.name}{where}: the ring touches or passes through itself (edges {pair[0]} "
             f"and {pair[1]} are {dmin * 1e3:.3g} mm apart, less than max(t, h) = "
             f"{thick * 1e3:.3g} mm); the model has no contact, so this state is not physical")
    return {"self_contact": hit, "min_edge_distance_m": dmin,
            "min_edge_distance_over_thickness": dmin / thick}


def _contact_model_summary(scene, ring, state, where):
    from der.analysis.contact_model import ContactModel

    c = scene.contact
    cm = ContactModel.from_ring(ring, c)
    dmin, pair = cm.min_distance(state.x)
    dmin_m = float(dmin) * ring.L
    hit = dmin_m < (1 - CONTACT_SLACK) * c.thickness
    if hit:
        warn(f"{scene.name}{where}: the ring passes through itself although contact is on "
             f"(edges {pair[0]} and {pair[1]} are {dmin_m * 1e3:.4g} mm apart, less than the "
             f"thickness {c.thickness * 1e3:.4g} mm)")
    return {"self_contact": hit, "min_edge_distance_m": dmin_m,
            "min_edge_distance_over_thickness": dmin_m / c.thickness,
            "contact_thickness_m": c.thickness,
            "in_contact": bool(dmin_m < c.thickness + c.activation),
            "contact_energy_UL_GJ": float(cm.energy(state.x))}


def cells(col) -> list:
    """A table column as CSV cells: None, NaN and the -1 of a nullable int column (see
    :func:`column`) become empty cells, numpy scalars plain Python values."""
    nullable_int = np.asarray(col).dtype.kind == "i"
    out = []
    for v in col:
        if hasattr(v, "item"):
            v = v.item()
        if v is None or (isinstance(v, float) and v != v) or (nullable_int and v == -1):
            v = ""
        out.append(v)
    return out
