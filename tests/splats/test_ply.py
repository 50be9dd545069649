"""3DGS PLY: the reference layout, bit-exact round trip, decoding, bad files; point clouds."""

import numpy as np
import pytest

from cp4d_graph.splats import (
    read_point_cloud,
    read_splats,
    transform_splats,
    write_ply_sequence,
    write_splats,
)
from solvers.errors import ConfigError

C0 = 0.28209479177387814


def reference_ply_bytes(n=50, sh_degree=3, seed=0):
    """A file laid out exactly as the reference 3DGS ``save_ply`` writes it (via plyfile):
    the header lines joined by newlines, then the float32 records."""
    rng = np.random.default_rng(seed)
    k = (sh_degree + 1) ** 2 - 1
    names = ["x", "y", "z", "nx", "ny", "nz"] + [f"f_dc_{i}" for i in range(3)]
    names += [f"f_rest_{i}" for i in range(3 * k)] + ["opacity"]
    names += [f"scale_{i}" for i in range(3)] + [f"rot_{i}" for i in range(4)]
    data = np.empty(n, dtype=[(a, "f4") for a in names])
    for a in names:
        data[a] = rng.normal(0, 1, n).astype("f4")
    data["nx"] = data["ny"] = data["nz"] = 0
    data["opacity"] = rng.uniform(-25, 25, n)  # logits far into saturation
    data["scale_0"] = rng.uniform(-9, 0, n)
    data["rot_0"] = rng.uniform(0.2, 3, n)  # unnormalised, as the optimiser leaves them
    data["f_dc_1"][:5] = [1e-9, -3e-8, 0.0, 4.0, -4.0]  # near zero and far out of [0, 1]
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    header += [f"property float {a}" for a in names] + ["end_header"]
    return ("\n".join(header) + "\n").encode("ascii") + data.tobytes(), data, k


def test_reference_file_loads_with_the_documented_decoding(tmp_path):
    raw, data, k = reference_ply_bytes()
    p = tmp_path / "point_cloud.ply"
    p.write_bytes(raw)
    ds = read_splats(p)
    assert ds.sizes == {"gaussian": 50, "xyz": 3, "quat": 4, "rgb": 3, "sh_coeff": k}
    np.testing.assert_array_equal(ds.position.values[:, 1], data["y"].astype(float))
    np.testing.assert_allclose(ds.opacity.values, 1 / (1 + np.exp(-data["opacity"].astype(float))))
    np.testing.assert_allclose(ds.scale.values[:, 0], np.exp(data["scale_0"].astype(float)))
    q = np.stack([data[f"rot_{i}"] for i in range(4)], 1).astype(float)
    np.testing.assert_allclose(ds.rotation.values, q / np.linalg.norm(q, axis=1, keepdims=True))
    np.testing.assert_allclose(
        ds.color.values[:, 2], np.clip(0.5 + C0 * data["f_dc_2"].astype(float), 0, 1)
    )
    # f_rest is channel-major: coefficient j of channel c is f_rest_{c*k + j}
    for c in range(3):
        for j in (0, 7, k - 1):
            np.testing.assert_array_equal(ds.sh.values[:, j, c], data[f"f_rest_{c * k + j}"])


@pytest.mark.parametrize("sh_degree", [0, 1, 3])
def test_round_trip_is_bit_exact(tmp_path, sh_degree):
    raw, _, _ = reference_ply_bytes(n=40, sh_degree=sh_degree, seed=sh_degree)
    a = tmp_path / "a.ply"
    a.write_bytes(raw)
    write_splats(read_splats(a), tmp_path / "b.ply")
    assert (tmp_path / "b.ply").read_bytes() == raw
    # written from scratch (no raw values kept): decodes back to the same dataset
    ds = read_splats(a)
    moved = transform_splats(ds, t=[0.5, 0, 0])
    write_splats(moved, tmp_path / "c.ply")
    back = read_splats(tmp_path / "c.ply")
    np.testing.assert_allclose(back.position.values, moved.position.values, atol=1e-6)
    for var in ("scale", "rotation", "opacity", "color"):  # untouched fields: raw reused
        np.testing.assert_array_equal(back[var].values, ds[var].values)
    write_splats(back, tmp_path / "d.ply")
    assert (tmp_path / "d.ply").read_bytes() == (tmp_path / "c.ply").read_bytes()


