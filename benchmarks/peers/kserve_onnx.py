"""KServe's Python model server with one ONNX model in onnxruntime, as KServe's docs write one.

``python kserve_onnx.py --onnx maniac=model.onnx [--onnx …] --threads 1
--http_port P --grpc_port Q``: one ``kserve.Model`` per model, whose
``predict`` takes the v2 ``InferRequest`` (inputs as numpy via ``as_numpy``)
and answers an ``InferResponse``, served by ``kserve.ModelServer`` with its
defaults otherwise (its own argument parser reads the ports).
"""

from __future__ import annotations

import argparse

import kserve
import onnxruntime as ort
from kserve import InferOutput, InferRequest, InferResponse
from kserve.utils.utils import generate_uuid


class OnnxModel(kserve.Model):
    def __init__(self, name: str, path: str, threads: int) -> None:
        super().__init__(name)
        self.path = path
        self.threads = threads
        self.load()

    def load(self) -> bool:
        options = ort.SessionOptions()
        options.intra_op_num_threads = self.threads
        options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(self.path, options, providers=["CPUExecutionProvider"])
        self.outputs = [o.name for o in self.session.get_outputs()]
        self.ready = True
        return self.ready

    def predict(
        self, payload: InferRequest, headers: dict[str, str] | None = None
    ) -> InferResponse:
        feeds = {tensor.name: tensor.as_numpy() for tensor in payload.inputs}
        arrays = self.session.run(self.outputs, feeds)
        outputs = [
            InferOutput(name=name, shape=list(array.shape), datatype="FP32", data=array)
            for name, array in zip(self.outputs, arrays, strict=True)
        ]
        # KServe's response needs an id: the request's, else a new one (as its docs do).
        response_id = payload.id or generate_uuid()
        return InferResponse(response_id=response_id, model_name=self.name, infer_outputs=outputs)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(parents=[kserve.model_server.parser])
    parser.add_argument("--onnx", action="append", required=True, metavar="NAME=PATH")
    parser.add_argument("--threads", type=int, default=1)
    args, _ = parser.parse_known_args()
    named = (entry.split("=", 1) for entry in args.onnx)
    kserve.ModelServer().start([OnnxModel(name, path, args.threads) for name, path in named])
