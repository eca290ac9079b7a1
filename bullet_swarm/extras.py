"""The optional parts of the package (pyproject.toml's extras) and the one line that says how
to install a missing one.

The core (``pip install bullet_swarm``) runs a scenario and writes its outputs. Each extra adds
a job: ``plots`` (matplotlib: the PNG plots), ``sweep`` (Dask, pandas, pyarrow), ``viz``
(Rerun), ``rl`` (Gymnasium, PettingZoo), ``docs`` (the documentation site), ``fly`` (cflib,
for real Crazyflies). Their modules are imported only by the code that does that job, which
first calls :func:`require`: without the extra, one :class:`MissingExtra` line names the
``pip install`` to run, and the command lines exit 2.

The plots are the one part a job goes on without: a run, a comparison, a flight or a sweep
without matplotlib writes everything else, and its command line prints
:func:`plots_skipped`'s one line once (the summary of a run keeps it too).
"""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Sequence

#: The modules each extra brings, as imported (the packages of pyproject.toml's extras).
EXTRAS: dict[str, tuple[str, ...]] = {
    "plots": ("matplotlib",),
    "sweep": ("dask", "distributed", "pandas", "pyarrow"),
    "viz": ("rerun",),
    "rl": ("gymnasium", "pettingzoo"),
    "docs": ("mkdocs", "mkdocstrings"),
    "fly": ("cflib",),
}


class MissingExtra(ImportError):
    """An optional part is not installed; the message is one line with the pip command."""


def install_command(extra: str) -> str:
    """The command that installs ``extra``: ``pip install "bullet_swarm[extra]"``."""
    if extra not in EXTRAS:
        raise ValueError(f"no extra {extra!r}; the extras are {', '.join(EXTRAS)}")
    return f'pip install "bullet_swarm[{extra}]"'


def missing_modules(extra: str, modules: Sequence[str] | None = None) -> list[str]:
    """The modules of ``extra`` that cannot be imported here (found, not imported): all of
    its modules, or only ``modules``, the part of it that one job uses (e.g. reading a
    sweep's table needs pandas and pyarrow, not Dask)."""
    if extra not in EXTRAS:
        raise ValueError(f"no extra {extra!r}; the extras are {', '.join(EXTRAS)}")
    wanted = EXTRAS[extra] if modules is None else tuple(modules)
    foreign = [m for m in wanted if m not in EXTRAS[extra]]
    if foreign:
        raise ValueError(f"the {extra!r} extra brings {', '.join(EXTRAS[extra])}, "
                         f"not {', '.join(foreign)}")
    return [m for m in wanted if importlib.util.find_spec(m) is None]


def missing_message(extra: str, job: str, modules: Sequence[str] | None = None) -> str | None:
    """Why ``job`` cannot run, in one line naming the command that fixes it, or None when
    every module of ``extra`` (or the ``modules`` of it that ``job`` uses) is installed."""
    gone = missing_modules(extra, modules)
    if not gone:
        return None
    return (f"{job} needs the {extra!r} extra, which is not installed (no module "
            f"{', '.join(gone)}): {install_command(extra)}")


def require(extra: str, job: str, modules: Sequence[str] | None = None) -> None:
    """Raise :class:`MissingExtra` (one line) unless every module of ``extra`` (or the
    ``modules`` of it that ``job`` uses) is installed."""
    message = missing_message(extra, job, modules)
    if message is not None:
        raise MissingExtra(message)


def require_or_exit(extra: str, job: str, modules: Sequence[str] | None = None) -> None:
    """For scripts whose whole output needs ``extra`` (the benchmarks' and the docs' figure
    writers): its one line as ``error: ...`` on stderr and exit 1 unless it is installed,
    checked before any work."""
    message = missing_message(extra, job, modules)
    if message is not None:
        raise SystemExit(f"error: {message}")


def skipped_message(extra: str, what: str, modules: Sequence[str] | None = None) -> str | None:
    """One line saying that ``what`` was left out because ``extra`` (or the ``modules`` of it
    that make ``what``) is not installed, naming the command that adds it; None when it is."""
    gone = missing_modules(extra, modules)
    if not gone:
        return None
    return (f"{what} skipped: the {extra!r} extra is not installed (no module "
            f"{', '.join(gone)}): {install_command(extra)}")


def plots_skipped() -> str | None:
    """The line of a run, a comparison, a flight or a sweep without the ``plots`` extra (the
    PNG plots left out, the rest written), or None when matplotlib is installed."""
    return skipped_message("plots", "PNG plots")


def say_skipped(line: str | None) -> None:
    """A command line's one line on stderr for a part it left out (``line``, e.g.
    :func:`plots_skipped`'s or a summary's ``"plots_skipped"``); nothing for None or ""."""
    if line:
        print(f"bullet_swarm: {line}", file=sys.stderr)
