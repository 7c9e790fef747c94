"""Publish and fetch LeRobot v3.0 datasets: on the Hugging Face Hub or on a plain remote.

- Hub (``remote=None``): push goes through LeRobot's own ``LeRobotDataset.push_to_hub``
  (``tag_version=True``, so the codebase-version tag that loading needs is created); pull
  resolves the revision the way ``LeRobotDatasetMetadata`` does (the newest compatible
  ``vX.Y`` tag unless ``revision`` is given) and downloads the whole repo with
  ``snapshot_download``, exactly as ``LeRobotDataset`` does.
- Remote (``remote=URL``): any fsspec location (``/path``, ``file:///path``, ``memory://x``,
  ``s3://bucket/prefix``...). The dataset folder is copied to ``<remote>/<repo_id>/`` and back.

A pull always downloads into a hidden sibling of ``root`` and renames it into place only
when complete, so an interrupted pull never leaves a half-written dataset at ``root``.
Every file of the dataset folder travels, including repadapt's ``meta/repadapt_tasks.json``.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import tempfile
import uuid
from pathlib import Path, PurePosixPath

import fsspec
from fsspec import AbstractFileSystem

from dataset_tools.atomic import check_output_root
from policies.repadapt.dataset_checks import DatasetError, check_dataset

_HUB_DEFAULT_ENDPOINT = "https://huggingface.co"

INFO_PATH = "meta/info.json"
# Never published: huggingface_hub's download bookkeeping, git data, and LeRobot's
# temporary image folder (push_to_hub ignores ``images/`` too).
_SKIP_PREFIXES = (".cache/huggingface/", ".git/", "images/")
_REPO_ID_RE = re.compile(r"^[A-Za-z0-9][\w.\-]*/[A-Za-z0-9][\w.\-]*$")


# ── validation ────────────────────────────────────────────────────────────────
def _check_repo_id(repo_id: str) -> None:
    if not isinstance(repo_id, str) or not _REPO_ID_RE.match(repo_id) or ".." in repo_id:
        raise ValueError(
            f"--repo_id must look like 'user/name' (letters, digits, '-', '_', '.'); got {repo_id!r}"
        )


def check_dataset_root(root: Path, flag: str = "--root") -> dict:
    """Return ``meta/info.json`` of the LeRobot dataset at ``root``, or raise naming what is missing."""
    info_path = Path(root) / INFO_PATH
    if not info_path.is_file():
        raise FileNotFoundError(f"{flag}={root} is not a LeRobot dataset: {info_path} not found")
    try:
        info = json.loads(info_path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(
            f"{flag}={root} is not a LeRobot dataset: {info_path} is not valid JSON ({err})"
        ) from err
    if not isinstance(info, dict) or "codebase_version" not in info:
        raise ValueError(f"{flag}={root} is not a LeRobot dataset: {info_path} has no 'codebase_version'")
    for required in ("meta/tasks.parquet", "meta/episodes", "data"):
        if not (Path(root) / required).exists():
            raise FileNotFoundError(
                f"{flag}={root} is not a complete LeRobot dataset: {Path(root) / required} not found"
            )
    return info


def _local_files(root: Path) -> list[str]:
    """Relative POSIX paths of the files of the dataset folder that are published."""
    files = []
    for path in sorted(Path(root).rglob("*")):
        if path.is_file():
            rel = path.relative_to(root).as_posix()
            if not any(rel.startswith(p) for p in _SKIP_PREFIXES):
                files.append(rel)
    return files


# ── fsspec copies (module-level so tests can interrupt them) ────────────────────
def _put_file(fs: AbstractFileSystem, local_path: Path, remote_path: str) -> None:
    """Upload one file to the remote."""
    fs.put_file(str(local_path), remote_path)


def _fetch_file(fs: AbstractFileSystem, remote_path: str, local_path: Path) -> None:
    """Download one file from the remote."""
    fs.get_file(remote_path, str(local_path))


def _remote_location(remote: str, repo_id: str) -> tuple[AbstractFileSystem, str]:
    fs, base = fsspec.core.url_to_fs(remote)
    base = base.rstrip("/")
    return fs, f"{base}/{repo_id}" if base else repo_id


def _display(fs: AbstractFileSystem, path: str) -> str:
    return fs.unstrip_protocol(path)


# ── push ─────────────────────────────────────────────────────────────────────
def push_dataset(
    repo_id: str,
    root: Path,
    remote: str | None = None,
    private: bool = False,
    branch: str | None = None,
    revision: str | None = None,
) -> str:
    """Publish the LeRobot dataset at ``root`` as ``repo_id``; return its URL or location.

    With ``remote=None`` it goes to the Hub through ``LeRobotDataset.push_to_hub`` (with the
    codebase-version tag); ``branch`` (alias ``revision``) pushes to that branch, created if
    needed. With ``remote=URL`` the folder is copied to ``<remote>/<repo_id>/``, replacing
    what was there.
    """
    _check_repo_id(repo_id)
    if branch and revision and branch != revision:
        raise ValueError(f"--branch={branch} and --revision={revision} disagree; pass only one")
    branch = branch or revision
    root = Path(root).expanduser()
    check_dataset_root(root)
    check_dataset(root)  # a damaged dataset is not published
    if remote is not None:
        if branch:
            raise ValueError(
                "--revision/--branch apply only to the Hub; a --remote holds one copy per repo_id"
            )
        if private:
            raise ValueError("--private applies only to the Hub, not to --remote")
        return _push_to_remote(repo_id, root, remote)
    return _push_to_hub(repo_id, root, private=private, branch=branch)


def _push_to_hub(repo_id: str, root: Path, private: bool, branch: str | None) -> str:
    from huggingface_hub import HfApi
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    api = HfApi()
    dataset = LeRobotDataset(repo_id, root=root)
    if branch:
        # LeRobot creates the branch from the dataset's revision (the codebase version), which
        # a fresh repo has no tag for yet: create the repo and branch from main first.
        api.create_repo(repo_id, repo_type="dataset", private=private or None, exist_ok=True)
        api.create_branch(repo_id, branch=branch, repo_type="dataset", exist_ok=True)
        dataset.revision = branch
    with _card_validation_on(api.endpoint):
        dataset.push_to_hub(branch=branch, private=private or None, tag_version=True)
    url = f"{api.endpoint}/datasets/{repo_id}"
    return f"{url}/tree/{branch}" if branch else url


@contextlib.contextmanager
def _card_validation_on(endpoint: str):
    """Keep the dataset card's YAML check on the configured endpoint.

    huggingface_hub's ``RepoCard.validate`` (called by ``card.push_to_hub``) posts to the
    hard-coded https://huggingface.co/api/validate-yaml whatever ``HF_ENDPOINT`` says, so on a
    self-hosted or air-gapped endpoint the push would fail after the upload and before the
    version tag. The commit that uploads README.md validates it on the configured endpoint
    anyway (``HfApi._validate_yaml``), so off huggingface.co the separate check is skipped.
    """
    from huggingface_hub.repocard import RepoCard

    if endpoint.rstrip("/") == _HUB_DEFAULT_ENDPOINT:
        yield
        return
    original = RepoCard.__dict__["validate"]
    RepoCard.validate = lambda self, repo_type=None: None  # type: ignore[method-assign]
    try:
        yield
    finally:
        RepoCard.validate = original  # type: ignore[method-assign]


def _push_to_remote(repo_id: str, root: Path, remote: str) -> str:
    fs, dest = _remote_location(remote, repo_id)
    staging = f"{dest}.partial-{uuid.uuid4().hex[:8]}"
    try:
        for rel in _local_files(root):
            target = f"{staging}/{rel}"
            fs.makedirs(str(PurePosixPath(target).parent), exist_ok=True)
            _put_file(fs, root / rel, target)
        old = None
        if fs.exists(dest):
            old = f"{dest}.old-{uuid.uuid4().hex[:8]}"
            fs.mv(dest, old, recursive=True)
        fs.mv(staging, dest, recursive=True)
        if old is not None:
            fs.rm(old, recursive=True)
    except BaseException:
        if fs.exists(staging):
            fs.rm(staging, recursive=True)
        raise
    return _display(fs, dest)


# ── pull ─────────────────────────────────────────────────────────────────────
def pull_dataset(
    repo_id: str,
    root: Path,
    remote: str | None = None,
    revision: str | None = None,
    overwrite: bool = False,
) -> Path:
    """Fetch dataset ``repo_id`` into ``root`` (from the Hub, or from ``<remote>/<repo_id>/``).

    ``revision`` (Hub only) is a branch, tag or commit; by default the newest tag compatible
    with this LeRobot's codebase version. An existing ``root`` is refused unless
    ``overwrite=True``. Returns ``root``.
    """
    _check_repo_id(repo_id)
    root = Path(root).expanduser().absolute()
    check_output_root(root, overwrite)
    if remote is not None and revision:
        raise ValueError("--revision applies only to the Hub; a --remote holds one copy per repo_id")
    root.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{root.name}.partial-", dir=root.parent))
    try:
        if remote is None:
            _download_from_hub(repo_id, staging, revision)
        else:
            _download_from_remote(repo_id, remote, staging)
        shutil.rmtree(staging / ".cache", ignore_errors=True)  # huggingface_hub's local_dir bookkeeping
        check_dataset_root(staging, flag=f"the download of {repo_id}")
        try:
            check_dataset(staging)  # a damaged download is not moved into place
        except (DatasetError, FileNotFoundError) as err:
            raise DatasetError(
                f"the download of {repo_id} is damaged, nothing was written at {root}: "
                + str(err).replace(str(staging), "<download>")
            ) from None
        if root.exists() or root.is_symlink():  # overwrite: swap, then drop the old copy
            old = Path(tempfile.mkdtemp(prefix=f".{root.name}.old-", dir=root.parent))
            os.replace(root, old / root.name)
            try:
                os.replace(staging, root)
            except BaseException:
                os.replace(old / root.name, root)  # put the old copy back
                old.rmdir()
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(staging, root)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return root


def _download_from_hub(repo_id: str, dest: Path, revision: str | None) -> None:
    from huggingface_hub import HfApi, snapshot_download
    from huggingface_hub.errors import RepositoryNotFoundError, RevisionNotFoundError
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    api = HfApi()
    try:
        api.repo_info(repo_id, repo_type="dataset", revision=revision)
    except RepositoryNotFoundError as err:
        raise FileNotFoundError(
            f"dataset repo {repo_id!r} not found on the Hub at {api.endpoint} "
            "(check --repo_id, your token, or pass --remote=URL for a directory remote)"
        ) from err
    except RevisionNotFoundError as err:
        raise ValueError(
            f"--revision={revision} not found in dataset repo {repo_id!r} at {api.endpoint}"
        ) from err
    # Resolves the codebase-version tag (or takes `revision`) and fetches meta/, as LeRobot does.
    meta = LeRobotDatasetMetadata(repo_id, root=dest, revision=revision)
    snapshot_download(repo_id, repo_type="dataset", revision=meta.revision, local_dir=dest)


def _download_from_remote(repo_id: str, remote: str, dest: Path) -> None:
    fs, src = _remote_location(remote, repo_id)
    if not fs.isfile(f"{src}/{INFO_PATH}"):
        raise FileNotFoundError(
            f"dataset {repo_id!r} not found on --remote={remote}: "
            f"{_display(fs, src)}/{INFO_PATH} does not exist"
        )
    src_norm = PurePosixPath(fs._strip_protocol(src))
    for remote_path in sorted(fs.find(src)):
        rel = PurePosixPath(fs._strip_protocol(remote_path)).relative_to(src_norm).as_posix()
        if any(rel.startswith(p) for p in _SKIP_PREFIXES):
            continue
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        _fetch_file(fs, remote_path, target)
