#!/usr/bin/env python3
"""Exports the selected models of a training run to ONNX and writes policies/manifest.json.

    python training/export.py [--run training/runs/full] [--out policies]

Each graph takes the 28 raw observations (`observation`, float32 [batch, 28]), normalises them
with the spec's offsets and scales, runs the policy network of the SB3 PPO model, and returns
`logits` (float32 [batch, 18]: 7 offset logits, then 11 pump logits) and `action` (int64
[batch, 2]: the argmax of each, i.e. the deterministic action)."""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import platform
import shutil
import sys
import tomllib
from importlib import metadata
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import heatflex_gym  # noqa: E402
import numpy as np  # noqa: E402
import onnx  # noqa: E402
from onnx import TensorProto, helper, numpy_helper  # noqa: E402
from provenance import git_commit  # noqa: E402
from run_folders import stage_dir, stage_seed  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from train import KPI_COLUMNS  # noqa: E402

DATA_FILES = [
    "data/weather/SWE_Stockholm.Arlanda.024600_IWEC.epw",
    "data/prices/se3_2024_hourly.csv",
    "data/co2/se3_2023_hourly.csv",
]
SPEC_HASH_KEY = "heatflex_spec_hash"


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def to_onnx(model: PPO, name: str, spec: dict, spec_hash: str) -> onnx.ModelProto:
    policy = model.policy
    offsets = np.array([o["offset"] for o in spec["observations"]], dtype=np.float32)
    scales = np.array([o["scale"] for o in spec["observations"]], dtype=np.float32)
    nvec = spec["action_nvec"]
    inits = [
        numpy_helper.from_array(offsets, "obs_offset"),
        numpy_helper.from_array(scales, "obs_scale"),
        numpy_helper.from_array(np.array([0], dtype=np.int64), "s0"),
        numpy_helper.from_array(np.array([nvec[0]], dtype=np.int64), "s1"),
        numpy_helper.from_array(np.array([nvec[0] + nvec[1]], dtype=np.int64), "s2"),
        numpy_helper.from_array(np.array([1], dtype=np.int64), "axis1"),
    ]
    nodes = [
        helper.make_node("Sub", ["observation", "obs_offset"], ["centred"]),
        helper.make_node("Div", ["centred", "obs_scale"], ["x0"]),
    ]
    current, layer = "x0", 0
    for module in policy.mlp_extractor.policy_net:
        kind = type(module).__name__
        out = f"h{layer}"
        if kind == "Linear":
            w, b = f"w{layer}", f"b{layer}"
            inits.append(numpy_helper.from_array(module.weight.detach().numpy().astype(np.float32), w))
            inits.append(numpy_helper.from_array(module.bias.detach().numpy().astype(np.float32), b))
            nodes.append(helper.make_node("Gemm", [current, w, b], [out], transB=1))
        elif kind == "Tanh":
            nodes.append(helper.make_node("Tanh", [current], [out]))
        elif kind == "ReLU":
            nodes.append(helper.make_node("Relu", [current], [out]))
        else:
            raise ValueError(f"unsupported layer {kind} in the policy network")
        current, layer = out, layer + 1
    head = policy.action_net
    inits.append(numpy_helper.from_array(head.weight.detach().numpy().astype(np.float32), "w_head"))
    inits.append(numpy_helper.from_array(head.bias.detach().numpy().astype(np.float32), "b_head"))
    nodes += [
        helper.make_node("Gemm", [current, "w_head", "b_head"], ["logits"], transB=1),
        helper.make_node("Slice", ["logits", "s0", "s1", "axis1"], ["offset_logits"]),
        helper.make_node("Slice", ["logits", "s1", "s2", "axis1"], ["pump_logits"]),
        helper.make_node("ArgMax", ["offset_logits"], ["offset_index"], axis=1, keepdims=1),
        helper.make_node("ArgMax", ["pump_logits"], ["pump_index"], axis=1, keepdims=1),
        helper.make_node("Concat", ["offset_index", "pump_index"], ["action"], axis=1),
    ]
    graph = helper.make_graph(
        nodes,
        f"heatflex_{name}",
        [helper.make_tensor_value_info("observation", TensorProto.FLOAT, ["batch", 28])],
        [
            helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["batch", sum(nvec)]),
            helper.make_tensor_value_info("action", TensorProto.INT64, ["batch", 2]),
        ],
        inits,
    )
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="heatflex")
    m.ir_version = 8
    helper.set_model_props(m, {SPEC_HASH_KEY: spec_hash, "heatflex_policy": name})
    onnx.checker.check_model(m)
    return m


