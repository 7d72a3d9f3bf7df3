"""The inference service: FastAPI + onnxruntime over the versioned model store.

``gnet serve`` runs :func:`service.app.create_app` under uvicorn. The service
imports ``scene_graph`` (the schema and the one numpy featurization that
training uses too), ``model_store`` (resolve, verify, load) and the web and
onnxruntime stack — never torch, torch_geometric or ``training``, and it
loads only ONNX and JSON. This package's ``__init__`` imports nothing, so
registering ``gnet serve`` in the CLI costs nothing. See ``service/README.md``.
"""
