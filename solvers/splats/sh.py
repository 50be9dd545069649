"""View-dependent colour from real spherical harmonics (the 3DGS basis and sign conventions)."""

from __future__ import annotations

import numpy as np

C0 = 0.28209479177387814
C1 = 0.4886025119029199
C2 = (
    1.0925484305920792,
    -1.0925484305920792,
    0.31539156525252005,
    -1.0925484305920792,
    0.5462742152960396,
)
C3 = (
    -0.5900435899266435,
    2.890611442640554,
    -0.4570457994644658,
    0.3731763325901154,
    -0.4570457994644658,
    1.445305721320277,
    -0.5900435899266435,
)


def sh_basis(dirs: np.ndarray, degree: int) -> np.ndarray:
    """(N, 3) unit directions -> (N, (degree+1)^2 - 1) basis values of degrees 1..degree."""
    x, y, z = dirs[:, 0], dirs[:, 1], dirs[:, 2]
    out = []
    if degree >= 1:
        out += [-C1 * y, C1 * z, -C1 * x]
    if degree >= 2:
        xx, yy, zz, xy, yz, xz = x * x, y * y, z * z, x * y, y * z, x * z
        out += [
            C2[0] * xy,
            C2[1] * yz,
            C2[2] * (2 * zz - xx - yy),
            C2[3] * xz,
            C2[4] * (xx - yy),
        ]
    if degree >= 3:
        out += [
            C3[0] * y * (3 * xx - yy),
            C3[1] * xy * z,
            C3[2] * y * (4 * zz - xx - yy),
            C3[3] * z * (2 * zz - 3 * xx - 3 * yy),
            C3[4] * x * (4 * zz - xx - yy),
            C3[5] * z * (xx - yy),
            C3[6] * x * (xx - 3 * yy),
        ]
    return np.stack(out, axis=1)


def view_colors(color: np.ndarray, sh: np.ndarray, means: np.ndarray, cam_center: np.ndarray):
    """Degree-0 colour plus the higher-degree terms seen from ``cam_center``, clipped to [0, 1].

    ``sh`` is (N, n_coeff, 3) in the 3DGS order (the f_rest coefficients).
    """
    degree = {3: 1, 8: 2, 15: 3}[sh.shape[1]]
    d = means - cam_center[None, :]
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    basis = sh_basis(d, degree)
    return np.clip(color + np.einsum("nk,nkc->nc", basis, sh.astype(np.float64)), 0.0, 1.0)
