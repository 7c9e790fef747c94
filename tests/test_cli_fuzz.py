"""Random flag values thrown at repadapt-data and repadapt-eval (hypothesis): each call either runs or
exits non-zero with one ``prog: error: ...`` line on stderr and no traceback. Explicit cases for
repadapt-train and repadapt-experiment, whose valid runs are too long to draw at random.

The CLIs' ``main`` functions run in this process on tiny sizes: the sizes a draw can make valid are
at most 2 episodes, so a run that succeeds stays short.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import sys

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from test_eval_support import save_repadapt_checkpoint

from dataset_tools.cli import main as data_main
from eval.cli import main as eval_main
from eval.protocol.cli import main as experiment_main
from policies.repadapt import train_fast

pytestmark = pytest.mark.usefixtures("keep_logging")

# REPADAPT_FUZZ_EXAMPLES=300 draws more, and new ones each run; the default 30 are the same every run.
EXAMPLES = int(os.environ.get("REPADAPT_FUZZ_EXAMPLES", "30"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
    derandomize="REPADAPT_FUZZ_EXAMPLES" not in os.environ,
    database=None,
)
TEXT = st.text(st.characters(codec="utf-8", exclude_categories=["Cs", "Cc"]), max_size=10)
NUMBER = st.one_of(
    st.sampled_from(
        ["-1", "0", "-7", "1e3", "1.5", "nan", "inf", "-inf", "0x10", "", "abc", "None", "[1]", "{}"]
    ),
    st.integers(-(10**13), 10**13).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    TEXT,
)
# Random text used as a path or remote stays relative (under the test's folder): the tests run as root.
REL_TEXT = TEXT.map(lambda t: t.lstrip("/~") or "rel")
SMALL = st.one_of(
    st.sampled_from(["-1", "0", "-1000000", "1.5", "two", "", "nan", "None"]), st.integers(-3, 2).map(str)
)
BOOL = st.sampled_from(["true", "false", "maybe", "2", "", "None"])
UNKNOWN = st.sampled_from(
    ["--bogus=1", "--num-episodes=1", "positional", "--policy.nope=1", "--task", "-x", "--="]
)


def call(main, argv: list[str]) -> tuple[int, str]:
    """Run a CLI's ``main(argv)`` here: (exit status, stderr). An escaping exception fails the test."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, err.getvalue()


def runs_or_says_why(code: int, err: str, prog: str) -> None:
    event(f"exit {code}")
    if code == 0:
        return
    assert code in (1, 2), (code, err)
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines and lines[-1].startswith(prog) and ": error: " in lines[-1], err
    assert len(lines[-1]) < 2000, lines[-1]


def flags(pools: dict[str, st.SearchStrategy]) -> st.SearchStrategy[list[str]]:
    """1 to 3 flags drawn from ``pools`` (flag name -> value strategy), sometimes an unknown one too."""
    one = st.sampled_from(sorted(pools)).flatmap(lambda k: pools[k].map(lambda v: f"--{k}={v}"))
    unknown = st.one_of(st.just([]), st.just([]), st.just([]), UNKNOWN.map(lambda u: [u]))  # 1 in 4
    return st.tuples(st.lists(one, min_size=1, max_size=3), unknown).map(lambda pair: pair[0] + pair[1])


