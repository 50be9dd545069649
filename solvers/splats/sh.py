"""View-dependent colour from real spherical harmonics (the 3DGS basis and sign conventions).

The basis is written once (``_basis_terms``) on plain arithmetic, so the same code evaluates it
on numpy arrays (the Numba forward path) and on torch tensors (the differentiable rasterizer).
"""

from __future__ import annotations

import numpy as np

from solvers.errors import ConfigError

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

SH_DEGREE = {3: 1, 8: 2, 15: 3}  # coefficients per channel (3DGS f_rest / 3) -> degree


def _basis_terms(x, y, z, degree: int) -> list:
    """Basis functions of degrees 1..degree at unit directions (x, y, z), in the 3DGS order."""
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
    return out


def sh_basis(dirs: np.ndarray, degree: int) -> np.ndarray:
    """(..., 3) unit directions -> (..., (degree+1)^2 - 1) basis values of degrees 1..degree."""
    return np.stack(_basis_terms(dirs[..., 0], dirs[..., 1], dirs[..., 2], degree), axis=-1)


def sh_degree(n_coeff: int) -> int:
    """Degree of an SH block with ``n_coeff`` coefficients per channel (3, 8 or 15)."""
    try:
        return SH_DEGREE[int(n_coeff)]
    except KeyError:
        raise ConfigError(
            f"sh has {n_coeff} coefficients per channel; expected 3, 8 or 15 (degree 1, 2 or 3)"
        ) from None


def eval_sh(sh: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Higher-degree part of the colour: (N, n_coeff, 3) coefficients at (N, 3) unit directions."""
    basis = sh_basis(dirs, sh_degree(sh.shape[1]))
    return np.einsum("nk,nkc->nc", basis, sh.astype(np.float64))


def view_colors(color: np.ndarray, sh: np.ndarray, means: np.ndarray, cam_center: np.ndarray):
    """Degree-0 colour plus the higher-degree terms seen from ``cam_center``, clipped to [0, 1].

    ``sh`` is (N, n_coeff, 3) in the 3DGS order (the f_rest coefficients). The direction is
    from the camera centre to the Gaussian, in the world frame, as in 3DGS.
    """
    d = means - cam_center[None, :]
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    return np.clip(color + eval_sh(sh, d), 0.0, 1.0)


# --- rotation --------------------------------------------------------------------------------
#
# Rotating a colour field f by R gives f'(d) = f(Rᵀ d). Each degree l spans a space that
# rotations map into itself, so f' has exact coefficients in the same basis, and they are a
# linear function of the old ones. We get them by least squares: evaluate the old field at
# Rᵀ d_k for K fixed, well-spread directions d_k, and solve Y(d_k) c' = f(Rᵀ d_k). Because f' lies
# exactly in the span of Y, the fit is exact up to rounding (the residual is zero), and with
# K = 64 Fibonacci directions Y is well conditioned (cond 1.03), so it is accurate to ~1e-15.
# This needs no Wigner-D recurrences and no sign bookkeeping: it uses the very basis the
# renderer evaluates, so it cannot disagree with it. The pseudo-inverse is computed once.

_N_FIT = 64


def _fibonacci_directions(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


_FIT_DIRS = _fibonacci_directions(_N_FIT)
_FIT_PINV: dict[int, np.ndarray] = {}


def _fit_pinv(degree: int) -> np.ndarray:
    if degree not in _FIT_PINV:
        _FIT_PINV[degree] = np.linalg.pinv(sh_basis(_FIT_DIRS, degree))
    return _FIT_PINV[degree]


def sh_rotation_matrix(R: np.ndarray, degree: int) -> np.ndarray:
    """(..., 3, 3) rotations -> (..., n, n) matrices D with c' = D c, n = (degree+1)^2 - 1.

    D is block diagonal by degree (rotations never mix degrees; the fit finds the zeros).
    """
    R = np.asarray(R, dtype=np.float64)
    rotated = np.einsum("...ji,kj->...ki", R, _FIT_DIRS)  # Rᵀ d_k for each k
    return _fit_pinv(degree) @ sh_basis(rotated, degree)


def rotate_sh(sh: np.ndarray, R: np.ndarray, chunk: int = 8192) -> np.ndarray:
    """Coefficients of the field rotated by R: f'(d) = f(Rᵀ d). Degree 0 is invariant.

    ``sh`` is (N, n_coeff, 3); ``R`` is one (3, 3) rotation or (N, 3, 3), one per Gaussian.
    Returns float64 (the caller decides the stored dtype).
    """
    sh = np.asarray(sh, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    degree = sh_degree(sh.shape[1])
    if sh.ndim != 3 or sh.shape[2] != 3 or R.shape not in ((3, 3), (sh.shape[0], 3, 3)):
        raise ConfigError(
            f"rotate_sh: sh must be (N, n_coeff, 3) and R (3, 3) or (N, 3, 3); "
            f"got sh {sh.shape}, R {R.shape}"
        )
    if R.shape == (3, 3):
        return np.einsum("ij,njc->nic", sh_rotation_matrix(R, degree), sh)
    out = np.empty_like(sh)
    for s in range(0, sh.shape[0], chunk):  # per-Gaussian D is (n, n): chunk the temporaries
        D = sh_rotation_matrix(R[s : s + chunk], degree)
        out[s : s + chunk] = np.einsum("nij,njc->nic", D, sh[s : s + chunk])
    return out
