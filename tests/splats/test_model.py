"""The splat dataset: validation, repairs, transforms, MPM deformation, concatenation."""

import numpy as np
import pytest

from cp4d_graph.splats import (
    concat_splats,
    deform_splats,
    make_splats,
    rotmat_to_quat,
    transform_splats,
    validate_splats,
)
from cp4d_graph.splats.model import covariances, quat_to_rotmat
from solvers.errors import ConfigError


def small(n=4, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return make_splats(rng.normal(size=(n, 3)), rng.uniform(0.1, 0.3, (n, 3)),
                       q / np.linalg.norm(q, axis=1, keepdims=True), rng.uniform(0, 1, n),
                       rng.uniform(0, 1, (n, 3)))  # fmt: skip


def test_layout():
    ds = small()
    assert ds.position.dims == ("gaussian", "xyz")
    assert list(ds.quat.values) == ["w", "x", "y", "z"]
    assert ds.position.dtype == np.float64


@pytest.mark.parametrize(
    "field,index,value,match",
    [
        ("position", 2, np.nan, "position has 1 Gaussian.*NaN or inf.*index 2"),
        ("position", 1, np.inf, "index 1"),
        ("scale", 3, 0.0, "scale must be > 0.*index 3"),
        ("scale", 0, -0.1, "scale must be > 0.*index 0"),
        ("opacity", 1, 1.5, "opacity must lie in \\[0, 1\\].*index 1"),
        ("color", 2, -0.2, "color must lie in.*index 2"),
        ("rotation", 1, 0.0, "rotation.*zero at gaussian index 1"),
    ],
)
def test_bad_values_are_named(field, index, value, match):
    ds = small().copy(deep=True)
    ds[field][index] = value
    with pytest.raises(ConfigError, match=match):
        validate_splats(ds, name="G_f")


def test_non_unit_quaternions_are_normalised_with_a_count():
    ds = small().copy(deep=True)
    ds["rotation"][1] = [2.0, 0, 0, 0]
    ds["rotation"][3] = [0, 0, 0, 0.5]
    with pytest.warns(UserWarning, match="normalised 2 non-unit"):
        fixed = validate_splats(ds)
    np.testing.assert_allclose(fixed.rotation.values[[1, 3]], [[1, 0, 0, 0], [0, 0, 0, 1]])
    assert ds.rotation.values[1, 0] == 2.0  # the input is untouched
    with pytest.raises(ConfigError, match="index 1 is not a unit quaternion"):
        validate_splats(ds, repair=False)


def test_transform_is_a_similarity_of_the_covariances():
    ds = small(6)
    ang = 0.7
    R = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
    out = transform_splats(ds, R, t=[1, 2, 3], s=2.0)
    np.testing.assert_allclose(out.position.values, 2 * ds.position.values @ R.T + [1, 2, 3])
    np.testing.assert_allclose(covariances(out), 4 * R @ covariances(ds) @ R.T, atol=1e-12)
    same = transform_splats(ds, rotmat_to_quat(R), t=[1, 2, 3], s=2.0)  # quaternion form
    np.testing.assert_allclose(covariances(same), covariances(out), atol=1e-12)
    with pytest.raises(ConfigError, match="scale s"):
        transform_splats(ds, s=0)


def test_deform_applies_F_sigma_FT():
    ds = small(8, seed=3)
    rng = np.random.default_rng(1)
    F = np.eye(3) + 0.3 * rng.normal(size=(8, 3, 3))
    F[np.linalg.det(F) < 0, :, 0] *= -1
    x = rng.normal(size=(8, 3))
    out = deform_splats(ds, F, x)
    np.testing.assert_allclose(
        covariances(out), F @ covariances(ds) @ np.swapaxes(F, 1, 2), atol=1e-12
    )
    np.testing.assert_allclose(out.position.values, x)
    np.testing.assert_allclose(np.linalg.det(quat_to_rotmat(out.rotation.values)), 1.0)
    F[5] = np.diag([1, 1, -1.0])
    with pytest.raises(ConfigError, match="det F.*index 5"):
        deform_splats(ds, F, x)


def test_rotmat_quat_round_trip():
    rng = np.random.default_rng(2)
    q = rng.normal(size=(100, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.sign(q[:, :1])
    np.testing.assert_allclose(rotmat_to_quat(quat_to_rotmat(q)), q, atol=1e-12)


def test_concat_pads_sh_and_records_objects():
    a = small(3)
    b = make_splats(np.zeros((2, 3)), 0.1, sh=np.ones((2, 3, 3), np.float32))
    out = concat_splats([a, b], object_ids=[-1, 0])
    assert out.sizes["gaussian"] == 5 and out.sizes["sh_coeff"] == 3
    np.testing.assert_array_equal(out.sh.values[:3], 0)
    np.testing.assert_array_equal(out.object_id.values, [-1, -1, -1, 0, 0])
    validate_splats(out)
