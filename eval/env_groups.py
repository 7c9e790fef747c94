"""Episodes of a task in batches: ``N`` envs split over at most one worker process per core.

One ``AsyncVectorEnv`` worker per episode oversubscribes a small machine (8 workers and the
policy on 2 cores) and pays a pipe round trip per env and step. Here each worker holds an
:class:`EnvGroup` of ``k`` envs stepped in a loop, so ``N`` envs cost ``W = ceil(N / k)`` round
trips a step, with ``W`` at most the number of cores. A batch of 1 runs in-process
(``SyncVectorEnv``). Kept free of torch: workers import this module.

An :class:`EnvGroup` never ends from the vector env's point of view (no autoreset ever fires):
each of its envs reports its own reward, end and success in ``info``, and a finished env is
left alone (no simulation) until the next batch starts.

When the policy has a picklable, torch-free stand-in (``EvalPolicy.worker_actor``: the experts,
repadapt's numpy inference), each group runs its episodes to their end by itself
(:meth:`EnvGroup.run_episodes`, one ``call`` per worker and batch): no pipe message, pickling or
main-process work per step, and the policy's cost is spread over the workers. Other policies act
in the main process, one ``step`` of the vector env at a time.
"""

from __future__ import annotations

import math
import multiprocessing
import os

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space
from threadpoolctl import threadpool_limits

from dataset_tools.tasks import Task, get_task
from eval.simulators import make_task_env

SEEDS_OPTION = "episode_seeds"
STEP_SLACK = 5  # steps past the time limit after which a batch that has not ended is a bug
FAMILY_MODULES = {  # the simulator and the expert of each family
    "classic": ["gymnasium.envs.classic_control", "dataset_tools.experts.classic"],
    "metaworld": ["metaworld", "dataset_tools.experts.metaworld_expert"],
    "adroit": ["gymnasium_robotics", "dataset_tools.experts.dapg"],
}
WORKER_MODULES = ["threadpoolctl", "policies.repadapt.inference"]  # what worker actors unpickle into


