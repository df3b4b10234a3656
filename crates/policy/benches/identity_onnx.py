"""Writes identity.onnx, the floor of the inference bench: a graph with the policy's input
(`observation`, float32 [batch, 28]) that returns it unchanged (`out`), so one call of it costs
ONNX Runtime's own work per `Run` and nothing of a network.

    .venv/bin/python crates/policy/benches/identity_onnx.py
"""

from pathlib import Path

import onnx
from onnx import TensorProto, helper

graph = helper.make_graph(
    [helper.make_node("Identity", ["observation"], ["out"])],
    "identity",
    [helper.make_tensor_value_info("observation", TensorProto.FLOAT, ["batch", 28])],
    [helper.make_tensor_value_info("out", TensorProto.FLOAT, ["batch", 28])],
)
model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
model.ir_version = 8
onnx.checker.check_model(model)
onnx.save(model, Path(__file__).with_name("identity.onnx"))
