"""The ``der`` command: a thin layer over the library (``der.studies``).

    der [-q | -v] run SCENE [--out DIR] [--set KEY=VALUE ...]   every study the scene names
    der check SCENE [--set KEY=VALUE ...]                        validate, describe the ring
    der path|bend|states|bvp|compare SCENE [--out DIR] [--set ...]   one study
    der sweep SCENE --grid KEY=START:STOP:N [--values KEY=a,b] [--study relax|path|bend]
              [--workers N | --scheduler tcp://HOST:PORT] [--resume] [--out DIR] [--set ...]
    der render RESULTS_DIR
    der schema                                                   the scene format, JSON Schema

Exit codes: 0 success, 1 a study did not converge or complete, 2 bad input (one line
``error: ...`` on stderr, no results folder), 130 interrupted. Results lines go to stdout,
warnings and progress bars to stderr. ``DER_DEBUG=1`` shows tracebacks of unexpected errors.
Only the scene layer is imported up front; numerics load when a command needs them.
"""
from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import stat
import sys
import warnings
from pathlib import Path

from der._version import __version__
from der.scene import SceneError, load_scene

# subcommand -> (study module in der.studies, study table, help)
_STUDIES = {
    "path": ("path", "path", "Follow an equilibrium path in a scene parameter."),
    "bend": ("bending", "bending", "Apply the bending angle Theta at two points."),
    "states": ("states", "states", "Find every stable state of the ring and the transitions "
               "between them."),
    "bvp": ("bvp", "bvp", "Cross-check with the Kirchhoff-rod BVP solver."),
    "compare": ("compare", "compare", "DER on a mesh ladder against the BVP."),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, like every other bad input
        raise SceneError(f"{message} (try '{self.prog} --help')")


def _build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="der", description="Discrete elastic rods for ring origami: closed rings of "
                "naturally curved rods joined by rigid joints. Scene keys: docs/scenes.md.")
    p.add_argument("--version", action="version", version=f"der {__version__}")
    loud = p.add_mutually_exclusive_group()
    loud.add_argument("-q", "--quiet", action="store_true",
                      help="print nothing on success (no result lines, no progress bars)")
    loud.add_argument("-v", "--verbose", action="store_true",
                      help="also log what the solvers do (to stderr)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    def scene_cmd(name, help, out=True):
        s = sub.add_parser(name, help=help, description=help)
        s.add_argument("scene", metavar="SCENE",
                       help="scene file (TOML), e.g. scenes/square-I.toml")
        if out:
            s.add_argument("--out", metavar="DIR",
                           help=f"results folder (default results/<scene name>"
                           f"{'' if name == 'run' else '-' + name})")
        s.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                       help="override a scene key, VALUE parsed as TOML (repeatable), "
                            "e.g. --set curvature.out_of_plane=0.5")
        return s

    scene_cmd("run", "Run every study the scene names (relax, stability, dynamics, path, "
              "bending, states, bvp, compare).")
    scene_cmd("check", "Validate a scene and print the ring it builds.", out=False)
    for name, (_, table, help) in _STUDIES.items():
        c = scene_cmd(name, help + " Uses the scene's table, or its defaults.")
        if name in ("path", "bvp"):
            c.add_argument("--param", metavar="KEY", help=f"parameter to continue in (sets "
                           f"{table}.param), e.g. curvature.out_of_plane")
        if name in ("path", "bend", "bvp"):
            unit = "rad" if name == "bend" else "in the units of the parameter"
            c.add_argument("--from", dest="from_", metavar="VALUE", type=float,
                           help=f"start value, {unit} (sets {table}.from)")
            c.add_argument("--to", metavar="VALUE", type=float,
                           help=f"end value, {unit} (sets {table}.to)")
        if name == "bvp":
            c.add_argument("--bend", action="store_true",
                           help="continue in the bending angle Theta instead (writes bvp_bend.csv)")
    _sweep_parser(scene_cmd)
    r = sub.add_parser("render",
                       help="Render a results folder (final.png, GIFs of the .pvd files).",
                       description="Render a results folder (final.png, GIFs of the .pvd files).")
    r.add_argument("results", metavar="RESULTS_DIR", help="a folder written by der run")
    sub.add_parser("schema", help="Print the scene format as JSON Schema.",
                   description="Print the scene format as JSON Schema (draft 2020-12).")
    return p


