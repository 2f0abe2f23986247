#!/usr/bin/env python3
"""Exports torchvision's VGG16 as the split ONNX pair of eusbsp's MC-dropout
classifier (data-prep/classifier-vgg16.toml):

- trunk.onnx: image [N, 3, 224, 224] -> features [N, 25088]
  (vgg.features, vgg.avgpool, flatten);
- head.onnx: features [N, 25088], mask_fc6 [N, 4096], mask_fc7 [N, 4096]
  -> logits [N, 1000]: vgg.classifier with each Dropout replaced by a
  multiplication with its mask input, so eusbsp feeds |W| fixed, seeded
  masks (0 or 1/(1 - p)) in one batch and the realizations are the same for
  every image.

Usage: pip install torch torchvision onnx
       python3 scripts/export-vgg16-onnx.py [OUT_DIR]   (default data-prep/vgg16)
It downloads the ImageNet weights through torchvision, so run it where that
is possible; eusbsp itself then needs only the two files. Any classifier with
the same split works: keep the dropout layers' inputs as mask inputs of the
head, and list the head's feature input as `features_input` in the spec.
"""
import os
import sys

import torch
import torchvision


class Trunk(torch.nn.Module):
    def __init__(self, vgg):
        super().__init__()
        self.features, self.avgpool = vgg.features, vgg.avgpool

    def forward(self, image):
        return torch.flatten(self.avgpool(self.features(image)), 1)


class Head(torch.nn.Module):
    """vgg.classifier = [fc6, ReLU, Dropout, fc7, ReLU, Dropout, fc8]."""

    def __init__(self, vgg):
        super().__init__()
        c = vgg.classifier
        self.fc6, self.fc7, self.fc8 = c[0], c[3], c[6]

    def forward(self, features, mask_fc6, mask_fc7):
        h = torch.relu(self.fc6(features)) * mask_fc6
        h = torch.relu(self.fc7(h)) * mask_fc7
        return self.fc8(h)


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.join("data-prep", "vgg16")
    os.makedirs(out, exist_ok=True)
    vgg = torchvision.models.vgg16(weights=torchvision.models.VGG16_Weights.IMAGENET1K_V1).eval()
    batch = {0: "N"}
    torch.onnx.export(Trunk(vgg), (torch.zeros(1, 3, 224, 224),), os.path.join(out, "trunk.onnx"),
                      input_names=["image"], output_names=["features"],
                      dynamic_axes={"image": batch, "features": batch}, opset_version=17)
    ones = torch.ones(1, 4096)
    torch.onnx.export(Head(vgg), (torch.zeros(1, 25088), ones, ones), os.path.join(out, "head.onnx"),
                      input_names=["features", "mask_fc6", "mask_fc7"], output_names=["logits"],
                      dynamic_axes={"features": batch, "mask_fc6": batch, "mask_fc7": batch,
                                    "logits": batch}, opset_version=17)
    # The split with all-ones masks is the deterministic network: check it.
    x = torch.randn(2, 3, 224, 224)
    with torch.no_grad():
        full = vgg(x)
        split = Head(vgg)(Trunk(vgg)(x), torch.ones(2, 4096), torch.ones(2, 4096))
    assert torch.allclose(full, split, atol=1e-4), "the split does not reproduce VGG16"
    print(f"wrote {out}/trunk.onnx and {out}/head.onnx")


if __name__ == "__main__":
    main()
