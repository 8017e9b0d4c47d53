from pathlib import Path

import numpy as np
import pytest
import torch

from core.policy.controller import ExpertController, LowLevelController
from core.policy.evaluate import evaluate_policy
from core.policy.features import policy_features
from core.policy.imitation import ImitationConfig, train_policy
from core.policy.learned import MODELS_ENV_VAR, PolicyController, load_controller, models_dir
from core.policy.network import NumpyMLP, PolicyNet
from core.tasks import make_env


def test_numpy_forward_matches_torch() -> None:
    torch.manual_seed(0)
    net = PolicyNet(7, (16, 16))
    net.fit_normaliser(torch.randn(50, 7) * 3 + 1)
    x = np.random.default_rng(0).normal(size=7)
    expected = net(torch.as_tensor(x, dtype=torch.float32).unsqueeze(0))[0].detach().numpy()
    assert np.allclose(NumpyMLP(net)(x), expected, atol=1e-5)


def test_ensemble_averages_its_members_and_round_trips() -> None:
    torch.manual_seed(0)
    net = PolicyNet(7, (16, 16), members=3)
    net.fit_normaliser(torch.randn(50, 7) * 3 + 1)
    x = torch.randn(4, 7)
    outs = net.member_outputs(x)
    assert outs.shape == (3, 4, 3)
    assert not torch.allclose(outs[0], outs[1])  # independently initialised
    assert torch.allclose(net(x), outs.mean(dim=0))
    xi = x[0].double().numpy()
    assert np.allclose(NumpyMLP(net)(xi), net(x[:1])[0].detach().numpy(), atol=1e-5)
    loaded = PolicyNet.from_checkpoint(net.to_checkpoint())
    assert loaded.members == 3 and torch.allclose(loaded(x), net(x))
    # A single-network checkpoint (no "members" in its config) still loads.
    single = PolicyNet(7, (16, 16)).to_checkpoint()
    del single["config"]["members"]
    assert PolicyNet.from_checkpoint(single).members == 1
    with pytest.raises(ValueError, match="members"):
        PolicyNet(7, (16,), members=0)


def test_bad_shapes_raise_with_the_shapes() -> None:
    with pytest.raises(ValueError, match=r"\(5,\)"):
        policy_features("wipe", np.zeros(5), 0.8)
    with pytest.raises(ValueError, match="task"):
        policy_features("lift", np.zeros(27), 0.8)
    with pytest.raises(ValueError, match=r"\(3, 4\)"):
        PolicyNet(7)(torch.zeros(3, 4))


def test_missing_checkpoint_says_how_to_make_it(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="coachlab pretrain --task wipe"):
        load_controller("wipe", tmp_path)


def test_models_dir_env_var(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(MODELS_ENV_VAR, str(tmp_path))
    assert models_dir() == tmp_path
    assert models_dir(tmp_path / "x") == tmp_path / "x"


def test_tiny_wipe_policy_imitates_and_round_trips(tmp_path: Path) -> None:
    cfg = ImitationConfig(expert_episodes=40, dagger_rounds=1, dagger_episodes=20, epochs=25)
    result = train_policy("wipe", cfg)
    controller = PolicyController("wipe", result.net)
    controller.save(tmp_path / "wipe_policy.pt")
    loaded = load_controller("wipe", tmp_path)
    check: LowLevelController = loaded  # satisfies the Protocol
    env = make_env("wipe")
    obs, _ = env.reset(seed=3)
    assert np.allclose(check.action(env, obs, 0.8), controller.action(env, obs, 0.8))
    stats = evaluate_policy("wipe", loaded, episodes=8, seed=123)
    # A tiny policy (seconds of training) heads for the goal; the full one (pretrain) reaches it.
    assert stats["policy_mean_final_distance"] < 0.06
    assert stats["in_band_of_contact"] >= 0.8
    expert = evaluate_policy("wipe", ExpertController(), episodes=3, seed=123)
    assert expert["policy_success_rate"] == expert["expert_success_rate"]


def test_pretrained_checkpoint_meets_the_bar_if_present() -> None:
    try:
        controller = load_controller("wipe")
    except FileNotFoundError:
        pytest.skip("no pretrained wipe policy in models/")
    stats = evaluate_policy("wipe", controller, episodes=10, seed=777)
    assert stats["policy_success_given_expert"] >= 0.9
    assert stats["in_band_of_contact"] >= 0.8


@pytest.mark.slow
def test_pretrained_push_checkpoint_meets_the_bar_if_present() -> None:
    try:
        controller = load_controller("push")
    except FileNotFoundError:
        pytest.skip("no pretrained push policy in models/")
    stats = evaluate_policy("push", controller, episodes=20, seed=777)
    assert stats["policy_success_given_expert"] >= 0.9