def _sweep_parser(scene_cmd):
    w = scene_cmd("sweep", "Run a study at every point of a grid of scene keys (a phase "
                  "diagram): one tidy table sweep.csv (and sweep.parquet), sweep.png.")
    w.add_argument("--grid", metavar="KEY=START:STOP:N", action="append", dest="axes",
                   type=lambda v: ("grid", v), default=[],
                   help="an axis of N values from START to STOP, both included (repeatable)")
    w.add_argument("--values", metavar="KEY=a,b,c", action="append", dest="axes",
                   type=lambda v: ("values", v),
                   help="an axis of listed values, each TOML or a bare string, e.g. "
                        "curvature.pattern=I,II or ring.slot_angles=[90,90],[90,45]")
    w.add_argument("--study", default="relax", metavar="STUDY",
                   help="what each point computes: relax (default), path, bend (or states)")
    w.add_argument("--workers", type=int, metavar="N",
                   help="local worker processes (default: all cores; 1: in this process)")
    w.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask cluster, e.g. tcp://127.0.0.1:8786 (pip install -e "
                        "'.[dask]')")
    w.add_argument("--resume", action="store_true",
                   help="keep the points already in the sweep folder, compute the missing ones")
    for flag, what in (("--x", "axis across"), ("--y", "axis up (a map) or output"),
                       ("--color", "output of a map, or axis of the series")):
        w.add_argument(flag, metavar="KEY", help=f"sweep.png: the {what}")


def _cmd_sweep(args) -> int:
    from der.studies import sweep as study

    scene = load_scene(args.scene, args.overrides)
    axes = [study.parse_grid(v) if kind == "grid" else study.parse_values(v)
            for kind, v in args.axes]
    grid = study.grid_axes(axes)
    point = study.point_study(args.study)
    if args.workers is not None and args.workers < 1:
        raise SceneError("must be >= 1", "--workers", None, args.workers)
    out = _out_dir(args, scene, "-sweep")
    if args.resume and out.is_dir() and not (out / "points").is_dir():
        raise SceneError(f"{out} is not a sweep folder (no points/); nothing to resume",
                         "--resume")
    result = study.compute(scene, grid, study=point.name, workers=args.workers,
                           scheduler=args.scheduler, progress=_progress(args), out=out,
                           resume=args.resume)
    if args.x or args.y or args.color:
        from der.output.plots import plot_on_new_figure

        try:
            plot_on_new_figure(lambda ax: result.plot(ax, x=args.x, y=args.y, color=args.color),
                               out / "sweep.png")
        except (ValueError, KeyError) as e:
            raise SceneError(f"cannot draw sweep.png: {e}", "--x/--y/--color") from None
    _say(args, study.line(result))
    return 0 if result.ok else 1


def _out_dir(args, scene, suffix=""):
    """The results folder, checked before anything is computed (exit 2 if it cannot be
    written or would replace something that is not a results folder)."""
    from der.output.results import check_replaceable

    out = Path(args.out) if args.out else Path("results") / (scene.name + suffix)
    try:
        check_replaceable(out)
    except FileExistsError as e:
        raise SceneError(str(e), "--out") from None
    probe = out.resolve().parent
    while not probe.exists():
        probe = probe.parent
    try:  # can a folder be made there? (an actual try: permissions, read-only file systems)
        import tempfile

        os.rmdir(tempfile.mkdtemp(prefix=".der-probe-", dir=probe))
    except OSError as e:
        raise SceneError(f"cannot write the results folder {out} in {probe}: "
                         f"{e.strerror or e}", "--out") from None
    if out.is_dir() and not out.stat().st_mode & stat.S_IWUSR:
        raise SceneError(f"{out} is write-protected; it is left as it is (remove the protection "
                         "or choose another --out)", "--out")
    return out


def _say(args, text):
    if not args.quiet:
        print(text, flush=True)


def _save_and_report(args, result, out, line):
    """Save the result folder, then print its line (a closed stdout loses no results)."""
    result.save(out)
    _say(args, line)
    return 0 if result.ok else 1


