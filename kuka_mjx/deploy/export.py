"""Export a run's deterministic policy as an ONNX model, for deployment on the real robot.

  python -m kuka_mjx.export RUN_DIR --onnx policy.onnx

The graph is the whole of `kuka_mjx.deploy.policy.Policy`: observation normaliser, MLP, mean
head and the clip to [-1, 1], so nothing outside the model needs to know how the policy
was trained (the silent failure of a reloaded policy missing one of them: MuJoCo
Playground issue 267). Input `obs` is float32 (batch, 9), output `action` (batch, A);
the policy.json metadata rides along in the model's metadata_props. Needs the optional
extra `[deploy]` (onnx; onnxruntime to run it).
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from kuka_mjx import cli, stop
from kuka_mjx.deploy import policy as policy_io

OPSET = 17
IR_VERSION = 8  # the oldest IR that carries opset 17: loadable by older onnxruntime builds on robots


class ExportError(Exception):
    """Input the export cannot use; the message names the fix."""


def to_onnx(policy: policy_io.Policy) -> Any:
    """An onnx.ModelProto computing `policy(obs)` for a batch of observations."""
    from onnx import TensorProto, checker, helper, numpy_helper

    inits: list[Any] = []
    nodes: list[Any] = []

    def const(name: str, value: np.ndarray) -> str:
        inits.append(numpy_helper.from_array(np.asarray(value, np.float32), name))
        return name

    def node(op: str, inputs: list[str], name: str) -> str:
        nodes.append(helper.make_node(op, inputs, [name], name=name))
        return name

    x = node("Sub", ["obs", const("obs_mean", policy.mean)], "centred")
    x = node("Div", [x, const("obs_std", policy.std)], "normalised")
    activation = policy.meta["activation"]
    for i, (kernel, bias) in enumerate(policy.layers):
        x = node("MatMul", [x, const(f"hidden_{i}_kernel", kernel)], f"hidden_{i}_matmul")
        x = node("Add", [x, const(f"hidden_{i}_bias", bias)], f"hidden_{i}_pre")
        if activation == "tanh":
            x = node("Tanh", [x], f"hidden_{i}")
        elif activation == "relu":
            x = node("Relu", [x], f"hidden_{i}")
        elif activation == "swish":  # x * sigmoid(x), as policy.py and flax's swish
            x = node("Mul", [x, node("Sigmoid", [x], f"hidden_{i}_sigmoid")], f"hidden_{i}")
        else:
            raise ExportError(f"activation {activation!r} has no ONNX mapping; expected tanh, relu or swish")
    x = node("MatMul", [x, const("mean_kernel", policy.head[0])], "mean_matmul")
    x = node("Add", [x, const("mean_bias", policy.head[1])], "mean")
    # The deterministic action is the Gaussian mean, clipped as the env clips it.
    nodes.append(helper.make_node("Clip", [x, const("action_low", -1.0), const("action_high", 1.0)], ["action"]))

    graph = helper.make_graph(
        nodes,
        "kuka_mjx_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", policy.observation_size])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", policy.action_size])],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="kuka_mjx")
    model.ir_version = IR_VERSION
    helper.set_model_props(model, {"kuka_mjx.policy": json.dumps(policy.meta)})
    checker.check_model(model)
    return model


def export_onnx(run_dir: Path, out: Path, overwrite: bool = False) -> Path:
    """Write RUN_DIR's exported policy to `out` as ONNX (a new file unless `overwrite`: a typo
    must not replace, say, the run's config.json); ExportError on bad input."""
    try:
        import onnx
    except ImportError as e:
        raise ExportError("the onnx package is missing; pip install 'kuka_mjx[deploy]'") from e
    try:
        policy = policy_io.load(run_dir)
    except policy_io.PolicyError as e:
        raise ExportError(str(e)) from e
    if out.is_dir() or not out.parent.is_dir():
        raise ExportError(f"cannot write {out}: pass a file name in an existing directory to --onnx")
    if out.exists() and not overwrite:
        raise ExportError(f"--onnx {out} already exists; pass --force to replace it, or another file name")
    model = to_onnx(policy)
    tmp = out.with_name(out.name + ".tmp")
    try:  # written whole, then renamed: a full disk never leaves half a model under `out`
        onnx.save(model, str(tmp))
        os.replace(tmp, out)
    except OSError as e:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise ExportError(f"cannot write {out} ({e.strerror or e}); pass a writable --onnx path") from e
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """python -m kuka_mjx.export; Ctrl-C or SIGTERM: exit 130 and one line on stderr (kuka_mjx.stop)."""
    return stop.command("python -m kuka_mjx.export", lambda: _main(argv))


def _main(argv: Sequence[str] | None) -> int:
    p = cli.Parser(prog="python -m kuka_mjx.export", description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=Path, help="a training run directory (or its policy/ directory)")
    p.add_argument("--onnx", type=Path, required=True, help="where to write the ONNX model (a new file)")
    p.add_argument("--force", action="store_true", help="let --onnx replace an existing file")
    args = p.parse_args(argv)
    try:
        out = export_onnx(args.run_dir, args.onnx, overwrite=args.force)
    except ExportError as e:
        print(f"python -m kuka_mjx.export: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
