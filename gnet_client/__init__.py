"""A Python client of the GNet service's v1 API: predictions and keyframe streams.

    from gnet_client import Client

    client = Client("http://127.0.0.1:8000")
    client.predict({"keyframes": [...]}, model="maniac").recognition.label
    with client.stream("maniac") as stream:
        for answer in stream.feed(keyframes):        # one answer per keyframe
            print(answer.step, answer.recognition.label, answer.prediction.label)

:class:`AsyncClient` is the same over asyncio. A stream runs over the
WebSocket ``/v1/models/{name}/stream``; when the service answers
``sequence_unknown`` (the sequence expired, or the replica that held it went
away and the connection was re-made), the stream resumes by itself from the
last state token and sends the keyframe again — a caller never writes that
retry. Needs ``httpx`` and ``websockets`` (the ``client`` extra).
"""

from gnet_client._answers import Answer, HeadAnswer
from gnet_client._async import AsyncClient, AsyncStream
from gnet_client._errors import GNetError, ServiceError, StreamClosed
from gnet_client._sync import Client, Stream

__all__ = [
    "Answer",
    "AsyncClient",
    "AsyncStream",
    "Client",
    "GNetError",
    "HeadAnswer",
    "ServiceError",
    "Stream",
    "StreamClosed",
]
