"""``morphorod``: the command line of the scenarios of docs/model.md §9.

::

    morphorod scenarios                         # the presets, one line each
    morphorod scenarios NAME --ros-params F     # a params file that runs NAME in the ROS node
    morphorod simulate NAME --hours H [--set name=value ...] --out DIR
    morphorod analyze DIR [--from H] [--to H]  # tip-orbit metrics of a simulated run
    morphorod stability [NAME] [--set name=value ...] [--map FILE [--scheduler ADDR]]
    morphorod sweep NAME --grid name=A:B:N [--grid ...] --hours H --out DIR [--scheduler ADDR]
    morphorod fit TRACK.csv --scenario NAME --free NAME=LOW:HIGH ... [--out DIR]  # docs/fitting.md

``--set`` takes parameter-table names (``morphorod_core/parameters.py``); values are numbers
(``1e-3``), booleans (``true``/``false``), vectors (``0,1e-6,0``) or words (``linear``). Bad
arguments give one line on stderr (``morphorod: error: ...``) and exit code 2, no traceback;
a missing optional package names its extra (``pip install '.[bag]'``). Ctrl-C or SIGTERM ends
a command with one line and exit code 130, keeping what was computed (simulate writes the run
so far, a sweep keeps its finished points). ``--out`` is new, empty, or a previous run of the
same command (replaced with ``--overwrite``, a sweep resumed); other files are never touched.

This module parses and runs the commands; the files are written by :mod:`.recording` (CSV,
NPZ, JSON, the MCAP rosbag2, ROS params files) and the figures drawn by :mod:`.figures`. Heavy
imports (matplotlib, rosbags, the stability module) happen only in the sub-command that needs
them. Nothing here imports ``morphorod_ros`` (test/test_layering.py).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .analysis.figures import PLOTS
from .parameters import BOOL, FLOAT, HOUR, INT, STR, VECTOR3, ShootParams, spec

__all__ = ["main", "parse_assignment", "parse_value", "UsageError"]

PROG = "morphorod"


class UsageError(Exception):
    """A bad command line: reported as one line, exit code 2."""


# ------------------------------------------------------------------------------------------------
# argument parsing
# ------------------------------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        raise UsageError(message)


_TRUE = {"true", "yes", "on", "1"}
_FALSE = {"false", "no", "off", "0"}


#: Names a user finds in the README's tables that are command-line options, not table entries.
_OPTIONS = {"n_elements": "n_elements is not a --set parameter: the initial element count is the "
                          "option --n-elements (of simulate and sweep; the ROS node's n_elements "
                          "parameter)"}


def _spec(name: str):
    """:func:`spec`, with a pointer to the option for a name that is one (``n_elements``)."""
    if name in _OPTIONS:
        raise ValueError(_OPTIONS[name])
    return spec(name)  # ValueError: unknown parameter 'x' (did you mean ...)


def parse_value(name: str, text: str) -> Any:
    """Convert the command-line ``text`` for parameter ``name`` to the table's type.

    ``ValueError`` naming the parameter for an unknown name or an unreadable value (range checks
    happen when the :class:`ShootParams` is built).
    """
    s = _spec(name)
    raw = text.strip()
    where = f"parameter '{name}'"
    if s.kind == BOOL:
        low = raw.lower()
        if low in _TRUE:
            return True
        if low in _FALSE:
            return False
        raise ValueError(f"{where}: expected true/false, got {text!r}")
    if s.kind == STR:
        return raw
    if s.kind == VECTOR3:
        parts = [p for p in raw.strip("[]() ").replace(";", ",").split(",")]
        try:
            vec = tuple(float(p) for p in parts)
        except ValueError:
            raise ValueError(f"{where}: expected 3 comma-separated numbers, got {text!r}") \
                from None
        if len(vec) != 3:
            raise ValueError(f"{where}: expected 3 comma-separated numbers, got {text!r}")
        return vec
    try:
        number = float(raw)
    except ValueError:
        raise ValueError(f"{where}: expected a number, got {text!r}") from None
    if s.kind == INT:
        if not math.isfinite(number) or number != int(number):
            raise ValueError(f"{where}: expected an integer, got {text!r}")
        return int(number)
    return number


def parse_assignment(text: str) -> tuple[str, Any]:
    """``'name=value'`` → ``(name, value)`` (see :func:`parse_value`)."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ValueError(f"--set expects name=value, got {text!r}")
    return name, parse_value(name, value)


