"""`load_reward` on hand-made checkpoints: the values of the server's own unit tests
(server/src/irl/nets.rs, obs_norm.rs), both bounds, normalisation, inputs, the shapes,
and the refusals. The match with the server's numbers on a trained reward is in
test_checkpoints_e2e.py."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from safetensors.numpy import save_file

import stirl

# nets.rs reward_net_matches_a_hand_computed_value: fc1 identity, fc2 [[1, -1], [0, 2]]
# with bias (0, -1), fc3 (1, 1) with bias 0.5.
HAND = {
    "fc1.weight": np.eye(2, dtype=np.float32),
    "fc1.bias": np.zeros(2, np.float32),
    "fc2.weight": np.array([[1, -1], [0, 2]], np.float32),
    "fc2.bias": np.array([0, -1], np.float32),
    "fc3.weight": np.array([[1, 1]], np.float32),
    "fc3.bias": np.array([0.5], np.float32),
}


def checkpoint(folder, tensors=HAND, obs_dim=2, **reward):
    folder.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(folder / "reward.safetensors"))
    manifest = {"job_id": "j-1", "env": "stirl/PointMaze-v0", "obs_dim": obs_dim, "act_dim": 2}
    manifest["reward"] = {"algorithm": "st-irl", "hidden": 2, "iteration": 1, **reward}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return folder


def test_the_hand_computed_values_with_each_bound(tmp_path):
    states = np.array([[3.0, 1.0], [100.0, 0.0]])
    # s = (3, 1): relu((2, 1)) summed + 0.5 = 3.5. s = (100, 0): 100.5, past the bound.
    clamped = stirl.load_reward(checkpoint(tmp_path / "old"))  # no `bound`: clamp
    assert clamped.bound == "clamp"
    assert clamped(states).tolist() == [3.5, 10.0]
    tanh = stirl.load_reward(checkpoint(tmp_path / "tanh", bound="tanh"))
    np.testing.assert_allclose(tanh(states), 10 * np.tanh(np.array([3.5, 100.5]) / 10), rtol=1e-6)
    assert tanh(states).dtype == np.float32


def test_states_are_normalised_then_restricted_to_the_inputs(tmp_path):
    norm = {"mean": [1.0, 0.0, -2.0, 5.0], "std": [0.5, 1.0, 4.0, 0.0]}
    reward = stirl.load_reward(checkpoint(tmp_path / "c", obs_dim=4, inputs=[0, 2], obs_norm=norm))
    # (2, 9, 2, 5) normalises to (2, 9, 1, 0): inputs 0 and 2 give (2, 1) → relu((1, 1)) + 0.5.
    # Coordinate 3's std of 0 is floored at 1e-6 (obs_norm.rs), so it stays finite.
    assert reward(np.array([2.0, 9.0, 2.0, 5.0])) == pytest.approx(2.5)
    assert reward(np.array([2.0, -7.0, 2.0, 5.0])) == pytest.approx(2.5), "coordinate 1 is not read"


def test_shapes_follow_the_states(tmp_path):
    reward = stirl.load_reward(checkpoint(tmp_path / "c"))
    assert reward(np.zeros(2)).shape == ()
    assert reward(np.zeros((5, 2))).shape == (5,)
    assert reward(np.zeros((3, 7, 2))).shape == (3, 7)
    with pytest.raises(ValueError, match="expected states of width 2, got shape"):
        reward(np.zeros(3))


@pytest.mark.parametrize(
    "edit, message",
    [
        ({"bound": "sigmoid"}, "unknown reward bound `sigmoid`; expected clamp or tanh"),
        ({"inputs": [0, 2]}, "reward inputs [0, 2] reach past 2-wide observations"),
        (
            {"obs_norm": {"mean": [0.0], "std": [1.0]}},
            "obs_norm holds 1 means and 1 stds for 2-wide",
        ),
    ],
)
def test_manifests_that_do_not_fit_are_refused(tmp_path, edit, message):
    with pytest.raises(stirl.CheckpointError, match=re.escape(message)):
        stirl.load_reward(checkpoint(tmp_path / "c", **edit))


def test_tensors_that_do_not_fit_are_refused(tmp_path):
    with pytest.raises(stirl.CheckpointError, match="holds `critic.weight`, which the reward net"):
        stirl.load_reward(
            checkpoint(tmp_path / "a", {**HAND, "critic.weight": np.eye(2, dtype=np.float32)})
        )
    narrow = {**HAND, "fc1.weight": np.eye(2, 3, dtype=np.float32)}
    with pytest.raises(
        stirl.CheckpointError, match=r"fc1.weight is \(2, 3\), but its input is 2 wide"
    ):
        stirl.load_reward(checkpoint(tmp_path / "b", narrow))
    with pytest.raises(stirl.CheckpointError, match="cannot read reward.safetensors"):
        stirl.load_reward(tmp_path)
    with pytest.raises(FileNotFoundError, match="no such checkpoint folder, and not a job"):
        stirl.load_reward("runs/j-1/checkpoints/step-1")
