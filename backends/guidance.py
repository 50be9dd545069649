"""Video guidance for Stage II refinement: dL/dV for a rendered video V.

The refinement (``nodes/refine``) needs, for a video ``V`` of shape (T, H, W, 3) in
[0, 1], a scalar loss and its gradient dL/dV of the same shape. It chains that with
finite differences dV/dtheta of the simulated, rendered video, since the Numba solvers
are not differentiable.

Backends (``GUIDANCES``, built by :func:`get_guidance`):

``none``
    No guidance: refinement keeps the estimated parameters.
``video-match``
    System identification against a target clip (an ``.npy``/``.npz`` array or a video
    file read with imageio): L2 on pixels, or on silhouettes (alpha). What a user with a
    reference clip wants; it also makes the optimiser testable against a known answer.
``sds-video``
    Score distillation (the paper's Eq. for nabla_Theta L_SDS) from a diffusers
    text-to-video model loaded from a local directory (a ``TextToVideoSDPipeline``
    layout: ``unet`` (UNet3DConditionModel), ``vae``, ``text_encoder``, ``tokenizer``,
    ``scheduler``), safetensors only. Frames are encoded to latents z, noise is added at
    zeta ~ U[zeta_min, zeta_max] (t = round(zeta * (T_train - 1))), classifier-free
    guidance gives eps_hat = eps_u + g (eps_c - eps_u), and w(zeta) (eps_hat - eps) is
    pulled back through the encoder: dL/dV = (dz/dV)^T w(zeta) (eps_hat - eps), with
    w(zeta) = 1 - alpha_bar_t (DreamFusion's weighting).

No backend imports the graph.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from solvers.errors import ConfigError


class Guidance(Protocol):
    """dL/dV for a rendered video; ``identity()`` enters the refine node's key.

    ``loss_and_grad(video, alpha, prompt=, seed=)`` returns the loss and its gradient with
    respect to ``signal``: the RGB video (T, H, W, 3), or the alpha (T, H, W)."""

    name: str
    signal: str

    def loss_and_grad(
        self, video: np.ndarray, alpha: np.ndarray, *, prompt: str, seed: int
    ) -> tuple[float, np.ndarray]: ...

    def identity(self) -> dict[str, Any]: ...


# --------------------------------------------------------------------------- none
@dataclass
class NoGuidance:
    name: str = "none"
    signal: str = "rgb"

    def loss_and_grad(self, video, alpha, *, prompt: str = "", seed: int = 0):
        return 0.0, np.zeros_like(video, dtype=np.float64)

    def identity(self) -> dict[str, Any]:
        return {"name": self.name}


# --------------------------------------------------------------------------- video-match
def load_clip(path: str | Path) -> np.ndarray:
    """A target clip as float64 (T, H, W, 3) in [0, 1], or (T, H, W) silhouettes.

    ``.npy``: the array; ``.npz``: its ``video`` (or only) array; anything else is read
    as a video with imageio (mp4, gif, ...)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"video-match: target {str(p)!r} does not exist; give a clip file")
    try:
        if p.suffix == ".npy":
            a = np.load(p, allow_pickle=False)
        elif p.suffix == ".npz":
            with np.load(p, allow_pickle=False) as z:
                a = z["video"] if "video" in z else z[z.files[0]]
        else:
            import imageio.v3 as iio

            a = np.asarray(iio.imread(p, index=None))
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the user's input
        raise ConfigError(
            f"video-match: cannot read target {str(p)!r} ({type(exc).__name__}: {exc}); give an "
            ".npy/.npz array (T, H, W[, 3]) or a video file"
        ) from None
    a = np.asarray(a)
    if a.dtype == np.uint8:
        a = a.astype(np.float64) / 255.0
    a = a.astype(np.float64)
    if a.ndim == 4 and a.shape[-1] == 4:
        a = a[..., :3]
    if a.ndim not in (3, 4) or (a.ndim == 4 and a.shape[-1] != 3) or not np.isfinite(a).all():
        raise ConfigError(
            f"video-match: target {str(p)!r} has shape {a.shape}; expected finite (T, H, W, 3) "
            "frames or (T, H, W) silhouettes"
        )
    return a