def versions() -> dict:
    out = {"python": platform.python_version()}
    for pkg in ["stable-baselines3", "torch", "gymnasium", "numpy", "onnx", "heatflex-env-core"]:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def selection_kpis(state: dict, run_dir: Path) -> dict | None:
    """The in-training KPIs of the shipped model: the kept one's, else (latest.zip is shipped)
    the last simulation's evaluation in the stage's log."""
    if state.get("best"):
        return state["best"]["kpis"]
    with (run_dir / "log.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    last = rows[-1] if rows else {}
    values = {k: float(v) for k, v in last.items() if k in KPI_COLUMNS and v not in ("", None)}
    return values or None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", type=Path, default=HERE / "runs" / "full")
    ap.add_argument("--config", type=Path, default=HERE / "curriculum.toml")
    ap.add_argument("--out", type=Path, default=ROOT / "policies")
    ap.add_argument(
        "--command", default="python training/train.py --jobs 2", help="the training command to record"
    )
    ap.add_argument("--stages", help="comma-separated stage names (default: the six final policies)")
    ap.add_argument(
        "--parents", type=Path, help="the run the stages RUN lacks come from (train.py --parents)"
    )
    args = ap.parse_args()
    cfg = tomllib.loads(args.config.read_text())
    stages = {s["name"]: s for s in cfg["stage"]}
    final = [s["name"] for s in cfg["stage"] if s["stage"] >= 2]
    wanted = args.stages.split(",") if args.stages else final
    spec = heatflex_gym.spec()
    spec_hash = heatflex_gym.spec_hash()
    args.out.mkdir(parents=True, exist_ok=True)
    entries = []
    for name in wanted:
        stage = stages[name]
        run_dir = stage_dir(name, args.run, args.parents)
        state = json.loads((run_dir / "state.json").read_text())
        source = run_dir / "best.zip" if (run_dir / "best.zip").exists() else run_dir / "latest.zip"
        model = PPO.load(source, device="cpu")
        # Ship the exact SB3 model beside its ONNX graph (the parity test compares the two).
        (args.out / "checkpoints").mkdir(exist_ok=True)
        shipped = args.out / "checkpoints" / f"{name}.zip"
        shutil.copyfile(source, shipped)
        onnx_path = args.out / f"{name}.onnx"
        onnx.save(to_onnx(model, name, spec, spec_hash), onnx_path)
        lineage, parent = [], name
        while parent:
            s = json.loads((stage_dir(parent, args.run, args.parents) / "state.json").read_text())
            lineage.append(
                {
                    "stage": parent,
                    "simulations": s["sims_done"],
                    "planned": stages[parent]["simulations"],
                    "wall_s": round(s.get("wall_s", 0.0), 1),
                    "git_commit": s.get("git_commit"),
                    "selected_simulation": (s.get("best") or {}).get("simulation"),
                }
            )
            parent = stages[parent].get("parent")
        shortened = [
            f"{step['stage']}: {step['simulations']} of {step['planned']} simulations"
            for step in lineage
            if step["simulations"] < step["planned"]
        ]
        entries.append(
            {
                "name": name,
                "mode": stage["mode"],
                "stage": stage["stage"],
                "flexibility": stage["stage"] == 3,
                "file": onnx_path.name,
                "sha256": sha256(onnx_path),
                "spec_hash": spec_hash,
                "observations": [o["name"] for o in spec["observations"]],
                "action_nvec": spec["action_nvec"],
                "source_checkpoint": str(shipped.relative_to(ROOT))
                if shipped.is_relative_to(ROOT)
                else str(shipped),
                "trained_checkpoint": str(source.relative_to(ROOT))
                if source.is_relative_to(ROOT)
                else str(source),
                "training": {
                    "command": args.command,
                    "config": str(args.config.relative_to(ROOT))
                    if args.config.is_relative_to(ROOT)
                    else str(args.config),
                    "seed": stage_seed(cfg, name, state),
                    "ppo": {**cfg["ppo"], "seed": state.get("ppo_seed", cfg["ppo"]["seed"])},
                    "period": cfg["period"],
                    "evaluation_period": cfg.get("evaluation"),
                    "training_hash": state.get("training_hash"),
                    # RewardWeights overridden by the curriculum's `[reward]` table (none: defaults).
                    "reward_overrides": cfg.get("reward", {}),
                    "curriculum": list(reversed(lineage)),
                    "training_time_s": round(sum(step["wall_s"] for step in lineage), 1),
                    "shortened": shortened or None,
                    "selection": state.get("selection_note")
                    or "best model by the selection rule of training/curriculum.toml",
                    "data_files": {f: sha256(ROOT / f) for f in DATA_FILES},
                    "library_versions": versions(),
                    "export_git_commit": git_commit(),
                },
                "selection_kpis": selection_kpis(state, run_dir),
            }
        )
        print(f"exported {name} from {source.name} -> {onnx_path}")
    manifest = {"spec_hash": spec_hash, "spec": spec, "policies": entries}
    (args.out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
