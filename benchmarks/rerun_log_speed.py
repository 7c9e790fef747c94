"""Cost of ``eval.rerun_log.RolloutRecorder`` per step, on real expert rollouts.

    MUJOCO_GL=egl .venv/bin/python benchmarks/rerun_log_speed.py [--task=door] [--episodes=3]

Only the recorder's calls are timed (``start_episode``, ``log_step``, ``end_episode``, ``close``),
not the simulator nor rendering. Variants: states/actions/reward/success and a 16-d embedding
with cosines to two task means (``scalars``), plus the MuJoCo 3D replay (``scalars+3d``), plus a
JPEG camera frame every step (``scalars+3d+jpeg``). Writes benchmarks/results/rerun_log_speed.json.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from dataset_tools.tasks import get_task  # noqa: E402
from eval.rerun_log import RolloutRecorder, mujoco_handles, render_frame  # noqa: E402


def run(task_name: str, episodes: int, scene: bool, images: bool) -> dict:
    task = get_task(task_name)
    env = task.make_env(render_mode="rgb_array" if images else None)
    expert = task.make_expert(env)
    handles = mujoco_handles(env) if scene else None
    rng = np.random.default_rng(0)
    means = {"door": rng.normal(size=16), "hammer": rng.normal(size=16)}
    spent, steps, in_steps, in_close, first = 0.0, 0, 0.0, 0.0, 0.0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.rrd"
        t = time.perf_counter()
        rec = RolloutRecorder(path, task, render=images)
        spent += time.perf_counter() - t
        for ep in range(episodes):
            obs, _ = env.reset(seed=ep)
            t = time.perf_counter()
            rec.start_episode(ep, ep, "repadapt", list(means))
            spent += time.perf_counter() - t
            ret, success = 0.0, False
            for step in range(task.episode_length):
                action = expert.act(obs)
                next_obs, reward, terminated, truncated, info = env.step(action)
                ret += float(reward)
                success = success or bool(info["is_success"])
                frame = render_frame(task, env) if images else None
                z = rng.normal(size=16)
                t = time.perf_counter()
                rec.log_step(step, obs, action, reward, success, z, means, frame, handles)
                if step == 0:  # logs the MuJoCo model
                    first += time.perf_counter() - t
                else:
                    in_steps += time.perf_counter() - t
                steps += 1
                obs = next_obs
                if terminated or truncated:
                    break
            t = time.perf_counter()
            rec.end_episode(
                {"seed": ep, "return": ret, "success": success, "length": step + 1, "policy": "repadapt"}
            )
            spent += time.perf_counter() - t
        t = time.perf_counter()
        rec.close()
        in_close = time.perf_counter() - t
        size = path.stat().st_size
    env.close()
    total = spent + in_steps + in_close + first
    return {
        "steps": steps,
        "us_per_step": round(1e6 * total / steps, 1),  # everything, over all steps
        "log_step_us": round(1e6 * in_steps / (steps - episodes), 1),  # log_step, but the first
        "first_step_ms": round(1e3 * first / episodes, 1),  # the first log_step of an episode
        "episode_ms": round(1e3 * spent / episodes, 1),  # start/end_episode (and the recorder)
        "close_ms": round(1e3 * in_close, 1),  # merging the episodes into one .rrd
        "rrd_bytes": size,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="door")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "rerun_log_speed.json"))
    args = parser.parse_args()
    results = {"task": args.task, "episodes": args.episodes}
    for name, scene, images in (
        ("scalars", False, False),
        ("scalars+3d", True, False),
        ("scalars+3d+jpeg", True, True),
    ):
        results[name] = run(args.task, args.episodes, scene, images)
        print(name, json.dumps(results[name]), flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
