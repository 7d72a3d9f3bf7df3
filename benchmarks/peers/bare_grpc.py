"""The least a v2 gRPC ``ModelInfer`` server can do on this stack: the floor under every server.

``python bare_grpc.py --port P --onnx maniac=model.onnx [--onnx …]``: grpcio's asyncio
server, one generic handler that parses the request, reads each raw input with
``np.frombuffer``, runs onnxruntime (one thread) on the event loop's thread and
answers the outputs as raw contents. No checks, no limits, no logs, no metrics: what
no real server can skip, so a real server's rate over this one is its share of the
floor (``benchmarks.grpc_floor``).
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from pathlib import Path

import grpc
import numpy as np
import onnxruntime as ort
from grpc import aio

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from service.grpc import grpc_predict_v2_pb2 as pb

DTYPES = {"FP32": np.float32, "INT64": np.int64}


def session(path: str) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    return ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])


async def serve(port: int, models: dict[str, ort.InferenceSession]) -> None:
    outputs = {name: [o.name for o in s.get_outputs()] for name, s in models.items()}

    async def infer(raw: bytes, context: aio.ServicerContext) -> bytes:
        request = pb.ModelInferRequest.FromString(raw)
        feeds = {
            tensor.name: np.frombuffer(data, DTYPES[tensor.datatype]).reshape(tuple(tensor.shape))
            for tensor, data in zip(request.inputs, request.raw_input_contents, strict=True)
        }
        names = outputs[request.model_name]
        arrays = models[request.model_name].run(names, feeds)
        response = pb.ModelInferResponse(model_name=request.model_name, model_version="1")
        for name, array in zip(names, arrays, strict=True):
            response.outputs.add(name=name, datatype="FP32", shape=list(array.shape))
            response.raw_output_contents.append(array.astype("<f4").tobytes())
        return bytes(response.SerializeToString())

    async def ready(raw: bytes, context: aio.ServicerContext) -> bytes:
        return bytes(pb.ServerReadyResponse(ready=True).SerializeToString())

    handler = grpc.method_handlers_generic_handler(
        "inference.GRPCInferenceService",
        {
            "ModelInfer": grpc.unary_unary_rpc_method_handler(infer),
            "ServerReady": grpc.unary_unary_rpc_method_handler(ready),
        },
    )
    server = aio.server()
    server.add_generic_rpc_handlers((handler,))
    server.add_insecure_port(f"127.0.0.1:{port}")
    await server.start()
    await server.wait_for_termination()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--onnx", action="append", required=True, metavar="NAME=PATH")
    args = parser.parse_args()
    models = {name: session(path) for name, path in (e.split("=", 1) for e in args.onnx)}
    asyncio.run(serve(args.port, models))


if __name__ == "__main__":
    main()