def _overrides(assignments: Sequence[str] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for text in assignments or ():
        name, value = _checked(parse_assignment, text)
        out[name] = value
    return out


def _checked(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` with a ``ValueError`` (bad user input) turned into a
    :class:`UsageError`."""
    try:
        return fn(*args, **kwargs)
    except ValueError as exc:
        raise UsageError(_one_line(exc)) from None


def _writable_dir(flag: str, path: Path) -> list[Path]:
    """Create ``path`` (a directory) and check that a file can be written in it, or raise a
    :class:`UsageError` naming ``flag``: an output problem is found before the computation.
    Returns the directories it created, deepest last (:func:`_remove_created` undoes them)."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag} {path}: exists and is not a directory")
    created = [d for d in (path, *path.parents) if not d.exists()][::-1]
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        _remove_created(created)
        reason = exc.strerror or _one_line(exc)
        raise UsageError(f"{flag} {path}: not a writable directory ({reason})") from None
    return created


def _remove_created(created: Sequence[Path]) -> None:
    """Remove the (still empty) directories that :func:`_writable_dir` created."""
    for d in reversed(created):
        with contextlib.suppress(OSError):
            d.rmdir()


#: What ``morphorod simulate`` and ``morphorod sweep`` write into ``--out``.
_SIMULATE_FILES = {"run.json", "tip.csv", "shapes.csv", "run.npz", "bag"}
_SWEEP_FILES = {"points", "sweep.csv", "sweep.nc", "phase_diagram.png"}


def _previous_run(path: Path, command: str) -> tuple[set[str], str] | None:
    """``(names, description)`` of the previous ``command`` run that ``path`` holds (the names
    in ``path`` it wrote), or ``None`` if ``path`` holds no such run. A simulate run is known by
    its ``run.json``, a sweep by its ``points`` store."""
    if command == "simulate":
        try:
            summary = json.loads((path / "run.json").read_text())
        except (OSError, ValueError):
            return None
        if not (isinstance(summary, dict) and summary.get("command", command) == command
                and isinstance(summary.get("files"), dict) and "params" in summary):
            return None
        names = set(_SIMULATE_FILES)
        for v in summary["files"].values():  # figures, perhaps in --figures-dir
            f = Path(str(v))
            if f.parent == Path(".") or f.parent.resolve() == path.resolve():
                names.add(f.name)
        hours = summary.get("simulated_hours")
        hours = f", {hours:g} h" if isinstance(hours, (int, float)) else ""
        return names, f"a previous simulate run ({summary.get('scenario') or 'run'}{hours})"
    if (path / "points").is_dir():
        return set(_SWEEP_FILES), "a previous sweep"
    return None


def _check_out(path: Path, command: str, overwrite: bool, resume: bool = False) -> list[Path]:
    """Check ``--out`` before any work: new or empty, or a previous ``command`` run (resumed if
    ``resume``, else only with ``overwrite``); never a directory of other files. Returns the
    files of a previous run to remove before writing (``overwrite``)."""
    if not path.is_dir():
        return []
    present = sorted(p.name for p in path.iterdir())
    if not present:
        return []
    previous = _previous_run(path, command)
    foreign = present if previous is None else [n for n in present if n not in previous[0]]
    if foreign:
        shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
        what = "not empty" if previous is None else f"holds {previous[1]} and other files"
        raise UsageError(f"--out {path}: {what} ({shown}); give a new or empty directory "
                         f"(morphorod never deletes files it did not write)")
    if overwrite:
        return [path / n for n in present]
    if resume:
        return []
    raise UsageError(f"--out {path}: holds {previous[1]}; add --overwrite to replace it")


def _remove(paths: Sequence[Path]) -> None:
    """Delete the files of a previous run (``--overwrite``)."""
    for p in paths:
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        elif p.exists() or p.is_symlink():
            p.unlink()


def _writable_file(flag: str, path: Path, formats: Sequence[str]) -> None:
    """Check that ``path`` has a known format (its extension) and can be written, or raise a
    :class:`UsageError` naming ``flag``."""
    ext = path.suffix.lower().lstrip(".")
    if ext not in formats:
        raise UsageError(f"{flag} {path}: unknown format {('.' + ext) if ext else '(none)'}; "
                         f"use one of {', '.join('.' + f for f in formats)}")
    if path.is_dir():
        raise UsageError(f"{flag} {path}: is a directory")
    parent = path.parent
    _writable_dir(flag, parent)
    if path.exists() and not os.access(path, os.W_OK):
        raise UsageError(f"{flag} {path}: not writable")


def _figure_formats() -> tuple[str, ...]:
    from .analysis.figures import file_formats

    return file_formats()


def _positive(kind):
    what = "a positive integer" if kind is int else "a positive number"

    def convert(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return value

    convert.__name__ = kind.__name__
    return convert


def _bag_start(text: str) -> float:
    from .analysis.recording import parse_start_time
    try:
        return parse_start_time(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


SET_HELP = ("override a parameter, repeatable: NAME=VALUE with NAME from the parameter table "
            "(docs/parameters.md) and VALUE in SI units (m, s, kg, N, Pa, rad; e.g. "
            "length=0.05, growth_time=72000, perturbation.load=0,1e-8,0)")


def _scenario_epilog() -> str:
    """The list of scenario names with their descriptions, for ``--help``."""
    import textwrap

    from .scenarios import ALIASES, list_scenarios

    lines = ["scenarios (also the node's `preset`):"]
    for name, text in list_scenarios():
        lines += textwrap.wrap(text, 96, initial_indent=f"  {name:<28} ",
                               subsequent_indent=" " * 31)
    lines.append("  aliases: " + ", ".join(f"{a} = {n}" for a, n in ALIASES.items()))
    return "\n".join(lines)


def _build_parser() -> argparse.ArgumentParser:
    from ._version import __version__
    from .analysis.sweep import MAX_POINTS

    MAX_MAP_POINTS = 1_000_000  # a map point is ~15 ms of CPU: about 4 CPU hours

    p = _Parser(prog=PROG, description="Scenarios of a growing plant shoot as a 3D "
                "morphoelastic rod (docs/model.md §9): run, analyse, check linear stability.")
    p.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    listed = dict(epilog=_scenario_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter)

    sc = sub.add_parser("scenarios", help="list the scenarios (= the node's presets)", **listed)
    sc.add_argument("name", nargs="?", help="show one scenario in full")
    sc.add_argument("--ros-params", metavar="FILE", help="write a ROS 2 params file that starts "
                    "the shoot node with this scenario's parameters")
    sc.add_argument("--set", action="append", metavar="NAME=VALUE", help=SET_HELP)

    sim = sub.add_parser("simulate", help="run a scenario and write trajectory, bag and figures",
                         **listed)
    sim.add_argument("scenario", help="a scenario name (listed below)")
    sim.add_argument("--hours", type=_positive(float), help="plant hours (default: the "
                     "scenario's suggested duration)")
    sim.add_argument("--set", action="append", metavar="NAME=VALUE", help=SET_HELP)
    sim.add_argument("--out", required=True, metavar="DIR", help="output directory: new or "
                     "empty, or a previous simulate run with --overwrite")
    sim.add_argument("--overwrite", action="store_true", help="replace the previous simulate "
                     "run in --out (its files are removed first; other files are never touched)")
    sim.add_argument("--n-elements", type=_positive(int), help="initial rod elements "
                     "(default: the scenario's)")
    sim.add_argument("--sample", type=_positive(float), metavar="SECONDS",
                     help="tip sampling interval (default: the time step, at most 1/48 of the "
                     "oscillator period when the oscillator is on, so that orbits are smooth; "
                     "a shorter interval shortens the steps to land on every sample)")
    sim.add_argument("--shapes", type=_positive(int), default=12, metavar="K",
                     help="number of sampled shapes (default 12)")
    sim.add_argument("--progress", action="store_true", help="progress bar even if stderr is "
                     "not a terminal")
    sim.add_argument("--no-bag", action="store_true", help="do not write the rosbag2")
    sim.add_argument("--bag-start", type=_bag_start, metavar="TIME", help="wall-clock time "
                     "at which the bag's receive times start (s since the Unix epoch or ISO "
                     "8601; default: when the run started), plant time added")
    sim.add_argument("--no-figures", action="store_true", help="do not write PNG figures")
    sim.add_argument("--figure-prefix", default="", metavar="TEXT",
                     help="prefix of the PNG file names")
    sim.add_argument("--plots", default=",".join(PLOTS), metavar="LIST",
                     help=f"comma-separated figures to write (default all: {','.join(PLOTS)})")
    sim.add_argument("--xy-last", type=_positive(float), metavar="HOURS", help="colour only "
                     "the last HOURS of the tip projection (the rest grey)")
    sim.add_argument("--figures-dir", metavar="DIR", help="write the PNG figures here instead "
                     "of --out (e.g. docs/figures)")

    an_ = sub.add_parser("analyze", help="tip-orbit metrics of a run written by simulate")
    an_.add_argument("run", metavar="DIR", help="output directory of `morphorod simulate`")
    an_.add_argument("--from", dest="start", type=float, metavar="H", help="window start [h]")
    an_.add_argument("--to", dest="stop", type=float, metavar="H", help="window end [h]")
    an_.add_argument("--peaks", type=_positive(int), default=3, help="spectral peaks to print")

    st = sub.add_parser("stability", help="critical length, critical growth rate, leading "
                        "eigenvalues of the straight shoot (docs/model.md §10)", **listed)
    st.add_argument("scenario", nargs="?", default="paper_constant", help="start from a "
                    "scenario's parameters (default: paper_constant, Table 1, reduced model)")
    st.add_argument("--set", action="append", metavar="NAME=VALUE", help=SET_HELP)
    st.add_argument("-k", type=_positive(int), default=4, help="eigenvalues to print (default 4)")
    st.add_argument("--map", metavar="FILE", help="write a stability map PNG (paper Fig. 5)")
    st.add_argument("--x", default="length", metavar="NAME", help="map x axis (default length)")
    st.add_argument("--x-range", default="0.02:0.078:40", metavar="A:B:N",
                    help="x values, linearly spaced (default 0.02:0.078:40)")
    st.add_argument("--y", default="growth_rate", metavar="NAME",
                    help="map y axis (default growth_rate = 1/τg in 1/s)")
    st.add_argument("--y-range", default="2e-6:2e-4:40", metavar="A:B:N",
                    help="y values, linearly spaced (default 2e-6:2e-4:40)")
    st.add_argument("--max-points", type=_positive(int), default=MAX_MAP_POINTS, metavar="N",
                    help=f"refuse a map of more than N points (default {MAX_MAP_POINTS})")
    _engine_arguments(st)

    sw = sub.add_parser("sweep", help="run a scenario over a parameter grid on Dask: "
                        "sweep.csv, sweep.nc, phase diagram (docs/sweeps.md)", **listed)
    sw.add_argument("scenario", help="a scenario name (listed below)")
    sw.add_argument("--grid", action="append", required=True, metavar="NAME=A:B:N",
                    help="a grid axis: N values from A to B (SI units), or NAME=v1,v2,...; "
                    "repeatable (NAME: a parameter-table name or growth_rate = 1/τg)")
    sw.add_argument("--log", action="append", default=[], metavar="NAME",
                    help="space this axis geometrically (A, B > 0)")
    sw.add_argument("--set", action="append", metavar="NAME=VALUE", help=SET_HELP)
    sw.add_argument("--hours", type=_positive(float), required=True, help="plant hours per point")
    sw.add_argument("--n-elements", type=_positive(int), help="rod elements (default: the "
                    "scenario's)")
    sw.add_argument("--out", required=True, metavar="DIR", help="output directory: new or "
                    "empty, or a previous sweep (a rerun resumes from the points stored there)")
    sw.add_argument("--overwrite", action="store_true", help="remove the previous sweep's "
                    "files in --out and compute every point afresh")
    sw.add_argument("--max-points", type=_positive(int), default=MAX_POINTS, metavar="N",
                    help=f"refuse a grid of more than N points (default {MAX_POINTS}), saying "
                    "what it would cost")
    sw.add_argument("--no-figure", action="store_true", help="do not write phase_diagram.png")
    _engine_arguments(sw)

    from .cli_fit import add_fit_parser  # `morphorod fit` (docs/fitting.md)

    add_fit_parser(sub, listed)
    return p


def _engine_arguments(p) -> None:
    p.add_argument("--scheduler", metavar="ADDR", help="Dask scheduler, e.g. tcp://host:8786 "
                   "(default DASK_SCHEDULER_ADDRESS, else a local cluster)")
    p.add_argument("--workers", type=_positive(int), metavar="N", help="local worker processes "
                   "(default: one per core); with --scheduler, wait for N workers")
    p.add_argument("--progress", action="store_true", help="progress bar even if stderr is "
                   "not a terminal")


# ------------------------------------------------------------------------------------------------
# scenarios
# ------------------------------------------------------------------------------------------------
def _cmd_scenarios(args) -> int:
    from . import scenarios as S

    if args.name is None:
        if args.ros_params or args.set:
            raise UsageError("--ros-params and --set need a scenario name")
        width = max(len(n) for n in S.SCENARIOS)
        for name, text in S.list_scenarios():
            print(f"{name:<{width}}  {text}")
        print("aliases: " + ", ".join(f"{a} = {n}" for a, n in S.ALIASES.items()))
        return 0
    sc = _checked(S.scenario, args.name)
    params = _checked(sc.params, **_overrides(args.set))
    if args.ros_params:
        from .analysis.recording import ros_params_text

        path = Path(args.ros_params)
        _writable_file("--ros-params", path, ("yaml", "yml"))
        path.write_text(ros_params_text(sc.name, sc.description, params, sc.n_elements,
                                        sc.events, path.name))
        print(f"wrote {args.ros_params}: ros2 run morphorod_ros shoot_node --ros-args "
              f"--params-file {args.ros_params}")
        return 0
    print(f"{sc.name}: {sc.description}")
    print(f"  claim (docs/model.md §9): {sc.claim}")
    print(f"  base preset: {sc.base}; suggested: {sc.hours:g} h, {sc.n_elements} elements")
    changed = {k: v for k, v in params.items() if v != S.BASES[sc.base]()[k]}
    for k, v in changed.items():
        print(f"  {k} = {_fmt_value(v)}")
    for e in sc.events:
        changes = ", ".join(f"{k} = {_fmt_value(v)}" for k, v in e.changes.items())
        if e.lights is not None:
            lit = [i for i, on in enumerate(e.lights["on"]) if on]
            changes = ", ".join(filter(None, [changes, f"lamps lit {lit} of "
                                                       f"{len(e.lights['on'])}"]))
        print(f"  at {e.time / HOUR:g} h: {changes}")
    return 0


def _fmt_value(v) -> str:
    if isinstance(v, tuple):
        return ",".join(f"{x:g}" for x in v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


# ------------------------------------------------------------------------------------------------
# simulate
# ------------------------------------------------------------------------------------------------
class _Progress:
    """A plain stderr progress bar of a run in plant hours (no dependency)."""

    def __init__(self, total: float, enabled: bool, width: int = 30):
        self.total, self.enabled, self.width = total, enabled, width
        self.start = time.perf_counter()
        self.last = -1.0

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if fraction < 1.0 and now - self.last < 0.2:
            return
        self.last = now
        filled = int(round(self.width * fraction))
        elapsed = now - self.start
        eta = elapsed * (1.0 - fraction) / fraction if fraction > 0 else math.nan
        eta_text = f" eta {eta:5.0f} s" if math.isfinite(eta) else ""
        where = f"t = {fraction * self.total:7.2f} / {self.total:g} h"
        sys.stderr.write(f"\r[{'#' * filled}{'.' * (self.width - filled)}] {100 * fraction:5.1f}%"
                         f"  {where}{eta_text}  ")
        if fraction >= 1.0:
            sys.stderr.write("\n")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.last >= 0:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _write_outputs(record, out: Path, bag: bool, figures: bool, prefix: str,
                   figures_dir: str | None, xy_last: float | None, plots: Sequence[str]) -> dict:
    """The data files and bag (:mod:`.recording`), the figures (:mod:`.figures`, into
    ``figures_dir`` if given), then ``run.json`` listing them all."""
    from .analysis import recording

    summary = {"command": "simulate", **recording.write_run(record, out, bag=bag)}
    if figures and record.times.size >= 2:
        from .analysis.figures import run_figures

        fig_dir = out if figures_dir is None else Path(figures_dir)
        fig_dir.mkdir(parents=True, exist_ok=True)
        names = run_figures(record, fig_dir, prefix, xy_last, plots)
        summary["files"].update({k: (v if figures_dir is None else str(fig_dir / v))
                                 for k, v in names.items()})
    recording.write_summary(out, summary)
    return summary


def default_sample_interval(params: ShootParams) -> float:
    """The time step, or 1/48 of the oscillator period if that is shorter and the oscillator is
    on: the endogenous loops are drawn from 48 computed points, not a 16-gon."""
    dt = params["time_step"]
    if params["oscillator.sensitivity"] > 0:
        return min(dt, params["oscillator.period"] / 48.0)
    return dt


#: The optional packages of the commands, with the extra of setup.py that installs each.
EXTRAS = {"rosbags": "bag", "matplotlib": "figures", "dask": "sweep", "distributed": "sweep",
          "pandas": "sweep", "xarray": "sweep"}


def _need(module: str, what: str, instead: str | None = None) -> None:
    """A :class:`UsageError` saying which extra installs ``module`` if it is missing."""
    import importlib.util

    if importlib.util.find_spec(module) is None:
        alt = f" (or add {instead})" if instead else ""
        raise UsageError(f"{what} needs {module}: pip install '.[{EXTRAS[module]}]'{alt}")


def _cmd_simulate(args) -> int:
    from . import scenarios as S
    from .errors import RunInterrupted

    sc = _checked(S.scenario, args.scenario)
    params = _checked(sc.params, **_overrides(args.set))  # validates before any work
    hours = sc.hours if args.hours is None else args.hours
    n = sc.n_elements if args.n_elements is None else args.n_elements
    if not 2 <= n <= 100_000:
        raise UsageError(f"--n-elements must be in [2, 100000], got {n}")
    out = Path(args.out)
    plots = tuple(p.strip() for p in args.plots.split(",") if p.strip())
    unknown = [p for p in plots if p not in PLOTS]
    if unknown or not plots:
        raise UsageError(f"--plots: unknown figure(s) {', '.join(unknown) or '(none given)'}; "
                         f"choose from {', '.join(PLOTS)}")
    if not args.no_bag:
        _need("rosbags", "writing the rosbag2", "--no-bag")
    if not args.no_figures:
        _need("matplotlib", "drawing the figures", "--no-figures")
    stale = _check_out(out, "simulate", args.overwrite)
    created = _writable_dir("--out", out)  # every output checked before hours of work
    try:
        if args.figures_dir is not None and not args.no_figures:
            _writable_dir("--figures-dir", Path(args.figures_dir))
    except UsageError:
        _remove_created(created)
        raise
    enabled = args.progress or sys.stderr.isatty()
    bar = _Progress(hours, enabled)
    events = tuple(e for e in sc.events if e.time < hours * HOUR)
    sample = args.sample if args.sample is not None else default_sample_interval(params)
    try:
        record = S.simulate(params, hours * HOUR, n, sample, hours * HOUR / args.shapes,
                            events, bar, scenario_name=sc.name)
        interrupted = False
    except RunInterrupted as exc:  # Ctrl-C or SIGTERM: keep what was computed
        record, interrupted = exc.record, True
    if args.bag_start is not None:
        record.started = args.bag_start
    if record.stopped:
        bar.close()
        if not interrupted:
            print(f"{PROG}: warning: {record.stopped}", file=sys.stderr)
    _remove(stale)  # --overwrite: the previous run's files go, never mixed with this run's
    summary = _write_outputs(record, out, bag=not args.no_bag, figures=not args.no_figures,
                             prefix=args.figure_prefix, figures_dir=args.figures_dir,
                             xy_last=args.xy_last, plots=plots)
    if interrupted:
        print(f"{PROG}: {record.stopped}: kept {summary['simulated_hours']:g} h, wrote "
              f"{', '.join(summary['files'].values())} to {out}", file=sys.stderr)
        return 130
    orbit = summary.get("orbit_last_cycles", {})
    print(f"{sc.name}: {summary['simulated_hours']:g} h simulated in {record.wall_time:.1f} s; "
          f"wrote {', '.join(summary['files'].values())} to {out}")
    if orbit:
        print(_orbit_line(orbit))
    return 0 if record.stopped is None else 1


def _sense(sense: int) -> str:
    return f"{sense:+d}" if sense else "0"


def _orbit_line(orbit: dict) -> str:
    """simulate's one line about the last cycles (analysis.orbit_summary); "no period" where the
    tip does not oscillate, and then no trochoid pattern either."""
    a, b = orbit["window_h"]
    shape = (f"amplitude {orbit['amplitude_m'] * 100:.3g} cm, minor/major "
             f"{orbit['axis_ratio']:.3f}, sense {_sense(orbit['winding_sense'])}")
    if not orbit.get("periods"):
        return f"no period over the second half of the run; t = {a:.4g} .. {b:.4g} h: {shape}"
    freqs = ", ".join(f"{f:+.4f}" for f in orbit.get("frequencies_per_h", []))
    return (f"last {orbit['periods']} periods (t = {a:.4g} .. {b:.4g} h): period "
            f"{orbit['period_h']:.4g} h, {shape}, {orbit['pattern']} (spectral peaks {freqs} 1/h)")


# ------------------------------------------------------------------------------------------------
# analyze
# ------------------------------------------------------------------------------------------------
def _cmd_analyze(args) -> int:
    from .analysis import metrics as an

    from .analysis.recording import load_run

    for flag, value in (("--from", args.start), ("--to", args.stop)):
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise UsageError(f"{flag}: expected a plant time >= 0 h, got {value:g}")
    if args.start is not None and args.stop is not None and not args.start < args.stop:
        raise UsageError(f"--from must be before --to, got --from {args.start:g} --to "
                         f"{args.stop:g}")
    record = _checked(load_run, args.run)
    times, tips, lengths = record.times, record.tips, record.lengths
    name = record.scenario or "run"
    start = None if args.start is None else args.start * HOUR
    stop = None if args.stop is None else args.stop * HOUR
    t, w = an.select(times, tips, start, stop)
    if t.size < 16:
        raise UsageError(f"the window holds {t.size} samples; at least 16 are needed")
    L = an.select(times, lengths, start, stop)[1]
    print(f"{name}: t = {t[0] / HOUR:g} .. {t[-1] / HOUR:g} h ({t.size} samples), "
          f"ℓ = {L[0] * 100:.4g} .. {L[-1] * 100:.4g} cm")
    o = an.orbit(t, w)
    if o.periods:
        print(f"  period (zero crossings) {o.period / HOUR:.5g} h; over the last {o.periods} "
              f"whole period{'s' if o.periods > 1 else ''} (t = {o.start / HOUR:.4g} .. "
              f"{o.stop / HOUR:.4g} h):")
    else:
        print("  no period (the orbit does not close within the window); over all of it:")
    print(f"  amplitude (max distance from the orbit centre): {o.amplitude * 100:.4g} cm")
    print(f"  minor/major axis ratio: {o.axis_ratio:.4f}; winding sense "
          f"{_sense(o.sense)} (+1 counter-clockwise seen from above, z up; 0 pendular)")
    peaks = an.spectral_peaks(t, w, args.peaks)
    print("  spectral peaks of x + iy (1/h, > 0 counter-clockwise): " + ", ".join(
        f"{p.frequency * HOUR:+.5f} (period {p.period / HOUR:.4g} h, rel. power {p.relative:.2g})"
        for p in peaks))
    print(f"  pattern: {an.classify_trochoid(t, w).kind if o.periods else 'none (no period)'}")
    lam = an.oscillation_rate(t, w, 5)
    print(f"  damped-exponential fit (linear regime): σ = {lam.real:+.5e} 1/s, ω = "
          f"{lam.imag:.5e} rad/s")
    return 0


# ------------------------------------------------------------------------------------------------
# stability
# ------------------------------------------------------------------------------------------------
def _range(text: str, what: str) -> tuple[float, float, int]:
    """``A:B:N`` → ``(A, B, N)``, checked (the values are built once their number is known)."""
    parts = text.split(":")
    try:
        a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
        if len(parts) != 3 or n < 2 or not (math.isfinite(a) and math.isfinite(b)) or a == b:
            raise ValueError
    except (ValueError, IndexError):
        raise UsageError(f"{what}: expected A:B:N with A != B and N >= 2, got {text!r}") \
            from None
    return a, b, n


def _cmd_stability(args) -> int:
    from .analysis import stability as stab

    from . import scenarios as S

    params = _checked(S.scenario_params, args.scenario, **_overrides(args.set))
    if args.map:
        (xa, xb, nx), (ya, yb, ny) = _range(args.x_range, "--x-range"), _range(args.y_range,
                                                                             "--y-range")
        if nx * ny > args.max_points:  # ~15 ms of CPU per point (sweep.py, docs/sweeps.md)
            raise UsageError(f"the map has {nx * ny} points (about {nx * ny * 0.015 / 3600:.3g} "
                             f"CPU hours), more than the limit of {args.max_points}; raise the "
                             "limit (--max-points) to draw it")
        xs, ys = np.linspace(xa, xb, nx), np.linspace(ya, yb, ny)
        for axis in (args.x, args.y):
            if axis not in stab.PSEUDO_PARAMETERS:
                _checked(_spec, axis)
        if args.x == args.y:
            raise UsageError(f"--x and --y must differ, got {args.x!r} twice")
        _checked(stability_map_axes_check, params, args.x, xs, args.y, ys)
        from .analysis.sweep import check_dependencies

        _checked(check_dependencies, "dask", "distributed")  # the map runs on the sweep engine
        _need("matplotlib", "a stability map")
        _writable_file("--map", Path(args.map), _figure_formats())
    if not params["reduced_model"]:
        print("note: linear stability is that of the reduced model (length fixed, whole organ "
              "active, E = E0; docs/model.md §10)")
    L = params["length"]
    print(f"straight vertical shoot, ℓ = {L * 100:.4g} cm, τg = {params['growth_time'] / HOUR:.4g} "
          f"h, β = {params['gravitropism.sensitivity']:g}, η = "
          f"{params['proprioception.sensitivity']:g}, g = {params['gravity']:g} m/s²")
    if params.weight_per_length > 0:
        print(f"Greenhill self-weight buckling length: {stab.greenhill_length(params) * 100:.4f} cm")
        _print_onset("critical length ℓ*", lambda: stab.critical_length(params),
                     lambda on: f"= {on.length * 100:.4f} cm (onset period "
                                f"{on.period / HOUR:.4f} h)")
    else:
        print("critical length ℓ*: none (no weight: the linear problem does not depend on ℓ)")
    _print_onset("critical growth rate", lambda: stab.critical_growth_rate(params),
                 lambda gr: f"(microgravity, §9) 1/τg* = {gr.growth_rate:.6g} 1/s "
                            f"(τg* = {gr.growth_time / HOUR:.4f} h, onset period "
                            f"{gr.period / HOUR:.4f} h)")
    eig = stab.leading_eigenvalues(params, k=args.k)
    print(f"leading eigenvalues at ℓ = {L * 100:.4g} cm (1/s; Re > 0 unstable):")
    for lam in eig:
        per = f", period {2 * math.pi / abs(lam.imag) / HOUR:.4f} h" if lam.imag else ""
        print(f"  {lam.real:+.6e} {lam.imag:+.6e}j{per}")
    state = "UNSTABLE" if eig[0].real > 0 else "stable"
    print(f"straight shoot: {state}")
    if args.map:
        from .analysis import sweep
        from .analysis.figures import stability_map_figure

        bar = sweep.ProgressBar(args.progress or sys.stderr.isatty())
        try:
            m = _checked(sweep.stability_map, params, args.x, xs, args.y, ys,
                         scheduler=args.scheduler, workers=args.workers, progress=bar)
        except KeyboardInterrupt:
            bar.close()
            print(f"{PROG}: interrupted: no map written", file=sys.stderr)
            return 130
        stability_map_figure(m, Path(args.map), params)
        print(f"wrote {args.map}")
    return 0


def stability_map_axes_check(params: ShootParams, x_name: str, xs, y_name: str, ys) -> None:
    """``ValueError`` naming the parameter if a map corner is outside the parameter table."""
    from .analysis.stability import PSEUDO_PARAMETERS

    def set_(p, name, v):
        if name in PSEUDO_PARAMETERS:
            target, conv = PSEUDO_PARAMETERS[name]
            if not v > 0:
                raise ValueError(f"map axis '{name}': values must be > 0, got {v:g}")
            return p.replace(**{target: conv(float(v))})
        return p.replace(**{name: float(v)})

    for xv in (xs[0], xs[-1]):
        for yv in (ys[0], ys[-1]):
            set_(set_(params, x_name, xv), y_name, yv)


# ------------------------------------------------------------------------------------------------
# sweep
# ------------------------------------------------------------------------------------------------
def _grid_axis(text: str, log: bool) -> tuple[str, list]:
    """``NAME=A:B:N`` (N values, linear or with ``log`` geometric) or ``NAME=v1,v2,...``."""
    from .analysis.stability import PSEUDO_PARAMETERS

    name, sep, values = text.partition("=")
    name = name.strip()
    if not sep or not name or not values.strip():
        raise UsageError(f"--grid expects NAME=A:B:N or NAME=v1,v2,..., got {text!r}")
    s = None if name in PSEUDO_PARAMETERS else _checked(_spec, name)
    if ":" in values:
        parts = values.split(":")
        try:
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
            if len(parts) != 3 or n < 1 or not (math.isfinite(a) and math.isfinite(b)):
                raise ValueError
        except (ValueError, IndexError):
            raise UsageError(f"--grid {name}: expected A:B:N with N >= 1, got {values!r}") \
                from None
        if s is not None and s.kind not in (FLOAT, INT):
            raise UsageError(f"--grid {name}: a {s.kind} parameter takes a list v1,v2,...")
        if log and not (a > 0 and b > 0):
            raise UsageError(f"--grid {name}: --log needs A, B > 0, got {values!r}")
        xs = (np.geomspace if log else np.linspace)(a, b, n).tolist()
        if s is not None and s.kind == INT:
            if any(abs(x - round(x)) > 1e-9 for x in xs):
                raise UsageError(f"--grid {name}: an integer parameter, but {values!r} gives "
                                 "non-integer values")
            xs = [int(round(x)) for x in xs]
    else:
        if log:
            raise UsageError(f"--log {name}: only for an A:B:N axis")
        xs = [_checked(parse_value, name, v) if s is not None else _checked(float, v)
              for v in values.split(",")]
    for x in xs:
        if s is not None:
            _checked(s.validate, x)
        elif not x > 0:
            raise UsageError(f"--grid {name}: values must be > 0, got {x:g}")
    return name, xs


def _axis_size(text: str) -> int:
    """The number of values of a ``--grid`` axis, read without building them (0 if unreadable:
    :func:`_grid_axis` then says why)."""
    values = text.partition("=")[2]
    if ":" in values:
        try:
            return max(0, int(values.split(":")[2]))
        except (ValueError, IndexError):
            return 0
    return len(values.split(","))


def _cmd_sweep(args) -> int:
    from . import scenarios as S
    from .analysis import sweep

    _checked(sweep.check_dependencies)
    if not args.no_figure:
        _need("matplotlib", "the phase diagram", "--no-figure")
    sc = _checked(S.scenario, args.scenario)
    overrides = _overrides(args.set)
    params = _checked(sc.params, **overrides)
    n_el = sc.n_elements if args.n_elements is None else args.n_elements
    # the cost from the axes' sizes, before a single value is built (a 10^6-point grid)
    _checked(sweep.check_size, [_axis_size(t) for t in args.grid], args.hours,
             params["time_step"], n_el, args.max_points)
    grid: dict[str, list] = {}
    for text in args.grid:
        name, values = _grid_axis(text, text.partition("=")[0].strip() in args.log)
        if name in grid:
            raise UsageError(f"--grid {name}: given twice")
        grid[name] = values
    unused = [n for n in args.log if n not in grid]
    if unused:
        raise UsageError(f"--log {unused[0]}: not a --grid axis")
    out = Path(args.out)
    stale = _check_out(out, "sweep", args.overwrite, resume=True)
    _writable_dir("--out", out)
    _remove(stale)  # --overwrite: every point afresh
    bar = sweep.ProgressBar(args.progress or sys.stderr.isatty())
    start = time.perf_counter()
    try:
        table = _checked(sweep.sweep, sc.name, grid, args.hours, scheduler=args.scheduler,
                         workers=args.workers, overrides=overrides, n_elements=args.n_elements,
                         out=out, progress=bar, max_points=args.max_points)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the finished points are in out/points
        bar.close()
        kept = len(list((out / "points").glob("*.json")))
        print(f"{PROG}: interrupted: {kept} finished point{'s' * (kept != 1)} kept in "
              f"{out / 'points'} (the same command resumes)", file=sys.stderr)
        return 130
    files = sweep.write_results(table, out, figure=not args.no_figure, log_axes=args.log)
    counts = table["status"].value_counts()
    print(f"{sc.name}: {len(table)} points ({table.attrs['computed']} computed, "
          f"{len(table) - table.attrs['computed']} from {out}) in "
          f"{time.perf_counter() - start:.1f} s: "
          + ", ".join(f"{k} {counts[k]}" for k in sweep.STATUSES if k in counts)
          + f"; wrote {', '.join(files)}")
    return 1 if "lost" in counts else 0


def _cmd_fit(args) -> int:
    from .cli_fit import fit_command

    return fit_command(args)


# ------------------------------------------------------------------------------------------------
def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``morphorod`` console script; returns the exit code."""
    parser = _build_parser()
    if not list(sys.argv[1:] if argv is None else argv):  # bare `morphorod`: where to look
        print(parser.format_usage().strip(), file=sys.stderr)
        print(f"{PROG}: error: no command given; see `{PROG} --help`", file=sys.stderr)
        return 2
    sigterm = _sigterm_as_interrupt()
    try:
        args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
        handler = {"scenarios": _cmd_scenarios, "simulate": _cmd_simulate,
                   "analyze": _cmd_analyze, "stability": _cmd_stability,
                   "sweep": _cmd_sweep, "fit": _cmd_fit}[args.command]
        return handler(args)
    except UsageError as exc:
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0) if isinstance(exc.code, int) else 0
    except BrokenPipeError:  # e.g. `morphorod scenarios | head -1`
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except OSError:
            pass
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return 1
    finally:
        sigterm()


def _sigterm_as_interrupt():
    """Make SIGTERM raise ``KeyboardInterrupt`` (in the main thread), as Ctrl-C does: a ``kill``
    keeps the work done as an interrupt keeps it, and exits 130. Returns the undo."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, interrupt)
    return lambda: signal.signal(signal.SIGTERM, old)


def _print_onset(label: str, compute, describe) -> None:
    """Print one stability threshold: its value, 'none' (no threshold: ValueError) or 'not
    determined' (the eigenvalue could not be followed: StabilityError)."""
    try:
        print(f"{label} {describe(compute())}")
    except ValueError as exc:
        print(f"{label}: none ({exc})")
    except RuntimeError as exc:
        print(f"{label}: not determined ({_one_line(exc)})")


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