@pytest.fixture(scope="module")
def world(recorded, tmp_path_factory):
    """Real inputs the draws can point at: datasets, a remote copy, a checkpoint, metrics files."""
    base = tmp_path_factory.mktemp("fuzz")
    pendulum = base / "pendulum"
    shutil.copytree(recorded("pendulum", 2), pendulum)  # a copy: a draw may --overwrite it
    cartpole = recorded("cartpole", 1)
    remote = base / "remote"
    assert data_main(["push", "--repo_id=u/p", f"--root={pendulum}", f"--remote={remote}"]) == 0
    metrics = base / "metrics.json"
    argv = ["--policy.path=expert:pendulum", "--task=pendulum", "--num_episodes=1", "--batch_size=1"]
    assert call(eval_main, [*argv, "--progress=false", f"--output={metrics}"])[0] == 0
    (base / "not.json").write_text("{not json")
    (base / "other.json").write_text(json.dumps({"hello": 1}))
    checkpoint = save_repadapt_checkpoint(recorded("pendulum", 2), base / "ckpt" / "pretrained_model")
    return {
        "base": base,
        "pendulum": pendulum,
        "cartpole": cartpole,
        "remote": remote,
        "metrics": metrics,
        "checkpoint": checkpoint,
    }


def paths(world, *names: str) -> st.SearchStrategy[str]:
    fixed = [str(world[n]) for n in names] + [
        "/proc/nonexistent/x",
        "",
        str(world["base"] / "not.json"),
        "/proc/x",
    ]
    return st.one_of(
        st.sampled_from(fixed), REL_TEXT, st.integers(0, 10**6).map(lambda i: str(world["base"] / f"n{i}"))
    )


@given(data=st.data())
@FUZZ
def test_data_tools_run_or_say_why(world, data, monkeypatch):
    monkeypatch.chdir(world["base"])  # relative paths a draw makes land in the test's folder
    w = world
    repo_id = st.one_of(st.sampled_from(["local/p", "u/p", "bad id", "../x", "a/b/c", ""]), TEXT)
    roots = st.sampled_from(
        [
            f"['{w['cartpole']}','{w['pendulum']}']",
            "[]",
            f"['{w['pendulum']}']",
            "['/proc/nonexistent','/proc/x']",
            "x",
            "",
        ]
    )
    commands = {
        "record": {
            "task": st.one_of(
                st.sampled_from(["pendulum", "cartpole", "nope", "", "button-press-v3x"]), TEXT
            ),
            "num_episodes": SMALL,
            "seed": NUMBER,
            "expert_noise": NUMBER,
            "keep_failures": BOOL,
            "render": st.sampled_from(["false", "maybe", "2", ""]),
            "overwrite": BOOL,
            "root": paths(w, "pendulum"),
            "repo_id": repo_id,
            "expert_path": paths(w, "metrics"),
        },
        "info": {"repo_id": repo_id, "root": paths(w, "pendulum", "cartpole", "remote", "metrics")},
        "merge": {
            "repo_ids": st.sampled_from(["['local/c','local/p']", "[]", "x", "['a']", "['a','b','c']", ""]),
            "roots": roots,
            "repo_id": repo_id,
            "root": paths(w, "pendulum"),
            "overwrite": BOOL,
        },
        "push": {
            "repo_id": repo_id,
            "root": paths(w, "pendulum", "cartpole", "metrics"),
            "remote": st.one_of(
                st.sampled_from([str(w["remote"]), "memory://fuzz", "nope://x", ""]), REL_TEXT
            ),
            "private": BOOL,
        },
        "pull": {
            "repo_id": repo_id,
            "root": paths(w, "pendulum"),
            "remote": st.sampled_from(
                [str(w["remote"]), "memory://fuzz", "nope://x", "", "/proc/nonexistent"]
            ),
            "revision": st.one_of(st.sampled_from(["v3.0", "main"]), TEXT),
            "overwrite": BOOL,
        },
    }
    command = data.draw(st.sampled_from(sorted(commands)), label="command")
    base = {
        "record": [
            "--task=pendulum",
            "--num_episodes=1",
            f"--root={w['base'] / 'fresh'}",
            "--overwrite=true",
        ],
        "merge": [f"--root={w['base'] / 'merged'}", "--overwrite=true"],
        "push": [f"--remote={w['remote']}"],
        "pull": [
            "--repo_id=u/p",
            f"--remote={w['remote']}",
            f"--root={w['base'] / 'pulled'}",
            "--overwrite=true",
        ],
    }.get(command, [])
    argv = [command, *base, *data.draw(flags(commands[command]), label="flags")]
    code, err = call(data_main, argv)
    runs_or_says_why(code, err, f"repadapt-data {command}")
    # The shared inputs survive every draw (a refused command leaves them; a valid one rewrites them whole).
    assert data_main(["info", "--repo_id=local/p", f"--root={w['pendulum']}"]) == 0