def _cmd_run(args) -> int:
    from der.studies import run as study, study as get

    scene = load_scene(args.scene, args.overrides)
    out = _out_dir(args, scene)
    result = study.compute(scene, progress=_progress(args))
    result.save(out)
    for name, res in result.results.items():
        _say(args, get(name).line(res))
    if not result.results:
        _say(args, f"{scene.name}: ring built ({result.ring.n_nodes} nodes); the scene names no "
                   "study (no [relax], [dynamics], [path], ... table)")
    return 0 if result.ok else 1


def _flag_values(args):
    """The study flags as (flag, scene key, value) triples."""
    _, table, _ = _STUDIES[args.command]
    flags = [("--param", f"{table}.param", getattr(args, "param", None)),
             ("--from", f"{table}.from", getattr(args, "from_", None)),
             ("--to", f"{table}.to", getattr(args, "to", None))]
    return [f for f in flags if f[2] is not None]


def _cmd_study(args) -> int:
    from der.scene.parse import check_mesh
    from der.studies import study

    name, table, _ = _STUDIES[args.command]
    # the mesh is checked once the flags have set the study's range
    scene = load_scene(args.scene, args.overrides, check_mesh=False)
    check_mesh(scene, include_path=False)
    scene = scene.with_table(table, check_mesh=False)  # its defaults if the scene has none
    values = {key: v for _, key, v in _flag_values(args)}
    if getattr(args, "bend", False):
        values["bvp.bending"] = True
        values.setdefault("bvp.to", 2 * math.pi)
    try:
        scene = scene.with_values(values, check_mesh=False) if values else scene
        check_mesh(scene)
    except SceneError as e:
        flag = next((f for f, key, _ in _flag_values(args) if key == e.key), None)
        if flag is None:
            raise
        raise SceneError(e.problem, flag, None, e.got) from None
    out = _out_dir(args, scene, "-" + args.command)
    mod = study(name)
    result = mod.compute(scene, progress=_progress(args))
    return _save_and_report(args, result, out, mod.line(result))


def _cmd_render(args) -> int:
    folder = Path(args.results)
    if not folder.is_dir():
        raise SceneError("not a results folder", str(folder))
    from der.output.render import render_results

    written = render_results(folder)
    for path in written:
        _say(args, str(path))
    if not written:
        _say(args, f"nothing to render in {folder} (no final state, no .pvd)")
    return 0


def _cmd_schema(args) -> int:
    import json

    from der.scene.jsonschema import json_schema

    print(json.dumps(json_schema(), indent=2))
    return 0


def _signs(signs) -> str:
    return " ".join("+" if s > 0 else "-" if s < 0 else "0" for s in signs)


def _cmd_check(args) -> int:
    from der.model.section import stiffness

    s = load_scene(args.scene, args.overrides)
    r, sec, m, c = s.ring, s.section, s.material, s.curvature
    k = stiffness(sec, m)
    lengths = ", ".join(f"{x:.6g}" for x in r.edge_lengths)
    factors = ", ".join(f"{f:g}" for f in r.edge_length_factors)
    slots = [f"{math.degrees(a):.6g}/{math.degrees(b):.6g}" for a, b in r.slot_angles_rad]
    slot_text = (f"{slots[0]} at every joint" if len(set(slots)) == 1
                 else ", ".join(f"joint {k}: {x}" for k, x in enumerate(slots)))
    corners = (f"rounded, radius {r.corner_radius:g} m "
               f"(L/r = {r.edge_length / r.corner_radius:.4g}), "
               f"{s.mesh.nodes_per_corner} nodes per corner" if r.corners == "rounded"
               else "rigid (exact: a concentrated rest rotation, no compliance)")
    J_from = ("stated via material.beta" if m.beta is not None else "converged series")
    lines = [
        f"scene: {s.name} ({s.source})",
        f"sides: n = {r.sides}",
        f"edge lengths: L = {r.edge_length:g} m, factors [{factors}] -> [{lengths}] m",
        f"corners: {corners}",
        f"slot angles (theta_1/theta_2, deg): {slot_text}",
        f"section: t = {sec.width:g} m, h = {sec.height:g} m, h/t = {sec.height / sec.width:.4g}",
        f"material: E = {m.E:g} Pa, nu = {m.nu:g}, density = {m.density:g} kg/m^3",
        f"stiffness: EI1 = {k.EI1:.6g} N m^2, EI2 = {k.EI2:.6g} N m^2, "
        f"GJ = {k.GJ:.6g} N m^2 (J: {J_from})",
        f"alpha = EI1/GJ = {k.alpha:.8g}, beta = EI2/GJ = {k.beta:.8g}"
        + (" (stated)" if m.alpha is not None or m.beta is not None else ""),
        f"curvature: kappa_n L/2pi = {c.out_of_plane:g}, kappa_0 L/2pi = {c.in_plane:g}, "
        f"pattern {c.pattern} [{_signs(c.signs)}]",
        f"mesh: {s.mesh.nodes_per_edge} nodes per edge",
        f"nodes: {_node_count(s)}",
        f"studies: {', '.join(s.studies) or '(none)'}; output: "
        + ", ".join(f for f in ("vtk", "strip", "render", "gif") if getattr(s.output, f)),
    ]
    print("\n".join(lines))
    return 0


