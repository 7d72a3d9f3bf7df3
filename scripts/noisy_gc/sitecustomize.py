"""Loaded by every Python started with this folder on PYTHONPATH (research only, issue 37):
in a ``gnet`` process, ``GCLOG=PATH`` logs every collection (time, generation, seconds,
objects collected, thread) to ``PATH.<pid>`` every 2 s; ``GCOFF=1`` turns the automatic
collector off; ``GCTHRESH=a,b,c`` sets its thresholds. See ``drive.py``."""

import gc
import json
import os
import sys
import threading
import time

if "gnet" in " ".join(sys.argv) and os.environ.get("GCLOG"):
    _start = [0.0]
    _log = []

    def _cb(phase, info):
        if phase == "start":
            _start[0] = time.perf_counter()
        else:
            _log.append(
                (
                    time.time(),
                    info["generation"],
                    time.perf_counter() - _start[0],
                    info["collected"],
                    threading.current_thread().name,
                )
            )

    gc.callbacks.append(_cb)

    def _dump():
        path = os.environ["GCLOG"] + f".{os.getpid()}"
        while True:
            time.sleep(2)
            with open(path, "w") as f:
                json.dump(
                    {
                        "log": _log,
                        "objects": len(gc.get_objects()),
                        "threshold": gc.get_threshold(),
                    },
                    f,
                )

    threading.Thread(target=_dump, daemon=True).start()
if "gnet" in " ".join(sys.argv) and os.environ.get("GCOFF"):
    gc.disable()
if "gnet" in " ".join(sys.argv) and os.environ.get("GCTHRESH"):
    gc.set_threshold(*map(int, os.environ["GCTHRESH"].split(",")))
