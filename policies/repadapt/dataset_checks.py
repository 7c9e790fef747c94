"""Refuse a damaged LeRobot dataset at load, naming the file, and the episode and frame where it applies.

:func:`check_dataset` checks what LeRobot's loader takes on trust: every metadata file is there
and readable, each data file's columns have the dtype and shape that ``meta/info.json`` declares,
hold no NaN, infinity or null, every frame's ``task_index`` is listed in ``meta/tasks.parquet``,
and each episode has as many frames as ``meta/episodes`` says. One vectorised pass over each
file's columns (a few milliseconds for the paper's datasets); a dataset whose files did not
change since it passed is not read again. :func:`check_task_specs_fit` checks repadapt's own
``meta/repadapt_tasks.json`` against the stored features.

Used by repadapt-data (info, merge, push, pull), repadapt-train, and the policy itself when
``lerobot-train`` builds it (LeRobot's loader runs first there, so a missing or truncated file
gets LeRobot's own error; bad values and shapes get these messages).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .task_spec import TaskSpec

META_FILES = ("meta/info.json", "meta/stats.json", "meta/tasks.parquet")
INDEX_COLUMNS = ("episode_index", "frame_index", "task_index")
SKIPPED_DTYPES = ("video", "image", "string")
_checked: set[tuple] = set()


class DatasetError(ValueError):
    """A dataset on disk that cannot be used as it is; the message names the file (and frame)."""


def check_dataset(root: str | os.PathLike) -> dict:
    """Check the LeRobot v3 dataset at ``root``; return its ``meta/info.json``, or raise naming the fault.

    Raises FileNotFoundError for a missing file and :class:`DatasetError` for a bad one.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset root {root} does not exist")
    for rel in META_FILES:
        if not (root / rel).is_file():
            raise FileNotFoundError(f"{root / rel} is missing: {root} is not a complete LeRobot dataset")
    episode_files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    if not episode_files:
        raise FileNotFoundError(f"{root / 'meta/episodes'} holds no parquet files: {root} is not complete")
    data_files = sorted((root / "data").glob("*/*.parquet"))
    if not data_files:
        raise FileNotFoundError(f"{root / 'data'} holds no parquet files: {root} has no frames")
    info = _read_info(root / "meta/info.json")
    signature = (
        str(root.resolve()),
        *(_stat(p) for p in (root / "meta/info.json", *episode_files, *data_files)),
    )
    if signature in _checked:
        return info
    tasks = _read_table(root / "meta/tasks.parquet", ["task_index"])
    known_tasks = np.asarray(tasks.column("task_index").to_numpy())
    episodes = pa.concat_tables(
        [_read_table(p, ["episode_index", "length"]) for p in episode_files], promote_options="default"
    )
    frames_seen: dict[int, int] = {}
    for path in data_files:
        counts = _check_data_file(path, info["features"], known_tasks)
        for episode, count in counts.items():
            frames_seen[episode] = frames_seen.get(episode, 0) + count
    _check_episode_lengths(root, episodes, frames_seen)
    _checked.add(signature)
    return info


def check_task_specs_fit(
    root: str | os.PathLike, specs: dict[str, TaskSpec], features: dict, task_names: list[str] | None = None
) -> None:
    """``meta/repadapt_tasks.json`` must describe every task of the dataset, each fitting the stored
    ``observation.state``/``action`` width (a task's own size is at most the padded width)."""
    path = Path(root) / "meta/repadapt_tasks.json"
    missing = [t for t in task_names or [] if t not in specs]
    if missing:
        raise DatasetError(
            f"{path} has no entry for the dataset's tasks {missing} (in meta/tasks.parquet); "
            f"it lists {list(specs)}"
        )
    for key, attr in (("observation.state", "state_dim"), ("action", "action_dim")):
        if key not in features:
            continue
        width = int(np.prod(features[key]["shape"]))
        for name, spec in specs.items():
            if getattr(spec, attr) > width:
                raise DatasetError(
                    f"{path}: task {name!r} has {attr} {getattr(spec, attr)} but the dataset stores {key} "
                    f"with {width} values per frame (meta/info.json)"
                )


# ── helpers ──────────────────────────────────────────────────────────────────
def _stat(path: Path) -> tuple:
    st = path.stat()
    return path.name, st.st_size, st.st_mtime_ns


def _read_info(path: Path) -> dict:
    try:
        info = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DatasetError(f"{path} is not valid JSON: {err}") from None
    if not isinstance(info, dict) or not isinstance(info.get("features"), dict):
        raise DatasetError(f"{path} has no 'features': not a LeRobot dataset's info.json")
    return info


def _read_table(path: Path, columns: list[str] | None = None) -> pa.Table:
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as err:
        reason = str(err).split("': ", 1)[-1]  # pyarrow repeats the path
        raise DatasetError(
            f"{path} is not a readable parquet file (truncated or corrupt?): {reason}"
        ) from None
    missing = [c for c in columns or [] if c not in table.column_names]
    if missing:
        raise DatasetError(f"{path} has no column {missing[0]!r}")
    return table


