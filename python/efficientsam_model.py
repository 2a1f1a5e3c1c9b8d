"""EfficientSAM (ViT-Ti / ViT-S), re-implemented for FindAnything.

This is our own implementation of the EfficientSAM network (Xiong et al., 2023), written
from the published design. Module and parameter names are chosen so that ``state_dict()``
has exactly the keys and shapes of the official checkpoints ``efficient_sam_vitt.pt`` and
``efficient_sam_vits.pt`` (a dict whose ``"model"`` entry is the state dict); use
``load_efficientsam_checkpoint`` to load them strictly.

The model can be compiled with ``torch.jit.script`` (torch 1.13 and newer, torch only) and
then offers the contract that the C++ ``efficientsam`` segmenter relies on:

* ``get_image_embeddings(images)``: images (B,3,H,W) float RGB in [0,1], any H and W.
  They are resized bilinearly to 1024x1024 and normalised with the ImageNet mean and std
  inside the model. Returns (B,256,64,64).
* ``predict_masks(emb, points, labels, multimask, input_h, input_w, output_h, output_w)``:
  points (B,Q,P,2) float pixel (x, y) in an input_h x input_w image, labels (B,Q,P) int64
  (1 foreground, 0 background, 2 / 3 box top-left / bottom-right, -1 padding). Returns
  (mask logits (B,Q,K,output_h,output_w), predicted IoU (B,Q,K)) with K = 3 when multimask
  is true and K = 1 otherwise; the three candidates are not sorted. Prompts are padded with
  -1 (or cut) to 6 points per query, as the official model does. A non-positive output_h or
  output_w returns the decoder's 256x256 masks unchanged.
* ``forward(images, points, labels)``: embeddings, then
  ``predict_masks(emb, points, labels, True, H, W, 256, 256)``.

Build with ``build_efficientsam("vitt" | "vits", depth=None)``; weights are random (seed
with ``torch.manual_seed`` beforehand) until a checkpoint is loaded.
"""

import math
from typing import List, Optional, Tuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["EfficientSAM", "build_efficientsam", "load_efficientsam_checkpoint", "VARIANTS"]

# Encoder width and head count of the two released sizes.
VARIANTS = {
    "vitt": (192, 3),
    "vits": (384, 6),
}

IMAGE_SIDE = 1024      # the encoder's fixed input side
PATCH = 16             # ViT patch side, so the embedding grid is 64x64
PRETRAIN_SIDE = 224    # the position table was learnt on 224x224 images (14x14 + class token)
EMBED_DIM = 256        # neck output and decoder width
MAX_POINTS = 6         # points per query the decoder is fed (padded or cut)
NUM_MULTIMASK = 3


# --------------------------------------------------------------------------------------
# Image encoder


class ChannelNorm(nn.Module):
    """LayerNorm over the channel axis of an NCHW tensor."""

    def __init__(self, channels: int, eps: float = 1e-6) -> None:
        super().__init__()
        self.eps = eps
        self.weight = nn.Parameter(torch.ones(channels))
        self.bias = nn.Parameter(torch.zeros(channels))

    def forward(self, x: Tensor) -> Tensor:
        mean = x.mean(dim=1, keepdim=True)
        centred = x - mean
        var = (centred * centred).mean(dim=1, keepdim=True)
        y = centred / torch.sqrt(var + self.eps)
        return y * self.weight.view(1, -1, 1, 1) + self.bias.view(1, -1, 1, 1)


class PatchProjection(nn.Module):
    """Non-overlapping patch convolution; NCHW in, NCHW (one cell per patch) out."""

    def __init__(self, patch: int, in_channels: int, dim: int) -> None:
        super().__init__()
        self.proj = nn.Conv2d(in_channels, dim, kernel_size=patch, stride=patch, bias=True)

    def forward(self, x: Tensor) -> Tensor:
        return self.proj(x)


