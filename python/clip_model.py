"""CLIP (ViT image tower and text tower) as FindAnything's C++ backend loads it.

Our own implementation of the CLIP architecture of Radford et al. (2021), with the
parameter names of OpenAI's released checkpoints (and of open_clip's OpenAI-compatible ViT
models), so that their state dicts load with strict checking. Two TorchScript modules come
out of it (contracts in ../shared/docs/models.md and src/fa/features/clip_encoder.hpp):

- DenseImageEncoder: (1,3,H,W) float RGB normalised with CLIP's mean and std, H and W
  multiples of the patch size -> (1,D,H/p,W/p) L2-normalised patch features. The positional
  grid is interpolated bicubically to the input's patch grid. The last block is made dense:
  "maskclip" (the value path out_proj(v(ln_1 x)), optionally with the residual and MLP kept)
  or "naclip" (key-key attention with a Gaussian spatial bias, no residual, no MLP). Then
  ln_post and proj on every patch token; the class token is dropped.
- TextEncoder: (N,77) int64 token ids -> (N,D), the end-token row after ln_final, projected
  (the C++ side L2-normalises).

Everything here is plain torch (1.13 or newer), scriptable with torch.jit.script.
"""
import math
from collections import OrderedDict
from typing import Dict, List, Optional, Tuple

import torch
import torch.nn.functional as F
from torch import nn

CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)

# Architectures for random initialisation (the checkpoint's own shapes win when one is given).
ARCHITECTURES: Dict[str, Dict[str, int]] = {
    # name: vision width / layers / heads / patch / input px, text width / layers / heads, embed dim
    "ViT-L/14@336px": dict(vw=1024, vl=24, vh=16, patch=14, res=336, tw=768, tl=12, th=12, dim=768),
    "ViT-L/14": dict(vw=1024, vl=24, vh=16, patch=14, res=224, tw=768, tl=12, th=12, dim=768),
    "ViT-B/16": dict(vw=768, vl=12, vh=12, patch=16, res=224, tw=512, tl=12, th=8, dim=512),
}
VOCAB_SIZE = 49408
CONTEXT_LENGTH = 77


class LayerNorm(nn.LayerNorm):
    """LayerNorm computed in float32 (the checkpoints may hold half-precision weights)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.layer_norm(x.float(), self.normalized_shape, self.weight.float(), self.bias.float(), self.eps).to(x.dtype)


class QuickGELU(nn.Module):
    """OpenAI CLIP's activation, x * sigmoid(1.702 x)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * torch.sigmoid(1.702 * x)


