"""A bounded asyncio load generator for v2 gRPC ``ModelInfer`` (``ghz`` is not to be had here).

``python -m benchmarks.grpc_load --target 127.0.0.1:PORT --requests FILE
--connections C --seconds S``: C concurrent callers on one channel, each
sending the next pre-serialized ``ModelInferRequest`` (the real windows as
``raw_input_contents``, as Triton's client sends numpy arrays) and awaiting
its answer, until S seconds have passed; prints one ``GRPC_JSON`` line with
the count, the latency percentiles and the errors. Requests and answers stay
bytes on the client (no protobuf work per call), so the client's own cost is
as small as Python's gRPC allows; it is still a Python client, so its
figures are a floor on what the server does, not wrk's equal.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import time
from pathlib import Path
from typing import Any

METHOD = "/inference.GRPCInferenceService/ModelInfer"


def request_bytes(model: str, feeds: dict[str, Any]) -> bytes:
    """One serialized ``ModelInferRequest``: the arrays as little-endian raw contents."""
    from service.grpc import grpc_predict_v2_pb2 as pb

    datatypes = {"float32": "FP32", "int64": "INT64"}
    request = pb.ModelInferRequest(model_name=model)
    for name, array in feeds.items():
        tensor = request.inputs.add()
        tensor.name, tensor.datatype = name, datatypes[str(array.dtype)]
        tensor.shape.extend(array.shape)
        request.raw_input_contents.append(array.astype(array.dtype.newbyteorder("<")).tobytes())
    return bytes(request.SerializeToString())


def write_requests(path: Path, model: str, feeds_list: list[dict[str, Any]]) -> Path:
    """Length-prefixed serialized requests, one per window."""
    with path.open("wb") as out:
        for feeds in feeds_list:
            raw = request_bytes(model, feeds)
            out.write(len(raw).to_bytes(4, "little") + raw)
    return path


def read_requests(path: Path) -> list[bytes]:
    data, requests, at = path.read_bytes(), [], 0
    while at < len(data):
        size = int.from_bytes(data[at : at + 4], "little")
        requests.append(data[at + 4 : at + 4 + size])
        at += 4 + size
    return requests


async def load(target: str, requests: list[bytes], connections: int, seconds: float) -> dict:
    import grpc
    from grpc import aio

    async with aio.insecure_channel(target) as channel:
        call = channel.unary_unary(METHOD)  # bytes in, bytes out
        await call(requests[0], timeout=30)  # the channel is up before the clock starts
        latencies: list[float] = []
        errors: dict[str, int] = {}
        stop = time.perf_counter() + seconds

        async def caller(offset: int) -> None:
            i = offset
            while time.perf_counter() < stop:
                started = time.perf_counter()
                try:
                    await call(requests[i % len(requests)], timeout=10)
                    latencies.append(time.perf_counter() - started)
                except grpc.RpcError as error:
                    code = str(error.code())
                    errors[code] = errors.get(code, 0) + 1
                i += 1

        started = time.perf_counter()
        await asyncio.gather(*(caller(c * 37) for c in range(connections)))
        elapsed = time.perf_counter() - started
    latencies.sort()

    def percentile(p: float) -> float:
        return latencies[min(len(latencies) - 1, int(p / 100 * len(latencies)))] * 1000

    return {
        "connections": connections,
        "seconds": elapsed,
        "requests": len(latencies),
        "requests_per_s": len(latencies) / elapsed,
        "p50_ms": percentile(50),
        "p90_ms": percentile(90),
        "p99_ms": percentile(99),
        "max_ms": latencies[-1] * 1000 if latencies else 0.0,
        "errors": sum(errors.values()),
        "error_kinds": errors,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--target", required=True)
    parser.add_argument("--requests", type=Path, required=True)
    parser.add_argument("--connections", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=10)
    args = parser.parse_args()
    requests = read_requests(args.requests)
    result = asyncio.run(load(args.target, requests, args.connections, args.seconds))
    print("GRPC_JSON " + json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
