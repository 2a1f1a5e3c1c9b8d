"""Checks of clip_model.py against obvious references (run: python3 -m unittest python/test_clip_model.py).

Not part of `make test` (CI needs no Python); `make check-export` runs these and the C++
load check of exported models.
"""
import math
import os
import sys
import tempfile
import unittest

import torch
import torch.nn.functional as F
from torch import nn

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import clip_model as cm  # noqa: E402


def small():
    torch.manual_seed(0)
    return cm.build_random("ViT-B/16", vision_layers=2, text_layers=2)


def mha_reference(block: cm.ResidualAttentionBlock, x: torch.Tensor, mask=None) -> torch.Tensor:
    """The block through torch's own nn.MultiheadAttention with the same weights."""
    width = x.shape[-1]
    mha = nn.MultiheadAttention(width, block.attn.heads, batch_first=True)
    mha.load_state_dict({"in_proj_weight": block.attn.in_proj_weight, "in_proj_bias": block.attn.in_proj_bias,
                         "out_proj.weight": block.attn.out_proj.weight, "out_proj.bias": block.attn.out_proj.bias})
    y = block.ln_1(x)
    x = x + mha(y, y, y, need_weights=False, attn_mask=mask)[0]
    return x + block.mlp(block.ln_2(x))


class ClipModelTest(unittest.TestCase):
    def test_attention_equals_torch_multihead_attention(self):
        visual, text = small()
        x = torch.randn(2, 10, 768)
        block = visual.transformer.resblocks[0]
        torch.testing.assert_close(block(x), mha_reference(block, x), atol=1e-4, rtol=1e-4)
        mask = torch.full((10, 10), float("-inf")).triu(1)
        tb = text.transformer.resblocks[0]
        y = torch.randn(2, 10, 512)
        torch.testing.assert_close(tb(y, mask), mha_reference(tb, y, mask), atol=1e-4, rtol=1e-4)

    def test_maskclip_last_block_is_the_value_path(self):
        visual, _ = small()
        enc = cm.DenseImageEncoder(visual, "maskclip").eval()
        img = torch.randn(1, 3, 224, 224)  # the native 14x14 grid: no interpolation
        with torch.no_grad():
            got = enc(img)
            x = visual.conv1(img).flatten(2).transpose(1, 2)
            x = torch.cat([visual.class_embedding.expand(1, 1, -1), x], 1) + visual.positional_embedding
            x = visual.ln_pre(x)
            x = mha_reference(visual.transformer.resblocks[0], x)
            last = visual.transformer.resblocks[1]
            w_v = last.attn.in_proj_weight[2 * 768:]
            b_v = last.attn.in_proj_bias[2 * 768:]
            y = last.attn.out_proj(F.linear(last.ln_1(x), w_v, b_v))
            y = F.normalize(visual.ln_post(y[:, 1:]) @ visual.proj, dim=-1)
            want = y.transpose(1, 2).reshape(1, -1, 14, 14)
        torch.testing.assert_close(got, want, atol=1e-4, rtol=1e-4)
        self.assertTrue(torch.allclose(got.norm(dim=1), torch.ones(1, 14, 14), atol=1e-5))

    def test_naclip_attends_to_spatial_neighbours(self):
        bias = cm._gaussian_bias(3, 4, 5.0)
        self.assertEqual(tuple(bias.shape), (13, 13))
        self.assertEqual(float(bias[0].abs().sum()), 0.0)   # the class token: no bias
        self.assertAlmostEqual(float(bias[1, 1]), 1.0)      # a patch with itself
        self.assertAlmostEqual(float(bias[1, 2]), math.exp(-1 / 50), places=6)  # its right neighbour
        visual, _ = small()
        enc = torch.jit.script(cm.DenseImageEncoder(visual, "naclip").eval())
        with torch.no_grad():
            out = enc(torch.randn(1, 3, 160, 224))
        self.assertEqual(tuple(out.shape), (1, 512, 10, 14))

    def test_positional_grid_interpolates_and_keeps_the_native_one(self):
        visual, _ = small()
        enc = cm.DenseImageEncoder(visual)
        torch.testing.assert_close(enc.positions(14, 14), visual.positional_embedding)
        self.assertEqual(tuple(enc.positions(24, 32).shape), (24 * 32 + 1, 768))

    def test_text_encoder_reads_the_end_token(self):
        _, text = small()
        tokens = torch.zeros(2, 77, dtype=torch.long)
        tokens[:, 0] = 49406
        tokens[0, 1:3] = torch.tensor([320, 49407])
        tokens[1, 1:4] = torch.tensor([320, 1929, 49407])
        with torch.no_grad():
            out = torch.jit.script(text.eval())(tokens)
            x = text.ln_final(torch.stack([
                text.transformer.resblocks[1](text.transformer.resblocks[0](
                    (text.token_embedding(tokens) + text.positional_embedding), text.causal), text.causal)[i]
                for i in range(2)]))
            want = torch.stack([x[0, 2], x[1, 3]]) @ text.text_projection
        torch.testing.assert_close(out, want, atol=1e-4, rtol=1e-4)

    def test_checkpoint_round_trip(self):
        visual, text = small()
        sd = {f"visual.{k}": v for k, v in visual.state_dict().items()}
        sd.update(text.state_dict())
        sd["logit_scale"] = torch.tensor(4.6)
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "clip.pt")
            torch.save({"state_dict": {f"module.{k}": v for k, v in sd.items()}}, path)
            v2, t2 = cm.build_from_state_dict(cm.read_state_dict(path))
            bad = os.path.join(d, "bad.pt")
            torch.save({"weights": torch.zeros(3)}, bad)
            with self.assertRaises(ValueError):
                cm.read_state_dict(bad)
        img = torch.randn(1, 3, 224, 224)
        with torch.no_grad():
            torch.testing.assert_close(cm.DenseImageEncoder(v2).eval()(img), cm.DenseImageEncoder(visual).eval()(img))


if __name__ == "__main__":
    unittest.main()