def _node_count(scene) -> str:
    return str(scene.n_nodes)  # no ring built: der check loads no numerics


_COMMANDS = {"run": _cmd_run, "check": _cmd_check, "render": _cmd_render, "schema": _cmd_schema,
             "sweep": _cmd_sweep,
             **{name: _cmd_study for name in _STUDIES}}


def _progress(args):
    """Progress bars on a terminal unless --quiet (TQDM_DISABLE=1 hides them too)."""
    return False if args.quiet else sys.stderr.isatty()


def _configure_messages(verbose: bool) -> None:
    """Library messages (logger "der", warnings) as one line each on stderr."""
    logger = logging.getLogger("der")
    if not logger.handlers:
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter("%(message)s"))
        logger.addHandler(h)
    logger.setLevel(logging.INFO if verbose else logging.WARNING)
    logger.propagate = False

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"warning: {' '.join(str(message).split())}", file=sys.stderr, flush=True)

    warnings.showwarning = show


_interrupted = []  # set by the SIGINT handler: an interrupt that a library turned into another
#                   exception (e.g. VTK's "Failed to load ..." ImportError) is still an interrupt


def _on_sigint(signum, frame):
    _interrupted.append(signum)
    raise KeyboardInterrupt


def console() -> None:
    """The ``der`` console script: :func:`main`, then the process ends at once. Everything is
    written and flushed by then (results folders are complete, stdout and stderr flushed,
    logging shut down); what is skipped is the interpreter's teardown, which with numba's
    compiled kernels loaded takes 0.2-0.3 s (llvmlite's finalizers) that a user waits for."""
    import logging

    rc = main()
    try:
        sys.stdout.flush()
    except (BrokenPipeError, ValueError):
        pass
    try:
        sys.stderr.flush()
    except ValueError:
        pass
    logging.shutdown()
    os._exit(rc)


def main(argv=None) -> int:
    """Entry point of the ``der`` command, for calling from Python; returns the exit code."""
    debug = os.environ.get("DER_DEBUG") == "1"
    argv = sys.argv[1:] if argv is None else list(argv)
    _interrupted.clear()
    try:
        previous = signal.signal(signal.SIGINT, _on_sigint)
    except ValueError:  # not the main thread
        previous = None
    try:
        return _main(argv, debug)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        from der.studies._provenance import set_command

        set_command(None)  # an API call after main() in the same process is not this command


def _main(argv, debug) -> int:
    try:
        args = _build_parser().parse_args(argv)
        if args.command is None:
            _build_parser().print_help()
            return 0
        from der.studies._provenance import set_command

        set_command(["der", *argv])
        _configure_messages(args.verbose)
        return int(_COMMANDS[args.command](args) or 0)
    except SceneError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (der ... | head): not an error, results kept
        try:  # Python's final flush of stdout must not fail again
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 0
    except Exception as e:  # noqa: BLE001 - the CLI's last line of defence
        if _interrupted:
            print("error: interrupted", file=sys.stderr)
            return 130
        if debug:
            raise
        print(f"error: {type(e).__name__}: {' '.join(str(e).split())[:300]}", file=sys.stderr)
        return 1