def resample_clip(a: np.ndarray, T: int, H: int, W: int) -> np.ndarray:
    """Nearest frame in time, bilinear in space (so a clip of any size can be a target)."""
    ti = np.clip(np.round(np.linspace(0, a.shape[0] - 1, T)).astype(int), 0, a.shape[0] - 1)
    a = a[ti]
    if a.shape[1:3] == (H, W):
        return a
    from scipy.ndimage import zoom

    f = (1.0, H / a.shape[1], W / a.shape[2]) + ((1.0,) if a.ndim == 4 else ())
    out = zoom(a, f, order=1)
    return out[:, :H, :W]


@dataclass
class VideoMatch:
    """L = sum over blur scales s of mean((G_s * (X - X*))^2), X the video (``pixels``) or
    its alpha (``silhouette``), G_s a Gaussian blur of std s * (the longer image side).

    The blurred scales widen the basin: an object that moved a few pixels from where the
    target has it still overlaps the target when blurred, so the gradient points towards
    it (pixel L2 alone is flat, or misleading, once the two no longer overlap)."""

    target: np.ndarray
    loss: str = "pixels"
    source: str = ""  # the target's content hash (for identity)
    scales: tuple[float, ...] = (0.0, 0.03, 0.06, 0.12)
    name: str = "video-match"

    def __post_init__(self) -> None:
        if self.loss not in ("pixels", "silhouette"):
            raise ConfigError(
                f"video-match: loss {self.loss!r} is not known; use 'pixels' or 'silhouette'"
            )

    @classmethod
    def from_file(cls, path: str | Path, loss: str = "pixels", **kw: Any) -> VideoMatch:
        digest = hashlib.sha256(Path(path).read_bytes()).hexdigest() if Path(path).is_file() else ""
        return cls(load_clip(path), loss, digest, **kw)

    def _blur(self, x: np.ndarray, s: float) -> np.ndarray:
        if s <= 0:
            return x
        from scipy.ndimage import gaussian_filter

        sig = s * max(x.shape[1], x.shape[2])
        return gaussian_filter(x, sigma=(0, sig, sig) + (0,) * (x.ndim - 3), mode="constant")

    def loss_and_grad(self, video, alpha, *, prompt: str = "", seed: int = 0):
        if self.loss == "silhouette":
            x = np.asarray(alpha, dtype=np.float64)
            tgt = self.target if self.target.ndim == 3 else self.target.max(axis=-1)
        else:
            x = np.asarray(video, dtype=np.float64)
            tgt = self.target
            if tgt.ndim == 3:
                raise ConfigError(
                    "video-match: a silhouette target (T, H, W) needs loss: silhouette"
                )
        r = x - resample_clip(tgt, *x.shape[:3])
        loss, grad = 0.0, np.zeros_like(r)
        for s in self.scales:
            b = self._blur(r, s)
            loss += float(np.mean(b * b))
            # Zero-padded Gaussian blur is a symmetric linear map: its own adjoint.
            grad += self._blur(2.0 * b / b.size, s)
        return loss, grad

    @property
    def signal(self) -> str:
        """Which rendered signal the gradient is on: ``rgb`` or ``alpha`` (silhouettes)."""
        return "alpha" if self.loss == "silhouette" else "rgb"

    def identity(self) -> dict[str, Any]:
        h = self.source or hashlib.sha256(np.ascontiguousarray(self.target).tobytes()).hexdigest()
        return {
            "name": self.name,
            "loss": self.loss,
            "target_sha256": h,
            "scales": list(self.scales),
        }


# --------------------------------------------------------------------------- sds-video
_T2V_PARTS = ("unet", "vae", "text_encoder", "tokenizer", "scheduler")


def weights_digest(path: str | Path) -> str:
    """sha256 over the weights directory's index: relative file names, sizes and the
    bytes of the small config/index files (not the path, so a moved folder still hits)."""
    root = Path(path)
    h = hashlib.sha256()
    for f in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = f.relative_to(root).as_posix()
        h.update(rel.encode())
        h.update(str(f.stat().st_size).encode())
        if f.suffix in (".json", ".txt") and f.stat().st_size < 1 << 20:
            h.update(f.read_bytes())
    return h.hexdigest()


