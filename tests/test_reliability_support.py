"""Helpers shared by tests/test_fuzz_*.py and tests/test_reliability_*.py (no tests here).

- `FUZZ`: hypothesis settings for reader fuzzing: a modest example count (the CI machine has
  two cores), no per-example deadline (speed is not what these tests judge), no example
  database written into the checkout.
- `time_limit`: a hard wall-clock limit per example (SIGALRM), so a reader that loops forever
  fails the test instead of hanging it; hypothesis' deadline only judges an example after it
  returns.
- `assert_input_error`: the one shape every user-input failure must have.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from pathlib import Path

from hypothesis import HealthCheck, settings

from model.errors import InputError

FUZZ = settings(
    max_examples=60,
    # No per-example deadline: it judges speed, which on a shared two-core machine is noise (an
    # example took 3.5 s under two trainings); hangs are caught by `time_limit` instead.
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                           HealthCheck.data_too_large],
    derandomize=True,  # a fixed seed, so a CI failure reproduces locally
)


class ExampleTimeout(Exception):
    """An example ran past `time_limit` (a hang)."""


@contextlib.contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Raise ExampleTimeout if the body runs longer than `seconds` (main thread, POSIX)."""

    def _expired(signum, frame):
        raise ExampleTimeout(f"example ran past {seconds} s")

    old = signal.signal(signal.SIGALRM, _expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def assert_input_error(exc: BaseException, allowed_paths: tuple[Path, ...], need_line: bool = False) -> InputError:
    """`exc` is an InputError that names one of `allowed_paths`, its message starts with that
    path (and `path:line:` when it knows the line); `need_line`: the line must be known."""
    assert isinstance(exc, InputError), f"{type(exc).__name__} escaped: {exc!r}"
    assert exc.path is not None, f"InputError names no file: {exc}"
    assert exc.path in allowed_paths, (exc.path, allowed_paths, str(exc))
    text = str(exc)
    if exc.line is not None:
        assert text.startswith(f"{exc.path}:{exc.line}: "), text
        assert exc.line >= 1, text
    else:
        assert not need_line, f"no line number in: {text}"
        assert text.startswith(f"{exc.path}: "), text
    assert "\n" not in exc.detail, text
    return exc


def default_sigint() -> None:
    """preexec_fn for children that a test interrupts: restore SIGINT's default disposition.
    A shell without job control starts background jobs (CI runners, `cmd &`) with SIGINT
    ignored, the child inherits that and Python then never raises KeyboardInterrupt."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)
