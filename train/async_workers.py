"""Asynchronous workers around one shared model: what A3C and ADQN have in common.

A :class:`ParameterServer` holds the global network (and ADQN's target
network), the optimiser, the shared episode and step counters and the run
folder. Workers keep a local copy, act in their own environment, compute
gradients locally and ``push`` them; the server applies each push as it comes
(no waiting for the others — a worker may compute on stale weights, as in
Mnih et al. 2016) and replies with fresh weights.

Two transports, one code path: ``threads`` runs the workers as threads of this
process calling the server directly (torch releases the GIL in its kernels);
``ray`` runs server and workers as Ray actors — the server pinned to this
machine, so the run folder is written here — locally or on a cluster
(``--ray-address``).

Each checkpoint also saves the server's trainer state (models, optimiser,
counters); ``resume`` reloads it and starts fresh workers, with fresh
environments, from the loaded shared model.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mghdata.parallel import start_ray
from train.checkpoint import TRAINER_FILE, load_trainer
from train.discrete import (
    EpisodeLog,
    RLConfig,
    build_model,
    count_parameters,
    env_dims,
    episode_extras,
    make_env,
    set_learning_rate,
)
from train.progress import episode_progress


@dataclass
class Reply:
    """The server's answer to a push: fresh weights, the target's if it changed, and whether to stop."""

    weights: dict[str, np.ndarray]
    target: dict[str, np.ndarray] | None
    target_version: int
    episodes: int
    """Episodes finished by all workers so far (drives ADQN's epsilon schedule)."""
    stop: bool


def state_arrays(model: torch.nn.Module) -> dict[str, np.ndarray]:
    return {k: v.detach().cpu().numpy().copy() for k, v in model.state_dict().items()}


def load_arrays(model: torch.nn.Module, arrays: dict[str, np.ndarray]) -> None:
    model.load_state_dict({k: torch.from_numpy(v) for k, v in arrays.items()})


class ParameterServer:
    """The global model; applies workers' gradients one push at a time (``resume``: from the run's last
    checkpoint)."""

    def __init__(self, cfg: RLConfig, n_obs: int, n_actions: int, overwrite: bool, use_target: bool,
                 resume: bool = False) -> None:
        torch.manual_seed(cfg.seed)
        torch.set_num_threads(1)
        self.cfg, self.n_obs, self.n_actions = cfg, n_obs, n_actions
        self.model = build_model(cfg, n_obs, n_actions)
        self.target = self._copy_of_model() if use_target else None
        self.target_version = 0
        self.average = self._copy_of_model() if cfg.average_policy else None
        """Polyak average of the model's weights: the policy the checkpoints save (``--average-policy``)."""
        self.optimiser = torch.optim.Adam(self.model.parameters(), lr=cfg.lr)
        self.run = EpisodeLog(cfg, overwrite, resume)
        self.steps = 0
        self.updates = 0
        self.update_log: list[tuple[int, int]] = []
        """(worker, global update index) of every push: shows the workers interleave."""
        self._losses: list[dict[str, float]] = []
        """The losses of the pushes since the last finished episode (charted as their mean)."""
        self._lock = threading.Lock()
        self._aborted = False
        if resume:
            try:
                self._resume()
            except BaseException:
                self.close()
                raise

    def _resume(self) -> None:
        state = self.run.resume(model=self.model, optimiser=self.optimiser, **self._copies())
        try:
            self.steps, self.updates = int(state["steps"]), int(state["updates"])
            self.target_version = int(state["target_version"])
            self.update_log = [(int(w), int(i)) for w, i in state["update_log"]]
        except (KeyError, TypeError, ValueError):
            raise self.run.unfit("counters") from None

    def _copy_of_model(self) -> torch.nn.Module:
        copy = build_model(self.cfg, self.n_obs, self.n_actions)
        copy.load_state_dict(self.model.state_dict())
        return copy

    def _copies(self) -> dict[str, torch.nn.Module]:
        """The model's kept copies by name (the target network, the averaged policy), where this run has them."""
        return {name: copy for name, copy in (("target", self.target), ("average", self.average)) if copy is not None}

    def trainer_state(self) -> dict:
        """What :meth:`_resume` reloads: the models, the optimiser and the server's counters."""
        return {"model": self.model.state_dict(), "optimiser": self.optimiser.state_dict(),
                **{name: copy.state_dict() for name, copy in self._copies().items()},
                "steps": self.steps, "updates": self.updates, "target_version": self.target_version,
                "update_log": [list(entry) for entry in self.update_log]}

    def abort(self) -> None:
        """Tell every worker to stop at its next push (one of them failed)."""
        self._aborted = True

    def pull(self) -> Reply:
        with self._lock:
            return self._reply(target_known=-1)

    def push(self, worker: int, grads: list[np.ndarray], steps: int, episodes: list[tuple[float, dict]],
             losses: dict[str, float], target_known: int) -> Reply:
        """Apply one worker's gradients; count its steps and finished episodes, chart its losses."""
        with self._lock:
            if self.run.episodes < self.cfg.episodes and not self._aborted:
                for p, g in zip(self.model.parameters(), grads):
                    p.grad = torch.from_numpy(g)
                torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.max_grad_norm)
                set_learning_rate(self.optimiser, self.cfg, self.run.episodes)
                self.optimiser.step()
                if self.average is not None:
                    with torch.no_grad():
                        for kept, new in zip(self.average.parameters(), self.model.parameters()):
                            kept.lerp_(new, self.cfg.average_policy)
                self.updates += 1
                self.update_log.append((worker, self.updates))
                previous, self.steps = self.steps, self.steps + steps
                period = self.cfg.target_update
                if self.target is not None and self.steps // period > previous // period:
                    self.target.load_state_dict(self.model.state_dict())
                    self.target_version += 1
                self._losses.append(losses)
                mean_losses = {}
                if episodes:
                    mean_losses = {k: float(np.mean([d[k] for d in self._losses])) for k in losses}
                    self._losses.clear()
                for episode_return, extras in episodes:
                    if self.run.episodes >= self.cfg.episodes:
                        break
                    if self.run.log_episode(episode_return, {"worker": worker, **extras}, mean_losses):
                        policy = self.model if self.average is None else self.average
                        self.run.save(policy, self.n_obs, self.n_actions, self.trainer_state())
            return self._reply(target_known)

    def _reply(self, target_known: int) -> Reply:
        fresh = self.target is not None and target_known != self.target_version
        return Reply(state_arrays(self.model), state_arrays(self.target) if fresh else None, self.target_version,
                     self.run.episodes, self._aborted or self.run.episodes >= self.cfg.episodes)

    def progress(self) -> int:
        return self.run.episodes

    def close(self) -> None:
        """Close the run folder's files without finishing it (training failed or was stopped)."""
        self.run.run.close(failed=True)

    def finish(self, wall_time_s: float) -> str:
        """Close the run; ``wall_time_s`` is the driver's, start-up of the workers included."""
        # Table 6.1: the model, and everything in memory while training (global + each worker's copies)
        model_params = count_parameters(self.model) * (2 if self.target is not None else 1)
        firsts, lasts = {}, {}
        for worker, index in self.update_log:
            firsts.setdefault(worker, index)
            lasts[worker] = index
        self.run.finish(model_parameters=model_params, training_parameters=model_params * (1 + self.cfg.workers),
                        updates=self.updates, steps=self.steps, backend=self.cfg.backend, wall_time_s=wall_time_s,
                        worker_updates={str(w): {"first": firsts[w], "last": lasts[w]} for w in sorted(firsts)})
        return str(self.run.path)


