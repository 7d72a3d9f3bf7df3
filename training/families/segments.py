"""The segment model (``gnet cv --models segments``): the stream model, compact, answering
in segments.

The stream model answers each keyframe by itself, so its answer breaks a true
segment into pieces, and at 300 trees a head it loads ~930 MB, over the
service's default budget. This model is the ``chain`` family again
(``family: chain``, exported, gated and served as the chain model is) with:

* the stream model's featurisation (:data:`~training.families.stream.STREAM_OPTIONS`:
  counters fading by 0.8 beside a 0.97 context chain, tracks let go after 3
  keyframes, trees grown on chained streams beside the demos);
* compact forests: ``trees`` and ``min_samples_leaf`` chosen on the folds'
  validation demos against size (``scripts/decode_study.py``); the fading chains'
  forests draw a tenth of their 2,174 features at each split (``max_features``; the
  segment forest the square root of its 1,087, ``segment_max_features``): on the
  validation folds, 3 seeds, carried keyframe +1.3, edit +1.3, cut keyframe +1.4,
  window_bal +1.4, single demos +0.8 against the square root (a twentieth: none; a
  fifth: single demos −0.5);
* a track that touches a new partner at every keyframe (five contact onsets or more,
  with four partners or more, 1.5 keyframes a contact or less: ``erratic_onsets``) read
  as no track, served but not trained on: the training demos' spurious copies keep
  their ghost, so the trees still read a scene before its ghost is known;
* not ``spurious_streams``: a spurious copy of each training stream took the
  spurious object's cost on validation demos from 5.0 points to -1.3, but lost
  5 keyframe and 6 edit points on the validation streams
  (``decode_study.py --spurious-study``);
* a segment chain (``segment_chain``; :mod:`scene_graph.segment_chain`): the plain
  chain of the ``chain`` model beside the fading ones, restarted where the scene's
  tracks turn over (:mod:`scene_graph.turnover`; and where four tracks came, or
  four went, at once, ``turnover_one_way``, or two came and went with no hand in
  view, ``turnover_handless``: both served but not trained on, so that the
  training segments that span a boundary teach the forest what the served ones
  that span a missed boundary look like), read by a forest of its own
  (``segment_trees`` of leaf ``segment_leaf``); the recognition head answers the
  product of that forest's answer and the stream forest's to the power
  ``stream_weight`` (in the ONNX graph). A single demo is then read as the chain
  model reads it, and a stream's segment from where it began;
* the recognition answer decoded into segments (``switch_cost`` and
  ``switch_rule``, stored in the spec as ``segments``; :mod:`scene_graph.segments`):
  the answer changes where a keyframe's leader beats it by 0.4 nats (the margin
  rule: the segment forest's answer already holds the segment's evidence), a new
  segment where the segment chain restarts, each answer saying where its segment
  began and which one ended last; a segment's first three keyframes *settle*
  (``settle_keyframes``, ``settle_cost``: a lead of 1 nat to change the answer there),
  and in its first four (``young_keyframes``) an action does not take the answer where
  held-out training demos found it right less than 0.4 of the time at that age
  (``reliability_floor``; :mod:`training.families.reliability`: *pushing*, read off a
  hand that moves an object before the action shows what for, starts many false
  segments there).

The segment chain, its forest's size and ``stream_weight`` were chosen on the
folds' validation demos and streams (``scripts/turnover_study.py``; results/
segment-design.md, session 10); the margin rule and its ``stream_weight`` of 0.25
in session 11 (``scripts/segment_study.py``, 3 seeds: +2.0 points of single demos,
+1.7 of carried F1@25 for 1.2 of edit); the one-way and hand-less restarts, settling and
the erratic tracks in session 12; the young reliabilities in session 13 (results/
segment-design.md).
"""

from __future__ import annotations

from typing import Any

from training.families.stream import STREAM_OPTIONS

SEGMENT_OPTIONS: dict[str, Any] = {
    **STREAM_OPTIONS,
    "trees": 30,
    "min_samples_leaf": 5,
    "max_features": 0.1,
    "segment_max_features": "sqrt",
    "switch_cost": 0.4,
    "switch_rule": "margin",
    "segment_chain": True,
    "segment_trees": 60,
    "segment_leaf": 3,
    "stream_weight": 0.25,
    "turnover_one_way": 4,
    "turnover_handless": 2,
    "extra_restarts_in_training": False,
    "settle_keyframes": 3,
    "settle_cost": 1.0,
    "erratic_onsets": 5,
    "erratic_in_training": False,
    "young_keyframes": 4,
    "reliability_floor": 0.4,
}
