"""Video output: mp4/GIF/PNG frames, grids, and sequences of moving objects."""

import imageio.v3 as iio
import numpy as np
import pytest

from cp4d_graph.splats import (
    Camera,
    concat_splats,
    grid_frames,
    look_at,
    make_splats,
    render,
    render_sequence,
    transform_splats,
    write_video,
)
from solvers.errors import ConfigError


def test_write_mp4_gif_png(tmp_path):
    t = np.linspace(0, 1, 6)
    frames = np.zeros((6, 24, 33, 3))
    frames[..., 0] = t[:, None, None]  # red ramps up over time
    mp4 = write_video(frames, tmp_path / "v.mp4", fps=12)
    back = iio.imread(mp4)
    assert back.shape == (6, 24, 34, 3)  # width padded to even for yuv420p
    np.testing.assert_allclose(back[:, :, :33, 0].mean(axis=(1, 2)) / 255, t, atol=0.03)
    gif = iio.imread(write_video(frames, tmp_path / "v.gif", fps=12))
    assert gif.shape[:3] == (6, 24, 33)
    folder = write_video(frames, tmp_path / "pngs")
    pngs = sorted(folder.glob("*.png"))
    assert len(pngs) == 6 and iio.imread(pngs[5])[0, 0, 0] == 255
    with pytest.raises(ConfigError, match="NaN"):
        write_video(np.full((2, 4, 4, 3), np.nan), tmp_path / "bad.mp4")
    with pytest.raises(ConfigError, match="unsupported"):
        write_video(frames, tmp_path / "v.avi")


def test_grid_layout():
    views = [np.full((2, 3, 4, 3), k / 4) for k in range(3)]
    g = grid_frames(views, ncols=2)
    assert g.shape == (2, 6, 8, 3)
    assert g[0, 0, 0, 0] == 0 and g[0, 0, 4, 0] == 0.25 and g[0, 3, 0, 0] == 0.5
    assert g[0, 3, 4, 0] == 1.0  # the empty cell
    with pytest.raises(ConfigError, match="view 1"):
        grid_frames([views[0], views[1][:, :2]])


def test_render_sequence_of_a_moving_object():
    ball = make_splats(np.zeros((1, 3)), 0.1, color=[1, 0, 0])
    floor = make_splats(
        [[0, 0, -1.0]], [[3.0, 3.0, 0.01]], opacity=[0.5], color=[0, 0, 1]
    )  # backdrop
    cam = Camera.from_fov(50, 40, 30, look_at((0, 0, 3), (0, 0, 0)))
    xs = [-0.6, 0.0, 0.6]
    scenes = lambda t: concat_splats([floor, transform_splats(ball, t=[xs[t], 0, 0])])  # noqa: E731
    res = render_sequence(scenes, [cam, [cam] * 3], n_frames=3, background=(1, 1, 1))
    assert res.rgb.shape == (2, 3, 30, 40, 3)
    np.testing.assert_array_equal(res.rgb[0], res.rgb[1])
    cols = [
        np.argmax(res.rgb[0, t, :, :, 0].sum(0) - res.rgb[0, t, :, :, 2].sum(0)) for t in range(3)
    ]
    assert cols[0] < cols[1] < cols[2]  # the red ball moves to the right
    uv, _ = cam.project(np.array([[x, 0, 0] for x in xs]))
    np.testing.assert_allclose(cols, uv[:, 0], atol=1.0)
    single = render(scenes(1), cam, (1, 1, 1))
    np.testing.assert_allclose(single.rgb, res.rgb[0, 1], atol=1e-6)  # stored as float32
