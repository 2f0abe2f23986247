#!/usr/bin/env python3
"""Writes the committed ONNX classifier fixture of tests/fixtures/classifier/.

A tiny convolutional classifier in the shape of a VGG16 split for MC-dropout:

- trunk.onnx: image [N, 3, 64, 64] -> features [N, 16]
  (conv 3x3 -> ReLU -> max-pool, twice, then global average pooling);
- head.onnx: features [N, 16], mask_fc1 [N, 32], mask_fc2 [N, 32] -> logits [N, 12]
  (fc -> ReLU -> x mask -> fc -> ReLU -> x mask -> fc), the dropout masks as inputs;
- member-{0,1,2}.onnx: trunk and head in one graph with one realization of the
  masks baked in as constants: an ensemble whose members equal the split model
  run with those masks;
- reference.json: numpy's forward pass of the input x[c, i, j] =
  sin(0.1 (c + 1) i) cos(0.07 j), its features and each member's masks and logits.

Usage: python3 scripts/make-classifier-fixture.py [OUT_DIR]  (needs `onnx`, `numpy`).
The weights come from a fixed seed, so the files are reproducible.
"""
import json
import os
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OUT = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
    os.path.dirname(__file__), "..", "tests", "fixtures", "classifier")
SIZE, FEATURES, HIDDEN, OUTPUTS, DROPOUT = 64, 16, 32, 12, 0.5
rng = np.random.default_rng(20261213)


def weights(*shape, fan_in):
    return (rng.standard_normal(shape) * np.sqrt(2.0 / fan_in)).astype(np.float32)


conv1_w, conv1_b = weights(8, 3, 3, 3, fan_in=27), np.zeros(8, np.float32)
conv2_w, conv2_b = weights(16, 8, 3, 3, fan_in=72), np.full(16, 0.05, np.float32)
fc1_w, fc1_b = weights(FEATURES, HIDDEN, fan_in=FEATURES), np.full(HIDDEN, 0.1, np.float32)
fc2_w, fc2_b = weights(HIDDEN, HIDDEN, fan_in=HIDDEN), np.full(HIDDEN, 0.1, np.float32)
fc3_w, fc3_b = weights(HIDDEN, OUTPUTS, fan_in=HIDDEN), (rng.standard_normal(OUTPUTS) * 0.3).astype(np.float32)


def init(name, array):
    return numpy_helper.from_array(array, name)


def trunk_nodes(x, out):
    return [
        helper.make_node("Conv", [x, "conv1_w", "conv1_b"], ["c1"], pads=[1, 1, 1, 1]),
        helper.make_node("Relu", ["c1"], ["r1"]),
        helper.make_node("MaxPool", ["r1"], ["p1"], kernel_shape=[2, 2], strides=[2, 2]),
        helper.make_node("Conv", ["p1", "conv2_w", "conv2_b"], ["c2"], pads=[1, 1, 1, 1]),
        helper.make_node("Relu", ["c2"], ["r2"]),
        helper.make_node("MaxPool", ["r2"], ["p2"], kernel_shape=[2, 2], strides=[2, 2]),
        helper.make_node("GlobalAveragePool", ["p2"], ["gap"]),
        helper.make_node("Flatten", ["gap"], [out], axis=1),
    ]


def trunk_inits():
    return [init("conv1_w", conv1_w), init("conv1_b", conv1_b),
            init("conv2_w", conv2_w), init("conv2_b", conv2_b)]


def head_nodes(f, m1, m2, out):
    return [
        helper.make_node("Gemm", [f, "fc1_w", "fc1_b"], ["h1"]),
        helper.make_node("Relu", ["h1"], ["a1"]),
        helper.make_node("Mul", ["a1", m1], ["d1"]),
        helper.make_node("Gemm", ["d1", "fc2_w", "fc2_b"], ["h2"]),
        helper.make_node("Relu", ["h2"], ["a2"]),
        helper.make_node("Mul", ["a2", m2], ["d2"]),
        helper.make_node("Gemm", ["d2", "fc3_w", "fc3_b"], [out]),
    ]


