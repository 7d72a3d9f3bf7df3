"""The OpenAPI document, made to tell the truth about errors.

FastAPI documents its request-validation 422 with its own
``HTTPValidationError`` body, which this service never sends (every error
has the one :class:`~service.errors.ErrorBody` shape). This module rewrites
every error response of every operation to that shape, adds it as the
``default`` response (a 405, 413 or 503 can come from any route), and adds
the bodies that routes read by hand: the Open Inference Protocol's (v2
infer) and the scene graphs of ``/v1`` (``service/bodies.py``).
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from service import bodies
from service.routes import v2

ERROR_REF = {"$ref": "#/components/schemas/ErrorBody"}
_FASTAPI_ONLY = ("HTTPValidationError", "ValidationError")


def _error_response(description: str) -> dict[str, Any]:
    return {"description": description, "content": {"application/json": {"schema": ERROR_REF}}}


def build_openapi(app: FastAPI) -> dict[str, Any]:
    schema = get_openapi(
        title=app.title, version=app.version, description=app.description, routes=app.routes
    )
    for operations in schema.get("paths", {}).values():
        for operation in operations.values():
            responses = operation.setdefault("responses", {})
            for status, response in responses.items():
                if status[:1] in ("4", "5"):
                    responses[status] = _error_response(response.get("description", "Error"))
            responses["default"] = _error_response("Any other error, in the one error shape")
    schemas = schema.setdefault("components", {}).setdefault("schemas", {})
    for name in _FASTAPI_ONLY:
        schemas.pop(name, None)
    schemas.update(v2.openapi_components())
    schemas.update(bodies.openapi_components())
    return schema
