"""The one exception type for bad evaluation input: the CLI prints its message, never a traceback."""

from __future__ import annotations


class EvalInputError(ValueError):
    """Bad input to an evaluation (a flag, a path, a policy that does not fit the task).

    The message names the flag or path at fault; ``repadapt-eval`` prints it and exits with 2.
    """
