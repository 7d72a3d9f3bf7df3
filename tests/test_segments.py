"""The segment decoder (scene_graph/segments.py): steady inside a segment, boundaries placed
where they happened, one step folded the same way by training and the service."""

from __future__ import annotations

import numpy as np
import pytest

from scene_graph.chain_spec import ChainSpec
from scene_graph.segments import SegmentDecoder, SegmentDecoding

K = 4
NO_END = [-1, -1, -1]  # the columns of the ended segment while none has ended


def rows(*runs: tuple[int, int], sure: float = 0.85) -> np.ndarray:
    """Probabilities [T, K]: ``(action, keyframes)`` runs, each keyframe favouring its action."""
    out = []
    for action, length in runs:
        row = np.full(K, (1 - sure) / (K - 1), dtype=np.float32)
        row[action] = sure
        out += [row] * length
    return np.stack(out)


def decoder(cost: float = 3.0) -> SegmentDecoder:
    return SegmentDecoder(SegmentDecoding(switch_cost=cost), K)


def fold(dec: SegmentDecoder, p: np.ndarray) -> list[np.ndarray]:
    states, state = [], dec.initial_state()
    for row in p:
        state = dec.step(state, row)
        states.append(state)
    return states


def test_one_action_is_one_segment_from_the_first_keyframe() -> None:
    dec = decoder()
    states = fold(dec, rows((2, 12)))
    assert all(list(dec.columns(s)) == [2, 0, *NO_END] for s in states)


def test_a_boundary_found_late_is_placed_where_it_happened() -> None:
    dec = decoder()
    p = rows((1, 10), (3, 10))
    actions, starts = dec.decode(p)[:, :2].T
    switched = int(np.flatnonzero(actions == 3)[0])
    assert 10 < switched <= 13  # needs evidence: C = 3 nats over log(0.85/0.05) ≈ 2.8 each
    assert list(actions[:switched]) == [1] * switched and set(actions[switched:]) == {3}
    assert set(starts[switched:]) == {10}  # the segment began at keyframe 10, not when seen
    assert list(dec.columns(fold(dec, p)[-1])) == [3, 10, 1, 0, 9]  # 1 ended at 9, 3 since 10


def test_a_flicker_does_not_change_the_answer_but_argmax_would() -> None:
    p = rows((0, 8), (2, 1), (0, 8))
    actions, starts = decoder().decode(p)[:, :2].T
    assert set(actions) == {0} and set(starts) == {0}
    assert set(p.argmax(axis=1)) == {0, 2}


def test_a_higher_switch_cost_switches_later_never_earlier() -> None:
    p = rows((1, 10), (3, 10), sure=0.6)
    firsts = [int(np.flatnonzero(decoder(c).decode(p)[:, 0] == 3)[0]) for c in (0.5, 2, 4, 8)]
    assert firsts == sorted(firsts) and firsts[0] < firsts[-1]


@pytest.mark.parametrize("rule", ["sticky", "margin", "settling"])
def test_decode_is_the_fold_of_step_and_the_state_survives_float32_transport(rule: str) -> None:
    dec = {"sticky": decoder(), "margin": margin(0.4), "settling": settling(0.4, 3, 1.5)}[rule]
    rng = np.random.default_rng(3)
    p = rng.dirichlet(np.ones(K) * 0.5, size=200).astype(np.float32)
    fresh, restarts = rng.random(len(p)) > 0.1, rng.random(len(p)) < 0.05
    decoded = dec.decode(p, fresh, restarts)
    assert len(set(decoded[:, 0])) > 2  # (it switches)
    state = dec.initial_state()
    for t, row in enumerate(p):
        state = dec.step(state, row, bool(fresh[t]), bool(restarts[t]))
        state = np.frombuffer(state.tobytes(), dtype=np.float32).copy()
        dec.check_state(state, read=t + 1)
        action, since, ended, start, end = dec.columns(state)
        assert list(decoded[t]) == [action, since, ended, start, end]
        if ended >= 0:  # segments are ordered and touch
            assert end == since - 1 and start <= end


