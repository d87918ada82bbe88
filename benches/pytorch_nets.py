"""PyTorch's figures for the lines of `cargo bench --bench nets`, for a ratio taken on the
same machine in the same round (issue 14's numeric-core goals are ratios to PyTorch on one
thread). Not part of the build or the tests: run it by hand beside the Rust bench.

    python3 -m venv venv && venv/bin/pip install torch
    venv/bin/python benches/pytorch_nets.py            # one thread, JSON lines

Each figure is the median of 9 timed runs after 2 warm-up runs, like the Rust bench; the
models and inputs have the Rust bench's shapes (values differ, which does not matter for
dense arithmetic).
"""

import json
import statistics
import sys
import time

import torch
import torch.nn as nn


def median_secs(warm, reps, f):
    for _ in range(warm):
        f()
    t = []
    for _ in range(reps):
        s = time.perf_counter()
        f()
        t.append(time.perf_counter() - s)
    return statistics.median(t)


def line(bench, value, unit, **extra):
    print(json.dumps({"bench": bench, "value": round(value, 3), "unit": unit, "impl": "pytorch " + torch.__version__, **extra}))


def mlp(sizes):
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ELU())
    return nn.Sequential(*layers)


def encoder(c, h, w, channels, kernels, strides, hidden, latent):
    layers, prev = [], c
    for o, k, s in zip(channels, kernels, strides):
        layers += [nn.Conv2d(prev, o, k, s), nn.ELU()]
        prev = o
        h, w = (h - k) // s + 1, (w - k) // s + 1
    layers.append(nn.Flatten())
    return nn.Sequential(*layers, mlp([prev * h * w, *hidden, latent]))


def main():
    threads = int(sys.argv[1]) if len(sys.argv) > 1 else 1
    torch.set_num_threads(threads)
    torch.manual_seed(0)

    net = mlp([48, 512, 256, 128, 12])
    x, y = torch.randn(4096, 48), torch.randn(4096, 12)
    opt = torch.optim.Adam(net.parameters(), lr=3e-4)

    def step():
        opt.zero_grad(set_to_none=True)
        nn.functional.mse_loss(net(x), y).backward()
        opt.step()

    line("mlp_train_step_ms", median_secs(2, 11, step) * 1e3, "ms", batch=4096, threads=threads)

    xb = x[:1].clone()

    def infer():
        with torch.inference_mode():
            for _ in range(1000):
                net(xb)

    line("mlp_infer_b1_us", median_secs(3, 21, infer) * 1e3, "us", threads=threads)

    cell = nn.LSTMCell(48, 256)

    def lstm():
        h, _ = cell(x)
        h.mean().backward()

    line("lstm_step_ms", median_secs(2, 9, lstm) * 1e3, "ms", hidden=256, batch=4096, input=48, threads=threads)

    for name, imgs, enc in [
        ("64x1x48x64", torch.rand(64, 1, 48, 64), encoder(1, 48, 64, [16, 32], [5, 3], [2, 2], [128], 32)),
        ("4096x1x16x24", torch.rand(4096, 1, 16, 24), encoder(1, 16, 24, [8, 16], [5, 3], [2, 1], [64], 32)),
    ]:
        def conv():
            enc(imgs).mean().backward()

        line("conv_encoder_ms", median_secs(2, 9, conv) * 1e3, "ms", images=name, threads=threads)


if __name__ == "__main__":
    main()
