"""The stream model (``gnet cv --models stream``): the event chain made to let go.

A robot's camera does not stop between actions, and a chain that counts from
the sequence's start keeps answering the first action it saw. This model is
the ``chain`` family with three changes, each a field of its
:class:`~scene_graph.chain_spec.ChainSpec` or recipe, so that it is exported,
gated and served exactly as the chain model is (``family: chain``):

* ``decay``: every event counter is multiplied by 0.8 each keyframe, so what
  happened five keyframes ago weighs a third of what just happened;
* ``context_decay``: a second chain beside it fades by 0.97, the action's
  context over some thirty keyframes; both chains' features go to the trees;
* ``forget_after``: a track absent for 3 keyframes is let go with its pairs'
  counters, and a new track takes the slot of the one gone longest, so the
  state has a fixed size (and the token a bounded one) whatever the stream's
  length;
* the trees are grown on 40 streams of each boundary kind (``cut``,
  ``carried``) chained from the training demos, beside the demos themselves,
  every segment weighing as one demo.

The values were chosen on the fixed split's validation demos only
(results/README.md lists what was tried).
"""

from __future__ import annotations

from typing import Any

STREAM_OPTIONS: dict[str, Any] = {
    "decay": 0.8,
    "context_decay": 0.97,
    "forget_after": 3,
    "training_streams": 40,
}
