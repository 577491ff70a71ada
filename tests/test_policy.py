"""The phase_mlp policy: registration, architecture, processors, loading, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature, PreTrainedConfig
from lerobot.policies import get_policy_class, make_pre_post_processors

from lerobot_phasecure.engine.phases import NUM_PHASES
from lerobot_phasecure.policies.phase_mlp.configuration_phase_mlp import PhaseMLPConfig
from lerobot_phasecure.policies.phase_mlp.modeling_phase_mlp import PhaseMLPPolicy
from lerobot_phasecure.policies.phase_mlp.processor_phase_mlp import make_phase_mlp_pre_post_processors

STATE_DIM, ACTION_DIM = 7, 4


def make_config(**overrides) -> PhaseMLPConfig:
    config = PhaseMLPConfig(device="cpu", push_to_hub=False, **overrides)
    config.input_features = {
        "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,)),
        "observation.phase": PolicyFeature(type=FeatureType.STATE, shape=(1,)),
    }
    config.output_features = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))}
    return config


def make_stats() -> dict:
    return {
        "observation.state": {"mean": np.full(STATE_DIM, 1.0), "std": np.full(STATE_DIM, 2.0)},
        # Present in a dataset's stats.json; must not be applied.
        "observation.phase": {
            "mean": np.array([1.5]),
            "std": np.array([1.1]),
            "min": np.array([0.0]),
            "max": np.array([3.0]),
        },
        "action": {"min": np.full(ACTION_DIM, -0.5), "max": np.full(ACTION_DIM, 1.5)},
    }


def test_registered_with_lerobot_factory():
    import lerobot_policy_phasecure  # noqa: F401 - what LeRobot's plugin discovery imports

    assert "phase_mlp" in PreTrainedConfig.get_known_choices()
    assert PreTrainedConfig.get_choice_class("phase_mlp") is PhaseMLPConfig
    assert get_policy_class("phase_mlp") is PhaseMLPPolicy


def test_architecture_is_the_papers():
    config = make_config()
    policy = PhaseMLPPolicy(config, dataset_stats={}, dataset_meta=None)  # make_policy's kwargs
    linears = [m for m in policy.mlp if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [
        (STATE_DIM + NUM_PHASES, 256),
        (256, 256),
        (256, ACTION_DIM),
    ]
    assert isinstance(policy.mlp[-1], torch.nn.Tanh)
    optimizer = config.get_optimizer_preset()
    assert (optimizer.type, optimizer.lr, optimizer.weight_decay) == ("adam", 1e-3, 1e-4)
    assert isinstance(optimizer.build(policy.get_optim_params()), torch.optim.Adam)
    assert config.get_scheduler_preset() is None


def test_phase_is_one_hot_and_conditions_the_action():
    torch.manual_seed(0)
    policy = PhaseMLPPolicy(make_config())
    state = torch.randn(1, STATE_DIM).repeat(NUM_PHASES, 1)
    phase = torch.arange(NUM_PHASES).reshape(-1, 1)
    x = policy.model_input({"observation.state": state, "observation.phase": phase})
    assert torch.equal(x[:, STATE_DIM:], torch.eye(NUM_PHASES))
    action = policy.select_action({"observation.state": state, "observation.phase": phase})
    assert action.shape == (NUM_PHASES, ACTION_DIM)
    assert action.abs().max() < 1  # tanh range
    assert not torch.allclose(action[0], action[1])  # same state, different phase
    # A flat phase (B,) as LeRobot's collate makes it and an unbatched observation both work.
    assert torch.equal(policy.model_input({"observation.state": state, "observation.phase": phase.flatten()}), x)
    single = policy.select_action({"observation.state": state[0], "observation.phase": torch.tensor([2])})
    assert torch.allclose(single[0], action[2], atol=1e-6)


def test_preprocessor_normalises_state_and_action_but_not_phase():
    config = make_config()
    pre, post = make_phase_mlp_pre_post_processors(config, dataset_stats=make_stats())
    batch = {
        "observation.state": torch.full((3, STATE_DIM), 5.0),
        "observation.phase": torch.tensor([0, 2, 3]),
        "action": torch.full((3, ACTION_DIM), 1.5),
    }
    out = pre(batch)
    assert torch.allclose(out["observation.state"], torch.full((3, STATE_DIM), 2.0))  # (5 - 1) / 2
    assert torch.equal(out["observation.phase"], torch.tensor([0, 2, 3]))
    assert torch.allclose(out["action"], torch.ones(3, ACTION_DIM))  # max -> +1
    assert torch.allclose(post(torch.zeros(3, ACTION_DIM)), torch.full((3, ACTION_DIM), 0.5))  # mid-range


def test_constant_state_channels_are_centred_not_amplified():
    config = make_config()
    stats = make_stats()
    stats["observation.state"]["std"] = np.array([2.0, 0.0, 1e-9, 2.0, 2.0, 2.0, 2.0])
    pre, _ = make_phase_mlp_pre_post_processors(config, dataset_stats=stats)
    state = torch.full((1, STATE_DIM), 1.0 + 1e-6)  # the mean plus simulator jitter
    out = pre({"observation.state": state, "observation.phase": torch.tensor([0])})["observation.state"]
    assert out.abs().max() < 1e-2


def test_forward_loss_and_per_sample_loss():
    torch.manual_seed(0)
    policy = PhaseMLPPolicy(make_config())
    batch = {
        "observation.state": torch.randn(8, STATE_DIM),
        "observation.phase": torch.randint(0, NUM_PHASES, (8,)),
        "action": torch.rand(8, ACTION_DIM) * 2 - 1,
    }
    loss, info = policy.forward(batch)
    per_sample, _ = policy.forward(batch, reduction="none")
    assert loss.ndim == 0 and per_sample.shape == (8,)
    assert torch.allclose(per_sample.mean(), loss)
    assert info["loss"] == pytest.approx(loss.item())
    # The in-process trainer's path: input assembled once, then the same loss.
    same, _ = policy.loss(policy.model_input(batch), batch["action"])
    assert torch.equal(same, loss)
    loss.backward()
    assert all(p.grad is not None for p in policy.parameters())


def test_save_and_load_round_trip(tmp_path):
    torch.manual_seed(0)
    config = make_config()
    policy = PhaseMLPPolicy(config)
    pre, post = make_phase_mlp_pre_post_processors(config, dataset_stats=make_stats())
    policy.save_pretrained(tmp_path)
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)

    loaded = PhaseMLPPolicy.from_pretrained(tmp_path)
    via_factory = get_policy_class(PreTrainedConfig.from_pretrained(tmp_path).type).from_pretrained(tmp_path)
    pre2, post2 = make_pre_post_processors(loaded.config, pretrained_path=str(tmp_path))
    obs = {"observation.state": torch.randn(STATE_DIM), "observation.phase": torch.tensor([1])}
    expected = post(policy.select_action(pre(dict(obs))))
    assert torch.allclose(post2(loaded.select_action(pre2(dict(obs)))), expected)
    assert torch.allclose(post2(via_factory.select_action(pre2(dict(obs)))), expected)
    assert torch.equal(pre2(dict(obs))["observation.phase"], torch.tensor([1]))


def test_phase_outside_the_four_phases_is_a_clear_error():
    policy = PhaseMLPPolicy(make_config())
    state = torch.zeros(2, STATE_DIM)
    for bad in (torch.tensor([0, 4]), torch.tensor([-1, 0])):
        with pytest.raises(ValueError, match=r"outside 0\.\.3"):
            policy.select_action({"observation.state": state, "observation.phase": bad})
    with pytest.raises(ValueError, match="no phase index"):
        policy.select_action({"observation.state": state})


def test_missing_features_are_clear_errors():
    config = make_config()
    del config.input_features["observation.phase"]
    with pytest.raises(ValueError, match="needs the per-frame phase index 'observation.phase'"):
        PhaseMLPPolicy(config)
    config = make_config()
    del config.input_features["observation.state"]
    with pytest.raises(ValueError, match="at least one state feature"):
        PhaseMLPPolicy(config)
    config = make_config()
    config.output_features = {}
    with pytest.raises(ValueError, match="needs an 'action' output"):
        PhaseMLPPolicy(config)


def test_checkpoint_of_another_policy_type_is_a_clear_error(tmp_path):
    from lerobot.policies.act.configuration_act import ACTConfig

    act = ACTConfig(device="cpu", push_to_hub=False)
    act._save_pretrained(tmp_path)
    with pytest.raises(ValueError, match="holds a 'act' policy, not a 'phase_mlp' one"):
        PhaseMLPPolicy.from_pretrained(tmp_path)
    with pytest.raises(TypeError, match="needs a PhaseMLPConfig"):
        PhaseMLPPolicy(act)
    assert json.loads((tmp_path / "config.json").read_text())["type"] == "act"
