"""Rerun recordings of evaluation rollouts: one ``.rrd`` a run, one recording per episode.

Conventions follow LeRobot's dataset viewer (``lerobot/scripts/lerobot_dataset_viz.py``) so a
rollout and a recorded dataset episode read alike:

- timelines ``step`` (sequence, 0..T-1) and ``timestamp`` (duration, ``step / task.fps`` s);
- ``state`` (the ``observation.state`` vector) and ``action``: one entity per vector, ``rr.Scalars``
  with the registry's names as static ``rr.SeriesLines(names=...)``;
- ``next.reward`` and ``next.success`` (0/1) scalars;
- the camera, JPEG-compressed, at the dataset's camera key (``observation.images.main`` or
  ``observation.images.corner``);
- ``embedding/norm`` (||z||) and ``embedding/cosine`` (cosine of z to each known task's mean
  embedding, one named series per task) for repadapt policies;
- ``scene/...``: the MuJoCo model (``rerun-loader-mjcf``), its body poses replayed each step;
- ``summary``: text logs at the start and end of the episode, the summary as ``rr.AnyValues``;
  the recording properties ``episode`` and ``summary`` hold the same.

Per-step values are buffered and sent with ``send_columns`` at the end of the episode. Every
episode is its own ``RecordingStream`` (own recording id, application id ``repadapt-eval``),
saved to a temporary ``.rrd``; ``close`` merges them with ``rerun rrd merge`` (plain
concatenation of ``.rrd`` files does not load in Rerun 0.33) into a temporary file next to
``path`` and moves it into place with ``os.replace``.
"""

from __future__ import annotations

import io
import logging
import os
import shutil
import subprocess
import tempfile
import uuid
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun_loader_mjcf import MJCFLogger, MJCFRecorder

if TYPE_CHECKING:
    import gymnasium as gym

    from dataset_tools.tasks import Task

logger = logging.getLogger(__name__)

APPLICATION_ID = "repadapt-eval"
STEP = "step"
TIME = "timestamp"
STATE = "state"
ACTION = "action"
REWARD = "next.reward"
SUCCESS = "next.success"
EMBEDDING_NORM = "embedding/norm"
EMBEDDING_COSINE = "embedding/cosine"
SCENE = "scene"
SUMMARY = "summary"
_BATCHER = dict(flush_tick=30.0, flush_num_bytes=8 << 20)


def camera_entity(task: Task) -> str:
    """The entity path of the camera: the dataset's camera key for this task."""
    return f"observation.images.{'corner' if task.family == 'metaworld' else 'main'}"


def render_frame(task: Task, env: gym.Env) -> np.ndarray:
    """An RGB frame of ``env`` (made with ``render_mode="rgb_array"``) as the datasets hold it.

    Meta-World: shadows switched off (4-7x faster) and the frame flipped upright.
    """
    if task.family == "metaworld":
        model = env.unwrapped.model
        if model.light_castshadow.any():
            model.light_castshadow[:] = 0
        return np.ascontiguousarray(np.asarray(env.render())[::-1])
    return np.asarray(env.render())


def jpeg(frame: np.ndarray, quality: int = 75) -> rr.EncodedImage | rr.Image:
    """An RGB frame as a JPEG ``rr.EncodedImage``: Pillow's encoder (2-5x faster than
    ``rr.Image(frame).compress``, which is the fallback)."""
    frame = np.asarray(frame)
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover
        return rr.Image(frame).compress(jpeg_quality=quality)
    buf = io.BytesIO()
    Image.fromarray(frame).save(buf, format="JPEG", quality=quality)
    return rr.EncodedImage(contents=buf.getvalue(), media_type="image/jpeg")


def mujoco_handles(env: gym.Env) -> tuple | None:
    """``(model, data)`` of a MuJoCo environment, ``None`` for the others (pendulum, cartpole)."""
    try:
        import mujoco
    except ImportError:  # pragma: no cover
        return None
    unwrapped = env.unwrapped
    model, data = getattr(unwrapped, "model", None), getattr(unwrapped, "data", None)
    if isinstance(model, mujoco.MjModel) and isinstance(data, mujoco.MjData):
        return model, data
    return None


def rerun_binary() -> str:
    """The Rerun CLI binary shipped with the SDK (not the Python wrapper)."""
    try:
        import rerun_cli

        path = Path(rerun_cli.__file__).parent / "rerun"
        if path.is_file():
            return str(path)
    except ImportError:  # pragma: no cover
        pass
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("the rerun binary (rerun_cli/rerun of rerun-sdk) is not installed")
    return found


