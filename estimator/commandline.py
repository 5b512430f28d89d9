"""What every command line of the testbed shares: options, value syntax, logging, errors, progress.

The commands (``icesim``, ``estimator``, ``experiments.*``) are thin layers over the libraries, and
they behave alike:

- ``--version``, and ``-v``/``-q`` for the log level (the libraries log through :mod:`logging`
  and never print; a command prints only its result);
- ``--set``/``--fit KEY=VALUE`` take TOML values (``5``, ``2.5``, ``true``, ``"text"``,
  ``[1, 2]``); a bare word that is not TOML is taken as a string, so ``--set eq10=literal`` works;
- seed lists have one syntax: ``7``, ``0-19``, ``0,3,7`` or ``0-4,10``;
- a bad input exits with status 2 and one line ``error: ...`` on stderr (raise :class:`UsageError`,
  or let the library's own error reach :func:`run`); argparse's own usage errors read the same;
- an output path is checked before any work (:func:`check_output_dir`, :func:`check_output_file`);
- a tqdm progress bar on stderr, shown on a terminal or with ``--progress`` (:func:`progress_bar`,
  and :func:`progress_steps` for a command made of a few long steps).

A command's ``main(argv=None) -> int`` is ``run(_main, argv, errors=(LibraryError,))``, so that the
same function serves ``python -m package`` and the installed script.

This module imports only the standard library at import time (tqdm on use), so a command's
``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import functools
import logging
import os
import re
import sys
import threading
import tomllib
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NoReturn

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2

DISTRIBUTION = "iceberg-auv-testbed"
PROJECT_LOGGERS = ("icesim", "estimator", "experiments", "benchmarks")
MAX_SEEDS = 1_000_000  # a longer seed list is a typo (0-10000000), not a study


class UsageError(Exception):
    """Bad input to a command line: reported as ``error: <message>``, exit status 2."""


def package_version() -> str:
    """The installed distribution's version (``0+unknown`` when run from a source tree only)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(DISTRIBUTION)
    except PackageNotFoundError:
        return "0+unknown"


def program_name(module: str, script: str) -> str:
    """The name a command was started by, for its usage line: the installed ``script`` if that is
    how it was started, else ``python -m module``."""
    return script if Path(sys.argv[0]).name == script else f"python -m {module}"


def add_standard_options(parser: argparse.ArgumentParser, *, progress: bool = False) -> None:
    """``--version``, ``-v``/``--verbose``, ``-q``/``--quiet`` (and ``--progress`` if asked).

    Also makes the parser's own usage errors (an unknown option, a missing argument) end with a
    line ``error: ...`` and exit status 2, as every other bad input does."""
    parser.add_argument("--version", action=_VersionAction,
                        help="show program's version number and exit")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output: -v the testbed's debug messages, -vv also other "
                             "libraries' (repeatable)")
    parser.add_argument("-q", "--quiet", action="count", default=0,
                        help="less log output: -q warnings and errors only, -qq errors only")
    if progress:
        parser.add_argument("--progress", action="store_true",
                            help="show the progress bar even when stderr is not a terminal")
    parser.error = functools.partial(_usage_error, parser)  # type: ignore[method-assign]


class _VersionAction(argparse.Action):
    """``--version`` (as argparse's ``action="version"``): the installed version, looked up only
    when asked (importlib.metadata scans the installed distributions: ~40 ms that every other
    start of a command would pay)."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 default: Any = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        sys.stdout.write(f"{parser.prog} ({DISTRIBUTION} {package_version()})\n")
        parser.exit()


def _usage_error(parser: argparse.ArgumentParser, message: str) -> None:
    parser.print_usage(sys.stderr)
    parser.exit(EXIT_USAGE, f"error: {message}\n")


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is at the time of the record (so that a command run
    in-process under a test's captured stderr, and later ones, each log to their own).

    Below ``-vv`` it lets other libraries' records through only from WARNING up."""

    def __init__(self, everyone_from: int) -> None:
        super().__init__()
        self.everyone_from = everyone_from

    @property
    def stream(self):  # type: ignore[override]
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno < self.everyone_from and record.name.partition(".")[0] not in PROJECT_LOGGERS:
            return False
        return super().filter(record)


