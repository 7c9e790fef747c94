"""Bad input to any repadapt CLI: one line ``PROG: error: MESSAGE`` on stderr, an exit status, no traceback.

Shared by repadapt-data, repadapt-train, repadapt-eval and repadapt-experiment. It lives here, beside
repadapt-train, because ``policies`` is the one package every CLI may import (``dataset_tools``
and ``eval`` import ``policies``; ``policies`` imports neither).

- :func:`parse_flags` runs a draccus / LeRobot parse and turns its failures (unknown flags,
  values of the wrong type, a config's own range check) into :class:`FlagError` with one line:
  argparse's usage dump and draccus' nested "could not decode" text are dropped, and a
  config's own message (``--review_prob must lie in [0, 1]``) is kept.
- :func:`run_cli` runs the command: a flag error exits with 2, an expected error (``errors``)
  with ``code``, Ctrl-C with 130; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import pickle
import sys
from collections.abc import Callable

import yaml
from draccus.utils import DecodingError, ParsingError

EXIT_FLAGS = 2
EXIT_INTERRUPTED = 130
# Errors that mean bad input or a bad environment (a path, a file, a value), not a bug.
USER_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError, pickle.UnpicklingError)


class FlagError(ValueError):
    """A command-line flag that does not parse or is out of range."""


def one_line(err: BaseException) -> str:
    """The message of ``err`` on one line."""
    return " ".join(str(err).split()) or type(err).__name__


def _chain(err: BaseException | None) -> list[BaseException]:
    seen: list[BaseException] = []
    while err is not None and err not in seen:
        seen.append(err)
        err = err.__cause__ or err.__context__
    return seen


def _flag_message(err: BaseException, captured: str) -> str:
    chain = _chain(err)
    for i, e in enumerate(chain[:-1]):
        if type(e) is ParsingError and "instantiate" in str(e):  # not its subclass DecodingError
            return one_line(chain[i + 1])  # a config's own check, raised in its __post_init__
    decoding = [e for e in chain if isinstance(e, DecodingError)]
    if decoding:
        return one_line(decoding[-1])  # the innermost: "`policy.hidden_dim`: Couldn't parse 'x' ..."
    errors = [line.split(": error: ", 1)[1] for line in captured.splitlines() if ": error: " in line]
    if errors:
        return errors[-1]  # argparse: "unrecognized arguments: --bogus=1"
    if not isinstance(err, SystemExit):
        return one_line(chain[-1])
    return one_line(captured.strip().splitlines()[-1] if captured.strip() else err)


def parse_flags[T](parse: Callable[[], T]) -> T:
    """Run ``parse`` (a draccus or LeRobot parse); raise :class:`FlagError` with one line on failure.

    What the parser prints while failing (argparse's usage, LeRobot's "error: ...") is held back;
    ``--help`` still prints and exits 0.
    """
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            cfg = parse()
        _check_no_null(cfg, "")
        return cfg
    except SystemExit as exit_:
        if exit_.code in (0, None):
            sys.stdout.write(out.getvalue())
            sys.stderr.write(err.getvalue())
            raise
        raise FlagError(_flag_message(exit_, err.getvalue() + out.getvalue())) from None
    except (DecodingError, ParsingError, ValueError, TypeError) as error:
        raise FlagError(_flag_message(error, err.getvalue())) from None
    except yaml.YAMLError as error:  # draccus reads each value as YAML: "--seed=[" fails there
        raise FlagError(f"a flag value is not valid YAML: {one_line(error)}") from None


_PLAIN = (int, float, bool, str, "int", "float", "bool", "str")


def _check_no_null(cfg: object, prefix: str) -> None:
    """``--seed=null`` (YAML's null, also ``~``) makes draccus set None even where the type is ``int``."""
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        return
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name, None)
        if value is None and f.type in _PLAIN:
            raise FlagError(
                f"--{prefix}{f.name} needs a value of type {getattr(f.type, '__name__', f.type)}, got null"
            )
        _check_no_null(value, f"{prefix}{f.name}.")


def run_cli(
    prog: str,
    body: Callable[[], object],
    errors: tuple[type[BaseException], ...] = USER_ERRORS,
    code: int = 1,
    interrupted: str = "",
) -> int:
    """Run ``body``; return 0, or print ``prog: error: ...`` and return the exit status of the error."""
    try:
        body()
    except FlagError as err:
        print(f"{prog}: error: {one_line(err)}", file=sys.stderr)
        return EXIT_FLAGS
    except (DecodingError, ParsingError) as err:  # flags parsed later, e.g. --policy.path's overrides
        print(f"{prog}: error: {_flag_message(err, '')}", file=sys.stderr)
        return EXIT_FLAGS
    except errors as err:
        print(f"{prog}: error: {one_line(err)}", file=sys.stderr)
        return code
    except KeyboardInterrupt:
        print(f"{prog}: interrupted{interrupted}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0