class GlobalSelfAttention(nn.Module):
    """Multi-head self-attention with one fused q/k/v projection."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.head_dim = dim // heads
        self.scale = float(self.head_dim) ** -0.5
        self.qkv = nn.Linear(dim, 3 * dim, bias=True)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: Tensor) -> Tensor:
        b, n, c = x.shape
        # (B, N, 3C) -> (3, B, heads, N, head_dim)
        fused = self.qkv(x).view(b, n, 3, self.heads, self.head_dim).permute(2, 0, 3, 1, 4)
        q, k, v = fused[0], fused[1], fused[2]
        weights = torch.softmax(torch.matmul(q, k.transpose(-1, -2)) * self.scale, dim=-1)
        mixed = torch.matmul(weights, v).transpose(1, 2).reshape(b, n, c)
        return self.proj(mixed)


class FeedForward(nn.Module):
    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: Tensor) -> Tensor:
        return self.fc2(self.act(self.fc1(x)))


class ViTBlock(nn.Module):
    """Pre-norm transformer block (attention then MLP, both residual)."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = GlobalSelfAttention(dim, heads)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = FeedForward(dim, int(dim * mlp_ratio))

    def forward(self, x: Tensor) -> Tensor:
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class ViTImageEncoder(nn.Module):
    """Plain ViT over 1024x1024 inputs plus a convolutional neck to 256 channels."""

    def __init__(self, dim: int, heads: int, depth: int, mlp_ratio: float = 4.0,
                 neck_dim: int = EMBED_DIM) -> None:
        super().__init__()
        self.img_size = IMAGE_SIDE
        self.grid = IMAGE_SIDE // PATCH
        pretrain_grid = PRETRAIN_SIDE // PATCH
        self.patch_embed = PatchProjection(PATCH, 3, dim)
        # Entry 0 is the class-token slot of the pre-training table; it is never used here.
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + pretrain_grid * pretrain_grid, dim))
        nn.init.normal_(self.pos_embed, std=0.02)
        self.blocks = nn.ModuleList([ViTBlock(dim, heads, mlp_ratio) for _ in range(depth)])
        self.neck = nn.Sequential(
            nn.Conv2d(dim, neck_dim, kernel_size=1, bias=False),
            ChannelNorm(neck_dim),
            nn.Conv2d(neck_dim, neck_dim, kernel_size=3, padding=1, bias=False),
            ChannelNorm(neck_dim),
        )

    def position_table(self, h: int, w: int) -> Tensor:
        """The learnt positions without the class slot, resized to h x w; (1, h, w, C)."""
        table = self.pos_embed[:, 1:, :]
        side = int(math.sqrt(float(table.shape[1])))
        c = table.shape[2]
        square = table.reshape(1, side, side, c)
        if side == h and side == w:
            return square
        resized = F.interpolate(square.permute(0, 3, 1, 2), size=(h, w), mode="bicubic",
                                align_corners=False)
        return resized.permute(0, 2, 3, 1)

    def forward(self, x: Tensor) -> Tensor:
        if x.shape[2] != self.img_size or x.shape[3] != self.img_size:
            raise ValueError("the image encoder takes 1024x1024 inputs")
        cells = self.patch_embed(x).permute(0, 2, 3, 1)  # B, h, w, C
        b, h, w, c = cells.shape
        cells = cells + self.position_table(h, w)
        tokens = cells.reshape(b, h * w, c)
        for block in self.blocks:
            tokens = block(tokens)
        fmap = tokens.reshape(b, h, w, c).permute(0, 3, 1, 2)
        return self.neck(fmap)


# --------------------------------------------------------------------------------------
# Prompt encoder


class RandomFourierPE(nn.Module):
    """Positional encoding by a fixed random Gaussian projection of [0,1]^2 coordinates."""

    def __init__(self, half_dim: int) -> None:
        super().__init__()
        self.register_buffer("positional_encoding_gaussian_matrix", torch.randn(2, half_dim))

    def encode_unit(self, xy: Tensor) -> Tensor:
        """xy (..., 2) in [0,1] -> (..., 2 * half_dim) as [sin | cos]."""
        phase = torch.matmul(2.0 * xy - 1.0, self.positional_encoding_gaussian_matrix)
        phase = phase * (2.0 * math.pi)
        return torch.cat([torch.sin(phase), torch.cos(phase)], dim=-1)

    def dense(self, h: int, w: int) -> Tensor:
        """Encoding of the h x w cell centres; (C, h, w)."""
        dev = self.positional_encoding_gaussian_matrix.device
        ys = (torch.arange(h, device=dev, dtype=torch.float32) + 0.5) / h
        xs = (torch.arange(w, device=dev, dtype=torch.float32) + 0.5) / w
        xy = torch.stack([xs.view(1, w).expand(h, w), ys.view(h, 1).expand(h, w)], dim=-1)
        return self.encode_unit(xy).permute(2, 0, 1)

    def sparse(self, points: Tensor, frame_h: int, frame_w: int) -> Tensor:
        """Pixel points (..., 2) of a frame_h x frame_w frame -> (..., C)."""
        xy = torch.stack([points[..., 0] / frame_w, points[..., 1] / frame_h], dim=-1)
        return self.encode_unit(xy.to(torch.float32))