class EnvGroup(gym.Env):
    """``k`` copies of a task as one env: actions (k, A) in, observations (k, D) out.

    ``reset(options={SEEDS_OPTION: seeds})`` takes the seeds of every env of the vector env
    (``None`` for an env not used this batch) and starts this group's slice of them. ``step``
    advances the running envs only; ``info`` holds ``rewards``, ``dones`` and ``is_success``
    (k,) arrays. The reward returned is 0 and the group never terminates.
    """

    def __init__(self, task_name: str, size: int, group_index: int = 0, in_worker: bool = False):
        if in_worker:
            # One BLAS thread per worker: the workers already fill the cores, and OpenBLAS threads
            # on an actor's small matrices cost far more than they save (10x at 32 rows).
            threadpool_limits(1)
        self.task = get_task(task_name)
        self.envs = [make_task_env(task_name) for _ in range(size)]
        self.offset = group_index * size
        self.observation_space = batch_space(self.envs[0].observation_space, size)
        self.action_space = batch_space(self.envs[0].action_space, size)
        self.metadata = self.envs[0].metadata
        self._obs = np.zeros(self.observation_space.shape, dtype=self.observation_space.dtype)
        self._running = np.zeros(size, dtype=bool)
        self._success = np.zeros(size, dtype=bool)
        self._actor = None

    def _info(self, rewards: np.ndarray, dones: np.ndarray) -> dict:
        return {"rewards": rewards, "dones": dones, "is_success": self._success.copy()}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        seeds = (options or {}).get(SEEDS_OPTION)
        size = len(self.envs)
        if seeds is not None:
            mine = list(seeds[self.offset : self.offset + size])
            for i, env_seed in enumerate(mine):
                self._running[i] = env_seed is not None
                self._success[i] = False
                if env_seed is not None:
                    self._obs[i], _ = self.envs[i].reset(seed=int(env_seed))
        return self._obs.copy(), self._info(np.zeros(size), ~self._running)

    def step(self, actions):
        size = len(self.envs)
        rewards = np.zeros(size)
        for i in np.flatnonzero(self._running):
            obs, reward, terminated, truncated, info = self.envs[i].step(actions[i])
            self._obs[i] = obs
            rewards[i] = reward
            self._success[i] |= bool(info["is_success"])
            if terminated or truncated:
                self._running[i] = False
        return self._obs.copy(), 0.0, False, False, self._info(rewards, ~self._running)

    def set_actor(self, actor) -> None:
        """The policy stand-in (``act(states (k, D)) -> (k, A)``) that :meth:`run_episodes` uses."""
        self._actor = actor

    def run_episodes(self, seeds, max_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Run this group's slice of ``seeds`` (as in :meth:`reset`) to the end, acting with the actor.

        The loop of ``eval.vector_rollout.run_batch``, here: one ``act`` on all ``k`` states a step,
        then each running env steps; a return counts rewards up to the episode's end. Returns
        (k,) returns, lengths, successes, and the envs still running after ``max_steps +
        STEP_SLACK`` steps (a bug in the task's time limit).
        """
        if self._actor is None:
            raise RuntimeError("run_episodes needs set_actor first")
        size = len(self.envs)
        self.reset(options={SEEDS_OPTION: seeds})
        reset = getattr(self._actor, "reset", None)
        if callable(reset):
            reset()
        act, envs, states = self._actor.act, self.envs, self._obs
        # Python numbers in the loop (numpy scalars cost more per step); float(reward) + a float is
        # the float64 sum run_batch makes.
        returns, lengths, success = [0.0] * size, [0] * size, [False] * size
        running = [i for i in range(size) if self._running[i]]
        for _ in range(max_steps + STEP_SLACK):
            if not running:
                break
            actions = act(states)
            still = []
            for i in running:
                obs, reward, terminated, truncated, info = envs[i].step(actions[i])
                states[i] = obs
                returns[i] += float(reward)
                lengths[i] += 1
                success[i] = success[i] or bool(info["is_success"])
                if not (terminated or truncated):
                    still.append(i)
            running = still
        self._running[:] = False
        self._running[running] = True
        self._success[:] = success
        return np.array(returns), np.array(lengths), self._success.copy(), self._running.copy()

    def close(self):
        for env in self.envs:
            env.close()


def group_layout(num_envs: int, workers: int | None = None) -> tuple[int, int]:
    """(worker processes, envs per worker) for ``num_envs`` envs; 0 workers means in-process."""
    if num_envs <= 1:
        return 0, max(num_envs, 1)
    cap = workers if workers is not None else (os.cpu_count() or 1)
    per_worker = math.ceil(num_envs / max(1, min(cap, num_envs)))
    return math.ceil(num_envs / per_worker), per_worker


def preload_forkserver(task: Task) -> None:
    """Import the env code and the task's simulator once in the forkserver, not in every worker.

    Takes effect only before this process's forkserver starts; later it is a no-op.
    """
    modules = ["__main__", __name__, *FAMILY_MODULES[task.family], *WORKER_MODULES]
    multiprocessing.get_context("forkserver").set_forkserver_preload(modules)


class BatchedEpisodes:
    """Envs of a task for ``num_envs`` episodes at once, started with one seed each.

    Arrays are flat over the envs, (N, ...) with ``N = self.num_envs >= num_envs``: spreading the
    envs evenly over the workers may add spares, which stay idle.
    """

    def __init__(self, task_name: str, num_envs: int, workers: int | None = None):
        n_workers, per_worker = group_layout(num_envs, workers)
        self.workers = n_workers
        self.batch_size = num_envs  # episodes run at once; the layout may hold a spare env or two
        self.num_envs = max(n_workers, 1) * per_worker
        self.actor = None
        workers_on = n_workers > 0
        fns = [(lambda g=g: EnvGroup(task_name, per_worker, g, workers_on)) for g in range(max(n_workers, 1))]
        if n_workers == 0:
            self.vec = gym.vector.SyncVectorEnv(fns, copy=False)
        else:
            # forkserver: workers never inherit torch threads or an EGL context of this process.
            preload_forkserver(get_task(task_name))
            self.vec = gym.vector.AsyncVectorEnv(fns, context="forkserver", copy=False)

    def start(self, seeds: list[int]) -> np.ndarray:
        """Start one episode per seed (the spare envs stay idle); the (N, D) first observations."""
        padded = [*seeds, *([None] * (self.num_envs - len(seeds)))]
        obs, _ = self.vec.reset(options={SEEDS_OPTION: padded})
        return obs.reshape(self.num_envs, -1)

    def use_actor(self, actor) -> None:
        """Hand every group the policy stand-in of ``EvalPolicy.worker_actor`` (pickled once), or
        None to act in this process through :meth:`start` and :meth:`step`."""
        if actor is not self.actor:
            self.vec.call("set_actor", actor)
            self.actor = actor

    def run(self, seeds: list[int], max_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One episode per seed, each group running its own to the end with the actor.

        (N,) returns, lengths, successes and still-running flags (see :meth:`EnvGroup.run_episodes`).
        """
        padded = [*seeds, *([None] * (self.num_envs - len(seeds)))]
        parts = self.vec.call("run_episodes", padded, max_steps)
        return tuple(np.concatenate([part[j] for part in parts]) for j in range(4))

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(N, A) actions -> (N, D) observations, (N,) rewards, ends and successes so far."""
        groups = self.vec.num_envs
        obs, _, _, _, info = self.vec.step(np.asarray(actions).reshape(groups, self.num_envs // groups, -1))
        flat = self.num_envs
        return (
            obs.reshape(flat, -1),
            np.asarray(info["rewards"]).reshape(flat),
            np.asarray(info["dones"]).reshape(flat),
            np.asarray(info["is_success"]).reshape(flat),
        )

    def close(self) -> None:
        self.vec.close()
