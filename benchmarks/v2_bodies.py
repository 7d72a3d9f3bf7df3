"""The same real windows as every payload form the peers benchmark sends.

Each MANIAC test window (``common.load_inputs``) is featurized once, with the
served version's input spec, into the ONNX graph's four input tensors; those
tensors are sent as v2 JSON (flat row-major ``data``, as Triton's client
sends them) to every server, and as v2 binary tensor data (a JSON header,
then the raw little-endian bytes) to this service. ``/v1/.../predict`` gets
the window's scene graphs instead, so its figures include the featurization.
Record files are what ``wrk/records.lua`` reads: a line ``HEADER_LENGTH
BODY_LENGTH CONTENT_TYPE``, then the body.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from model_store import ModelStore
from scene_graph import GraphArrays, InputSpec, Sequence, featurize_last_window

NAMES = ("x", "edge_index", "edge_type", "graph_sizes")
DATATYPES = {"x": "FP32", "edge_index": "INT64", "edge_type": "INT64", "graph_sizes": "INT64"}
WIRE = {"FP32": "<f4", "INT64": "<i8"}


@dataclass(frozen=True)
class Window:
    body: dict[str, Any]  # the /v1 predict body: the window's keyframes
    graph: GraphArrays  # its tensors, featurized as the service featurizes it


def windows(store: Path, name: str, bodies: list[dict[str, Any]]) -> list[Window]:
    """Each body with its tensors, under the input spec of ``name``'s default version."""
    found = ModelStore(store).load(name)
    spec = InputSpec.model_validate(found.manifest.input_spec)
    return [Window(b, featurize_last_window(Sequence.model_validate(b), spec)) for b in bodies]


def v2_json(graph: GraphArrays) -> dict[str, Any]:
    feeds = graph.feeds()
    return {
        "inputs": [
            {
                "name": n,
                "shape": list(feeds[n].shape),
                "datatype": DATATYPES[n],
                "data": feeds[n].ravel().tolist(),
            }
            for n in NAMES
        ]
    }


def v2_binary(graph: GraphArrays) -> tuple[bytes, int]:
    """The binary-tensor-data body and its JSON header's length."""
    feeds = graph.feeds()
    raws = [feeds[n].astype(WIRE[DATATYPES[n]]).tobytes() for n in NAMES]
    header = {
        "inputs": [
            {
                "name": n,
                "shape": list(feeds[n].shape),
                "datatype": DATATYPES[n],
                "parameters": {"binary_data_size": len(raw)},
            }
            for n, raw in zip(NAMES, raws, strict=True)
        ]
    }
    head = json.dumps(header, separators=(",", ":")).encode()
    return head + b"".join(raws), len(head)


def dumps(document: Any) -> bytes:
    return json.dumps(document, separators=(",", ":")).encode()


def write_records(path: Path, records: list[tuple[bytes, int, str]]) -> Path:
    """``(body, header_length, content_type)`` records in ``wrk/records.lua``'s format."""
    with path.open("wb") as out:
        for body, header_length, content_type in records:
            out.write(f"{header_length} {len(body)} {content_type}\n".encode())
            out.write(body)
    return path


def write_forms(folder: Path, chosen: list[Window]) -> dict[str, Path]:
    """One record file per payload form: ``v2-json``, ``v2-binary``, ``v1``."""
    folder.mkdir(parents=True, exist_ok=True)
    json_type, binary_type = "application/json", "application/octet-stream"
    forms = {
        "v2-json": [(dumps(v2_json(w.graph)), 0, json_type) for w in chosen],
        "v2-binary": [(*v2_binary(w.graph), binary_type) for w in chosen],
        "v1": [(dumps(w.body), 0, json_type) for w in chosen],
    }
    return {form: write_records(folder / f"{form}.records", r) for form, r in forms.items()}
