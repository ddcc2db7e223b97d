"""der: discrete elastic rods for ring origami.

The public API (docs/api.md), imported lazily so that ``import der`` stays light::

    import der
    scene = der.load_scene("scenes/square-I.toml", {"mesh.nodes_per_edge": 20})
    eq = der.relax(scene)          # Equilibrium
    p = der.path(scene, stop=0.6)  # Path: p.folds, p.table(), p.to_pandas(), p.plot(ax)

``load_scene``, ``relax``, ``path``, ``bend``, ``states``, ``simulate``, ``bvp``, ``compare``,
``run``, ``sweep``, ``load_state``, ``load_results``; ``SceneError`` (bad input) and ``DerWarning``.

The package is layered, imports only downward: cli -> studies -> solvers -> analysis -> bvp ->
model / output -> kernels / scene (docs/architecture.md).
"""
import sys as _sys
import types as _types

from der._version import __version__

_API = ("load_scene", "relax", "path", "bend", "states", "simulate", "bvp", "compare", "run",
        "sweep", "load_state", "load_results", "SavedState", "reference")
__all__ = [*_API, "SceneError", "DerWarning", "__version__"]


def __getattr__(name):
    if name == "bvp":
        import der.bvp  # noqa: F401  (sets the attribute, callable: see _Der)

        return _sys.modules["der.bvp"]
    if name in _API:
        from der import api

        return getattr(api, name)
    if name == "SceneError":
        from der.scene.errors import SceneError

        return SceneError
    if name == "DerWarning":
        from der.studies._base import DerWarning

        return DerWarning
    raise AttributeError(f"module 'der' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)


# ``der.bvp`` is both the BVP solver package and the BVP study ``der.bvp(scene, ...)``: when the
# import system sets the subpackage on ``der``, it is given a class that makes it callable.


class _BvpPackage(_types.ModuleType):
    def __call__(self, scene, bending=False, start=None, stop=None, progress=None):
        """The BVP study (:func:`der.api.bvp`)."""
        from der.api import bvp

        return bvp(scene, bending=bending, start=start, stop=stop, progress=progress)


class _Der(_types.ModuleType):
    def __setattr__(self, name, value):
        if name == "bvp" and type(value) is _types.ModuleType:
            value.__class__ = _BvpPackage
        super().__setattr__(name, value)


_sys.modules[__name__].__class__ = _Der
