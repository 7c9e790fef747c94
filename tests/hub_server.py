"""A tiny in-memory fake of the Hugging Face Hub HTTP API, for tests only.

It implements just what ``LeRobotDataset.push_to_hub`` and LeRobot's download path
(``list_repo_refs``, ``snapshot_download``, ``hf_hub_download``) call with
``huggingface_hub`` 1.x and xet disabled:

- ``POST /api/repos/create``
- ``POST /api/validate-yaml``
- ``POST /api/{type}s/{repo}/preupload/{rev}`` (every file answered ``regular``, so
  contents travel inline, base64, in the commit: no LFS, no xet)
- ``POST /api/{type}s/{repo}/commit/{rev}`` (ndjson: header, file, deletedFile, deletedFolder)
- ``POST|DELETE /api/{type}s/{repo}/branch/{branch}``, ``POST /api/{type}s/{repo}/tag/{rev}``,
  ``DELETE /api/{type}s/{repo}/tag/{tag}``, ``GET /api/{type}s/{repo}/refs``
- ``GET /api/{type}s/{repo}[/revision/{rev}]`` (repo info with ``sha`` and ``siblings``)
- ``GET /api/{type}s/{repo}/tree/{rev}[/{path}]``
- ``HEAD|GET /[{type}s/]{repo}/resolve/{rev}/{path}``

Errors carry the ``X-Error-Code`` header (RepoNotFound, RevisionNotFound, EntryNotFound)
that ``huggingface_hub`` turns into its typed exceptions. It binds 127.0.0.1 only.
"""

from __future__ import annotations

import base64
import hashlib
import json
import threading
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, unquote, urlsplit

_TYPE_PREFIX = {"models": "model", "datasets": "dataset", "spaces": "space"}


def _git_blob_sha(content: bytes) -> str:
    return hashlib.sha1(b"blob %d\0" % len(content) + content).hexdigest()


@dataclass
class FakeRepo:
    """One repository: commits (sha -> full file tree), branches and tags (name -> sha)."""

    repo_id: str
    repo_type: str
    private: bool = False
    commits: dict[str, dict[str, bytes]] = field(default_factory=dict)
    branches: dict[str, str] = field(default_factory=dict)
    tags: dict[str, str] = field(default_factory=dict)

    def resolve(self, revision: str) -> str | None:
        if revision in self.branches:
            return self.branches[revision]
        if revision in self.tags:
            return self.tags[revision]
        if revision in self.commits:
            return revision
        return None

    def new_commit(self, files: dict[str, bytes], message: str) -> str:
        sha = hashlib.sha1(f"{self.repo_id}:{len(self.commits)}:{message}".encode()).hexdigest()
        self.commits[sha] = files
        return sha


class _HubError(Exception):
    def __init__(self, status: int, message: str, code: str | None = None):
        super().__init__(message)
        self.status, self.message, self.code = status, message, code