class Attention(nn.Module):
    """Multi-head self-attention on (N, L, width) tokens, with nn.MultiheadAttention's
    parameter names (in_proj_weight, in_proj_bias, out_proj) so that CLIP state dicts load.
    Written out instead of nn.MultiheadAttention because the dense variants need its pieces."""

    def __init__(self, width: int, heads: int):
        super().__init__()
        self.heads = heads
        self.in_proj_weight = nn.Parameter(torch.empty(3 * width, width))
        self.in_proj_bias = nn.Parameter(torch.zeros(3 * width))
        self.out_proj = nn.Linear(width, width)
        nn.init.xavier_uniform_(self.in_proj_weight)

    def qkv(self, x: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """q, k, v as (N, heads, L, head_dim)."""
        n, l, w = x.shape
        y = F.linear(x, self.in_proj_weight, self.in_proj_bias).view(n, l, 3, self.heads, w // self.heads)
        y = y.permute(2, 0, 3, 1, 4)
        return y[0], y[1], y[2]

    def merge(self, y: torch.Tensor) -> torch.Tensor:
        """(N, heads, L, head_dim) -> out_proj of (N, L, width)."""
        n, h, l, d = y.shape
        return self.out_proj(y.permute(0, 2, 1, 3).reshape(n, l, h * d))

    def forward(self, x: torch.Tensor, mask: Optional[torch.Tensor] = None) -> torch.Tensor:
        q, k, v = self.qkv(x)
        logits = (q @ k.transpose(-2, -1)) / math.sqrt(q.shape[-1])
        if mask is not None:
            logits = logits + mask
        return self.merge(logits.softmax(dim=-1) @ v)

    def values(self, x: torch.Tensor) -> torch.Tensor:
        """MaskCLIP's value path: out_proj(v), every token kept to itself."""
        _, _, v = self.qkv(x)
        return self.merge(v)

    def neighbourhood(self, x: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        """NACLIP's attention: key-key similarity plus a spatial bias (L x L)."""
        _, k, v = self.qkv(x)
        logits = (k @ k.transpose(-2, -1)) / math.sqrt(k.shape[-1]) + bias
        return self.merge(logits.softmax(dim=-1) @ v)


class ResidualAttentionBlock(nn.Module):
    def __init__(self, width: int, heads: int, quick_gelu: bool = True):
        super().__init__()
        self.attn = Attention(width, heads)
        self.ln_1 = LayerNorm(width)
        self.mlp = nn.Sequential(OrderedDict([
            ("c_fc", nn.Linear(width, 4 * width)),
            ("gelu", QuickGELU() if quick_gelu else nn.GELU()),
            ("c_proj", nn.Linear(4 * width, width)),
        ]))
        self.ln_2 = LayerNorm(width)

    def forward(self, x: torch.Tensor, mask: Optional[torch.Tensor] = None) -> torch.Tensor:
        x = x + self.attn(self.ln_1(x), mask)
        return x + self.mlp(self.ln_2(x))

    def dense(self, x: torch.Tensor, mode: int, keep_residual: bool, bias: torch.Tensor) -> torch.Tensor:
        """The last block made dense: mode 0 = MaskCLIP, 1 = NACLIP."""
        y = self.ln_1(x)
        if mode == 1:
            return self.attn.neighbourhood(y, bias)
        y = self.attn.values(y)
        if not keep_residual:
            return y
        x = x + y
        return x + self.mlp(self.ln_2(x))


class Transformer(nn.Module):
    def __init__(self, width: int, layers: int, heads: int, quick_gelu: bool = True):
        super().__init__()
        self.resblocks = nn.ModuleList([ResidualAttentionBlock(width, heads, quick_gelu) for _ in range(layers)])


def _gaussian_bias(rows: int, cols: int, sigma: float) -> torch.Tensor:
    """(1 + rows*cols)^2 NACLIP bias: a Gaussian of the patch distance (std sigma patches)
    between patch tokens; 0 for pairs with the class token."""
    ys, xs = torch.meshgrid(torch.arange(rows, dtype=torch.float32), torch.arange(cols, dtype=torch.float32), indexing="ij")
    p = torch.stack([ys.reshape(-1), xs.reshape(-1)], dim=1)
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    n = rows * cols
    bias = torch.zeros(n + 1, n + 1)
    bias[1:, 1:] = torch.exp(-d2 / (2.0 * sigma * sigma))
    return bias


class VisionTransformer(nn.Module):
    def __init__(self, width: int, layers: int, heads: int, patch: int, resolution: int, output_dim: int,
                 quick_gelu: bool = True):
        super().__init__()
        scale = width ** -0.5
        self.patch = patch
        self.conv1 = nn.Conv2d(3, width, kernel_size=patch, stride=patch, bias=False)
        self.class_embedding = nn.Parameter(scale * torch.randn(width))
        self.positional_embedding = nn.Parameter(scale * torch.randn((resolution // patch) ** 2 + 1, width))
        self.ln_pre = LayerNorm(width)
        self.transformer = Transformer(width, layers, heads, quick_gelu)
        self.ln_post = LayerNorm(width)
        self.proj = nn.Parameter(scale * torch.randn(width, output_dim))


class DenseImageEncoder(nn.Module):
    """The image tower with a dense last block; forward() is the C++ contract."""

    def __init__(self, visual: VisionTransformer, mode: str = "maskclip", keep_residual: bool = False,
                 naclip_sigma: float = 5.0):
        super().__init__()
        if mode not in ("maskclip", "naclip"):
            raise ValueError(f"dense mode must be maskclip or naclip, not {mode}")
        self.visual = visual
        self.mode = 0 if mode == "maskclip" else 1
        self.keep_residual = keep_residual
        self.naclip_sigma = naclip_sigma

    def positions(self, rows: int, cols: int) -> torch.Tensor:
        pos = self.visual.positional_embedding
        g = int(math.sqrt(pos.shape[0] - 1) + 0.5)
        grid = pos[1:].reshape(1, g, g, -1).permute(0, 3, 1, 2)
        if rows != g or cols != g:
            grid = F.interpolate(grid.float(), size=(rows, cols), mode="bicubic", align_corners=False).to(pos.dtype)
        return torch.cat([pos[:1], grid.permute(0, 2, 3, 1).reshape(rows * cols, -1)], dim=0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.visual.conv1(x.to(self.visual.conv1.weight.dtype))  # (1, width, rows, cols)
        rows, cols = x.shape[2], x.shape[3]
        x = x.flatten(2).transpose(1, 2)
        cls = self.visual.class_embedding.to(x.dtype).expand(x.shape[0], 1, -1)
        x = torch.cat([cls, x], dim=1) + self.positions(rows, cols).to(x.dtype)
        x = self.visual.ln_pre(x)
        bias = torch.zeros(1)
        if self.mode == 1:
            bias = _gaussian_bias(rows, cols, self.naclip_sigma).to(device=x.device, dtype=x.dtype)
        last = len(self.visual.transformer.resblocks) - 1
        for i, block in enumerate(self.visual.transformer.resblocks):
            if i < last:
                x = block(x, None)
            else:
                x = block.dense(x, self.mode, self.keep_residual, bias)
        x = self.visual.ln_post(x[:, 1:]) @ self.visual.proj  # (1, rows*cols, D), class token dropped
        x = F.normalize(x.float(), dim=-1)
        return x.transpose(1, 2).reshape(x.shape[0], -1, rows, cols)


class TextEncoder(nn.Module):
    """CLIP's text tower; forward() is the C++ contract."""

    def __init__(self, width: int, layers: int, heads: int, output_dim: int, quick_gelu: bool = True):
        super().__init__()
        self.token_embedding = nn.Embedding(VOCAB_SIZE, width)
        self.positional_embedding = nn.Parameter(torch.randn(CONTEXT_LENGTH, width) * 0.01)
        self.transformer = Transformer(width, layers, heads, quick_gelu)
        self.ln_final = LayerNorm(width)
        self.text_projection = nn.Parameter(torch.randn(width, output_dim) * width ** -0.5)
        self.register_buffer("causal", torch.full((CONTEXT_LENGTH, CONTEXT_LENGTH), float("-inf")).triu(1), persistent=False)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        x = self.token_embedding(tokens) + self.positional_embedding
        for block in self.transformer.resblocks:
            x = block(x, self.causal)
        x = self.ln_final(x)
        # The end token has the largest id: its row summarises the text.
        x = x[torch.arange(x.shape[0]), tokens.argmax(dim=-1)] @ self.text_projection
        return x.float()


def build_random(arch: str, quick_gelu: bool = True, vision_layers: Optional[int] = None,
                 text_layers: Optional[int] = None) -> Tuple[VisionTransformer, TextEncoder]:
    """Randomly initialised towers of a named architecture (seed with torch.manual_seed)."""
    if arch not in ARCHITECTURES:
        raise ValueError(f"unknown CLIP architecture {arch}; known: {', '.join(ARCHITECTURES)}")
    a = ARCHITECTURES[arch]
    visual = VisionTransformer(a["vw"], vision_layers or a["vl"], a["vh"], a["patch"], a["res"], a["dim"], quick_gelu)
    text = TextEncoder(a["tw"], text_layers or a["tl"], a["th"], a["dim"], quick_gelu)
    return visual, text


def read_state_dict(path: str) -> Dict[str, torch.Tensor]:
    """A CLIP checkpoint: OpenAI's TorchScript archives, or a (possibly wrapped) state dict
    such as open_clip's."""
    try:
        sd = torch.jit.load(path, map_location="cpu").state_dict()
    except RuntimeError:
        sd = torch.load(path, map_location="cpu")
        if isinstance(sd, dict) and "state_dict" in sd:
            sd = sd["state_dict"]
    if not isinstance(sd, dict) or "visual.conv1.weight" not in {k[7:] if k.startswith("module.") else k for k in sd}:
        raise ValueError(f"{path}: not a CLIP ViT checkpoint (no visual.conv1.weight)")
    return {(k[7:] if k.startswith("module.") else k): v for k, v in sd.items()}


def build_from_state_dict(sd: Dict[str, torch.Tensor], quick_gelu: bool = True) -> Tuple[VisionTransformer, TextEncoder]:
    """Both towers with the checkpoint's shapes, weights loaded strictly."""
    def count(prefix: str) -> int:
        return len({k.split(".")[prefix.count(".")] for k in sd if k.startswith(prefix)})

    vw = sd["visual.conv1.weight"].shape[0]
    patch = sd["visual.conv1.weight"].shape[-1]
    grid = int(math.sqrt(sd["visual.positional_embedding"].shape[0] - 1) + 0.5)
    dim = sd["visual.proj"].shape[1]
    tw = sd["ln_final.weight"].shape[0]
    visual = VisionTransformer(vw, count("visual.transformer.resblocks."), vw // 64, patch, grid * patch, dim, quick_gelu)
    text = TextEncoder(tw, count("transformer.resblocks."), tw // 64, sd["text_projection"].shape[1], quick_gelu)
    load_strict(visual, {k[len("visual."):]: v for k, v in sd.items() if k.startswith("visual.")}, "visual")
    text_keys = {k: v for k, v in sd.items() if not k.startswith("visual.") and k not in
                 ("logit_scale", "input_resolution", "context_length", "vocab_size")}
    load_strict(text, text_keys, "text")
    return visual, text


def load_strict(module: nn.Module, sd: Dict[str, torch.Tensor], what: str) -> None:
    missing, unexpected = module.load_state_dict({k: v.float() for k, v in sd.items()}, strict=False)
    if missing or unexpected:
        raise ValueError(f"the {what} tower does not match the checkpoint: missing {missing[:5]}, unexpected {unexpected[:5]}")
