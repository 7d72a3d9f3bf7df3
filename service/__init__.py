"""The inference service (FastAPI + onnxruntime) — not built yet: see issue 4.

It will import ``scene_graph`` and ``model_store`` only, never torch or ``training``.
"""