def test_new_dataset_round_trips_to_float32_precision(tmp_path):
    from cp4d_graph.splats import primitive_splats

    ds = primitive_splats("sphere", 0.3, n=200, color="random", seed=4)
    write_splats(ds, tmp_path / "s.ply")
    back = read_splats(tmp_path / "s.ply")
    for var in ("position", "scale", "rotation", "opacity", "color"):
        np.testing.assert_allclose(back[var].values, ds[var].values, rtol=2e-6, atol=2e-6)


def test_bad_files_get_clear_errors(tmp_path):
    raw, data, _ = reference_ply_bytes(n=10, sh_degree=0)
    empty = tmp_path / "empty.ply"
    empty.write_bytes(b"")
    with pytest.raises(ConfigError, match="empty.ply.*empty"):
        read_splats(empty)
    trunc = tmp_path / "trunc.ply"
    trunc.write_bytes(raw[: len(raw) - 30])
    with pytest.raises(ConfigError, match="trunc.ply: truncated.*vertex 9"):
        read_splats(trunc)
    with pytest.raises(ConfigError, match="no such"):
        read_splats(tmp_path / "missing.ply")
    bad = data.copy()
    bad["scale_1"][3] = np.nan
    head = raw[: len(raw) - data.nbytes]
    nanf = tmp_path / "nan.ply"
    nanf.write_bytes(head + bad.tobytes())
    with pytest.raises(
        ConfigError, match="nan.ply: property scale_0 scale_1 scale_2.*vertex index 3"
    ):
        read_splats(nanf)
    zq = data.copy()
    for i in range(4):
        zq[f"rot_{i}"][6] = 0
    zf = tmp_path / "zq.ply"
    zf.write_bytes(head + zq.tobytes())
    with pytest.raises(ConfigError, match="zero quaternion at vertex index 6"):
        read_splats(zf)
    notply = tmp_path / "x.ply"
    notply.write_bytes(b"hello world")
    with pytest.raises(ConfigError, match="not a PLY"):
        read_splats(notply)


def test_failed_write_keeps_the_existing_file(tmp_path):
    raw, _, _ = reference_ply_bytes(n=10, sh_degree=0)
    p = tmp_path / "keep.ply"
    p.write_bytes(raw)
    ds = read_splats(p).copy(deep=True)
    ds["scale"][2, 1] = -1.0
    with pytest.raises(ConfigError, match="scale must be > 0.*index 2"):
        write_splats(ds, p)
    assert p.read_bytes() == raw


def test_point_cloud_ply_and_sequence_export(tmp_path):
    p = tmp_path / "pc.ply"
    p.write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
        "end_header\n0 0 0 255 0 0\n1 0 0 0 255 0\n0 2 0 0 0 51\n"
    )
    ds = read_point_cloud(p)
    np.testing.assert_allclose(ds.color.values, [[1, 0, 0], [0, 1, 0], [0, 0, 0.2]])
    np.testing.assert_allclose(ds.scale.values, 0.5 * (1 + 1 + 2) / 3)  # half the mean NN distance
    with pytest.raises(ConfigError, match="read_point_cloud"):
        read_splats(p)
    frames = [transform_splats(ds, t=[0, 0.1 * t, 0]) for t in range(3)]
    paths = write_ply_sequence(frames, tmp_path / "seq")
    assert [q.name for q in paths] == ["frame_00000.ply", "frame_00001.ply", "frame_00002.ply"]
    np.testing.assert_allclose(
        read_splats(paths[2]).position.values[:, 1], ds.position.values[:, 1] + 0.2, atol=1e-6
    )