def _plain(value: Any) -> Any:
    """A value ``rr.AnyValues`` accepts: numpy scalars to Python, sequences to lists."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, Path):
        return str(value)
    return value


def _any_values(values: dict) -> rr.AnyValues:
    kept = {k: _plain(v) for k, v in values.items() if v is not None}
    return rr.AnyValues(**{k: v for k, v in kept.items() if not isinstance(v, dict)})


class _Episode:
    """Buffers of one episode's recording stream."""

    def __init__(self, rec: rr.RecordingStream, file: Path, known_tasks: list[str] | None):
        self.rec = rec
        self.file = file
        self.known_tasks = list(known_tasks) if known_tasks is not None else None
        self.steps: list[int] = []
        self.states: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        self.rewards: list[float] = []
        self.successes: list[bool] = []
        self.emb_steps: list[int] = []
        self.norms: list[float] = []
        self.cos_steps: list[int] = []
        self.cosines: list[np.ndarray] = []
        self.means_key: int | None = None
        self.means_unit: np.ndarray | None = None
        self.mj_logger: MJCFLogger | None = None
        self.mj_recorder: _StepRecorder | None = None
        self.has_frames = False


class RolloutRecorder:
    """Records evaluation episodes of ``task`` into one ``.rrd`` at ``path``.

    Usage: ``start_episode``, ``log_step`` for each step, ``end_episode``, ..., ``close``.
    ``render=True`` says camera frames will come (the blueprint then shows the camera).
    """

    def __init__(self, path: str | Path, task: Task, render: bool = False):
        self.path = Path(path)
        self.task = task
        self.render = render
        self.camera = camera_entity(task)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmpdir = Path(tempfile.mkdtemp(prefix=".rerun-episodes-", dir=self.path.parent))
        self._files: list[Path] = []
        self._episode: _Episode | None = None
        self._closed = False

    # ------------------------------------------------------------------ episodes
    def start_episode(
        self, episode_index: int, seed: int, policy_name: str, known_tasks: list[str] | None = None
    ) -> None:
        """Open the recording of one episode (ends a still open one first)."""
        if self._closed:
            raise RuntimeError("RolloutRecorder is closed")
        if self._episode is not None:
            self.end_episode({"interrupted": True})
        rec = rr.RecordingStream(
            APPLICATION_ID,
            recording_id=str(uuid.uuid4()),
            batcher_config=rr.ChunkBatcherConfig(**_BATCHER),
        )
        file = self._tmpdir / f"episode_{len(self._files):05d}.rrd"
        rec.save(file)
        rec.send_recording_name(f"{self.task.name} episode {episode_index} (seed {seed}, {policy_name})")
        info = {
            "task": self.task.name,
            "episode_index": int(episode_index),
            "seed": int(seed),
            "policy": policy_name,
            "fps": int(self.task.fps),
        }
        if known_tasks:
            info["known_tasks"] = list(known_tasks)
        rec.send_property("episode", _any_values(info))
        rec.log(STATE, rr.SeriesLines(names=list(self.task.state_names)), static=True)
        rec.log(ACTION, rr.SeriesLines(names=list(self.task.action_names)), static=True)
        rec.log(REWARD, rr.SeriesLines(names="reward"), static=True)
        rec.log(SUCCESS, rr.SeriesLines(names="success"), static=True)
        self._set_time(rec, 0)
        rec.log(
            SUMMARY,
            rr.TextLog(
                f"start: task {self.task.name}, episode {episode_index}, seed {seed}, policy {policy_name}",
                level=rr.TextLogLevel.INFO,
            ),
        )
        self._episode = _Episode(rec, file, known_tasks)
        self._files.append(file)

    def log_step(
        self,
        step: int,
        state: np.ndarray,
        action: np.ndarray,
        reward: float,
        success: bool,
        embedding: np.ndarray | None = None,
        task_means: dict[str, np.ndarray] | None = None,
        frame: np.ndarray | None = None,
        mj_model_data: tuple | None = None,
    ) -> None:
        """Buffer one step; ``frame`` (HxWx3 uint8) is JPEG-compressed and logged now.

        ``mj_model_data``: the simulator's ``(MjModel, MjData)``; its body poses as they are at
        this call are replayed in the 3D view (the model itself is logged on the first call).
        """
        ep = self._current()
        step = int(step)
        ep.steps.append(step)
        ep.states.append(np.asarray(state, dtype=np.float64).reshape(-1))
        ep.actions.append(np.asarray(action, dtype=np.float64).reshape(-1))
        ep.rewards.append(float(reward))
        ep.successes.append(bool(success))
        if embedding is not None:
            z = np.asarray(embedding, dtype=np.float64).reshape(-1)
            norm = float(np.sqrt(z @ z))
            ep.emb_steps.append(step)
            ep.norms.append(norm)
            if task_means:
                unit = self._unit_means(ep, task_means)
                ep.cos_steps.append(step)
                ep.cosines.append(unit @ z / max(norm, 1e-12))
        if frame is not None:
            self._set_time(ep.rec, step)
            ep.rec.log(self.camera, jpeg(frame))
            ep.has_frames = True
        if mj_model_data is not None:
            model, data = mj_model_data
            if ep.mj_recorder is None:
                self._set_time(ep.rec, step)
                ep.mj_logger = MJCFLogger(model, entity_path_prefix=SCENE)
                ep.mj_logger.log_model(recording=ep.rec)
                ep.mj_recorder = _StepRecorder(ep.mj_logger, recording=ep.rec, fps=self.task.fps)
            ep.mj_recorder.record(data, sequence=step)

    def end_episode(self, summary: dict) -> None:
        """Send the buffered steps, the summary and the blueprint; finish the episode's file."""
        ep = self._current()
        rec = ep.rec
        if ep.steps:
            idx = self._indexes(ep.steps)
            rec.send_columns(STATE, indexes=idx, columns=rr.Scalars.columns(scalars=np.stack(ep.states)))
            rec.send_columns(ACTION, indexes=idx, columns=rr.Scalars.columns(scalars=np.stack(ep.actions)))
            rec.send_columns(REWARD, indexes=idx, columns=rr.Scalars.columns(scalars=np.asarray(ep.rewards)))
            rec.send_columns(
                SUCCESS,
                indexes=idx,
                columns=rr.Scalars.columns(scalars=np.asarray(ep.successes, dtype=np.float64)),
            )
        if ep.emb_steps:
            rec.log(EMBEDDING_NORM, rr.SeriesLines(names="norm"), static=True)
            rec.send_columns(
                EMBEDDING_NORM,
                indexes=self._indexes(ep.emb_steps),
                columns=rr.Scalars.columns(scalars=np.asarray(ep.norms)),
            )
        if ep.cos_steps:
            rec.log(EMBEDDING_COSINE, rr.SeriesLines(names=list(ep.known_tasks or [])), static=True)
            rec.send_columns(
                EMBEDDING_COSINE,
                indexes=self._indexes(ep.cos_steps),
                columns=rr.Scalars.columns(scalars=np.stack(ep.cosines)),
            )
        if ep.mj_recorder is not None:
            ep.mj_recorder.flush()
        last = ep.steps[-1] if ep.steps else 0
        self._set_time(rec, last)
        values = {"task": self.task.name, **summary}
        rec.log(SUMMARY, rr.TextLog(self._summary_text(values), level=rr.TextLogLevel.INFO))
        rec.log(SUMMARY, _any_values(values), static=True)
        rec.send_property("summary", _any_values(values))
        rec.send_blueprint(self.blueprint(ep), make_active=True, make_default=True)
        rec.flush()
        rec.disconnect()
        self._episode = None

    def close(self) -> None:
        """Merge the episodes' recordings into ``path`` (atomically) and remove the temporaries."""
        if self._closed:
            return
        if self._episode is not None:
            self.end_episode({"interrupted": True})
        self._closed = True
        try:
            if not self._files:
                logger.warning("no episode recorded; %s not written", self.path)
                return
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_name(f".{self.path.stem}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp.rrd")
            try:
                subprocess.run(
                    [rerun_binary(), "rrd", "merge", *map(str, self._files), "-o", str(tmp)],
                    check=True,
                    capture_output=True,
                    timeout=600,
                )
                os.replace(tmp, self.path)
            finally:
                tmp.unlink(missing_ok=True)
        finally:
            shutil.rmtree(self._tmpdir, ignore_errors=True)

    def __enter__(self) -> RolloutRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ helpers
    def blueprint(self, ep: _Episode | None = None) -> rrb.Blueprint:
        """Plots on the left; camera, 3D scene and embedding plots on the right; ``step`` timeline."""
        has_frames = self.render or (ep is not None and ep.has_frames)
        has_scene = ep.mj_recorder is not None if ep is not None else self.task.family != "classic"
        left = rrb.Vertical(
            rrb.TimeSeriesView(origin=STATE, name="observation.state"),
            rrb.TimeSeriesView(origin=ACTION, name="action"),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin=REWARD, name="reward"),
                rrb.TimeSeriesView(origin=SUCCESS, name="success"),
            ),
            row_shares=[2, 2, 1],
        )
        visuals = []
        if has_frames:
            visuals.append(rrb.Spatial2DView(origin=self.camera, name="camera"))
        if has_scene:
            visuals.append(rrb.Spatial3DView(origin=SCENE, name="scene"))
        right: list = []
        if visuals:
            right.append(rrb.Horizontal(*visuals) if len(visuals) > 1 else visuals[0])
        if ep is None or ep.emb_steps:
            right.append(
                rrb.Horizontal(
                    rrb.TimeSeriesView(origin=EMBEDDING_COSINE, name="cosine to task means"),
                    rrb.TimeSeriesView(origin=EMBEDDING_NORM, name="|z|"),
                    column_shares=[2, 1],
                )
            )
        right.append(rrb.TextLogView(origin=SUMMARY, name="summary"))
        layout = rrb.Horizontal(left, rrb.Vertical(*right), column_shares=[3, 2]) if right else left
        return rrb.Blueprint(
            layout,
            rrb.TimePanel(timeline=STEP, state="collapsed"),
            rrb.SelectionPanel(state="collapsed"),
            rrb.BlueprintPanel(state="collapsed"),
        )

    def _current(self) -> _Episode:
        if self._episode is None:
            raise RuntimeError("start_episode must come first")
        return self._episode

    def _set_time(self, rec: rr.RecordingStream, step: int) -> None:
        rec.set_time(STEP, sequence=step)
        rec.set_time(TIME, duration=step / self.task.fps)

    def _indexes(self, steps: list[int]) -> list[rr.TimeColumn]:
        seq = np.asarray(steps, dtype=np.int64)
        return [rr.TimeColumn(STEP, sequence=seq), rr.TimeColumn(TIME, duration=seq / self.task.fps)]

    @staticmethod
    def _unit_means(ep: _Episode, task_means: dict[str, np.ndarray]) -> np.ndarray:
        """Unit-norm task means in ``known_tasks`` order (cached while the dict is the same)."""
        if ep.means_key != id(task_means) or ep.means_unit is None:
            if ep.known_tasks is None:
                ep.known_tasks = list(task_means)
            missing = [t for t in ep.known_tasks if t not in task_means]
            if missing:
                raise KeyError(f"task_means lacks the known tasks {missing}")
            means = np.stack(
                [np.asarray(task_means[t], dtype=np.float64).reshape(-1) for t in ep.known_tasks]
            )
            ep.means_unit = means / np.maximum(np.linalg.norm(means, axis=1, keepdims=True), 1e-12)
            ep.means_key = id(task_means)
        return ep.means_unit

    @staticmethod
    def _summary_text(values: dict) -> str:
        def fmt(v: Any) -> str:
            v = _plain(v)
            return f"{v:.4g}" if isinstance(v, float) else str(v)

        parts = [f"{k} {fmt(v)}" for k, v in values.items() if k != "task"]
        return f"end: task {values['task']}: " + ", ".join(parts)


class _StepRecorder(MJCFRecorder):
    """``MJCFRecorder`` that sends the body poses on both timelines, ``step`` and ``timestamp``."""

    def __init__(self, logger: MJCFLogger, recording: rr.RecordingStream, fps: int):
        super().__init__(logger, timeline_name=STEP, recording=recording)
        self.fps = fps

    def flush(self) -> None:
        if not self._positions:
            return
        seq = np.asarray(self._sequences, dtype=np.int64)
        indexes = [rr.TimeColumn(STEP, sequence=seq), rr.TimeColumn(TIME, duration=seq / self.fps)]
        positions = np.asarray(self._positions)
        quats = np.asarray(self._quaternions)[:, :, [1, 2, 3, 0]]  # MuJoCo wxyz -> Rerun xyzw
        model = self.logger.model
        for body_id in range(model.nbody):
            name = model.body(body_id).name or f"body_{body_id}"
            self.recording.send_columns(
                self.logger.paths.body_path(name),
                indexes=indexes,
                columns=rr.Transform3D.columns(
                    translation=positions[:, body_id], quaternion=quats[:, body_id]
                ),
            )
        self._sequences.clear()
        self._positions.clear()
        self._quaternions.clear()
