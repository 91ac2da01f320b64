"""Forward-kinematics throughput on this CPU (target: >= 200,000 poses/s at B = 4096).

    python scripts/bench_fk.py [--batch 4096] [--repeats 50]
"""

from __future__ import annotations

import argparse

import torch
from common import Stopwatch

from sketchfit.core.kinematics import forward_kinematics, forward_kinematics_euler


def bench(fn, x: torch.Tensor, repeats: int, backward: bool = False) -> float:
    for _ in range(5):
        y = fn(x)
        if backward:
            y.sum().backward()
    with Stopwatch() as sw:
        for _ in range(repeats):
            y = fn(x)
            if backward:
                y.sum().backward()
    return sw.seconds / repeats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--repeats", type=int, default=50)
    args = ap.parse_args()
    g = torch.Generator().manual_seed(0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, B = {args.batch}")
    print("| input | dtype | pass | ms / batch | poses / s |")
    print("|---|---|---|---:|---:|")
    for name, fn in (("axis-angle", forward_kinematics), ("euler XZY", forward_kinematics_euler)):
        for dtype in (torch.float32, torch.float64):
            for backward in (False, True):
                x = (torch.randn(args.batch, 16, 3, generator=g) * 0.5).to(dtype).requires_grad_(backward)
                dt = bench(fn, x, args.repeats, backward)
                kind = "fwd+bwd" if backward else "fwd"
                print(f"| {name} | {str(dtype).split('.')[-1]} | {kind} | {dt * 1e3:.2f} | {args.batch / dt:,.0f} |")


if __name__ == "__main__":
    main()
