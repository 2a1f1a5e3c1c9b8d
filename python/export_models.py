#!/usr/bin/env python3
"""Builds the three TorchScript files of FindAnything's real model backends.

    clip_image.pt   dense CLIP image encoder  (1,3,H,W) -> (1,D,H/p,W/p)
    clip_text.pt    CLIP text encoder         (N,77) int64 -> (N,D)
    efficientsam.pt EfficientSAM, scripted    get_image_embeddings / predict_masks / forward

from official checkpoints (OpenAI CLIP or open_clip ViT weights; EfficientSAM ViT-Ti / ViT-S
weights), or with random weights of the full architectures (--random) to try the code path
and measure its cost without weights. The contracts are in ../shared/docs/models.md and in
src/fa/features/clip_encoder.hpp and src/fa/segments/efficientsam_segmenter.hpp; `fa map
--encoder clip --segmenter efficientsam --models DIR` loads the result (it checks the
contracts at load).

Run it with a Python 3 that has PyTorch 1.13 or newer (on Debian 12: /usr/bin/python3 with
the python3-torch package). Examples:

    /usr/bin/python3 python/export_models.py --out models \\
        --clip ViT-L-14-336px.pt --efficientsam efficient_sam_vits.pt --vocab bpe_simple_vocab_16e6.txt.gz
    /usr/bin/python3 python/export_models.py --out models-random --random --vocab ../shared/data/clip/bpe_simple_vocab_16e6.txt.gz
"""
import argparse
import json
import os
import shutil
import sys
import tempfile
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import clip_model  # noqa: E402
import efficientsam_model  # noqa: E402


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True, help="folder to write the model files into (created)")
    p.add_argument("--clip", help="CLIP checkpoint: OpenAI's .pt (a TorchScript archive) or a state dict (open_clip)")
    p.add_argument("--efficientsam", help="EfficientSAM checkpoint (efficient_sam_vitt.pt or efficient_sam_vits.pt)")
    p.add_argument("--efficientsam-variant", choices=["vitt", "vits"],
                   help="architecture of the EfficientSAM checkpoint (default: from its file name, else vitt)")
    p.add_argument("--random", action="store_true", help="random weights for whatever has no checkpoint")
    p.add_argument("--clip-arch", default="ViT-L/14@336px", choices=list(clip_model.ARCHITECTURES),
                   help="CLIP architecture for --random (default ViT-L/14@336px, the paper's)")
    p.add_argument("--layers", type=int, help="--random only: blocks per transformer (fewer, for quick checks)")
    p.add_argument("--dense", default="maskclip", choices=["maskclip", "naclip"], help="dense variant of the last image block")
    p.add_argument("--maskclip-residual", action="store_true", help="maskclip: keep the last block's residual and MLP")
    p.add_argument("--naclip-sigma", type=float, default=5.0, help="naclip: std of the Gaussian spatial bias, in patches")
    p.add_argument("--gelu", default="quick", choices=["quick", "exact"],
                   help="activation: quick (OpenAI's checkpoints) or exact (most open_clip-trained ones)")
    p.add_argument("--vocab", help="CLIP's BPE merges (bpe_simple_vocab_16e6.txt.gz), copied next to the models")
    p.add_argument("--seed", type=int, default=0, help="seed of the random weights")
    p.add_argument("--only", choices=["clip", "efficientsam"], help="export only one of the two")
    args = p.parse_args(argv)
    if not args.random:
        if args.only != "efficientsam" and not args.clip:
            p.error("give --clip CHECKPOINT (or --random)")
        if args.only != "clip" and not args.efficientsam:
            p.error("give --efficientsam CHECKPOINT (or --random)")
    return args