class FakeHub:
    """Start with ``FakeHub().start()``; ``url`` is the endpoint; ``stop()`` shuts it down."""

    def __init__(self) -> None:
        self.repos: dict[tuple[str, str], FakeRepo] = {}
        self.requests: list[tuple[str, str]] = []
        self.lock = threading.Lock()
        self.fail_downloads_under: str | None = None  # GET of files under this prefix fails
        self.authorizations: list[str] = []  # the Authorization header of each request
        hub = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, format: str, *args: object) -> None:  # quiet
                pass

            def _handle(self, method: str) -> None:
                hub.authorizations.append(self.headers.get("Authorization", ""))
                length = int(self.headers.get("Content-Length") or 0)
                body = self.rfile.read(length) if length else b""
                try:
                    status, headers, payload = hub.dispatch(method, self.path, body)
                except _HubError as err:
                    status, payload = err.status, json.dumps({"error": err.message}).encode()
                    headers = {"Content-Type": "application/json", "X-Error-Message": err.message}
                    if err.code:
                        headers["X-Error-Code"] = err.code
                except Exception as err:  # noqa: BLE001 - report server bugs to the client
                    status, payload = 500, json.dumps({"error": repr(err)}).encode()
                    headers = {"Content-Type": "application/json"}
                self.send_response(status)
                for key, value in headers.items():
                    self.send_header(key, value)
                if "Content-Length" not in headers:
                    self.send_header("Content-Length", str(len(payload)))
                self.end_headers()
                if method != "HEAD":
                    self.wfile.write(payload)

            def do_GET(self) -> None:
                self._handle("GET")

            def do_HEAD(self) -> None:
                self._handle("HEAD")

            def do_POST(self) -> None:
                self._handle("POST")

            def do_DELETE(self) -> None:
                self._handle("DELETE")

        self._server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self._server.server_address[1]}"
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05})
        self._thread.daemon = True

    def start(self) -> FakeHub:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=5)

    def __enter__(self) -> FakeHub:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ── helpers ───────────────────────────────────────────────────────────
    def files(self, repo_id: str, revision: str = "main", repo_type: str = "dataset") -> dict[str, bytes]:
        """The file tree of ``repo_id`` at ``revision`` (for assertions)."""
        repo = self.repos[(repo_type, repo_id)]
        sha = repo.resolve(revision)
        assert sha is not None, f"no revision {revision} in {repo_id}"
        return repo.commits[sha]

    def _repo(self, repo_type: str, repo_id: str) -> FakeRepo:
        repo = self.repos.get((repo_type, repo_id))
        if repo is None:
            raise _HubError(404, f"Repository Not Found for {repo_type} {repo_id}", "RepoNotFound")
        return repo

    def _sha(self, repo: FakeRepo, revision: str) -> str:
        sha = repo.resolve(revision)
        if sha is None:
            raise _HubError(404, f"Invalid rev id: {revision}", "RevisionNotFound")
        return sha

    @staticmethod
    def _json(obj: object, status: int = 200) -> tuple[int, dict[str, str], bytes]:
        return status, {"Content-Type": "application/json"}, json.dumps(obj).encode()

    # ── routing ───────────────────────────────────────────────────────────
    def dispatch(self, method: str, raw_path: str, body: bytes) -> tuple[int, dict[str, str], bytes]:
        parts = urlsplit(raw_path)
        query = parse_qs(parts.query)
        segs = [unquote(s) for s in parts.path.strip("/").split("/")]
        with self.lock:
            self.requests.append((method, parts.path))
            if segs[:1] == ["api"]:
                return self._api(method, segs[1:], query, body)
            return self._resolve(method, segs)

    def _api(
        self, method: str, segs: list[str], query: dict, body: bytes
    ) -> tuple[int, dict[str, str], bytes]:
        if segs == ["repos", "create"] and method == "POST":
            return self._create_repo(json.loads(body))
        if segs == ["validate-yaml"] and method == "POST":
            return self._json({"errors": [], "warnings": []})
        if len(segs) < 3 or segs[0] not in _TYPE_PREFIX:
            raise _HubError(404, f"unknown endpoint /api/{'/'.join(segs)}")
        repo_type, repo_id, rest = _TYPE_PREFIX[segs[0]], f"{segs[1]}/{segs[2]}", segs[3:]
        repo = self._repo(repo_type, repo_id)
        action, args = (rest[0], rest[1:]) if rest else ("", [])
        if action in ("", "revision") and method == "GET":
            sha = self._sha(repo, args[0] if args else "main")
            return self._json(
                {
                    "id": repo_id,
                    "sha": sha,
                    "private": repo.private,
                    "siblings": [{"rfilename": p} for p in sorted(repo.commits[sha])],
                }
            )
        if action == "refs" and method == "GET":

            def refs(kind: str, names: dict[str, str]) -> list[dict]:
                return [{"name": n, "ref": f"refs/{kind}/{n}", "targetCommit": s} for n, s in names.items()]

            return self._json(
                {
                    "branches": refs("heads", repo.branches),
                    "tags": refs("tags", repo.tags),
                    "converts": [],
                    "pullRequests": [],
                }
            )
        if action == "preupload" and method == "POST":
            files = json.loads(body)["files"]
            return self._json(
                {
                    "files": [
                        {"path": f["path"], "uploadMode": "regular", "shouldIgnore": False} for f in files
                    ]
                }
            )
        if action == "commit" and method == "POST":
            return self._commit(repo, "/".join(args) or "main", body)
        if action == "branch":
            branch = "/".join(args)
            if method == "POST":
                if branch in repo.branches:
                    raise _HubError(409, f"Branch {branch} already exists")
                start = (json.loads(body) if body else {}).get("startingPoint") or "main"
                repo.branches[branch] = self._sha(repo, start)
                return self._json({})
            if method == "DELETE":
                if repo.branches.pop(branch, None) is None:
                    raise _HubError(404, f"Invalid rev id: {branch}", "RevisionNotFound")
                return self._json({})
        if action == "tag":
            if method == "POST":
                tag = json.loads(body)["tag"]
                if tag in repo.tags:
                    raise _HubError(409, f"Tag {tag} already exists")
                repo.tags[tag] = self._sha(repo, "/".join(args) or "main")
                return self._json({})
            if method == "DELETE":
                if repo.tags.pop("/".join(args), None) is None:
                    raise _HubError(404, f"Invalid rev id: {'/'.join(args)}", "RevisionNotFound")
                return self._json({})
        if action == "tree" and method == "GET" and args:
            sha = self._sha(repo, args[0])
            prefix = "/".join(args[1:]).strip("/")
            recursive = query.get("recursive", ["false"])[0].lower() == "true"
            return self._json(self._tree(repo.commits[sha], prefix, recursive))
        raise _HubError(404, f"unknown endpoint {method} /api/{'/'.join(segs)}")

    def _create_repo(self, payload: dict) -> tuple[int, dict[str, str], bytes]:
        repo_type = payload.get("type") or "model"
        repo_id = f"{payload['organization']}/{payload['name']}"
        prefix = "" if repo_type == "model" else f"{repo_type}s/"
        url = f"{self.url}/{prefix}{repo_id}"
        if (repo_type, repo_id) in self.repos:
            return self._json({"error": "You already created this repo", "url": url}, status=409)
        repo = FakeRepo(repo_id, repo_type, private=payload.get("visibility") == "private")
        repo.branches["main"] = repo.new_commit({".gitattributes": b""}, "initial commit")
        self.repos[(repo_type, repo_id)] = repo
        return self._json({"url": url, "name": repo_id})

    def _commit(self, repo: FakeRepo, revision: str, body: bytes) -> tuple[int, dict[str, str], bytes]:
        if revision not in repo.branches:
            raise _HubError(404, f"Invalid rev id: {revision}", "RevisionNotFound")
        files = dict(repo.commits[repo.branches[revision]])
        summary = ""
        for line in body.splitlines():
            if not line.strip():
                continue
            item = json.loads(line)
            key, value = item["key"], item["value"]
            if key == "header":
                summary = value.get("summary", "")
            elif key == "file":
                if value.get("encoding") != "base64":
                    raise _HubError(400, "only base64 file content is supported")
                files[value["path"]] = base64.b64decode(value["content"])
            elif key == "deletedFile":
                files.pop(value["path"], None)
            elif key == "deletedFolder":
                folder = value["path"].rstrip("/") + "/"
                files = {p: c for p, c in files.items() if not p.startswith(folder)}
            else:  # lfsFile and anything else: this fake never asks for LFS
                raise _HubError(400, f"unsupported commit operation {key!r}")
        sha = repo.new_commit(files, summary)
        repo.branches[revision] = sha
        prefix = "" if repo.repo_type == "model" else f"{repo.repo_type}s/"
        return self._json(
            {
                "commitUrl": f"{self.url}/{prefix}{repo.repo_id}/commit/{sha}",
                "commitOid": sha,
                "success": True,
            }
        )

    @staticmethod
    def _tree(files: dict[str, bytes], prefix: str, recursive: bool) -> list[dict]:
        base = f"{prefix}/" if prefix else ""
        entries: dict[str, dict] = {}
        for path, content in sorted(files.items()):
            if not path.startswith(base):
                continue
            rel = path[len(base) :].split("/")
            for depth in range(1, len(rel)):  # the folders on the way
                folder = base + "/".join(rel[:depth])
                if recursive or depth == 1:
                    entries.setdefault(
                        folder, {"type": "directory", "path": folder, "oid": "0" * 40, "size": 0}
                    )
                if not recursive:
                    break
            if recursive or len(rel) == 1:
                entries[path] = {
                    "type": "file",
                    "path": path,
                    "size": len(content),
                    "oid": _git_blob_sha(content),
                }
        return list(entries.values())

    def _resolve(self, method: str, segs: list[str]) -> tuple[int, dict[str, str], bytes]:
        if segs and segs[0] in _TYPE_PREFIX:
            repo_type, segs = _TYPE_PREFIX[segs[0]], segs[1:]
        else:
            repo_type = "model"
        if len(segs) < 5 or segs[2] != "resolve" or method not in ("GET", "HEAD"):
            raise _HubError(404, f"unknown endpoint {method} /{'/'.join(segs)}")
        repo = self._repo(repo_type, f"{segs[0]}/{segs[1]}")
        sha = self._sha(repo, segs[3])
        path = "/".join(segs[4:])
        if path not in repo.commits[sha]:
            raise _HubError(404, f"Entry not found: {path}", "EntryNotFound")
        if method == "GET" and self.fail_downloads_under and path.startswith(self.fail_downloads_under):
            raise _HubError(404, f"injected failure for {path}", "EntryNotFound")
        content = repo.commits[sha][path]
        headers = {
            "Content-Type": "application/octet-stream",
            "Content-Length": str(len(content)),
            "ETag": f'"{_git_blob_sha(content)}"',
            "X-Repo-Commit": sha,
        }
        return 200, headers, content
