"""Checks of efficientsam_model.py (run: python3 -m unittest python/test_efficientsam_model.py).

Not part of `make test` (CI needs no Python); `make check-export` runs these and the C++
load check of exported models. The key and parameter counts are those of the official
EfficientSAM ViT-Ti / ViT-S checkpoints (compared against the upstream model definition when
this file was written).
"""
import os
import sys
import tempfile
import unittest

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import efficientsam_model as esam  # noqa: E402


def grid_points(n, w, h):
    """Everything mode's prompts: one positive point per cell centre of an n x n grid."""
    pts = [[(j + 0.5) / n * w, (i + 0.5) / n * h] for i in range(n) for j in range(n)]
    return torch.tensor(pts).view(1, n * n, 1, 2), torch.ones(1, n * n, 1, dtype=torch.long)


class EfficientSamModelTest(unittest.TestCase):
    def test_state_dicts_have_the_official_layout(self):
        for variant, params in (("vitt", 10_223_204), ("vits", 26_413_028)):
            model = esam.build_efficientsam(variant)
            sd = model.state_dict()
            self.assertEqual(len(sd), 278, variant)
            self.assertEqual(sum(p.numel() for p in model.parameters()), params, variant)
            self.assertIn("prompt_encoder.pe_layer.positional_encoding_gaussian_matrix", sd)
            self.assertIn("mask_decoder.output_hypernetworks_mlps.3.fc.weight", sd)
        self.assertEqual(tuple(esam.build_efficientsam("vits").state_dict()["image_encoder.pos_embed"].shape), (1, 197, 384))

    def test_scripted_model_meets_the_contract(self):
        torch.manual_seed(0)
        model = torch.jit.script(esam.build_efficientsam("vitt", depth=2))
        img = torch.rand(1, 3, 240, 320)
        points, labels = grid_points(6, 320, 240)
        with torch.no_grad():
            emb = model.get_image_embeddings(img)
            masks, iou = model.predict_masks(emb, points, labels, True, 240, 320, 256, 256)
            again, _ = model(img, points, labels)
        self.assertEqual(tuple(emb.shape), (1, 256, 64, 64))
        self.assertEqual(tuple(masks.shape), (1, 36, 3, 256, 256))
        self.assertEqual(tuple(iou.shape), (1, 36, 3))
        self.assertEqual(masks.dtype, torch.float32)
        torch.testing.assert_close(masks, again)  # forward = embed + decode, deterministic
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "efficientsam.pt")
            torch.jit.save(model, path)
            loaded = torch.jit.load(path)
            with torch.no_grad():
                torch.testing.assert_close(loaded(img, points, labels)[0], masks)

    def test_checkpoints_load_strictly_and_mismatches_name_the_file(self):
        torch.manual_seed(1)
        src = esam.build_efficientsam("vitt", depth=2)
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "efficient_sam_vitt.pt")
            torch.save({"model": src.state_dict()}, path)
            dst = esam.load_efficientsam_checkpoint(esam.build_efficientsam("vitt", depth=2), path)
            for k, v in src.state_dict().items():
                torch.testing.assert_close(dst.state_dict()[k], v)
            with self.assertRaises(RuntimeError) as e:
                esam.load_efficientsam_checkpoint(esam.build_efficientsam("vits", depth=2), path)
            self.assertIn(path, str(e.exception))


if __name__ == "__main__":
    unittest.main()