def save_atomic(module, path):
    """torch.jit.save to a temporary file in the same folder, then rename: a crash never leaves
    a truncated model where the C++ side would load it."""
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path), suffix=".tmp")
    os.close(fd)
    try:
        torch.jit.save(module, tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def parameter_count(module):
    return sum(p.numel() for p in module.parameters())


def export_clip(args, info):
    quick = args.gelu == "quick"
    if args.clip:
        print(f"CLIP: reading {args.clip}")
        visual, text = clip_model.build_from_state_dict(clip_model.read_state_dict(args.clip), quick)
        source = os.path.abspath(args.clip)
    else:
        print(f"CLIP: random {args.clip_arch} (seed {args.seed})")
        visual, text = clip_model.build_random(args.clip_arch, quick, args.layers, args.layers)
        source = f"random {args.clip_arch}, seed {args.seed}" + (f", {args.layers} layers" if args.layers else "")
    image = clip_model.DenseImageEncoder(visual, args.dense, args.maskclip_residual, args.naclip_sigma).eval()
    text = text.eval()
    with torch.no_grad():
        image_s, text_s = torch.jit.script(image), torch.jit.script(text)
        # The contract, checked here too: 640x480 -> 448x336 input -> a 32x24 grid.
        patch = visual.patch
        h, w = 24 * patch, 32 * patch
        f = image_s(torch.zeros(1, 3, h, w))
        if tuple(f.shape[2:]) != (h // patch, w // patch):
            raise RuntimeError(f"dense image encoder gives {tuple(f.shape)} for (1,3,{h},{w})")
        t = text_s(torch.zeros(1, clip_model.CONTEXT_LENGTH, dtype=torch.long))
        if t.shape[1] != f.shape[1]:
            raise RuntimeError(f"text dimension {t.shape[1]} differs from the image feature dimension {f.shape[1]}")
    save_atomic(image_s, os.path.join(args.out, "clip_image.pt"))
    save_atomic(text_s, os.path.join(args.out, "clip_text.pt"))
    info["clip"] = {"source": source, "dense": args.dense, "maskclip_residual": args.maskclip_residual,
                    "naclip_sigma": args.naclip_sigma, "gelu": args.gelu, "patch_px": patch, "feature_dim": int(f.shape[1]),
                    "image_parameters": parameter_count(image), "text_parameters": parameter_count(text)}
    print(f"  clip_image.pt ({args.dense}, {parameter_count(image) / 1e6:.1f} M parameters, D = {f.shape[1]}), "
          f"clip_text.pt ({parameter_count(text) / 1e6:.1f} M)")
    if patch != 14:
        print(f"  note: patch size {patch}: run fa with --set clip.patch_px={patch}")


def export_efficientsam(args, info):
    variant = args.efficientsam_variant
    if variant is None:
        variant = "vits" if args.efficientsam and "vits" in os.path.basename(args.efficientsam) else "vitt"
    model = efficientsam_model.build_efficientsam(variant, depth=args.layers if not args.efficientsam else None)
    if args.efficientsam:
        print(f"EfficientSAM: reading {args.efficientsam} ({variant})")
        efficientsam_model.load_efficientsam_checkpoint(model, args.efficientsam)
        source = os.path.abspath(args.efficientsam)
    else:
        print(f"EfficientSAM: random {variant} (seed {args.seed})")
        source = f"random {variant}, seed {args.seed}" + (f", {args.layers} layers" if args.layers else "")
    model = model.eval()
    with torch.no_grad():
        scripted = torch.jit.script(model)
        points = torch.tensor([[[[80.0, 60.0]]]])
        masks, iou = scripted(torch.zeros(1, 3, 120, 160), points, torch.ones(1, 1, 1, dtype=torch.long))
        if tuple(masks.shape) != (1, 1, 3, 256, 256) or tuple(iou.shape) != (1, 1, 3):
            raise RuntimeError(f"EfficientSAM gives masks {tuple(masks.shape)} and IoUs {tuple(iou.shape)}")
    save_atomic(scripted, os.path.join(args.out, "efficientsam.pt"))
    info["efficientsam"] = {"source": source, "variant": variant, "parameters": parameter_count(model)}
    print(f"  efficientsam.pt ({variant}, {parameter_count(model) / 1e6:.1f} M parameters)")


def main(argv=None):
    args = parse_args(argv if argv is not None else sys.argv[1:])
    torch.manual_seed(args.seed)
    os.makedirs(args.out, exist_ok=True)
    info = {"torch": torch.__version__, "exported": time.strftime("%Y-%m-%dT%H:%M:%S")}
    if args.only != "efficientsam":
        export_clip(args, info)
    if args.only != "clip":
        export_efficientsam(args, info)
    if args.vocab:
        dst = os.path.join(args.out, os.path.basename(args.vocab))
        shutil.copyfile(args.vocab, dst + ".tmp")
        os.replace(dst + ".tmp", dst)
        info["vocab"] = os.path.basename(args.vocab)
    tmp = os.path.join(args.out, "export.json.tmp")
    with open(tmp, "w") as f:
        json.dump(info, f, indent=2)
    os.replace(tmp, os.path.join(args.out, "export.json"))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