def test_a_keyframe_that_brings_no_new_evidence_is_counted_but_not_scored() -> None:
    dec = decoder()
    p = rows((1, 6), (3, 4), sure=0.6)
    once = dec.decode(p)
    twice = dec.decode(np.repeat(p, 2, axis=0), np.tile([True, False], len(p)))
    # each keyframe sent twice: the same actions, where they changed; indices in keyframes
    assert list(twice[1::2, 0]) == list(once[:, 0]) == list(twice[::2, 0])
    assert set(twice[np.flatnonzero(twice[:, 0] == 3), 1]) == {2 * int(once[-1, 1])}
    first = dec.step(dec.initial_state(), p[0])
    counted = dec.step(first, p[1], fresh=False)
    assert counted[-6] == 2 and np.array_equal(counted[:-6], first[:-6])
    assert list(dec.decode(np.repeat(p, 2, axis=0))[:, 0]) != list(twice[:, 0])  # as if new
    with pytest.raises(ValueError, match="3 flags for 10 keyframes"):
        dec.decode(p, np.ones(3, dtype=bool))


def test_a_restart_begins_a_segment_from_its_own_evidence() -> None:
    dec = decoder()
    p = rows((1, 12), (3, 4), sure=0.6)
    restarts = np.zeros(len(p), dtype=bool)
    restarts[12] = True
    late = dec.decode(p)
    now = dec.decode(p, restarts=restarts)
    assert int(np.flatnonzero(late[:, 0] == 3)[0]) > 12  # the old segment's evidence holds on
    assert list(now[12:, 0]) == [3] * 4 and set(now[12:, 1]) == {12}
    assert list(now[-1]) == [3, 12, 1, 0, 11]
    same = dec.decode(rows((1, 16), sure=0.6), restarts=restarts)
    assert set(same[:, 1]) == {0} and set(same[:, 2]) == {-1}  # the same action goes on
    with pytest.raises(ValueError, match="restarts: 2 flags for 16 keyframes"):
        dec.decode(p, restarts=np.ones(2, dtype=bool))


