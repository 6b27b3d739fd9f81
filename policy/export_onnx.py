"""ONNX export of the policy's MODE action, beside the TorchScript one (``policy/export.py``).

``export_onnx(model, path)`` writes one ``.onnx`` file (weights inside, no external data) with one input per
observation field, named by the field, in sorted order (uint8 images, float32 vectors, ``[batch, ...]`` with the batch
dynamic) and one output ``action [batch, A]``: the clipped mean, the same graph as ``ModePolicy``. The metadata that
the TorchScript file keeps in ``tadpo.json`` is the model's ``metadata_props["tadpo.json"]`` here. Any ONNX runtime
runs it; ``OnnxPolicy`` runs it with onnxruntime behind ``check_export``'s interface, which is how ``tadpo export
--onnx`` compares it with the eager policy before it reports it written.

torch.onnx's exporter (torch.export, onnxscript) is the one torch maintains; its TorchScript-based predecessor is
deprecated. onnx, onnxscript and onnxruntime are an optional extra (``pip install tadpo[onnx]``), imported here only.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from policy.export import META_FILE, ModePolicy, example_obs, export_meta
from policy.networks import ActorCritic

MAX_BATCH = 4096  # the dynamic batch's upper bound in the graph (torch.export wants one)


class _Positional(nn.Module):
    """ModePolicy over positional tensors in the fields' sorted order: ONNX inputs are a flat, named list."""

    def __init__(self, model: ActorCritic):
        super().__init__()
        self.keys = sorted(model.spec.obs)
        self.mode = ModePolicy(model)

    def forward(self, *fields: torch.Tensor) -> torch.Tensor:
        return self.mode(dict(zip(self.keys, fields, strict=True)))


def export_onnx(model: ActorCritic, path: str | Path, meta: dict[str, Any] | None = None) -> Path:
    """Write the ONNX model of ``model``'s mode action to ``path``; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    wrapper = _Positional(model).eval()
    example = tuple(example_obs(model.spec, 2)[k] for k in wrapper.keys)
    batch = torch.export.Dim("batch", min=1, max=MAX_BATCH)
    with warnings.catch_warnings():  # the exporter's notes on its own internals say nothing about this model
        warnings.simplefilter("ignore")
        program = torch.onnx.export(wrapper, example, None, input_names=wrapper.keys, output_names=["action"],
                                    dynamo=True, verbose=False,
                                    dynamic_shapes=(tuple({0: batch} for _ in wrapper.keys),))
    program.model.metadata_props[META_FILE] = json.dumps(export_meta(model, meta))
    program.save(path, external_data=False)
    return path


class OnnxPolicy:
    """An exported ``.onnx`` file run by onnxruntime on one CPU thread: ``policy(obs) -> action``, with ``obs``
    {field: [B, ...]} as numpy arrays or torch tensors; a torch tensor comes back for torch input (``check_export``)."""

    def __init__(self, path: str | Path, threads: int = 1):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = threads
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        self.input_names = [i.name for i in self.session.get_inputs()]
        raw = self.session.get_modelmeta().custom_metadata_map.get(META_FILE)
        self.meta: dict[str, Any] = json.loads(raw) if raw else {}

    def __call__(self, obs: dict[str, Any]) -> Any:
        as_torch = isinstance(next(iter(obs.values())), torch.Tensor)
        feed = {k: np.asarray(obs[k].numpy() if as_torch else obs[k]) for k in self.input_names}
        (action,) = self.session.run(["action"], feed)
        return torch.from_numpy(action) if as_torch else action
