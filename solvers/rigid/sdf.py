"""Signed distances of body shapes in the body's COM frame (Numba).

Each returns (phi, gx, gy, gz): phi < 0 inside, (gx, gy, gz) the unit outward normal.
The narrow phase evaluates one body's contact particles against the other body's SDF.
"""

from __future__ import annotations

import math

from numba import njit

SPHERE = 0
BOX = 1
CYLINDER = 2
CAPSULE = 3
GRID = 4

KIND_NAMES = {SPHERE: "sphere", BOX: "box", CYLINDER: "cylinder", CAPSULE: "capsule", GRID: "grid"}

# gmeta columns of a grid SDF: origin (3), spacing, nx, ny, nz, offset into gdata
G_OX, G_OY, G_OZ, G_H, G_NX, G_NY, G_NZ, G_OFF = range(8)


@njit(cache=True, nogil=True)
def _normalise(x: float, y: float, z: float) -> tuple[float, float, float]:
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-300:
        return 0.0, 1.0, 0.0
    return x / n, y / n, z / n


@njit(cache=True, nogil=True)
def sdf_sphere(x: float, y: float, z: float, r: float):
    d = math.sqrt(x * x + y * y + z * z)
    gx, gy, gz = _normalise(x, y, z)
    return d - r, gx, gy, gz


@njit(cache=True, nogil=True)
def sdf_box(x: float, y: float, z: float, hx: float, hy: float, hz: float):
    qx = abs(x) - hx
    qy = abs(y) - hy
    qz = abs(z) - hz
    sx = 1.0 if x >= 0.0 else -1.0
    sy = 1.0 if y >= 0.0 else -1.0
    sz = 1.0 if z >= 0.0 else -1.0
    if qx > 0.0 or qy > 0.0 or qz > 0.0:
        ox = max(qx, 0.0)
        oy = max(qy, 0.0)
        oz = max(qz, 0.0)
        d = math.sqrt(ox * ox + oy * oy + oz * oz)
        gx, gy, gz = _normalise(ox * sx, oy * sy, oz * sz)
        return d, gx, gy, gz
    # inside: the nearest face wins
    if qx >= qy and qx >= qz:
        return qx, sx, 0.0, 0.0
    if qy >= qz:
        return qy, 0.0, sy, 0.0
    return qz, 0.0, 0.0, sz


@njit(cache=True, nogil=True)
def sdf_cylinder(x: float, y: float, z: float, r: float, hh: float):
    """Solid cylinder of radius r and half height hh along the local y axis."""
    rho = math.sqrt(x * x + z * z)
    if rho > 1e-300:
        ux = x / rho
        uz = z / rho
    else:
        ux = 1.0
        uz = 0.0
    dr = rho - r
    dy = abs(y) - hh
    sy = 1.0 if y >= 0.0 else -1.0
    if dr > 0.0 or dy > 0.0:
        a = max(dr, 0.0)
        b = max(dy, 0.0)
        d = math.sqrt(a * a + b * b)
        gx, gy, gz = _normalise(a * ux, b * sy, a * uz)
        return d, gx, gy, gz
    if dr >= dy:
        return dr, ux, 0.0, uz
    return dy, 0.0, sy, 0.0


@njit(cache=True, nogil=True)
def sdf_capsule(x: float, y: float, z: float, r: float, hh: float):
    """Capsule: segment from (0,-hh,0) to (0,hh,0) swept by radius r."""
    cy = min(max(y, -hh), hh)
    dy = y - cy
    d = math.sqrt(x * x + dy * dy + z * z)
    gx, gy, gz = _normalise(x, dy, z)
    return d - r, gx, gy, gz


@njit(cache=True, nogil=True)
def sdf_grid(x: float, y: float, z: float, meta, data):
    """Trilinear grid SDF; outside the grid box the distance to the box is added."""
    h = meta[G_H]
    nx = int(meta[G_NX])
    ny = int(meta[G_NY])
    nz = int(meta[G_NZ])
    off = int(meta[G_OFF])
    fx = (x - meta[G_OX]) / h
    fy = (y - meta[G_OY]) / h
    fz = (z - meta[G_OZ]) / h
    cx = min(max(fx, 0.0), nx - 1.0)
    cy = min(max(fy, 0.0), ny - 1.0)
    cz = min(max(fz, 0.0), nz - 1.0)
    ex = (fx - cx) * h
    ey = (fy - cy) * h
    ez = (fz - cz) * h
    i = min(int(cx), nx - 2)
    j = min(int(cy), ny - 2)
    k = min(int(cz), nz - 2)
    tx = cx - i
    ty = cy - j
    tz = cz - k
    syz = ny * nz
    c000 = data[off + i * syz + j * nz + k]
    c001 = data[off + i * syz + j * nz + k + 1]
    c010 = data[off + i * syz + (j + 1) * nz + k]
    c011 = data[off + i * syz + (j + 1) * nz + k + 1]
    c100 = data[off + (i + 1) * syz + j * nz + k]
    c101 = data[off + (i + 1) * syz + j * nz + k + 1]
    c110 = data[off + (i + 1) * syz + (j + 1) * nz + k]
    c111 = data[off + (i + 1) * syz + (j + 1) * nz + k + 1]
    c00 = c000 * (1 - tz) + c001 * tz
    c01 = c010 * (1 - tz) + c011 * tz
    c10 = c100 * (1 - tz) + c101 * tz
    c11 = c110 * (1 - tz) + c111 * tz
    c0 = c00 * (1 - ty) + c01 * ty
    c1 = c10 * (1 - ty) + c11 * ty
    phi = c0 * (1 - tx) + c1 * tx
    gx = (c1 - c0) / h
    gy = ((c01 - c00) * (1 - tx) + (c11 - c10) * tx) / h
    gz = (
        ((c001 - c000) * (1 - ty) + (c011 - c010) * ty) * (1 - tx)
        + ((c101 - c100) * (1 - ty) + (c111 - c110) * ty) * tx
    ) / h
    e2 = ex * ex + ey * ey + ez * ez
    if e2 > 0.0:
        # outside the sampled box: a lower bound that keeps growing with the distance
        phi = max(phi, 0.0) + math.sqrt(e2)
        gx, gy, gz = _normalise(ex + gx * 1e-12, ey + gy * 1e-12, ez + gz * 1e-12)
        return phi, gx, gy, gz
    gx, gy, gz = _normalise(gx, gy, gz)
    return phi, gx, gy, gz


@njit(cache=True, nogil=True)
def body_sdf(kind: int, x: float, y: float, z: float, sp, meta, data):
    """SDF of a body of `kind` with shape parameters sp (4,), grid meta row and data."""
    if kind == SPHERE:
        return sdf_sphere(x, y, z, sp[0])
    if kind == BOX:
        return sdf_box(x, y, z, sp[0], sp[1], sp[2])
    if kind == CYLINDER:
        return sdf_cylinder(x, y, z, sp[0], sp[1])
    if kind == CAPSULE:
        return sdf_capsule(x, y, z, sp[0], sp[1])
    return sdf_grid(x, y, z, meta, data)
