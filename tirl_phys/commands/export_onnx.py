"""``tirl-phys export-onnx CKPT OUT.onnx``: export a policy checkpoint to ONNX and check it with onnxruntime."""

from __future__ import annotations

import numpy as np

from ..errors import InputError

NAME = "export-onnx"
HELP = "export a policy checkpoint to ONNX (dynamic batch) and check Q-value parity with onnxruntime"


def add_arguments(p) -> None:
    p.add_argument("checkpoint", help="policy checkpoint (.pt) written by tirl_phys.policy.save_checkpoint")
    p.add_argument("out", help="ONNX file to write (atomically)")
    p.add_argument("--opset", type=int, default=None, help="ONNX opset (default 17)")
    p.add_argument("--check-batch", type=int, default=256, help="random observations for the parity check (0: skip)")
    p.add_argument("--tolerance", type=float, default=1e-4, help="max abs Q-value difference accepted")


def run(args) -> int:
    from ..policy import OnnxPolicy, export_onnx, load  # lazy: torch only when an export runs (tested torch-free)
    from ..policy.onnx_export import DEFAULT_OPSET, example_observation  # lazy: as above

    policy = load(args.checkpoint)
    out = export_onnx(policy, args.out, opset=args.opset or DEFAULT_OPSET)
    msg = f"wrote {out} ({policy.net.name}, {policy.net.num_parameters():,} parameters, border {policy.border!r})"
    if args.check_batch > 0:
        obs = example_observation(args.check_batch, seed=0)
        diff = float(np.abs(OnnxPolicy(out).q_values(obs) - policy.q_values(obs)).max())
        if not diff <= args.tolerance:
            raise InputError(f"{out}: onnxruntime Q-values differ from torch by {diff:.3g} (> {args.tolerance:g})")
        msg += f"; onnxruntime parity on {args.check_batch} observations: max |dQ| = {diff:.2e}"
    print(msg)
    return 0
