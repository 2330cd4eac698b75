"""A2C, A3C and ADQN: their maths, that they learn CartPole-v1, concurrency, determinism, checkpoints, CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from train import a2c, a3c, adqn
from train.a2c import nstep_returns
from train.adqn import action_gap_correction, double_q_targets, nstep_double_q_targets
from train.discrete import DiscretePolicy, RLConfig, build_model, checkpoints_of, make_env

# Settings that learn CartPole in seconds (Table 5.1's are for the coverage env: lr 1e-4, gamma 0.9).
# The asynchronous learners run one worker here so the learning checks are deterministic for their seed;
# concurrency has its own tests below.
CARTPOLE = {
    "a2c": {"lr": 7e-4, "gamma": 0.99, "update_every": 10, "workers": 8, "entropy_coef": 0.0, "episodes": 900},
    "a3c": {"lr": 1e-3, "gamma": 0.9, "update_every": 10, "workers": 1, "episodes": 300},
    "adqn": {"lr": 1e-3, "gamma": 0.9, "update_every": 5, "workers": 1, "target_update": 250, "q_loss": "huber",
             "lr_schedule": "linear", "episodes": 1200},
}
MODULES = {"a2c": a2c, "a3c": a3c, "adqn": adqn}


def cartpole(algo: str, out: Path, **overrides: object) -> RLConfig:
    settings = {"env": "CartPole-v1", "hidden": (64, 64), "seed": 0, **CARTPOLE[algo], **overrides}
    return RLConfig(algo=algo, output=str(out), **settings)


def mean_return(policy, cfg: RLConfig, episodes: int = 20) -> float:
    env = make_env(cfg)
    total = 0.0
    for i in range(episodes):
        obs, _ = env.reset(seed=10_000 + i)
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += reward
            done = terminated or truncated
    return total / episodes


def test_nstep_returns_by_hand():
    rewards = np.ones((3, 1))
    no_end = np.zeros((3, 1), dtype=bool)
    boot = np.full((3, 1), np.nan)
    boot[-1] = 4.0
    np.testing.assert_allclose(nstep_returns(rewards, no_end, boot, 0.5)[:, 0], [2.25, 2.5, 3.0])
    ended = no_end.copy()
    ended[1] = True  # the episode terminates after step 1; step 2 starts the next one
    np.testing.assert_allclose(nstep_returns(rewards, ended, boot, 0.5)[:, 0], [1.5, 1.0, 3.0])
    cut = boot.copy()
    cut[1] = 10.0  # truncated after step 1: continue from the value of its last observation
    np.testing.assert_allclose(nstep_returns(rewards, no_end, cut, 0.5)[:, 0], [1 + 0.5 * 6, 6.0, 3.0])


def test_double_q_target_selects_with_main_and_values_with_target():
    main, target = torch.nn.Linear(1, 2, bias=True), torch.nn.Linear(1, 2, bias=True)
    with torch.no_grad():
        main.weight.zero_(), target.weight.zero_()
        main.bias.copy_(torch.tensor([0.0, 1.0]))  # main prefers action 1
        target.bias.copy_(torch.tensor([5.0, 2.0]))  # target would prefer action 0 (plain DQN's max)
    y = double_q_targets(torch.tensor([1.0, 1.0]), torch.zeros(2, 1), torch.tensor([False, True]), main, target, 0.9)
    np.testing.assert_allclose(y.numpy(), [1.0 + 0.9 * 2.0, 1.0])


def test_nstep_double_q_targets_sum_rewards_to_the_rollout_or_episode_end():
    main, target = torch.nn.Linear(1, 2), torch.nn.Linear(1, 2)
    with torch.no_grad():
        main.weight.zero_(), target.weight.zero_()
        main.bias.copy_(torch.tensor([0.0, 1.0]))
        target.bias.copy_(torch.tensor([5.0, 2.0]))  # the double-Q value of every state: 2
    rewards, next_obs = torch.ones(4), torch.zeros(4, 1)
    never = torch.zeros(4, dtype=torch.bool)
    y = nstep_double_q_targets(rewards, next_obs, never, never, main, target, 0.5)
    np.testing.assert_allclose(y.numpy(), [1 + 0.5 * (1 + 0.5 * (1 + 0.5 * 2.0)), 1 + 0.5 * (1 + 0.5 * 2.0),
                                           1 + 0.5 * 2.0, 2.0], rtol=1e-6)
    ends = torch.tensor([False, True, False, False])  # step 1 ends an episode; step 2 starts the next
    truncated = nstep_double_q_targets(rewards, next_obs, never, ends, main, target, 0.5)
    np.testing.assert_allclose(truncated.numpy()[:2], [1 + 0.5 * 2.0, 2.0], rtol=1e-6)  # bootstraps at the cut
    terminated = nstep_double_q_targets(rewards, next_obs, ends, ends, main, target, 0.5)
    np.testing.assert_allclose(terminated.numpy(), [1.5, 1.0, 1 + 0.5 * 2.0, 2.0], rtol=1e-6)


def test_advantage_learning_lowers_only_the_non_greedy_actions_targets():
    main, target = torch.nn.Linear(1, 3), torch.nn.Linear(1, 3)
    with torch.no_grad():
        main.weight.zero_(), target.weight.zero_()
        main.bias.copy_(torch.tensor([0.0, 1.0, 0.5]))  # the main network's greedy action: 1
        target.bias.copy_(torch.tensor([4.0, 3.0, 1.0]))  # V(s) = Q_target(s, 1) = 3
    gap = action_gap_correction(torch.zeros(3, 1), torch.tensor([0, 1, 2]), main, target, 0.5)
    np.testing.assert_allclose(gap.numpy(), [0.5 * (3 - 4), 0.0, 0.5 * (3 - 1)])


def test_factored_head_sums_per_uav_terms_into_joint_actions():
    from mghdata.coverage.sim import decode_joint_action
    from train.discrete import FactoredJointHead

    head = FactoredJointHead(3, n_agents=4, n_moves=5)
    x = torch.randn(2, 3)
    joint = head(x)
    per_uav = head.linear(x).view(2, 4, 5)
    digits = decode_joint_action(np.arange(625), 4)
    expected = np.stack([[per_uav[b, np.arange(4), d].sum().item() for d in digits] for b in range(2)])
    np.testing.assert_allclose(joint.detach().numpy(), expected, rtol=1e-5, atol=1e-6)
    # As logits: a product of independent per-UAV categoricals.
    joint_p = torch.softmax(joint[0], -1).view(5, 5, 5, 5)  # axes: UAV 3, 2, 1, 0 (UAV 0 is the last digit)
    uav0 = torch.softmax(per_uav[0, 0], -1)
    torch.testing.assert_close(joint_p.sum((0, 1, 2)), uav0)


@pytest.mark.parametrize("algo", ["a2c", "a3c", "adqn"])
def test_learns_cartpole_well_above_random(algo, tmp_path):
    # CartPole-v0's 200-step limit: a learned policy's episodes would otherwise run to 500 steps.
    cfg = cartpole(algo, tmp_path / algo, env_options={"max_episode_steps": 200})
    rng = np.random.default_rng(0)
    random_return = mean_return(lambda obs: int(rng.integers(2)), cfg)
    run = MODULES[algo].train(cfg, progress=False)
    learned = mean_return(DiscretePolicy.load(run, deterministic=True), cfg)
    assert learned > 3 * random_return, (learned, random_return)
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == cfg.episodes and rows[-1]["moving_average"] > rows[0]["moving_average"]
    assert len(list((run / "checkpoints").glob("*.safetensors"))) == cfg.checkpoints


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["a2c", "a3c", "adqn"])
def test_solves_cartpole(algo, tmp_path):
    """The full "solved" check: average return of at least 195 over 100 consecutive episodes."""
    episodes = {"a2c": 1500, "a3c": 1500, "adqn": 2000}[algo]
    cfg = cartpole(algo, tmp_path / algo, episodes=episodes)
    run = MODULES[algo].train(cfg, progress=False)
    assert mean_return(DiscretePolicy.load(run, deterministic=True), cfg, episodes=100) >= 195


def test_a3c_workers_update_the_shared_model_concurrently(tmp_path):
    cfg = cartpole("a3c", tmp_path / "a3c", workers=3, episodes=150)
    run = a3c.train(cfg, progress=False)
    updates = json.loads((run / "summary.json").read_text())["worker_updates"]
    assert set(updates) == {"0", "1", "2"}
    first_to_finish = min(updates.values(), key=lambda u: u["last"])
    overlapping = [u for u in updates.values() if u is not first_to_finish and u["first"] < first_to_finish["last"]]
    assert len(overlapping) >= 2  # the others pushed updates while the first was still working


@pytest.mark.parametrize("backend", ["ray"])
def test_adqn_on_ray_actors(backend, tmp_path):
    cfg = cartpole("adqn", tmp_path / "adqn", workers=2, episodes=60, backend=backend)
    run = adqn.train(cfg, progress=False)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["backend"] == "ray" and summary["episodes"] == 60
    assert set(summary["worker_updates"]) == {"0", "1"}
    assert summary["training_parameters"] == 3 * summary["model_parameters"]  # global (+target) and 2 copies


@pytest.mark.parametrize("tau", [1.0, 1e-9])
def test_average_policy_is_what_the_checkpoints_save(tau, tmp_path):
    """tau 1: the average is the last weights; tau ~0: it stays at the initial weights, while training moves on."""
    from train.checkpoint import TRAINER_FILE, load_trainer, load_weights

    cfg = cartpole("adqn", tmp_path / "run", episodes=12, checkpoints=1, hidden=(8,), average_policy=tau)
    run = adqn.train(cfg, progress=False)
    saved = load_weights(checkpoints_of(run)[-1], "policy")
    trainer = load_trainer(run / "checkpoints" / TRAINER_FILE)
    torch.manual_seed(cfg.seed)
    initial = build_model(cfg, 4, 2).state_dict()  # the server's first weights (seeded the same way)
    for name, weights in saved.items():
        assert not torch.equal(trainer["model"][name], initial[name])  # training moved the weights
        torch.testing.assert_close(weights, trainer["model"][name] if tau == 1.0 else initial[name])
        torch.testing.assert_close(trainer["average"][name], weights)


def test_a2c_is_deterministic_by_seed(tmp_path):
    def returns(seed: int, name: str) -> list[float]:
        run = a2c.train(cartpole("a2c", tmp_path / name, episodes=60, seed=seed), progress=False)
        return [json.loads(line)["return"] for line in (run / "metrics.jsonl").read_text().splitlines()]

    first = returns(3, "a")
    assert first == returns(3, "b")
    assert first != returns(4, "c")


def test_checkpoint_round_trip_and_damage(tmp_path):
    run = a2c.train(cartpole("a2c", tmp_path / "run", episodes=40, checkpoints=2), progress=False)
    checkpoints = sorted((run / "checkpoints").glob("*.safetensors"))
    assert [c.name for c in checkpoints] == ["episode-000020.safetensors", "episode-000040.safetensors"]
    policy = DiscretePolicy.load(run, deterministic=True)
    obs = np.array([0.01, 0.0, -0.02, 0.0], dtype=np.float32)
    with torch.no_grad():
        from safetensors.torch import load_file

        weights = load_file(str(checkpoints[-1]))
        assert torch.equal(policy.model.state_dict()["actor.1.weight"], weights["actor.1.weight"])
    assert policy(obs) == DiscretePolicy.load(checkpoints[-1], deterministic=True)(obs)
    checkpoints[-1].write_bytes(checkpoints[-1].read_bytes()[:100])
    from mghdata.errors import BadInputError

    with pytest.raises(BadInputError, match="cannot load checkpoint weights"):
        DiscretePolicy.load(run)
    with pytest.raises(BadInputError, match="not a run folder"):
        DiscretePolicy.load(tmp_path)


def _rows(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


@pytest.mark.parametrize("algo", ["a2c", "a3c", "adqn"])
def test_resumes_after_its_first_checkpoint(algo, tmp_path, monkeypatch):
    """Stopped with episodes past its first checkpoint logged, a resumed run ends as a whole one would."""
    from train.discrete import EpisodeLog
    from train.run import saved_config

    cfg = cartpole(algo, tmp_path / algo, episodes=40, checkpoints=4, hidden=(16,))
    save = EpisodeLog.save

    def stop_at_second_checkpoint(log, *args):
        if log.episodes > log.milestones[0]:
            raise KeyboardInterrupt  # episodes 11-20 are logged, their checkpoint is not written
        return save(log, *args)

    monkeypatch.setattr(EpisodeLog, "save", stop_at_second_checkpoint)
    with pytest.raises(KeyboardInterrupt):
        MODULES[algo].train(cfg, progress=False)
    assert len(_rows(Path(cfg.output))) == 20
    monkeypatch.setattr(EpisodeLog, "save", save)
    run = MODULES[algo].train(saved_config(RLConfig, cfg.output), resume=True, progress=False)
    assert [row["episode"] for row in _rows(run)] == list(range(1, 41))
    assert [c.name for c in sorted((run / "checkpoints").glob("*.safetensors"))] == [
        f"episode-{n:06d}.safetensors" for n in (10, 20, 30, 40)]
    assert DiscretePolicy.load(run).meta["episode"] == 40
    assert json.loads((run / "summary.json").read_text())["episodes"] == 40
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    board = EventAccumulator(str(run / "tensorboard"))
    board.Reload()
    assert [e.step for e in board.Scalars("charts/episode_return")] == list(range(1, 41))  # none twice
    loss = {"a2c": "losses/policy_loss", "a3c": "losses/value_loss", "adqn": "losses/q_loss"}[algo]
    assert {"charts/moving_average", loss} <= set(board.Tags()["scalars"])


def test_resume_and_device_refusals(tmp_path):
    from mghdata.errors import BadArgumentError, BadInputError

    with pytest.raises(BadInputError, match="no checkpoint to resume"):
        a2c.train(cartpole("a2c", tmp_path / "none"), resume=True, progress=False)
    run = a2c.train(cartpole("a2c", tmp_path / "a2c", episodes=10, checkpoints=1, hidden=(8,)), progress=False)
    with pytest.raises(BadInputError, match="cannot be resumed as adqn"):
        adqn.train(cartpole("adqn", run, hidden=(8,)), resume=True, progress=False)
    with pytest.raises(BadInputError, match="cannot be resumed"):
        a2c.train(cartpole("a2c", run, hidden=(32,)), resume=True, progress=False)
    assert (run / "summary.json").exists()  # a refused resume leaves the run as it was
    import yaml

    from train.run import saved_config

    a2c.train(saved_config(RLConfig, run, episodes=20), resume=True, progress=False)  # a raised budget
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved["episodes"] == 20 and "git_revision" in saved["provenance"] and len(_rows(run)) == 20
    assert RLConfig(algo="a2c", output="x", device="auto").device == "cpu"
    with pytest.raises(BadArgumentError, match="asynchronous"):
        RLConfig(algo="adqn", output="x", device="cuda")
    with pytest.raises(BadArgumentError, match="--device"):
        RLConfig(algo="a2c", output="x", device="tpu")
    for option in ({"q_target": "n-step"}, {"advantage_learning": 0.9}, {"dueling": True, "encoder": "groups"},
                   {"average_policy": 0.01}):
        with pytest.raises(BadArgumentError, match="adqn"):
            RLConfig(algo="a2c", output="x", **option)


def test_train_refuses_continuous_actions(tmp_path):
    from mghdata.errors import BadArgumentError

    with pytest.raises(BadArgumentError, match="Discrete"):
        make_env(RLConfig(algo="a2c", output=str(tmp_path / "x"), env="Pendulum-v1"))


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mghdata.cli", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


def test_coverage_train_eval_record_end_to_end(tmp_path):
    """The coverage commands on a small arena: train two algorithms, evaluate with the baselines, record."""
    config = tmp_path / "small.yaml"
    config.write_text("env_options: {grid_size: 24, users_per_group: 3, episode_steps: 40}\nlr: 0.001\n")
    for algo in ("a2c", "adqn"):
        done = _cli("train", algo, "--config", str(config), "--steps", "8", "--workers", "2", "--update-every", "20",
                    "-o", str(tmp_path / algo), cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        assert "episodes in" in done.stdout
    done = _cli("eval", "coverage", str(tmp_path / "a2c"), str(tmp_path / "adqn"), "--baseline-runs", "2",
                "--warmup-steps", "10", "--test-steps", "30", "-o", str(tmp_path / "report"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    rows = {row["algorithm"]: row for row in metrics["table"]}
    a2c, adqn, *baselines = rows  # learners are named by algorithm and the settings they changed
    assert (a2c, adqn) == ("a2c, update every 20, lr 0.001", "adqn, update every 20, lr 0.001")
    assert baselines == ["gradient", "oracle", "static", "random"]
    assert rows["oracle"]["mean_sinr_db"] > rows["static"]["mean_sinr_db"]  # the baseline does something
    assert metrics["environment"]["freeze_cells"] == 4  # the runs' preset (li2019, the default) flew the test
    page = (tmp_path / "report" / "report.html").read_text()
    assert "SINR of all users over the test episode" in page and "Best learner: " in page
    assert len(metrics["series"][a2c]["test_mean_sinr"]) == 8 * 30  # each of the 8 checkpoints flew the test
    done = _cli("record", "--source", "coverage", "--pilot", f"policy:{tmp_path / 'adqn'}", "--test-trace",
                "-o", str(tmp_path / "cov.mcap"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    from mghdata.log.reader import FlightLogReader

    reader = FlightLogReader(tmp_path / "cov.mcap")
    states = [m.json() for m in reader.messages(topics=["/coverage/state"])]
    assert len(states) == 2000 and states[0]["step"] == 501  # the test protocol: 500 warm-up steps not logged
    assert len(states[0]["sinr_db"]) == 12 and len(states[0]["uav_cells"]) == 4
    assert reader.recording()["environment"]["grid_size"] == 24  # the policy's own environment


def test_coverage_cli_bad_inputs(tmp_path):
    done = _cli("eval", "coverage", str(tmp_path / "missing"), "-o", str(tmp_path / "r"), cwd=tmp_path)
    assert done.returncode == 1 and "Traceback" not in done.stderr and "missing" in done.stderr
    done = _cli("record", "--source", "coverage", "--pilot", "expert", "-o", str(tmp_path / "c.mcap"), cwd=tmp_path)
    assert done.returncode == 1 and "coverage pilots are" in done.stderr
    done = _cli("train", "a2c", "--env", "NoSuchEnv-v9", "-o", str(tmp_path / "x"), cwd=tmp_path)
    assert done.returncode == 1 and "NoSuchEnv-v9" in done.stderr and "Traceback" not in done.stderr


def test_coverage_recording_interrupted_by_ctrl_c_is_complete(tmp_path):
    import signal
    import time

    from mcap.reader import make_reader

    from mghdata.log.reader import FlightLogReader

    path = tmp_path / "cov.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "mghdata.cli", "record", "--source", "coverage", "--pilot",
                             "gradient", "--episodes", "50", "-o", str(path)], stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    deadline = time.time() + 60
    while not (path.exists() and path.stat().st_size > 20_000):
        assert proc.poll() is None and time.time() < deadline, proc.stderr.read()
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and err.strip().startswith("interrupted:") and "Traceback" not in err
    steps = int(err.split(" steps")[0].split()[-1])
    with path.open("rb") as f:
        assert make_reader(f).get_summary() is not None  # a finished file: summary and index written
    assert sum(1 for _ in FlightLogReader(path).messages(["/coverage/state"])) == steps > 0
    events = [m.json() for m in FlightLogReader(path).messages(["/episode"])]
    assert [e["event"] for e in events] == ["start", "end"] * (len(events) // 2)  # every episode closed
    assert events[-1]["outcome"] in ("interrupted", "timeout")


@pytest.mark.parametrize("settings, episodes, env_options, gain_db", [
    ({"update_every": 10, "lr": 1e-3}, 60, {"grid_size": 24, "users_per_group": 3, "episode_steps": 40}, 1.0),
    # the study's --encoder groups setting, on an arena big enough for the UAVs to follow their users
    ({"encoder": "groups", "update_every": 2, "lr": 1e-3, "entropy_coef": 0.003}, 400,
     {"grid_size": 30, "users_per_group": 3, "episode_steps": 50}, 2.0),
], ids=["mlp", "groups"])
def test_a2c_learns_to_cover_a_small_li2019_arena(tmp_path, settings, episodes, env_options, gain_db):
    """On the env itself, not only CartPole: a short A2C run on a small arena of the original's environment, flown
    on the test protocol, beats a random pilot by 3 dB of median SINR, and its last checkpoint beats its first by
    ``gain_db`` of mean SINR."""
    from eval.coverage import evaluate

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the run is then the same on any machine
    try:
        run = a2c.train(RLConfig(algo="a2c", output=str(tmp_path / "a2c"), preset="li2019", episodes=episodes,
                                 workers=4, checkpoints=4, seed=0, env_options=env_options, **settings),
                        progress=False)
        metrics = evaluate([run], baselines=("random",), baseline_runs=3, warmup=20, steps=100, progress=False)
    finally:
        torch.set_num_threads(threads)
    learner, random = metrics["table"]
    assert learner["median_sinr_db"] >= random["median_sinr_db"] + 3.0
    per_checkpoint = np.array(metrics["series"][learner["algorithm"]]["test_mean_sinr"]).reshape(4, 100).mean(1)
    assert per_checkpoint[-1] > per_checkpoint[0] + gain_db
