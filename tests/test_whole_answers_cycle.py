"""A request's uvicorn cycle is freed with its answer, not left to the garbage collector.

``hold_heads`` once gave the cycle a writer whose callback held the cycle, a reference
cycle: every request's cycle (its scope, its body) lived on until a cyclic collection,
and the collector walked 10 more objects per request (full collections of 5-22 ms under
the noisy neighbour's heavy bodies, ``benchmarks/results/request-path.md``).
"""

from __future__ import annotations

import gc
import weakref
from collections.abc import Iterator

import pytest

from service.whole_answers import HeadWithBody, hold_heads


class Transport:
    def __init__(self) -> None:
        self.written: list[bytes] = []

    def write(self, data: bytes) -> None:
        self.written.append(data)

    def writelines(self, data: tuple[bytes, ...]) -> None:
        self.written.append(b"".join(data))


class Cycle:
    """uvicorn's ``RequestResponseCycle`` as ``hold_heads`` sees it."""

    def __init__(self, transport: Transport) -> None:
        self.transport: object = transport
        self.response_started = False
        self.completed = 0
        self.on_response = self.done_elsewhere

    def done_elsewhere(self) -> None:  # uvicorn's is the protocol's bound method
        self.completed += 1


@pytest.fixture
def no_collector() -> Iterator[None]:
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def test_a_cycle_is_freed_by_its_last_reference(no_collector: None) -> None:
    transport = Transport()
    cycle = Cycle(transport)
    cycle.on_response = lambda: None  # uvicorn's points at the protocol, not the cycle
    hold_heads(cycle)
    assert isinstance(cycle.transport, HeadWithBody)
    cycle.response_started = True
    cycle.transport.write(b"HTTP/1.1 200 OK\r\n\r\n")
    cycle.transport.write(b"body")
    cycle.on_response()
    assert transport.written == [b"HTTP/1.1 200 OK\r\n\r\nbody"]
    gone = weakref.ref(cycle)
    del cycle
    assert gone() is None  # freed at once: nothing but the collector could free a cycle


def test_the_writer_still_reads_whether_the_answer_started(no_collector: None) -> None:
    transport = Transport()
    cycle = Cycle(transport)
    hold_heads(cycle)
    writer = cycle.transport
    assert isinstance(writer, HeadWithBody)
    writer.write(b"HTTP/1.1 100 Continue\r\n\r\n")  # before the answer: at once
    cycle.response_started = True
    writer.write(b"HTTP/1.1 204 No Content\r\n\r\n")  # the head: held
    assert transport.written == [b"HTTP/1.1 100 Continue\r\n\r\n"]
    cycle.on_response()  # a body-less answer: the held head goes on its own
    assert transport.written[-1] == b"HTTP/1.1 204 No Content\r\n\r\n"
    assert cycle.completed == 1