class Worker:
    """Base of the A3C and ADQN workers: an env, a local model, and a loop of rollout-push.

    ``resumed_at`` (the episodes the resumed run had done) gives the worker its own fresh random stream and
    environment seed, so a resumed run does not replay its first episodes.
    """

    def __init__(self, cfg: RLConfig, index: int, resumed_at: int = 0) -> None:
        torch.set_num_threads(1)
        torch.manual_seed(cfg.seed * 1000 + index + 1)
        self.cfg, self.index = cfg, index
        self.env = make_env(cfg)
        self.n_obs, self.n_actions = env_dims(self.env)
        self.local = build_model(cfg, self.n_obs, self.n_actions)
        self.rng = np.random.default_rng([cfg.seed, index, resumed_at] if resumed_at else [cfg.seed, index])
        env_seed = int(self.rng.integers(2**31)) if resumed_at else cfg.seed * 1000 + index
        self.obs, _ = self.env.reset(seed=env_seed)
        self.episode_return = 0.0
        self.target_version = -1

    def run(self, server: ParameterServer | object) -> int:
        """Work until the server says stop; returns the number of pushes."""
        reply = _call(server, "pull")
        self.receive(reply)
        pushes = 0
        while not reply.stop:
            grads, steps, episodes, losses = self.rollout(reply)
            reply = _call(server, "push", self.index, grads, steps, episodes, losses, self.target_version)
            self.receive(reply)
            pushes += 1
        return pushes

    def receive(self, reply: Reply) -> None:
        load_arrays(self.local, reply.weights)

    def rollout(self, reply: Reply) -> tuple[list[np.ndarray], int, list[tuple[float, dict]], dict[str, float]]:
        """Act on the local model; returns the gradients, the steps taken, the episodes finished and the losses."""
        raise NotImplementedError

    def step_env(self, action: int) -> tuple[np.ndarray, float, bool, bool, tuple[float, dict] | None]:
        """Step, keep the episode return, reset at the end; returns the finished episode if one ended."""
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        self.episode_return += reward
        finished = None
        if terminated or truncated:
            finished = (float(self.episode_return), episode_extras(info))
            self.episode_return = 0.0
            self.obs, _ = self.env.reset()
        else:
            self.obs = next_obs
        return next_obs, float(reward), terminated, truncated, finished

    def gradients(self, loss: torch.Tensor) -> list[np.ndarray]:
        self.local.zero_grad()
        loss.backward()
        return [p.grad.numpy().copy() for p in self.local.parameters()]