def _check_weights_dir(path: str | Path, backend: str, parts: tuple[str, ...]) -> Path:
    p = Path(path).expanduser()
    if not p.is_dir():
        raise ConfigError(
            f"{backend}: weights directory {str(p)!r} does not exist or is not a directory; "
            "give the local path of a saved pipeline (save_pretrained)"
        )
    missing = [q for q in parts if not (p / q).is_dir()]
    if missing or not (p / "model_index.json").is_file():
        raise ConfigError(
            f"{backend}: {str(p)!r} is not a diffusers pipeline directory (missing "
            f"{', '.join(missing + ([] if (p / 'model_index.json').is_file() else ['model_index.json']))})"
        )
    pickled = [f.name for f in p.rglob("*.bin")] + [f.name for f in p.rglob("*.pt")]
    if pickled and not list(p.rglob("*.safetensors")):
        raise ConfigError(
            f"{backend}: {str(p)!r} holds only pickled weights ({pickled[0]}); cp4d loads "
            "safetensors only (convert with save_pretrained(safe_serialization=True))"
        )
    return p


class SDSVideo:
    """Score distillation sampling from a local diffusers text-to-video model."""

    name = "sds-video"
    signal = "rgb"

    def __init__(
        self,
        unet,
        vae,
        text_encoder,
        tokenizer,
        scheduler,
        *,
        guidance_scale: float = 7.5,
        zeta_range: tuple[float, float] = (0.02, 0.98),
        digest: str = "",
    ) -> None:
        import torch

        self.unet, self.vae, self.text_encoder = unet.eval(), vae.eval(), text_encoder.eval()
        self.tokenizer, self.scheduler = tokenizer, scheduler
        self.guidance_scale = float(guidance_scale)
        self.zeta_range = (float(zeta_range[0]), float(zeta_range[1]))
        if not 0.0 <= self.zeta_range[0] < self.zeta_range[1] <= 1.0:
            raise ConfigError(f"sds-video: zeta_range {zeta_range} must satisfy 0 <= lo < hi <= 1")
        self.digest = digest
        for m in (self.unet, self.vae, self.text_encoder):
            m.requires_grad_(False)
        self.alphas_cumprod = self.scheduler.alphas_cumprod.to(torch.float64)
        self._emb: dict[str, Any] = {}

    @classmethod
    def from_pretrained(cls, path: str | Path, **kw: Any) -> SDSVideo:
        """Load unet/vae/text_encoder/tokenizer/scheduler from a saved pipeline directory."""
        p = _check_weights_dir(path, "sds-video", _T2V_PARTS)
        try:
            from diffusers import AutoencoderKL, DDPMScheduler, UNet3DConditionModel
            from transformers import CLIPTextModel, CLIPTokenizer
        except ImportError as exc:  # pragma: no cover - the [models] extra
            raise ConfigError(
                f"sds-video needs diffusers and transformers (pip install 'cp4d[models]'): {exc}"
            ) from None
        try:
            unet = UNet3DConditionModel.from_pretrained(p / "unet", use_safetensors=True)
            vae = AutoencoderKL.from_pretrained(p / "vae", use_safetensors=True)
            te = CLIPTextModel.from_pretrained(p / "text_encoder", use_safetensors=True)
            tok = CLIPTokenizer.from_pretrained(p / "tokenizer")
            sched = DDPMScheduler.from_pretrained(p / "scheduler")
        except (OSError, ValueError, RuntimeError) as exc:
            raise ConfigError(
                f"sds-video: cannot load the pipeline at {str(p)!r}: {type(exc).__name__}: {exc}"
            ) from None
        return cls(unet, vae, te, tok, sched, digest=weights_digest(p), **kw)

    # -- pieces, public so tests can check them against the formula
    def weight(self, t: int) -> float:
        """w(zeta) = 1 - alpha_bar_t."""
        return float(1.0 - self.alphas_cumprod[int(t)])

    def timestep(self, zeta: float) -> int:
        n = int(self.scheduler.config.num_train_timesteps)
        return int(round(zeta * (n - 1)))

    def embed(self, prompt: str):
        import torch

        if prompt not in self._emb:
            ids = self.tokenizer(
                [prompt, ""],
                padding="max_length",
                max_length=self.tokenizer.model_max_length,
                truncation=True,
                return_tensors="pt",
            ).input_ids
            with torch.no_grad():
                self._emb[prompt] = self.text_encoder(ids)[0]
        return self._emb[prompt]  # (2, L, D): conditional, unconditional

    def encode(self, video):
        """(T, H, W, 3) in [0, 1] -> latents (1, C, T, h, w) (the posterior mean, scaled)."""
        import torch

        x = video.permute(0, 3, 1, 2) * 2.0 - 1.0  # (T, 3, H, W)
        z = self.vae.encode(x.to(self.vae.dtype)).latent_dist.mean
        z = z * float(getattr(self.vae.config, "scaling_factor", 1.0))
        return z.permute(1, 0, 2, 3).unsqueeze(0).to(torch.float32)

    def eps_hat(self, z_t, t: int, prompt: str, guidance_scale: float | None = None):
        import torch

        g = self.guidance_scale if guidance_scale is None else float(guidance_scale)
        emb = self.embed(prompt)
        tt = torch.full((2,), int(t), dtype=torch.long)
        with torch.no_grad():
            e = self.unet(torch.cat([z_t, z_t]), tt, encoder_hidden_states=emb).sample
        e_c, e_u = e[0:1], e[1:2]
        return e_u + g * (e_c - e_u)

    def loss_and_grad(self, video, alpha, *, prompt: str, seed: int):
        import torch

        gen = torch.Generator().manual_seed(int(seed) & ((1 << 63) - 1))
        lo, hi = self.zeta_range
        zeta = lo + (hi - lo) * float(torch.rand((), generator=gen, dtype=torch.float64))
        t = self.timestep(zeta)
        V = torch.tensor(np.asarray(video, dtype=np.float32), requires_grad=True)
        z = self.encode(V)
        eps = torch.randn(z.shape, generator=gen, dtype=torch.float32)
        ab = float(self.alphas_cumprod[t])
        z_t = (ab**0.5) * z.detach() + ((1.0 - ab) ** 0.5) * eps
        grad_z = self.weight(t) * (self.eps_hat(z_t, t, prompt) - eps)
        # Pull w (eps_hat - eps) back through the encoder: d/dV of <grad_z, z(V)>.
        (z * grad_z).sum().backward()
        loss = 0.5 * float((grad_z.double() ** 2).sum())
        return loss, V.grad.detach().double().numpy()

    def identity(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "weights_sha256": self.digest,
            "guidance_scale": self.guidance_scale,
            "zeta_range": list(self.zeta_range),
        }


