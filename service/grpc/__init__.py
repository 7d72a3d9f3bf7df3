"""The Open Inference Protocol (KServe v2) over gRPC, beside HTTP (``GNET_GRPC_PORT``).

``grpc_predict_v2.proto``  the protocol (package ``inference``, Triton's ModelStreamInfer)
``grpc_predict_v2_pb2``    its generated messages, in a private descriptor pool (``make proto``)
``convert``                protobuf ↔ the v2 request the REST route decodes; status codes
``server``                 the servicer over the shared engine, and its start
"""