class _Formatter(logging.Formatter):
    """``message`` for information, ``warning: message`` (``error:``, ``debug: logger:``) else."""

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        if record.levelno == logging.INFO:
            return text
        if record.levelno < logging.INFO:
            return f"debug: {record.name}: {text}"
        return f"{record.levelname.lower()}: {text}"


def configure_logging(args: argparse.Namespace) -> int:
    """Send log records to stderr at the level ``-v``/``-q`` ask for; returns that level.

    Default: the testbed's information (INFO) and other libraries' warnings. ``-v``: the testbed's
    debug messages too; ``-vv``: everyone's. ``-q``: warnings and errors only; ``-qq``: errors
    only. Sets the root logger's level and replaces this module's handler, nothing else."""
    verbosity = getattr(args, "verbose", 0) - getattr(args, "quiet", 0)
    level = {1: logging.DEBUG, 0: logging.INFO, -1: logging.WARNING}.get(
        verbosity, logging.DEBUG if verbosity > 0 else logging.ERROR)
    root = logging.getLogger()
    for old in [h for h in root.handlers if isinstance(h, _StderrHandler)]:
        root.removeHandler(old)
    handler = _StderrHandler(everyone_from=level if verbosity >= 2 else max(level, logging.WARNING))
    handler.setLevel(level)  # also for libraries that set their own loggers' levels (distributed)
    handler.setFormatter(_Formatter("%(message)s"))
    root.addHandler(handler)
    root.setLevel(level)
    return level


def parse_value(text: str) -> Any:
    """A TOML value (``5``, ``2.5``, ``true``, ``"a"``, ``[1, 2]``, ``{a = 1}``); a bare word that
    does not parse as TOML is the string itself. TOML arrays become tuples (configs are frozen)."""
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if not text.strip() or any(ch in text for ch in "[]{}\"'="):
            raise UsageError(f"{text!r} is not a TOML value (strings with spaces or quotes need "
                             f"TOML quotes, e.g. 'key=\"a b\"')") from None
        return text.strip()
    return _tuples(value)