@given(data=st.data())
@FUZZ
def test_evaluation_runs_or_says_why(world, data, monkeypatch):
    monkeypatch.chdir(world["base"])
    w = world
    policy = st.one_of(
        st.sampled_from(
            ["expert:pendulum", "expert:cartpole", "expert:nope", str(w["checkpoint"]), "/proc/nonexistent"]
        ),
        TEXT,
    )
    task = st.one_of(st.sampled_from(["pendulum", "cartpole", "hammer", "nope", ""]), TEXT)
    outputs = st.sampled_from([str(w["base"] / "m.json"), "/", "/proc/nope/m.json", "", str(w["base"])])
    if data.draw(st.booleans(), label="compare"):
        prog, argv = "repadapt-eval", ["compare", "--num_episodes=1", "--batch_size=1", "--progress=false"]
        before = st.sampled_from(
            [
                str(w["metrics"]),
                str(w["base"] / "not.json"),
                str(w["base"] / "other.json"),
                "/proc/nonexistent",
                "expert:pendulum",
                "",
            ]
        )
        pools = {
            "before": before,
            "after": before,
            "task": task,
            "num_episodes": SMALL,
            "batch_size": SMALL,
            "seed": NUMBER,
            "output": outputs,
            "device": st.sampled_from(["cpu", "tpu", ""]),
            "progress": BOOL,
        }
    else:
        prog = "repadapt-eval"
        argv = [
            "--policy.path=expert:pendulum",
            "--task=pendulum",
            "--num_episodes=1",
            "--batch_size=1",
            "--workers=1",
            "--progress=false",
            f"--output={w['base'] / 'm.json'}",
        ]
        pools = {
            "policy.path": policy,
            "policy.device": st.sampled_from(["cpu", "tpu", "cuda:7", ""]),
            "task": task,
            "num_episodes": SMALL,
            "batch_size": SMALL,
            "workers": SMALL,
            "seed": NUMBER,
            "output": outputs,
            "rerun": st.sampled_from([str(w["base"] / "r.rrd"), "/proc/x.rrd", "", str(w["base"])]),
            "rerun_episodes": SMALL,
            "render": st.sampled_from(["false", "maybe", "2"]),
            "dataset_root": paths(w, "pendulum", "cartpole"),
            "demo_seeds": st.one_of(st.sampled_from(["[0,1]", "[a]", "1", "[]", "[-1]", "[1.5]"]), TEXT),
            "progress": BOOL,
        }
    argv += data.draw(flags(pools), label="flags")
    code, err = call(eval_main, argv)
    runs_or_says_why(code, err, prog)


TRAIN_BASE = ["--policy.type=repadapt", "--policy.device=cpu", "--policy.push_to_hub=false", "--steps=2"]