def _check_data_file(path: Path, features: dict, known_tasks: np.ndarray) -> dict[int, int]:
    """Check one data file's columns; return its frame count per episode."""
    table = _read_table(path, list(INDEX_COLUMNS))
    index = {}
    for name in INDEX_COLUMNS:
        column = table.column(name)
        if not pa.types.is_integer(column.type) or column.null_count:
            raise DatasetError(
                f"{path}: column {name!r} holds {column.type} (with nulls: "
                f"{column.null_count}), expected integers"
            )
        index[name] = column.to_numpy()
    episode, frame = index["episode_index"], index["frame_index"]

    def where(row: int) -> str:
        return f"episode {int(episode[row])}, frame {int(frame[row])}"

    unknown = ~np.isin(index["task_index"], known_tasks)
    if unknown.any():
        row = int(np.argmax(unknown))
        raise DatasetError(
            f"{path}: {where(row)} has task_index {int(index['task_index'][row])}, which "
            f"meta/tasks.parquet does not list (it lists {sorted(int(t) for t in known_tasks)})"
        )
    for name, feature in features.items():
        if feature.get("dtype") in SKIPPED_DTYPES or name in INDEX_COLUMNS:
            continue
        if name not in table.column_names:
            raise DatasetError(f"{path} has no column {name!r}, which meta/info.json declares")
        _check_column(path, name, feature, table.column(name).combine_chunks(), where)
    values, counts = np.unique(episode, return_counts=True)
    return dict(zip(values.tolist(), counts.tolist(), strict=True))


def _check_column(path: Path, name: str, feature: dict, column: pa.Array, where) -> None:
    rows = len(column)
    if column.null_count:
        row = int(np.argmax(column.is_null().to_numpy(zero_copy_only=False)))
        raise DatasetError(f"{path}: {name} is missing (null) at {where(row)}")
    leaf, width, outer = column, 1, True
    while (
        pa.types.is_list(leaf.type)
        or pa.types.is_fixed_size_list(leaf.type)
        or pa.types.is_large_list(leaf.type)
    ):
        lengths = leaf.value_lengths().to_numpy(zero_copy_only=False)
        if len(lengths) and (lengths != lengths[0]).any():
            at = f" (first at {where(int(np.argmax(lengths != lengths[0])))})" if outer else ""
            raise DatasetError(f"{path}: {name} has frames of different sizes{at}")
        width *= int(lengths[0]) if len(lengths) else 0
        leaf, outer = leaf.flatten(), False
    expected = int(np.prod(feature.get("shape") or [1]))
    if rows and width != expected:
        raise DatasetError(
            f"{path}: {name} holds {width} values per frame but meta/info.json declares shape "
            f"{list(feature.get('shape') or [])}"
        )
    declared = feature.get("dtype")
    if declared and _dtype_name(leaf.type) != declared:
        raise DatasetError(f"{path}: {name} holds {leaf.type} values but meta/info.json declares {declared}")
    if leaf.null_count:
        bad = leaf.is_null().to_numpy(zero_copy_only=False).reshape(rows, -1).any(axis=1)
        raise DatasetError(f"{path}: {name} is missing (null) at {where(int(np.argmax(bad)))}")
    if pa.types.is_floating(leaf.type):
        values = leaf.to_numpy(zero_copy_only=False).reshape(rows, -1)
        bad = ~np.isfinite(values)
        if bad.any():
            row, dim = np.argwhere(bad)[0]
            raise DatasetError(
                f"{path}: {name} is {values[row, dim]} at {where(int(row))} (value {int(dim)} of "
                f"{values.shape[1]}; {int(bad.any(axis=1).sum())} frames hold NaN or infinite values)"
            )


def _dtype_name(arrow_type: pa.DataType) -> str:
    if pa.types.is_boolean(arrow_type):
        return "bool"
    try:
        return np.dtype(arrow_type.to_pandas_dtype()).name
    except (NotImplementedError, TypeError):
        return str(arrow_type)


def _check_episode_lengths(root: Path, episodes: pa.Table, frames_seen: dict[int, int]) -> None:
    expected = dict(
        zip(episodes.column("episode_index").to_pylist(), episodes.column("length").to_pylist(), strict=True)
    )
    for episode, count in frames_seen.items():
        if episode not in expected:
            raise DatasetError(
                f"{root / 'data'}: episode {episode} has {count} frames but is not listed in "
                f"{root / 'meta/episodes'}"
            )
    for episode, length in expected.items():
        if frames_seen.get(episode, 0) != length:
            raise DatasetError(
                f"{root / 'meta/episodes'} says episode {episode} has {length} frames, but the data files "
                f"under {root / 'data'} hold {frames_seen.get(episode, 0)}"
            )