def head_inits():
    return [init("fc1_w", fc1_w), init("fc1_b", fc1_b), init("fc2_w", fc2_w),
            init("fc2_b", fc2_b), init("fc3_w", fc3_w), init("fc3_b", fc3_b)]


def value(name, *dims):
    return helper.make_tensor_value_info(name, TensorProto.FLOAT, ["N", *dims])


def save(graph, name):
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)],
                              producer_name="eusbsp make-classifier-fixture")
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, os.path.join(OUT, name))


def mask():
    keep = rng.random(HIDDEN) >= DROPOUT
    return (keep / (1.0 - DROPOUT)).astype(np.float32)


# numpy reference of the same network
def conv(x, w, b):
    c, h, wd = x.shape
    p = np.pad(x, ((0, 0), (1, 1), (1, 1)))
    out = np.zeros((w.shape[0], h, wd), np.float64)
    for di in range(3):
        for dj in range(3):
            out += np.einsum("oc,chw->ohw", w[:, :, di, dj], p[:, di:di + h, dj:dj + wd])
    return out + b[:, None, None]


def pool(x):
    c, h, w = x.shape
    return x.reshape(c, h // 2, 2, w // 2, 2).max(axis=(2, 4))


def trunk_ref(x):
    y = pool(np.maximum(conv(x, conv1_w, conv1_b), 0))
    y = pool(np.maximum(conv(y, conv2_w, conv2_b), 0))
    return y.mean(axis=(1, 2))


def head_ref(f, m1, m2):
    a1 = np.maximum(f @ fc1_w + fc1_b, 0) * m1
    a2 = np.maximum(a1 @ fc2_w + fc2_b, 0) * m2
    return a2 @ fc3_w + fc3_b


os.makedirs(OUT, exist_ok=True)
save(helper.make_graph(trunk_nodes("image", "features"), "trunk",
                       [value("image", 3, SIZE, SIZE)], [value("features", FEATURES)],
                       trunk_inits()), "trunk.onnx")
save(helper.make_graph(head_nodes("features", "mask_fc1", "mask_fc2", "logits"), "head",
                       [value("features", FEATURES), value("mask_fc1", HIDDEN),
                        value("mask_fc2", HIDDEN)],
                       [value("logits", OUTPUTS)], head_inits()), "head.onnx")

c, i, j = np.meshgrid(np.arange(3), np.arange(SIZE), np.arange(SIZE), indexing="ij")
x = (np.sin(0.1 * (c + 1) * i) * np.cos(0.07 * j)).astype(np.float32)
features = trunk_ref(x.astype(np.float64))
members = []
for k in range(3):
    m1, m2 = mask(), mask()
    save(helper.make_graph(trunk_nodes("image", "features") + head_nodes("features", "m1", "m2", "logits"),
                           f"member-{k}", [value("image", 3, SIZE, SIZE)], [value("logits", OUTPUTS)],
                           trunk_inits() + head_inits()
                           + [init("m1", m1.reshape(1, HIDDEN)), init("m2", m2.reshape(1, HIDDEN))]),
         f"member-{k}.onnx")
    members.append({"mask_fc1": m1.tolist(), "mask_fc2": m2.tolist(),
                    "logits": head_ref(features, m1, m2).tolist()})
with open(os.path.join(OUT, "reference.json"), "w") as f:
    json.dump({"input": "x[c, i, j] = sin(0.1 (c + 1) i) cos(0.07 j), shape [1, 3, 64, 64]",
               "features": features.tolist(),
               "no_dropout_logits": head_ref(features, np.ones(HIDDEN), np.ones(HIDDEN)).tolist(),
               "members": members}, f, indent=1)
print(f"wrote {OUT}")