@pytest.mark.parametrize(
    "flag, message",
    [
        ("--bogus=1", "unrecognized arguments: --bogus=1"),
        ("--batch_size=0", "--batch_size must be >= 1, got 0"),
        ("--batch_size=-3", "--batch_size must be >= 1, got -3"),
        ("--steps=-5", "--steps must be >= 1, got -5"),
        ("--steps=abc", "`steps`: Couldn't parse 'abc' into an int"),
        ("--policy.review_prob=1.5", "`review_prob` must lie in [0, 1], got 1.5"),
        ("--policy.review_prob=-0.1", "`review_prob` must lie in [0, 1], got -0.1"),
        (
            "--policy.review_schedule=all",
            "`review_schedule` must be one of ('shared', 'per_task'), got 'all'",
        ),
        ("--policy.hidden_dim=x", "`policy.hidden_dim`: Couldn't parse 'x' into an int"),
        ("--policy.hidden_dim=0", "`hidden_dim` must be a positive integer, got 0"),
        ("--policy.type=nope", "argument --policy.type: invalid choice: 'nope'"),
        ("--dataset.episodes=[a]", "`dataset.episodes.0`: Couldn't parse 'a' into an int"),
        (
            "--dataset.root=/proc/nonexistent/x",
            "--dataset.root=/proc/nonexistent/x holds no dataset and --dataset.repo_id",
        ),
    ],
)
def test_repadapt_train_bad_flags_give_one_line_errors(
    flag, message, recorded, tmp_path, monkeypatch, capsys, one_line_error
):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    root = recorded("pendulum", 2)
    argv = [
        *TRAIN_BASE,
        "--dataset.repo_id=local/p",
        f"--dataset.root={root}",
        f"--output_dir={tmp_path / 'o'}",
        flag,
    ]
    monkeypatch.setattr(sys, "argv", ["repadapt-train", *argv])
    with pytest.raises(SystemExit) as exit_:
        train_fast.main()
    assert exit_.value.code in (1, 2)
    one_line_error(capsys.readouterr().err, "repadapt-train: error: ", message)
    assert not (tmp_path / "o" / "checkpoints").exists()


@pytest.mark.parametrize(
    "flag, message",
    [
        ("--bogus=1", "unrecognized arguments: --bogus=1"),
        ("--seeds=[x]", "`seeds.0`: Couldn't parse 'x' into an int"),
        ("--review_prob=-0.5", "--review_prob must lie in [0, 1], got -0.5"),
        ("--review_prob=abc", "`review_prob`: Couldn't parse 'abc' into a float"),
        ("--batch_size=0", "--batch_size must be >= 1, got 0"),
        ("--source_episodes=-2", "--source_episodes must be >= 1, got -2"),
        ("--seeds=[]", "--seeds must name at least one seed"),
    ],
)
def test_experiment_bad_flags_give_one_line_errors(flag, message, tmp_path, capsys, one_line_error):
    assert experiment_main([flag, f"--output_dir={tmp_path / 'x'}"]) == 2
    one_line_error(capsys.readouterr().err, "repadapt-experiment: error: ", message)
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    "main, argv, prog, message",
    [
        (eval_main, ["--seed=null"], "repadapt-eval", "--seed needs a value of type int, got null"),
        (eval_main, ["--seed=-1"], "repadapt-eval", "--seed must be >= 0"),
        (eval_main, ["--seed=["], "repadapt-eval", "a flag value is not valid YAML"),
        (eval_main, ["compare", "--seed=-3"], "repadapt-eval", "--seed must be >= 0"),
        (data_main, ["info", "--repo_id=,"], "repadapt-data info", "a flag value is not valid YAML"),
        (
            data_main,
            ["record", "--task=~"],
            "repadapt-data record",
            "--task needs a value of type str, got null",
        ),
    ],
)
def test_values_the_fuzzer_found_give_one_line_errors(main, argv, prog, message, tmp_path, one_line_error):
    """Draws that once escaped as tracebacks (YAML syntax, YAML null, a negative simulator seed)."""
    base = ["--policy.path=expert:pendulum", "--task=pendulum", "--num_episodes=1", "--batch_size=1"]
    if main is eval_main and argv[0] != "compare":
        argv = [*base, f"--output={tmp_path / 'm.json'}", *argv]
    elif argv[0] == "compare":
        argv = [*argv, "--before=expert:pendulum", "--after=expert:pendulum", "--task=pendulum"]
    code, err = call(main, argv)
    assert code == 2 or (code == 1 and prog.startswith("repadapt-data"))
    one_line_error(err, f"{prog}: error: ", message)
