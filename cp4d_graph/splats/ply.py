"""3DGS PLY files (the reference implementation's layout), plain point-cloud PLY, per-frame export.

Layout written (binary little-endian, every property float32, in this order):
``x y z nx ny nz f_dc_0 f_dc_1 f_dc_2 f_rest_0..f_rest_{3K-1} opacity scale_0 scale_1 scale_2
rot_0 rot_1 rot_2 rot_3``. Stored values are pre-activation: opacity is a logit, scales are
logs, rotations unnormalised quaternions (w first), colour RGB = 0.5 + C0 f_dc, and ``f_rest`` is
channel-major (all K coefficients of red, then green, then blue).

Bit-exact round trip: ``read_splats`` keeps the raw stored arrays in each variable's
``encoding["ply_raw"]``; ``write_splats`` writes them back for every variable whose values
still equal their decoding (so unchanged fields are written byte for byte, changed ones are
encoded from the new values).
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import xarray as xr

from cp4d_graph.splats.model import QUAT, RGB, SH_COEFFS, XYZ, make_splats, validate_splats
from solvers.errors import ConfigError

C0 = 0.28209479177387814
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_OPACITY_EPS = 1e-7  # opacity 0 or 1 has no finite logit


def _read_header(path: Path):
    """(format, vertex count, [(name, dtype)], header byte length) of a PLY file."""
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such PLY file") from None
    if size == 0:
        raise ConfigError(f"{path}: the file is empty (0 bytes); expected a PLY file")
    with open(path, "rb") as fh:
        head = fh.read(min(size, 1 << 20))
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        raise ConfigError(f"{path}: not a PLY file (no 'ply' magic or no 'end_header' line)")
    nl = head.find(b"\n", end)
    if nl < 0:
        raise ConfigError(f"{path}: truncated PLY header (no newline after end_header)")
    lines = head[:end].decode("ascii", errors="replace").splitlines()
    fmt, elements, current = None, [], None
    for line in lines[1:]:
        parts = line.split()
        if not parts or parts[0] in ("comment", "obj_info"):
            continue
        if parts[0] == "format":
            fmt = parts[1]
        elif parts[0] == "element":
            current = (parts[1], int(parts[2]), [])
            elements.append(current)
        elif parts[0] == "property":
            if current is None:
                raise ConfigError(f"{path}: property before any element in the header")
            if parts[1] == "list":
                current[2].append((parts[-1], "list"))
            else:
                if parts[1] not in _PLY_TYPES:
                    raise ConfigError(f"{path}: unknown PLY property type {parts[1]!r}")
                current[2].append((parts[2], _PLY_TYPES[parts[1]]))
    if not elements or elements[0][0] != "vertex":
        raise ConfigError(f"{path}: the first PLY element must be 'vertex'")
    return fmt, elements[0][1], elements[0][2], nl + 1


def _read_vertices(path: Path) -> np.ndarray:
    fmt, n, props, offset = _read_header(path)
    if any(t == "list" for _, t in props):
        raise ConfigError(f"{path}: list properties in the vertex element are not supported")
    if fmt == "ascii":
        try:
            rows = np.loadtxt(path, skiprows=_header_lines(path), max_rows=n, ndmin=2)
        except ValueError as exc:
            raise ConfigError(f"{path}: malformed ASCII PLY body ({exc})") from exc
        if rows.shape[0] < n:
            raise ConfigError(
                f"{path}: truncated: header says {n} vertices, the body has {rows.shape[0]}"
            )
        data = np.zeros(n, dtype=[(k, t) for k, t in props])
        for j, (k, _) in enumerate(props):
            data[k] = rows[:, j]
        return data
    order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(fmt)
    if order is None:
        raise ConfigError(f"{path}: unknown PLY format {fmt!r}")
    dtype = np.dtype([(k, order + t) for k, t in props])
    need = offset + n * dtype.itemsize
    size = path.stat().st_size
    if size < need:
        raise ConfigError(
            f"{path}: truncated: the header declares {n} vertices of {dtype.itemsize} bytes "
            f"({need} bytes in all) but the file has {size} bytes; vertex "
            f"{(size - offset) // max(dtype.itemsize, 1)} is the first one missing"
        )
    return np.fromfile(path, dtype=dtype, count=n, offset=offset)


def _header_lines(path: Path) -> int:
    with open(path, "rb") as fh:
        for i, line in enumerate(fh):
            if line.strip() == b"end_header":
                return i + 1
    return 0


def _sorted_fields(names, prefix: str) -> list[str]:
    fields = [f for f in names if re.fullmatch(prefix + r"\d+", f)]
    return sorted(fields, key=lambda f: int(f[len(prefix) :]))


def _decode_field(var: str, raw: np.ndarray) -> np.ndarray:
    """Activated dataset values of one field from its raw stored array (deterministic: write
    compares against it to decide whether the raw array is still valid)."""
    r = np.asarray(raw).astype(np.float64)
    with np.errstate(over="ignore"):
        if var == "opacity":
            return 1.0 / (1.0 + np.exp(-r))
        if var == "scale":
            return np.exp(r)
    if var == "rotation":
        norm = np.linalg.norm(r, axis=1, keepdims=True)
        return r / np.where(norm > 0, norm, 1.0)
    if var == "color":
        return np.clip(0.5 + C0 * r, 0.0, 1.0)
    return r


def _decode(raw: dict) -> dict:
    return {var: _decode_field(var, arr) for var, arr in raw.items()}


def read_splats(path) -> xr.Dataset:
    """Read a 3DGS PLY file into a splat dataset (see the module docstring for the layout).

    Colours are clipped to [0, 1] (the raw f_dc is kept for writing). Raises ConfigError naming
    the file, the field and the Gaussian index for empty, truncated or invalid files.
    """
    path = Path(path)
    v = _read_vertices(path)
    names = v.dtype.names
    need = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2",
            "rot_0", "rot_1", "rot_2", "rot_3"]  # fmt: skip
    missing = [f for f in need if f not in names]
    if missing:
        hint = (
            " (a plain point cloud? use read_point_cloud)" if {"x", "y", "z"} <= set(names) else ""
        )
        raise ConfigError(f"{path}: not a 3DGS PLY: missing properties {missing}{hint}")
    col = lambda fs: np.stack([v[f] for f in fs], axis=1)  # noqa: E731
    raw = {
        "position": col(["x", "y", "z"]),
        "scale": col(["scale_0", "scale_1", "scale_2"]),
        "rotation": col(["rot_0", "rot_1", "rot_2", "rot_3"]),
        "opacity": np.asarray(v["opacity"]),
        "color": col(["f_dc_0", "f_dc_1", "f_dc_2"]),
    }
    for var, fields in (("position", "x y z"), ("scale", "scale_0 scale_1 scale_2"),
                        ("rotation", "rot_0 rot_1 rot_2 rot_3"), ("opacity", "opacity"),
                        ("color", "f_dc_0 f_dc_1 f_dc_2")):  # fmt: skip
        bad = ~np.isfinite(raw[var].reshape(len(v), -1)).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ConfigError(
                f"{path}: property {fields.split()[0] if var == 'opacity' else fields} has NaN/inf "
                f"in {int(bad.sum())} vertices, first at vertex index {i}"
            )
    qn = np.linalg.norm(raw["rotation"].astype(np.float64), axis=1)
    if (qn == 0).any():
        i = int(np.flatnonzero(qn == 0)[0])
        raise ConfigError(f"{path}: rot_0..rot_3 is the zero quaternion at vertex index {i}")
    dec = _decode(raw)
    if (dec["scale"] <= 0).any() or not np.isfinite(dec["scale"]).all():
        i = int(np.flatnonzero(~((dec["scale"] > 0) & np.isfinite(dec["scale"])).all(1))[0])
        raise ConfigError(
            f"{path}: scale_0..2 (log scale) at vertex index {i} is {raw['scale'][i]}: exp() under- "
            "or overflows; the file is corrupt"
        )
    rest = _sorted_fields(names, "f_rest_")
    sh = None
    if rest:
        if len(rest) % 3 or len(rest) // 3 not in SH_COEFFS:
            raise ConfigError(
                f"{path}: {len(rest)} f_rest properties; expected 9, 24 or 45 (SH degree 1, 2, 3)"
            )
        k = len(rest) // 3
        flat = col(rest)
        sh = flat.reshape(len(v), 3, k).transpose(
            0, 2, 1
        )  # channel-major -> (gaussian, coeff, rgb)
    ds = make_splats(dec["position"], dec["scale"], dec["rotation"], dec["opacity"], dec["color"],
                     sh=sh, name=str(path), repair=False)  # fmt: skip
    for var, arr in raw.items():
        ds[var].encoding["ply_raw"] = arr
    if {"nx", "ny", "nz"} <= set(names):
        ds["position"].encoding["ply_normals"] = col(["nx", "ny", "nz"])
    ds.attrs["source"] = str(path)
    return ds


def _encoded(ds: xr.Dataset) -> dict:
    """Raw float32 arrays to store: reuse ``ply_raw`` where it still decodes to the values."""
    out = {}
    for var in ("position", "scale", "rotation", "opacity", "color"):
        values = np.asarray(ds[var].values, dtype=np.float64)
        r = ds[var].encoding.get("ply_raw")
        if (
            r is not None
            and np.shape(r) == values.shape
            and np.array_equal(_decode_field(var, r), values)
        ):
            out[var] = np.asarray(r, dtype=np.float32)
            continue
        if var == "position":
            out[var] = values.astype(np.float32)
        elif var == "scale":
            out[var] = np.log(values).astype(np.float32)
        elif var == "rotation":
            out[var] = values.astype(np.float32)
        elif var == "opacity":
            o = np.clip(values, _OPACITY_EPS, 1.0 - _OPACITY_EPS)
            out[var] = np.log(o / (1.0 - o)).astype(np.float32)
        else:
            out[var] = ((values - 0.5) / C0).astype(np.float32)
    return out


def write_splats(ds: xr.Dataset, path) -> Path:
    """Write a splat dataset as a 3DGS PLY file (atomically: a complete file or none)."""
    ds = validate_splats(ds, name="write_splats", repair=False)
    path = Path(path)
    n = ds.sizes["gaussian"]
    enc = _encoded(ds)
    normals = ds["position"].encoding.get("ply_normals")
    if normals is None or np.shape(normals) != (n, 3):
        normals = np.zeros((n, 3), np.float32)
    k = ds.sizes["sh_coeff"] if "sh" in ds else 0
    cols = [
        ("x", enc["position"][:, 0]),
        ("y", enc["position"][:, 1]),
        ("z", enc["position"][:, 2]),
    ]
    cols += [(f"n{a}", normals[:, i]) for i, a in enumerate("xyz")]
    cols += [(f"f_dc_{i}", enc["color"][:, i]) for i in range(3)]
    if k:
        flat = np.asarray(ds["sh"].values).transpose(0, 2, 1).reshape(n, 3 * k)  # channel-major
        cols += [(f"f_rest_{i}", flat[:, i]) for i in range(3 * k)]
    cols += [("opacity", enc["opacity"])]
    cols += [(f"scale_{i}", enc["scale"][:, i]) for i in range(3)]
    cols += [(f"rot_{i}", enc["rotation"][:, i]) for i in range(4)]
    data = np.empty(n, dtype=[(name, "<f4") for name, _ in cols])
    for name, values in cols:
        data[name] = values
    header = "ply\nformat binary_little_endian 1.0\n" + f"element vertex {n}\n"
    header += "".join(f"property float {name}\n" for name, _ in cols) + "end_header\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial")
    with open(tmp, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(data.tobytes())
    os.replace(tmp, path)
    return path


def read_point_cloud(path, *, scale: float | None = None, opacity: float = 1.0) -> xr.Dataset:
    """A plain point-cloud PLY (x y z, optional red green blue) as isotropic Gaussians.

    ``scale`` defaults to half the mean nearest-neighbour distance. uchar colours are /255.
    """
    path = Path(path)
    v = _read_vertices(path)
    names = set(v.dtype.names)
    if not {"x", "y", "z"} <= names:
        raise ConfigError(
            f"{path}: a point-cloud PLY needs x, y, z properties; has {sorted(names)}"
        )
    pos = np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64)
    if len(pos) == 0:
        raise ConfigError(f"{path}: the point cloud has no points")
    bad = ~np.isfinite(pos).all(1)
    if bad.any():
        raise ConfigError(
            f"{path}: x/y/z has NaN/inf at vertex index {int(np.flatnonzero(bad)[0])}"
        )
    color = None
    if {"red", "green", "blue"} <= names:
        color = np.stack([v["red"], v["green"], v["blue"]], 1).astype(np.float64)
        if v.dtype["red"].kind in "ui":
            color /= 255.0
        color = np.clip(color, 0.0, 1.0)
    if scale is None:
        if len(pos) > 1:
            from scipy.spatial import cKDTree

            d, _ = cKDTree(pos).query(pos, k=2)
            scale = 0.5 * float(np.mean(d[:, 1]))
        scale = scale if scale and scale > 0 else 0.01
    return make_splats(
        pos, np.full(len(pos), scale), None, np.full(len(pos), opacity), color, name=str(path)
    )


def write_ply_sequence(datasets: Sequence[xr.Dataset], folder, prefix: str = "frame") -> list[Path]:
    """One 3DGS PLY per frame, ``{prefix}_{t:05d}.ply``, for 4D viewers."""
    folder = Path(folder)
    return [write_splats(ds, folder / f"{prefix}_{t:05d}.ply") for t, ds in enumerate(datasets)]


__all__ = [
    "read_splats",
    "write_splats",
    "read_point_cloud",
    "write_ply_sequence",
    "C0",
    "XYZ",
    "QUAT",
    "RGB",
]