GUIDANCES: dict[str, str] = {
    "none": "NoGuidance",
    "video-match": "VideoMatch",
    "sds-video": "SDSVideo",
}


def get_guidance(settings: Mapping[str, Any] | None, base_dir: str | Path = ".") -> Guidance:
    """A guidance from scene settings: ``{name: none}``, ``{name: video-match, target:
    PATH, loss: pixels|silhouette}`` or ``{name: sds-video, path: DIR, guidance_scale,
    zeta_range}`` (relative paths are relative to ``base_dir``)."""
    s = dict(settings or {"name": "none"})
    name = s.pop("name", "none")
    if name == "none":
        return NoGuidance()
    if name == "video-match":
        if "target" not in s:
            raise ConfigError("refine.guidance: video-match needs 'target' (a clip file)")
        return VideoMatch.from_file(Path(base_dir) / s["target"], s.get("loss", "pixels"))
    if name == "sds-video":
        if "path" not in s:
            raise ConfigError(
                "refine.guidance: sds-video needs 'path' (a local pipeline directory)"
            )
        kw = {k: s[k] for k in ("guidance_scale", "zeta_range") if k in s}
        return SDSVideo.from_pretrained(Path(base_dir) / Path(s["path"]).expanduser(), **kw)
    raise ConfigError(f"refine.guidance: unknown guidance {name!r}; known: {', '.join(GUIDANCES)}")


def identity_json(g: Guidance) -> str:
    return json.dumps(g.identity(), sort_keys=True)
