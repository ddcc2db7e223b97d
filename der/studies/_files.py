"""VTK files of states and animations, with the field data every frame carries."""
from __future__ import annotations



def frame_fields(scene, ring, param_name, param, energy, stable=None, index=None,
                 energy_scale=None) -> dict:
    """Field data of a frame: scene, the path parameter, U L/GJ and J, stability;
    ``energy_scale``: G J / L (J) at the frame, if not the ring's."""
    f = {"scene": scene.name, "param_name": param_name,
         "param": float(param)}
    if energy is not None:
        f["U_L_GJ"] = float(energy)
        f["energy_J"] = float(energy) * (ring.energy_scale if energy_scale is None
                                         else energy_scale)
    if stable is not None:
        f["stable"] = bool(stable)
    if index is not None:
        f["index"] = int(index)
    return f


def write_state(out, scene, ring, model, state, name, fields=None, loaded_edges=()):
    """``name``'s VTK state file in the folder ``out`` (if ``output.vtk``); returns its file
    name relative to the folder, or None."""
    if not scene.output.vtk:
        return None
    from der.output.frames import frame_from_state
    from der.output.vtk import write_state as _write

    frame = frame_from_state(ring, model, state, 0.0, scene.section, fields=fields,
                             loaded_edges=loaded_edges)
    path = _write(out.path, name, frame, strip=scene.output.strip)
    return str(path.relative_to(out.path))


def write_animation(out, scene, ring, model, frames, name, loaded_edges=(), model_at=None,
                    units_at=None):
    """An animation ``name.pvd`` of ``frames``: (time, state, fields) triples, or (time, state,
    fields, point_data) with extra per-node arrays, with strictly increasing times.
    ``model_at(fields)``: the model of a frame (along a path, the model at its parameter
    value), or None for ``model`` throughout; ``units_at(fields)``: the frame's (L, G J / L)
    (along a path in ``ring.edge_length`` or a section key, at its parameter value), or None
    for the ring's."""
    from der.output.frames import frame_from_state
    from der.output.vtk import AnimationWriter

    # the results folder is written atomically: the .pvd once, at the end
    with AnimationWriter(out.path, name=name, strip=scene.output.strip, live=False) as w:
        for time, state, fields, *extra in frames:
            m = model if model_at is None else model_at(fields)
            fr = frame_from_state(ring, m, state, time, scene.section, fields=fields,
                                  loaded_edges=loaded_edges,
                                  units=None if units_at is None else units_at(fields))
            if extra and extra[0]:
                fr.point_data.update(extra[0])
            w.add(fr)
    return f"{name}.pvd"