class PointPromptEncoder(nn.Module):
    """Sparse prompt tokens: the point's Fourier encoding plus one learnt vector per label.

    Label 0 (background) adds nothing; -1 (padding) adds ``invalid_points``.
    """

    def __init__(self, dim: int, embed_grid: int, frame_side: int) -> None:
        super().__init__()
        self.embed_grid = embed_grid
        self.frame_side = frame_side
        self.pe_layer = RandomFourierPE(dim // 2)
        self.invalid_points = nn.Embedding(1, dim)
        self.point_embeddings = nn.Embedding(1, dim)
        self.bbox_top_left_embeddings = nn.Embedding(1, dim)
        self.bbox_bottom_right_embeddings = nn.Embedding(1, dim)

    def get_dense_pe(self) -> Tensor:
        return self.pe_layer.dense(self.embed_grid, self.embed_grid).unsqueeze(0)

    def forward(self, points: Tensor, labels: Tensor) -> Tensor:
        """points (N, P, 2) in the 1024 frame, labels (N, P) -> tokens (N, P, C)."""
        tokens = self.pe_layer.sparse(points + 0.5, self.frame_side, self.frame_side)
        lab = labels.unsqueeze(-1)
        dt = tokens.dtype
        tokens = tokens + (lab == -1).to(dt) * self.invalid_points.weight.view(1, 1, -1)
        tokens = tokens + (lab == 1).to(dt) * self.point_embeddings.weight.view(1, 1, -1)
        tokens = tokens + (lab == 2).to(dt) * self.bbox_top_left_embeddings.weight.view(1, 1, -1)
        tokens = tokens + (lab == 3).to(dt) * self.bbox_bottom_right_embeddings.weight.view(1, 1, -1)
        return tokens


# --------------------------------------------------------------------------------------
# Mask decoder


class StackedMLP(nn.Module):
    """``hidden_layers`` Linear+GELU stages of width ``hidden``, then a Linear head ``fc``."""

    def __init__(self, in_dim: int, hidden: int, out_dim: int, hidden_layers: int) -> None:
        super().__init__()
        widths = [in_dim] + [hidden] * hidden_layers
        self.layers = nn.ModuleList(
            [nn.Sequential(nn.Linear(widths[i], widths[i + 1]), nn.GELU()) for i in range(hidden_layers)]
        )
        self.fc = nn.Linear(hidden, out_dim)

    def forward(self, x: Tensor) -> Tensor:
        for stage in self.layers:
            x = stage(x)
        return self.fc(x)


class ProjectedAttention(nn.Module):
    """Multi-head attention whose q/k/v live in dim // downsample channels."""

    def __init__(self, dim: int, heads: int, downsample: int = 1) -> None:
        super().__init__()
        inner = dim // downsample
        if inner % heads != 0:
            raise ValueError("heads must divide the inner attention width")
        self.heads = heads
        self.scale = 1.0 / math.sqrt(inner / heads)
        self.q_proj = nn.Linear(dim, inner)
        self.k_proj = nn.Linear(dim, inner)
        self.v_proj = nn.Linear(dim, inner)
        self.out_proj = nn.Linear(inner, dim)
        # Xavier-style start for the input projections (fan-out taken as that of a fused qkv).
        limit = math.sqrt(6.0 / (dim + 3 * inner))
        for lin in (self.q_proj, self.k_proj, self.v_proj):
            nn.init.uniform_(lin.weight, -limit, limit)
            nn.init.zeros_(lin.bias)
        nn.init.zeros_(self.out_proj.bias)

    def split(self, x: Tensor) -> Tensor:
        b, n, c = x.shape
        return x.view(b, n, self.heads, c // self.heads).transpose(1, 2)

    def forward(self, q: Tensor, k: Tensor, v: Tensor) -> Tensor:
        # q, k, v may broadcast in their batch dimension against one another.
        qh = self.split(self.q_proj(q))
        kh = self.split(self.k_proj(k))
        vh = self.split(self.v_proj(v))
        weights = torch.softmax(torch.matmul(qh, kh.transpose(-1, -2)) * self.scale, dim=-1)
        out = torch.matmul(weights, vh)  # B, heads, Nq, c_head
        b, nh, nq, ch = out.shape
        return self.out_proj(out.transpose(1, 2).reshape(b, nq, nh * ch))


class TwoWayBlock(nn.Module):
    """Token self-attention, token->image attention, token MLP, image->token attention."""

    def __init__(self, dim: int, heads: int, mlp_dim: int, downsample: int, first: bool) -> None:
        super().__init__()
        self.first = first
        self.self_attn = ProjectedAttention(dim, heads)
        self.norm1 = nn.LayerNorm(dim)
        self.cross_attn_token_to_image = ProjectedAttention(dim, heads, downsample)
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = StackedMLP(dim, mlp_dim, dim, 1)
        self.norm3 = nn.LayerNorm(dim)
        self.norm4 = nn.LayerNorm(dim)
        self.cross_attn_image_to_token = ProjectedAttention(dim, heads, downsample)

    def forward(self, tokens: Tensor, image: Tensor, token_pe: Tensor, image_pe: Tensor
                ) -> Tuple[Tensor, Tensor]:
        # In the first block the tokens themselves (already carrying their encoding) are the
        # residual stream; later blocks add the encoding for the query side only.
        if self.first:
            tokens = self.norm1(tokens + self.self_attn(tokens, tokens, tokens))
        else:
            with_pe = tokens + token_pe
            tokens = self.norm1(with_pe + self.self_attn(with_pe, with_pe, with_pe))
        image_keys = image + image_pe
        tokens = self.norm2(tokens + self.cross_attn_token_to_image(tokens + token_pe, image_keys, image))
        tokens = self.norm3(tokens + self.mlp(tokens))
        image = self.norm4(image + self.cross_attn_image_to_token(image_keys, tokens + token_pe, tokens))
        return tokens, image


class TwoWayDecoderTransformer(nn.Module):
    def __init__(self, dim: int, heads: int, mlp_dim: int, depth: int = 2, downsample: int = 2) -> None:
        super().__init__()
        self.layers = nn.ModuleList(
            [TwoWayBlock(dim, heads, mlp_dim, downsample, i == 0) for i in range(depth)]
        )
        self.final_attn_token_to_image = ProjectedAttention(dim, heads, downsample)
        self.norm_final_attn = nn.LayerNorm(dim)

    def forward(self, image: Tensor, image_pe: Tensor, prompt_tokens: Tensor) -> Tuple[Tensor, Tensor]:
        """image (N,C,h,w), image_pe (1 or N,C,h,w), prompt_tokens (N,T,C)
        -> (tokens (N,T,C), image tokens (N,h*w,C))."""
        flat_image = image.flatten(2).transpose(1, 2)
        flat_pe = image_pe.flatten(2).transpose(1, 2)
        tokens = prompt_tokens
        for layer in self.layers:
            tokens, flat_image = layer(tokens, flat_image, prompt_tokens, flat_pe)
        attended = self.final_attn_token_to_image(tokens + prompt_tokens, flat_image + flat_pe, flat_image)
        tokens = self.norm_final_attn(tokens + attended)
        return tokens, flat_image


class MaskDecoder(nn.Module):
    """Two-way transformer over [IoU token, 4 mask tokens, prompt tokens] and the image,
    4x transposed-conv upscaling, and per-token hypernetworks that dot into the upscaled map."""

    def __init__(self, dim: int = EMBED_DIM, heads: int = 8, mlp_dim: int = 2048,
                 num_multimask: int = NUM_MULTIMASK, upscale_dims: Optional[List[int]] = None,
                 iou_hidden: int = 256) -> None:
        super().__init__()
        if upscale_dims is None:
            upscale_dims = [64, 32]
        self.num_multimask_outputs = num_multimask
        self.num_mask_tokens = num_multimask + 1 if num_multimask > 1 else 1
        self.transformer = TwoWayDecoderTransformer(dim, heads, mlp_dim)
        self.iou_token = nn.Embedding(1, dim)
        self.mask_tokens = nn.Embedding(self.num_mask_tokens, dim)
        stages: List[nn.Module] = []
        width = dim
        for i, out_w in enumerate(upscale_dims):
            last = i == len(upscale_dims) - 1
            stages.append(nn.Sequential(
                nn.ConvTranspose2d(width, out_w, kernel_size=2, stride=2),
                nn.Identity() if last else nn.GroupNorm(1, out_w),
                nn.GELU(),
            ))
            width = out_w
        self.final_output_upscaling_layers = nn.ModuleList(stages)
        self.output_hypernetworks_mlps = nn.ModuleList(
            [StackedMLP(dim, dim, width, 2) for _ in range(self.num_mask_tokens)]
        )
        self.iou_prediction_head = StackedMLP(dim, iou_hidden, self.num_mask_tokens, 2)

    def forward(self, image_embeddings: Tensor, image_pe: Tensor, prompt_tokens: Tensor,
                multimask: bool) -> Tuple[Tensor, Tensor]:
        """image_embeddings (B,C,h,w), image_pe (1,C,h,w), prompt_tokens (B,Q,P,C)
        -> masks (B*Q, K, 4h, 4w), iou (B*Q, K)."""
        b, q, p, c = prompt_tokens.shape
        _, ec, eh, ew = image_embeddings.shape
        n = b * q
        # Every query attends to (and rewrites) its own copy of its image's embedding.
        image = image_embeddings.unsqueeze(1).expand(b, q, ec, eh, ew).reshape(n, ec, eh, ew)
        output_tokens = torch.cat([self.iou_token.weight, self.mask_tokens.weight], dim=0)
        tokens = torch.cat([output_tokens.unsqueeze(0).expand(n, -1, -1),
                            prompt_tokens.reshape(n, p, c)], dim=1)
        tokens, image_tokens = self.transformer(image, image_pe, tokens)
        iou_all = self.iou_prediction_head(tokens[:, 0, :])

        use_multi = multimask and self.num_multimask_outputs > 1
        first = 1 if use_multi else 0
        stop = self.num_mask_tokens if use_multi else 1

        fmap = image_tokens.transpose(1, 2).reshape(n, ec, eh, ew)
        for stage in self.final_output_upscaling_layers:
            fmap = stage(fmap)
        _, uc, uh, uw = fmap.shape
        # Only the hypernetworks of the returned candidates are evaluated.
        weights: List[Tensor] = []
        for i, hyper in enumerate(self.output_hypernetworks_mlps):
            if i >= first and i < stop:
                weights.append(hyper(tokens[:, 1 + i, :]))
        hyper_w = torch.stack(weights, dim=1)  # n, K, uc
        masks = torch.matmul(hyper_w, fmap.reshape(n, uc, uh * uw)).view(n, stop - first, uh, uw)
        return masks, iou_all[:, first:stop]


# --------------------------------------------------------------------------------------
# Whole model


class EfficientSAM(nn.Module):
    def __init__(self, encoder_dim: int, encoder_heads: int, encoder_depth: int = 12,
                 mask_resize_mode: str = "bicubic") -> None:
        super().__init__()
        self.img_size = IMAGE_SIDE
        self.max_points = MAX_POINTS
        self.mask_resize_mode = mask_resize_mode
        self.image_encoder = ViTImageEncoder(encoder_dim, encoder_heads, encoder_depth)
        self.prompt_encoder = PointPromptEncoder(EMBED_DIM, IMAGE_SIDE // PATCH, IMAGE_SIDE)
        self.mask_decoder = MaskDecoder()
        self.register_buffer("pixel_mean", torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1),
                             persistent=False)
        self.register_buffer("pixel_std", torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1),
                             persistent=False)

    @torch.jit.export
    def get_image_embeddings(self, images: Tensor) -> Tensor:
        x = images
        if x.shape[2] != self.img_size or x.shape[3] != self.img_size:
            x = F.interpolate(x, size=(self.img_size, self.img_size), mode="bilinear",
                              align_corners=False)
        x = (x - self.pixel_mean) / self.pixel_std
        return self.image_encoder(x)

    def to_model_frame(self, points: Tensor, input_h: int, input_w: int) -> Tensor:
        """Pixel points of the input image -> the 1024 frame; negative coordinates become -1."""
        x = points[..., 0]
        y = points[..., 1]
        minus_one = torch.full_like(x, -1.0)
        x = torch.where(x >= 0, x * self.img_size / input_w, minus_one)
        y = torch.where(y >= 0, y * self.img_size / input_h, minus_one)
        return torch.stack([x, y], dim=-1)

    @torch.jit.export
    def predict_masks(self, emb: Tensor, points: Tensor, labels: Tensor, multimask: bool,
                      input_h: int, input_w: int, output_h: int, output_w: int
                      ) -> Tuple[Tensor, Tensor]:
        b, q, p, _ = points.shape
        pts = self.to_model_frame(points, input_h, input_w)
        lab = labels
        if p > self.max_points:
            pts = pts[:, :, : self.max_points, :]
            lab = lab[:, :, : self.max_points]
        elif p < self.max_points:
            missing = self.max_points - p
            pts = torch.cat([pts, torch.full([b, q, missing, 2], -1.0, dtype=pts.dtype, device=pts.device)],
                            dim=2)
            lab = torch.cat([lab, torch.full([b, q, missing], -1, dtype=lab.dtype, device=lab.device)],
                            dim=2)
        tokens = self.prompt_encoder(pts.reshape(b * q, self.max_points, 2),
                                     lab.reshape(b * q, self.max_points))
        tokens = tokens.view(b, q, self.max_points, tokens.shape[-1])
        masks, iou = self.mask_decoder(emb, self.prompt_encoder.get_dense_pe(), tokens, multimask)
        k = masks.shape[1]
        mh = masks.shape[2]
        mw = masks.shape[3]
        if output_h > 0 and output_w > 0:
            if output_h != mh or output_w != mw:
                masks = F.interpolate(masks, size=(output_h, output_w), mode=self.mask_resize_mode,
                                      align_corners=False)
            out = masks.reshape(b, q, k, output_h, output_w)
        else:
            out = masks.reshape(b, q, k, mh, mw)
        return out, iou.reshape(b, q, k)

    def forward(self, images: Tensor, points: Tensor, labels: Tensor) -> Tuple[Tensor, Tensor]:
        h = images.shape[2]
        w = images.shape[3]
        emb = self.get_image_embeddings(images)
        return self.predict_masks(emb, points, labels, True, h, w, 256, 256)


def build_efficientsam(variant: str, depth: Optional[int] = None) -> EfficientSAM:
    """The ViT-Ti ("vitt") or ViT-S ("vits") model, randomly initialised, in eval mode.

    ``depth`` replaces the 12 encoder blocks (only for fast tests; checkpoints need 12).
    """
    key = variant.lower()
    if key not in VARIANTS:
        raise ValueError(f"unknown EfficientSAM variant {variant!r}; expected one of {sorted(VARIANTS)}")
    dim, heads = VARIANTS[key]
    blocks = 12 if depth is None else int(depth)
    if blocks < 1:
        raise ValueError(f"depth must be at least 1, got {depth}")
    return EfficientSAM(dim, heads, blocks).eval()


def load_efficientsam_checkpoint(model: nn.Module, path) -> nn.Module:
    """Loads an official checkpoint (or a bare state dict) into ``model``, strictly."""
    try:
        blob = torch.load(str(path), map_location="cpu")
    except Exception as e:  # noqa: BLE001 - re-raised with the file name
        raise RuntimeError(f"{path}: cannot read an EfficientSAM checkpoint: {e}") from e
    state = blob["model"] if isinstance(blob, dict) and "model" in blob else blob
    if not isinstance(state, dict):
        raise RuntimeError(f"{path}: expected a state dict (or a dict with key 'model'), got {type(state).__name__}")
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise RuntimeError(f"{path}: does not match this EfficientSAM model "
                           f"(variant or depth wrong?): {e}") from e
    return model