def _call(server: object, method: str, *args: object) -> Reply:
    """Call the server directly (threads) or through Ray."""
    if isinstance(server, ParameterServer):
        return getattr(server, method)(*args)
    import ray

    return ray.get(getattr(server, method).remote(*args))


def run_async(cfg: RLConfig, worker_cls: Callable[[RLConfig, int, int], Worker], use_target: bool, overwrite: bool,
              progress: bool, resume: bool = False) -> Path:
    """Start the server and ``cfg.workers`` workers on the chosen backend; wait; return the run folder."""
    probe = make_env(cfg)
    n_obs, n_actions = env_dims(probe)
    probe.close()
    started = time.time()
    if cfg.backend == "threads":
        server = ParameterServer(cfg, n_obs, n_actions, overwrite, use_target, resume)
        resumed_at = server.progress()
        errors: list[BaseException] = []

        def work(index: int) -> None:
            try:
                worker_cls(cfg, index, resumed_at).run(server)
            except BaseException as exc:  # surfaced in the main thread below
                errors.append(exc)
                server.abort()

        threads = [threading.Thread(target=work, args=(i,), daemon=True) for i in range(cfg.workers)]
        for t in threads:
            t.start()
        try:
            _wait(lambda: server.progress(), lambda: any(t.is_alive() for t in threads), cfg, progress, resumed_at)
            for t in threads:
                t.join()
        except BaseException:  # Ctrl-C, SIGTERM: the workers stop at their next push, the run folder is closed
            server.abort()
            server.close()
            raise
        if errors:
            server.close()
            raise errors[0]
        return Path(server.finish(time.time() - started))
    if resume:  # refused here in one line, not as a Ray actor's traceback
        load_trainer(Path(cfg.output) / "checkpoints" / TRAINER_FILE)
    return _run_on_ray(cfg, worker_cls, n_obs, n_actions, use_target, overwrite, progress, started, resume)


def _wait(done: Callable[[], int], alive: Callable[[], bool], cfg: RLConfig, progress: bool, shown: int) -> None:
    with episode_progress(cfg.episodes, cfg.algo, progress) as advance:
        advance(shown)
        while alive():
            time.sleep(0.2)
            now = done()
            advance(now - shown)
            shown = now


def _run_on_ray(cfg: RLConfig, worker_cls: Callable[[RLConfig, int, int], Worker], n_obs: int, n_actions: int,
                use_target: bool, overwrite: bool, progress: bool, started: float, resume: bool) -> Path:
    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    owns_ray = start_ray(cfg.ray_address)
    try:
        here = NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=False)
        server = ray.remote(ParameterServer).options(num_cpus=0, scheduling_strategy=here).remote(
            cfg, n_obs, n_actions, overwrite, use_target, resume)
        resumed_at = ray.get(server.progress.remote())
        remote_worker = ray.remote(worker_cls).options(num_cpus=0)
        workers = [remote_worker.remote(cfg, i, resumed_at) for i in range(cfg.workers)]
        pending = [w.run.remote(server) for w in workers]
        _wait(lambda: ray.get(server.progress.remote()),
              lambda: bool(ray.wait(pending, num_returns=len(pending), timeout=0)[1]), cfg, progress, resumed_at)
        ray.get(pending)
        return Path(ray.get(server.finish.remote(time.time() - started)))
    finally:
        if owns_ray:
            ray.shutdown()