def _tuples(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    if isinstance(value, dict):
        return {k: _tuples(v) for k, v in value.items()}
    return value


def parse_assignments(items: Iterable[str], option: str = "--set") -> dict[str, Any]:
    """``KEY=VALUE`` strings → ``{KEY: value}`` with TOML values (:func:`parse_value`). Keys may be
    dotted (``pairs.cap_m``); a key given twice keeps its last value."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UsageError(f"{option} {item!r}: expected KEY=VALUE")
        try:
            out[key] = parse_value(text)
        except UsageError as exc:
            raise UsageError(f"{option} {key}: {exc}") from None
    return out


_SEED = re.compile(r"\s*(\d+)\s*")
_RANGE = re.compile(r"\s*(\d+)\s*-\s*(\d+)\s*")
_NEGATIVE = re.compile(r"\s*-\s*\d+\s*")


def parse_seeds(text: str, option: str = "--seeds") -> list[int]:
    """One seed syntax everywhere: ``7``, ``0-19`` (inclusive), ``0,3,7``, or a mix (``0-4,10``).
    Returns the seeds in the order given, without repeats; seeds are integers ≥ 0."""
    seeds: dict[int, None] = {}  # insertion-ordered set
    for part in str(text).split(","):
        if match := _SEED.fullmatch(part):
            values: Iterable[int] = (int(match[1]),)
        elif match := _RANGE.fullmatch(part):
            lo, hi = int(match[1]), int(match[2])
            if hi < lo:
                raise UsageError(f"{option} {text!r}: the range {part.strip()!r} runs backwards")
            if hi - lo + 1 + len(seeds) > MAX_SEEDS:
                raise UsageError(f"{option} {text!r}: more than {MAX_SEEDS} seeds")
            values = range(lo, hi + 1)
        elif _NEGATIVE.fullmatch(part):
            raise UsageError(f"{option} {text!r}: seed {part.strip()} is negative; seeds are "
                             f"integers >= 0")
        else:
            raise UsageError(f"{option} {text!r}: {part.strip()!r} is not a seed; use e.g. 7, 0-19 "
                             f"or 0,3,7")
        seeds.update(dict.fromkeys(values))
    return list(seeds)


def parse_seed(text: str, option: str = "--seed") -> int:
    """Exactly one seed (an integer ≥ 0), with :func:`parse_seeds`'s messages."""
    seeds = parse_seeds(text, option)
    if len(seeds) != 1:
        raise UsageError(f"{option} {text!r}: takes one seed, not {len(seeds)}")
    return seeds[0]


def format_seeds(seeds: Iterable[int]) -> str:
    """The shortest text :func:`parse_seeds` reads back as ``seeds`` (repeats dropped): runs of
    consecutive seeds become ranges, e.g. ``[0, 1, 2, 3, 7]`` → ``"0-3,7"``."""
    parts: list[str] = []
    run: list[int] = []
    for seed in dict.fromkeys(seeds):
        if run and seed == run[-1] + 1:
            run.append(seed)
            continue
        if run:
            parts.append(_run_text(run))
        run = [seed]
    if run:
        parts.append(_run_text(run))
    return ",".join(parts)


def _run_text(run: list[int]) -> str:
    if len(run) == 1:
        return str(run[0])
    if len(run) == 2:
        return f"{run[0]},{run[1]}"
    return f"{run[0]}-{run[-1]}"


def check_output_dir(path: str | os.PathLike, option: str = "--out") -> Path:
    """An output folder that exists or can be made: its nearest existing ancestor is a writable
    folder. Checked before any work; the folder itself is made by the caller when it writes."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{option} {str(out)!r} exists and is not a folder")
    _check_writable_ancestor(out, option)
    return out


def check_output_file(path: str | os.PathLike, option: str = "--out") -> Path:
    """An output file whose folder exists and is writable (the file itself may exist)."""
    out = Path(path)
    if out.is_dir():
        raise UsageError(f"{option} {str(out)!r} is a folder; give a file name")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{option} {str(out)!r}: the folder {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK):
        raise UsageError(f"{option} {str(out)!r}: the folder {str(parent)!r} is not writable")
    if out.exists() and not os.access(out, os.W_OK):
        raise UsageError(f"{option} {str(out)!r} exists and is not writable")
    return out


def _check_writable_ancestor(out: Path, option: str) -> None:
    ancestor = out
    while not ancestor.exists():
        if ancestor.parent == ancestor:
            break
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        raise UsageError(f"{option} {str(out)!r}: {str(ancestor)!r} is a file, not a folder")
    if not os.access(ancestor, os.W_OK):
        raise UsageError(f"{option} {str(out)!r}: {str(ancestor)!r} is not writable")


def progress_bar(total: int | None = None, *, enabled: bool | None = None, desc: str | None = None,
                 unit: str = "run", **options: Any):
    """A tqdm bar on stderr: shown when stderr is a terminal, or when ``enabled`` is True (the
    ``--progress`` flag); otherwise a disabled bar with the same interface. ``options`` go to
    tqdm (``initial``, ``smoothing``, ...; ``leave`` is False unless given). A bar not shown is a
    :class:`_HiddenBar`, which does not import tqdm (~50 ms of a command's start)."""
    show = bool(enabled) or sys.stderr.isatty()
    if not show:
        return _HiddenBar(total=total, initial=options.get("initial", 0))
    from tqdm.std import tqdm  # the terminal's bar (tqdm.auto would also load asyncio)

    options.setdefault("leave", False)
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=False, **options)


class _HiddenBar:
    """The part of tqdm's interface that the commands use, for a bar that is not shown: it counts
    (``n``, ``total``) and draws nothing."""

    disable = True

    def __init__(self, total: int | None = None, initial: int = 0) -> None:
        self.total, self.n = total, initial

    def update(self, n: int = 1) -> None:
        self.n += n

    def reset(self, total: int | None = None) -> None:
        self.n = 0
        if total is not None:
            self.total = total

    def set_description_str(self, *args: Any, **kwargs: Any) -> None:
        pass

    set_description = set_postfix = set_postfix_str = refresh = close = set_description_str

    def __enter__(self) -> _HiddenBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@contextmanager
def progress_steps(names: Sequence[str], *, enabled: bool | None = None,
                   desc: str | None = None) -> Iterator[Callable[[str], None]]:
    """A progress bar of a few named steps, for a command whose work is a few long calls::

        with progress_steps(["read survey", "fit", "write"], enabled=args.progress) as step:
            step("read survey"); survey = read_survey(path)
            step("fit"); estimate = fit(survey, config)
            ...

    ``step(name)`` marks the previous step done and shows ``name``; leaving the block marks the
    last one done. While shown, the bar is redrawn every second so that its clock runs during a
    long step."""
    # the rate and the time left of steps of unequal length would mislead: show the time so far
    bar = progress_bar(total=len(names), enabled=enabled, desc=desc, unit="step",
                       bar_format="{desc} |{bar}| {n_fmt}/{total_fmt} [{elapsed}]")
    prefix = f"{desc}: " if desc else ""
    started = False

    def step(name: str) -> None:
        nonlocal started
        if started:
            bar.update(1)
        started = True
        bar.set_description_str(prefix + name)

    stop = threading.Event()
    ticker = None
    if not bar.disable:
        ticker = threading.Thread(target=_redraw, args=(bar, stop), daemon=True)
        ticker.start()
    try:
        yield step
        if started:
            bar.update(1)
    finally:
        stop.set()
        if ticker is not None:
            ticker.join()
        bar.close()


def _redraw(bar, stop: threading.Event) -> None:
    while not stop.wait(1.0):
        bar.refresh()


def _message(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    return str(exc)


def exit_now(code: int | None) -> NoReturn:
    """End a command's process with exit status ``code`` (None: 0) without the interpreter's
    teardown: for the ``if __name__ == "__main__":`` of a command that writes no file (its output
    is stdout and stderr, flushed here, and the log, shut down here), never in a library call.

    Python's teardown clears every module and collects what they hold: after a fit (numba,
    SciPy, trimesh loaded) it takes ~0.3 s idle, ~1 s on a busy machine, as long as the fit
    itself. The process's state dies with it anyway."""
    try:
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
    except BaseException:  # a broken pipe, say: still end with the command's own status
        pass
    os._exit(code or 0)   # os._exit: documented, public (the underscore is historical)


def run(main: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None = None,
        errors: tuple[type[BaseException], ...] = ()) -> int:
    """Call ``main(argv)`` and turn bad input into ``error: ...`` with exit status 2.

    ``errors`` are the library's own bad-input exceptions (e.g. ``SurveyError``, ``ScenarioError``);
    :class:`UsageError`, a missing file and a permission error are always bad input. argparse's
    exits (``--help``, ``--version``, a usage error) are returned as exit statuses, so that
    ``main([...])`` in a test returns rather than raises. With ``-v`` the traceback of a bad
    input is logged at debug level."""
    try:
        return main(argv)
    except (UsageError, FileNotFoundError, PermissionError, IsADirectoryError, NotADirectoryError,
            *errors) as exc:
        logging.getLogger(__name__).debug("bad input", exc_info=True)
        print(f"error: {_message(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except SystemExit as exc:
        if exc.code is None or isinstance(exc.code, int):
            return exc.code or EXIT_OK
        print(exc.code, file=sys.stderr)
        return EXIT_FAILED
