"""TemporalGNet: the step interface, causality, and step-by-step == whole-demo outputs."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from training.data.maniac import ACTIONS, load_maniac, maniac_spec
from training.data.step_windows import StepSequence, collate_sequences, make_step_sequences
from training.model.temporal import TemporalConfig, TemporalGNet


def _model(spec_features: int, edge_types: int, members: int = 1) -> TemporalGNet:
    torch.manual_seed(0)
    config = TemporalConfig(
        in_channels=spec_features,
        num_recognition_classes=len(ACTIONS),
        num_prediction_classes=len(ACTIONS),
        num_edge_types=edge_types,
        members=members,
    )
    return TemporalGNet(config).eval()


def test_config_round_trips_and_names_the_state_size() -> None:
    config = TemporalConfig(in_channels=24, num_recognition_classes=8, num_prediction_classes=8)
    assert TemporalConfig.from_dict(config.to_dict()) == config
    assert config.state_size == config.recurrent_channels + config.embedding_channels
    three = TemporalConfig.from_dict({**config.to_dict(), "members": 3})
    assert three.state_size == 3 * config.state_size


@pytest.mark.parametrize("members", [1, 3])
def test_folded_steps_equal_the_whole_demo_pass(data_root: Path, members: int) -> None:
    spec = maniac_spec(position_features=True, relation_changes=True)
    demos = load_maniac(data_root)["test"][::4]
    sequences = make_step_sequences(demos, spec, list(ACTIONS))
    model = _model(spec.num_node_features, spec.num_edge_types, members)
    batch = collate_sequences(sequences)
    with torch.inference_mode():
        whole = model.forward_sequences(
            batch.x, batch.edge_index, batch.edge_type, batch.graph_sizes, batch.lengths
        )
        # All sequences stepped together (batch B), one keyframe at a time.
        state = torch.zeros(len(sequences), model.config.state_size)
        longest = max(len(s) for s in sequences)
        stepped: list[list[torch.Tensor]] = [[] for _ in sequences]
        for t in range(longest):
            alive = [i for i, s in enumerate(sequences) if t < len(s)]
            step = collate_sequences([_one(sequences[i], t) for i in alive])
            rec, pred, new = model.step(
                step.x, step.edge_index, step.edge_type, step.graph_sizes, state[alive]
            )
            state[alive] = new
            for row, i in enumerate(alive):
                stepped[i].append(torch.stack([rec[row], pred[row]]))
    folded = torch.cat([torch.stack(s) for s in stepped])  # [sum K, 2, C]
    assert folded.shape[0] == whole[0].shape[0]
    assert torch.max(torch.abs(folded[:, 0].exp() - whole[0].exp())) <= 1e-5
    assert torch.max(torch.abs(folded[:, 1].exp() - whole[1].exp())) <= 1e-5


def test_output_at_t_ignores_later_keyframes(data_root: Path) -> None:
    spec = maniac_spec(position_features=True, relation_changes=True)
    demo = load_maniac(data_root)["test"][0]
    [full] = make_step_sequences([demo], spec, list(ACTIONS))
    cut = len(full) // 2
    [prefix] = make_step_sequences(
        [
            type(demo)(
                demo.name,
                demo.split,
                type(demo.sequence)(keyframes=demo.sequence.keyframes[:cut]),
                demo.labels[:cut],
            )
        ],
        spec,
        list(ACTIONS),
    )
    model = _model(spec.num_node_features, spec.num_edge_types)
    with torch.inference_mode():
        a = collate_sequences([full])
        b = collate_sequences([prefix])
        whole = model.forward_sequences(a.x, a.edge_index, a.edge_type, a.graph_sizes, a.lengths)
        part = model.forward_sequences(b.x, b.edge_index, b.edge_type, b.graph_sizes, b.lengths)
    assert torch.allclose(whole[0][:cut], part[0], atol=1e-6)


def _one(sequence: StepSequence, t: int) -> StepSequence:
    return StepSequence(
        [sequence.windows[t]],
        sequence.recognition[t : t + 1],
        sequence.prediction[t : t + 1],
        sequence.name,
    )
