"""Off-screen renders: pictures of the right size, labels from field data, a fixed centred camera
over an animation, loaded sections marked, results folders."""
import math
import shutil
from dataclasses import replace

import numpy as np
import pytest

from der.output.annotate import frame_labels, param_label
from der.output.frames import synthetic_frame
from der.output.render_scene import fit_view

SIZE = (320, 240)
FIELDS = {"scene": "square-I", "param_name": "curvature.out_of_plane", "param": 0.5,
          "U_L_GJ": 5.28691, "stable": True}


@pytest.fixture(scope="module")
def render():
    pytest.importorskip("pyvista")
    pytest.importorskip("PIL")
    from der.output import render

    try:
        render.check_rendering()
    except RuntimeError as exc:
        pytest.skip(str(exc))
    return render


def _image(path, k=None):
    from PIL import Image

    with Image.open(path) as im:
        if k is not None:
            im.seek(k)
        return np.asarray(im.convert("RGB"), dtype=float)


def _assert_picture(img, size=SIZE):
    assert img.shape == (size[1], size[0], 3)
    assert img.std() > 10.0                                   # not blank
    ink = np.any(img < 200, axis=2)                           # non-white pixels (strip, text)
    assert 0.005 < ink.mean() < 0.6
    chroma = img.max(axis=2) - img.min(axis=2)                 # coloured by the colour map
    assert (chroma > 60).mean() > 0.002
    assert np.all(img[1, SIZE[0] // 2] == 255)                # white background


def _red(img):
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r > 150) & (g < 90) & (b < 90)


def test_labels_in_the_papers_quantities():
    assert frame_labels(FIELDS) == ["square-I", "κ_n L/2π = 0.500", "U L/GJ = 5.2869", "stable"]
    bend = {"scene": "s", "param_name": "bending", "param": math.pi / 4, "stable": False,
            "index": 2}
    assert frame_labels(bend) == ["s", "Θ/π = 0.250", "unstable, index 2"]
    assert frame_labels(bend, title="T")[0] == "T"
    assert param_label({"param_name": "curvature.in_plane", "param": 1.25}) == "κ_0 L/2π = 1.250"
    assert param_label({"param_name": "time", "param": 0.0125}) == "t = 0.0125 s"
    assert param_label({"param_name": "mesh.n", "param": 3.0}) == "mesh.n = 3"
    assert frame_labels({}) == []                         # nothing made up without data


def test_fit_view_sees_every_point_and_centres_the_ring():
    pts = synthetic_frame("figure_eight", n=50).nodes
    v = fit_view(pts, SIZE)
    pos, focal, up, half = v.camera()
    view = (pos - focal) / np.linalg.norm(pos - focal)
    assert abs(up @ view) < 1e-12 and np.allclose(view, v.view)
    q = pts - focal
    assert np.all(np.abs(q @ up) <= half)
    assert np.all(np.abs(q @ v.right) <= half * SIZE[0] / SIZE[1])
    assert np.ptp(q @ up) > 0.4 * half                        # and fills the window reasonably
    assert abs(focal @ v.right) < 1e-12                       # centroid on the vertical centre
    assert math.degrees(math.asin(view @ v.normal)) == pytest.approx(35.26, abs=0.01)
    tpos, tfocal, _, thalf = v.top_camera()
    assert np.allclose((tpos - tfocal) / np.linalg.norm(tpos - tfocal), v.normal)
    assert thalf >= np.linalg.norm(pts - np.outer(pts @ v.normal, v.normal), axis=1).max()


def test_render_png_from_frame(render, tmp_path):
    f = synthetic_frame("twisted_circle", n=60, turns=2.0, width=0.01, height=0.002,
                        fields=FIELDS)
    path = render.render_png(f, tmp_path / "ring.png", window_size=SIZE)
    img = _image(path)
    _assert_picture(img)
    inset = img[5:int(0.28 * SIZE[1]), int(0.72 * SIZE[0]):-5]            # the top view
    assert (np.any(inset < 200, axis=2)).mean() > 0.02
    assert not _red(img).any()                                # nothing loaded


def test_render_png_from_state_files(render, tmp_path):
    from der.output.vtk import write_state

    pvd = write_state(tmp_path, "s", synthetic_frame("figure_eight", n=60, width=0.01,
                                                     fields=FIELDS))
    a = _image(render.render_png(pvd, tmp_path / "a.png", window_size=SIZE))
    b = _image(render.render_png(tmp_path / "s_strip.vtu", tmp_path / "b.png", window_size=SIZE))
    _assert_picture(a)
    np.testing.assert_array_equal(a, b)                       # the same state


def test_loaded_sections_are_marked(render, tmp_path):
    f = synthetic_frame(n=60, width=0.01, height=0.002)
    f.loaded[[0, 30]] = 1
    img = _image(render.render_png(f, tmp_path / "l.png", window_size=SIZE))
    assert _red(img).sum() > 30


def test_animation_camera_is_fixed_and_centred(render, tmp_path):
    """The same ring drifting across space: every frame of an animation is the same picture;
    a ring growing is drawn at one scale."""
    f = synthetic_frame("figure_eight", n=40, width=0.01)
    frames = [replace(f, nodes=f.nodes + d, time=i)
              for i, d in enumerate(np.array([[0, 0, 0], [0.3, -0.2, 0.1], [-1.0, 2.0, 0.5]]))]
    imgs = [np.asarray(a, dtype=float) for a in render._sequence(frames, SIZE, None, None, 1.0,
                                                                 True)]
    _assert_picture(imgs[0])
    assert np.abs(imgs[1] - imgs[0]).max() == 0 and np.abs(imgs[2] - imgs[0]).max() == 0
    gif = render.render_gif(frames, tmp_path / "drift.gif", window_size=SIZE)
    _assert_picture(_image(gif))
    small, big = (replace(f, nodes=f.nodes * s, time=i) for i, s in enumerate((0.5, 1.0)))
    a, b = (np.any(np.asarray(m, dtype=float) < 200, axis=2)
            for m in render._sequence([small, big], SIZE, None, None, 1.0, False))

    def rows(ink):                                          # image rows with ink, in the band
        return np.flatnonzero(ink[int(0.17 * SIZE[1]):int(0.8 * SIZE[1])].any(1))

    assert np.ptp(rows(a)) < 0.75 * np.ptp(rows(b))          # the smaller ring looks smaller


def test_render_gif_labels_each_frame(render, tmp_path):
    from PIL import Image

    frames = [synthetic_frame(n=30, time=t, width=0.01,
                              fields={**FIELDS, "param": 0.5 + t}) for t in (0.0, 1.0)]
    path = render.render_gif(frames, tmp_path / "a.gif", fps=10, window_size=SIZE)
    with Image.open(path) as im:
        assert im.n_frames == 2 and im.size == SIZE and im.info["duration"] == 100
    a, b = _image(path, 0), _image(path, 1)
    label = (slice(0, int(0.25 * SIZE[1])), slice(0, int(0.5 * SIZE[0])))
    assert np.abs(a[label] - b[label]).max() > 0             # the parameter line changed


def test_render_results_folder(render, tmp_path):
    from PIL import Image

    from der.output.vtk import AnimationWriter, write_state

    with AnimationWriter(tmp_path) as w:
        for i in range(4):
            w.add(synthetic_frame(n=40, time=0.5 * i, width=0.01, height=0.002))
    with AnimationWriter(tmp_path, name="path_animation") as w:
        for i in range(3):
            w.add(synthetic_frame("figure_eight", n=40, time=i, width=0.01))
    write_state(tmp_path, "final", synthetic_frame(n=40, width=0.01, fields=FIELDS))
    write_state(tmp_path, "stable_state_0", synthetic_frame(n=40, width=0.01, fields=FIELDS))
    written = render.render_results(tmp_path, window_size=SIZE, gif_size=SIZE)
    assert sorted(p.name for p in written) == ["animation.gif", "final.png",
                                               "path_animation.gif", "stable_state_0.png"]
    _assert_picture(_image(tmp_path / "final.png"))
    with Image.open(tmp_path / "animation.gif") as gif:
        assert gif.n_frames == 4 and gif.size == SIZE
    _assert_picture(_image(tmp_path / "animation.gif", 2))
    with Image.open(tmp_path / "path_animation.gif") as gif:
        assert gif.n_frames == 3


def test_render_mp4_needs_ffmpeg(render, tmp_path):
    frames = [synthetic_frame(n=30, time=t, width=0.01) for t in (0.0, 1.0)]
    out = render.render_mp4(frames, tmp_path / "a.mp4", window_size=SIZE)
    if shutil.which("ffmpeg") is None:
        assert out is None and not (tmp_path / "a.mp4").exists()
    else:
        assert out.exists() and out.stat().st_size > 0


def test_centreline_only_frame_is_drawn_as_a_tube(render, tmp_path):
    f = synthetic_frame(n=30, width=0.0, height=0.0)
    img = _image(render.render_png(f, tmp_path / "c.png", window_size=SIZE))
    _assert_picture(img)