def test_bad_states_and_rows_are_refused_by_name() -> None:
    dec = decoder()
    with pytest.raises(ValueError, match="float32 \\[14\\]"):
        dec.check_state(np.zeros(13, dtype=np.float32), "sequence state")
    nan = dec.initial_state()
    nan[0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        dec.check_state(nan)
    bad = dec.initial_state()
    bad[-6] = 2.5
    with pytest.raises(ValueError, match="not a segment decoder's state"):
        dec.check_state(bad)
    with pytest.raises(ValueError, match="\\[4\\] probabilities"):
        dec.step(dec.initial_state(), np.ones(3))
    with pytest.raises(ValueError, match="no keyframe yet"):
        dec.columns(dec.initial_state())
    with pytest.raises(ValueError, match="has read 1 keyframes, the sequence 2"):
        dec.check_state(dec.step(dec.initial_state(), np.full(K, 0.25)), "state", read=2)


def test_the_decoding_is_part_of_the_stored_spec() -> None:
    spec = ChainSpec(
        object_labels=["Hand", "Knife"],
        relations=["touching"],
        segments=SegmentDecoding(switch_cost=2.5),
    )
    again = ChainSpec.model_validate_json(spec.model_dump_json())
    assert again.segments == SegmentDecoding(switch_cost=2.5, floor=0.02)
    with pytest.raises(ValueError, match="switch_cost"):
        ChainSpec.model_validate({**spec.model_dump(), "segments": {"switch_cost": 0}})
    with pytest.raises(ValueError, match="rule"):
        ChainSpec.model_validate({**spec.model_dump(), "segments": {"switch_cost": 1, "rule": "x"}})
    # a spec stored before the rule existed decodes as it did: the sticky filter
    stored = {**spec.model_dump(), "segments": {"switch_cost": 2.5, "floor": 0.02}}
    assert ChainSpec.model_validate(stored).segments.rule == "sticky"  # type: ignore[union-attr]


def margin(cost: float) -> SegmentDecoder:
    return SegmentDecoder(SegmentDecoding(switch_cost=cost, rule="margin"), K)


def test_the_margin_rule_switches_on_a_keyframe_s_lead_alone_and_begins_the_segment_there() -> None:
    # (the leader's lead, log(0.85 / 0.05) = 2.83 nats, beats C = 2.5 but not C = 3)
    p = rows((1, 6), (3, 1), (1, 3), (3, 4))
    actions, starts = margin(2.5).decode(p)[:, :2].T
    assert list(actions) == [1] * 6 + [3] + [1] * 3 + [3] * 4  # no evidence is summed
    assert list(starts) == [0] * 6 + [6] + [7] * 3 + [10] * 4  # each at its switch
    assert set(margin(3.0).decode(p)[:, 0]) == {1}
    # a lead below C, however long, keeps the answer; the sticky rule sums it and switches
    close = np.tile(np.array([0.30, 0.40, 0.15, 0.15], dtype=np.float32), (12, 1))
    close[0] = [0.7, 0.1, 0.1, 0.1]
    assert set(margin(0.5).decode(close)[:, 0]) == {0}
    assert decoder(0.5).decode(close)[-1, 0] == 1
    # at a restart every class starts from its own evidence: no lead needed
    restart = np.zeros(len(close), dtype=bool)
    restart[5] = True
    assert list(margin(0.5).decode(close, restarts=restart)[:, 0]) == [0] * 5 + [1] * 7


def settling(cost: float, keyframes: int, settle_cost: float) -> SegmentDecoder:
    rule = SegmentDecoding(
        switch_cost=cost, rule="margin", settle_keyframes=keyframes, settle_cost=settle_cost
    )
    return SegmentDecoder(rule, K)


def test_a_young_segment_settles_the_answer_changes_there_only_on_a_larger_lead() -> None:
    # leads of log(0.7 / 0.1) = 1.95 nats: over C = 0.4, under the settling C' = 2.5
    p = rows((1, 1), (2, 2), (1, 1), (2, 6), sure=0.7)
    assert list(margin(0.4).decode(p)[:, 0]) == [1, 2, 2, 1, 2, 2, 2, 2, 2, 2]
    settled = settling(0.4, 3, 2.5).decode(p)
    # the first three keyframes after the start keep the first answer; the fourth may move
    assert list(settled[:, 0]) == [1, 1, 1, 1, 2, 2, 2, 2, 2, 2]
    assert list(settled[-1]) == [2, 4, 1, 0, 3]
    # a restart begins a young segment again: its first answer is its own leader, then it
    # settles for three fresh keyframes (a repeated keyframe does not age it)
    restarts = np.zeros(len(p), dtype=bool)
    restarts[4] = True
    p[4:] = rows((3, 1), (2, 5), sure=0.7)
    fresh = np.ones(len(p), dtype=bool)
    fresh[6] = False
    again = settling(0.4, 3, 2.5).decode(p, fresh, restarts)
    assert list(again[:, 0]) == [1, 1, 1, 1, 3, 3, 3, 3, 3, 2]
    assert list(margin(0.4).decode(p, fresh, restarts)[:, 0])[4:] == [3, 2, 2, 2, 2, 2]


def test_settling_is_stored_with_the_rule_and_refused_without_it() -> None:
    rule = SegmentDecoding(switch_cost=0.4, rule="margin", settle_keyframes=2, settle_cost=1.0)
    assert SegmentDecoding.model_validate_json(rule.model_dump_json()) == rule
    assert SegmentDecoder(rule, K).state_size == margin(0.4).state_size + 1
    with pytest.raises(ValueError, match="settle_keyframes needs the margin rule"):
        SegmentDecoding(switch_cost=2.5, settle_keyframes=2, settle_cost=1.0)
    with pytest.raises(ValueError, match="given together"):
        SegmentDecoding(switch_cost=0.4, rule="margin", settle_keyframes=2)
    dec = SegmentDecoder(rule, K)
    state = dec.step(dec.initial_state(), np.full(K, 0.25))
    state[2 * K] = -1
    with pytest.raises(ValueError, match="segment age -1"):
        dec.check_state(state)


def gated(young: int, unreliable: dict[int, list[int]], floor: float = 0.5) -> SegmentDecoder:
    """The margin rule at C = 0.4 where each action of ``unreliable`` was right 0.2 of the
    time at the ages listed, every other one 0.9."""
    table = [[0.9] * young for _ in range(K)]
    for action, ages in unreliable.items():
        for age in ages:
            table[action][age] = 0.2
    rule = SegmentDecoding(
        switch_cost=0.4,
        rule="margin",
        young_keyframes=young,
        young_reliability=table,
        reliability_floor=floor,
    )
    return SegmentDecoder(rule, K)


def test_an_unreliable_action_does_not_take_a_young_segment_s_answer() -> None:
    # action 3 leads from a restart at keyframe 4 on: it was right 0.2 of the time in a
    # segment's first three keyframes, so the answer stays 1 until the segment is 3 old
    p = rows((1, 4), (3, 6))
    restarts = np.zeros(len(p), dtype=bool)
    restarts[4] = True
    assert list(margin(0.4).decode(p, None, restarts)[:, 0]) == [1] * 4 + [3] * 6
    held = gated(4, {3: [0, 1, 2]}).decode(p, None, restarts)
    assert list(held[:, 0]) == [1] * 7 + [3] * 3
    assert list(held[-1]) == [3, 7, 1, 0, 6]
    # a repeated keyframe does not age the segment; a reliable action takes over at once
    fresh = np.ones(len(p), dtype=bool)
    fresh[5] = False
    assert list(gated(4, {3: [0, 1, 2]}).decode(p, fresh, restarts)[:, 0]) == [1] * 8 + [3] * 2
    assert list(gated(4, {2: [0, 1, 2, 3]}).decode(p, None, restarts)[:, 0]) == [1] * 4 + [3] * 6
    # at the floor itself an action is reliable enough; the sequence's first answer is its
    # leader whatever its age's share (there is no answer to keep)
    assert list(gated(4, {3: [0, 1, 2]}, floor=0.2).decode(p, None, restarts)[:, 0]) == (
        [1] * 4 + [3] * 6
    )
    assert gated(4, {1: [0, 1, 2, 3]}).decode(p)[0, 0] == 1


def test_gating_folds_the_same_in_step_and_decode() -> None:
    dec = gated(5, {0: [0, 1, 2], 2: [1, 3, 4]})
    rng = np.random.default_rng(5)
    p = rng.dirichlet(np.ones(K) * 0.5, size=300).astype(np.float32)
    fresh, restarts = rng.random(len(p)) > 0.1, rng.random(len(p)) < 0.08
    decoded = dec.decode(p, fresh, restarts)
    assert not np.array_equal(decoded, margin(0.4).decode(p, fresh, restarts))
    state = dec.initial_state()
    for t, row in enumerate(p):
        state = dec.step(state, row, bool(fresh[t]), bool(restarts[t]))
        state = np.frombuffer(state.tobytes(), dtype=np.float32).copy()
        dec.check_state(state, read=t + 1)
        assert list(decoded[t]) == list(dec.columns(state))


def test_young_reliability_is_stored_with_the_rule_and_refused_when_malformed() -> None:
    rule = gated(2, {1: [0]}).decoding
    assert SegmentDecoding.model_validate_json(rule.model_dump_json()) == rule
    assert SegmentDecoder(rule, K).state_size == margin(0.4).state_size + 1
    base = {"switch_cost": 0.4, "rule": "margin", "young_keyframes": 2}
    with pytest.raises(ValueError, match="given together"):
        SegmentDecoding.model_validate({**base, "reliability_floor": 0.5})
    table = [[0.5, 0.5]] * K
    with pytest.raises(ValueError, match="young_keyframes needs the margin rule"):
        SegmentDecoding.model_validate(
            {**base, "rule": "sticky", "young_reliability": table, "reliability_floor": 0.5}
        )
    with pytest.raises(ValueError, match=r"young_reliability\[1\] has 3 ages"):
        SegmentDecoding.model_validate(
            {**base, "young_reliability": [[0.5, 0.5], [0.5] * 3], "reliability_floor": 0.5}
        )
    with pytest.raises(ValueError, match=r"young_reliability\[0\] holds a share outside"):
        SegmentDecoding.model_validate(
            {**base, "young_reliability": [[1.5, 0.5]], "reliability_floor": 0.5}
        )
    with pytest.raises(ValueError, match="model has 4 classes"):
        SegmentDecoder(
            SegmentDecoding.model_validate(
                {**base, "young_reliability": [[0.5, 0.5]] * 3, "reliability_floor": 0.5}
            ),
            K,
        )
