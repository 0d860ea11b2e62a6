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
arguments give one line on stderr (``morphorod: error: ...``) and exit code 2, no traceback.

This module parses and runs the commands; the files are written by :mod:`.recording` (CSV,
NPZ, JSON, the MCAP rosbag2, ROS params files) and the figures drawn by :mod:`.figures`. Heavy
imports (matplotlib, rosbags, the stability module) happen only in the sub-command that needs
them. Nothing here imports ``morphorod_ros`` (test/test_layering.py).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .figures import PLOTS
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


def parse_value(name: str, text: str) -> Any:
    """Convert the command-line ``text`` for parameter ``name`` to the table's type.

    ``ValueError`` naming the parameter for an unknown name or an unreadable value (range checks
    happen when the :class:`ShootParams` is built).
    """
    s = spec(name)  # ValueError: unknown parameter 'x' (did you mean ...)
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


def _writable_dir(flag: str, path: Path) -> None:
    """Create ``path`` (a directory) and check that a file can be written in it, or raise a
    :class:`UsageError` naming ``flag``: an output problem is found before the computation."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag} {path}: exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        reason = exc.strerror or _one_line(exc)
        raise UsageError(f"{flag} {path}: not a writable directory ({reason})") from None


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
    from .figures import file_formats

    return file_formats()


def _positive(kind):
    def convert(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") \
                from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
        return value

    convert.__name__ = kind.__name__
    return convert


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
    p = _Parser(prog=PROG, description="Scenarios of a growing plant shoot as a 3D "
                "morphoelastic rod (docs/model.md §9): run, analyse, check linear stability.")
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
    sim.add_argument("--out", required=True, metavar="DIR", help="output directory")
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
    sw.add_argument("--out", required=True, metavar="DIR", help="output directory (a rerun "
                    "resumes from the points stored there)")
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
        from .recording import ros_params_text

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
    from . import recording

    summary = recording.write_run(record, out, bag=bag)
    if figures and record.times.size >= 2:
        from .figures import run_figures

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


def _cmd_simulate(args) -> int:
    from . import scenarios as S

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
    _writable_dir("--out", out)  # every output checked before hours of work
    if args.figures_dir is not None and not args.no_figures:
        _writable_dir("--figures-dir", Path(args.figures_dir))
    enabled = args.progress or sys.stderr.isatty()
    bar = _Progress(hours, enabled)
    events = tuple(e for e in sc.events if e.time < hours * HOUR)
    sample = args.sample if args.sample is not None else default_sample_interval(params)
    record = S.simulate(params, hours * HOUR, n, sample, hours * HOUR / args.shapes,
                        events, bar, scenario_name=sc.name)
    if record.stopped:
        bar.close()
        print(f"{PROG}: warning: {record.stopped}", file=sys.stderr)
    summary = _write_outputs(record, out, bag=not args.no_bag, figures=not args.no_figures,
                             prefix=args.figure_prefix, figures_dir=args.figures_dir,
                             xy_last=args.xy_last, plots=plots)
    orbit = summary.get("orbit_last_cycles", {})
    print(f"{sc.name}: {summary['simulated_hours']:g} h simulated in {record.wall_time:.1f} s; "
          f"wrote {', '.join(summary['files'].values())} to {out}")
    if orbit:
        freqs = ", ".join(f"{f:+.4f}" for f in orbit.get("frequencies_per_h", []))
        print(f"last cycles: period {orbit['period_h']:.4g} h, amplitude "
              f"{orbit['amplitude_m'] * 100:.3g} cm, minor/major {orbit['axis_ratio']:.3f}, "
              f"sense {orbit['winding_sense']:+d}, {orbit.get('pattern', '?')} "
              f"(spectral peaks {freqs} 1/h)")
    return 0 if record.stopped is None else 1


# ------------------------------------------------------------------------------------------------
# analyze
# ------------------------------------------------------------------------------------------------
def _cmd_analyze(args) -> int:
    from . import analysis as an

    path = Path(args.run) / "run.npz"
    if not path.is_file():
        raise UsageError(f"{args.run}: no run.npz (not an output directory of simulate)")
    with np.load(path, allow_pickle=False) as d:
        times, tips, lengths = d["times"], d["tips"], d["lengths"]
        name = str(d["scenario"]) or "run"
    start = None if args.start is None else args.start * HOUR
    stop = None if args.stop is None else args.stop * HOUR
    t, w = an.select(times, tips, start, stop)
    if t.size < 16:
        raise UsageError(f"the window holds {t.size} samples; at least 16 are needed")
    L = an.select(times, lengths, start, stop)[1]
    print(f"{name}: t = {t[0] / HOUR:g} .. {t[-1] / HOUR:g} h ({t.size} samples), "
          f"ℓ = {L[0] * 100:.4g} .. {L[-1] * 100:.4g} cm")
    c = w[:, :2] - w[:, :2].mean(axis=0)
    print(f"  amplitude (max distance from the orbit centre): {np.hypot(*c.T).max() * 100:.4g} cm")
    print(f"  period (zero crossings): {an.period(t, w) / HOUR:.5g} h")
    print(f"  minor/major axis ratio: {an.axis_ratio(w):.4f}; winding sense "
          f"{an.winding_sense(w):+d} (+1 counter-clockwise from above)")
    peaks = an.spectral_peaks(t, w, args.peaks)
    print("  spectral peaks of x + iy (1/h, > 0 counter-clockwise): " + ", ".join(
        f"{p.frequency * HOUR:+.5f} (period {p.period / HOUR:.4g} h, rel. power {p.relative:.2g})"
        for p in peaks))
    print(f"  pattern: {an.classify_trochoid(t, w).kind}")
    lam = an.oscillation_rate(t, w, 5)
    print(f"  damped-exponential fit (linear regime): σ = {lam.real:+.5e} 1/s, ω = "
          f"{lam.imag:.5e} rad/s")
    return 0


# ------------------------------------------------------------------------------------------------
# stability
# ------------------------------------------------------------------------------------------------
def _range(text: str, what: str) -> np.ndarray:
    parts = text.split(":")
    try:
        a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
        if len(parts) != 3 or n < 2 or not (math.isfinite(a) and math.isfinite(b)) or a == b:
            raise ValueError
    except (ValueError, IndexError):
        raise UsageError(f"{what}: expected A:B:N with A != B and N >= 2, got {text!r}") \
            from None
    return np.linspace(a, b, n)


def _cmd_stability(args) -> int:
    from . import stability as stab

    from . import scenarios as S

    params = _checked(S.scenario_params, args.scenario, **_overrides(args.set))
    if args.map:
        xs = _range(args.x_range, "--x-range")
        ys = _range(args.y_range, "--y-range")
        for axis in (args.x, args.y):
            if axis not in stab.PSEUDO_PARAMETERS:
                _checked(spec, axis)
        if args.x == args.y:
            raise UsageError(f"--x and --y must differ, got {args.x!r} twice")
        _checked(stability_map_axes_check, params, args.x, xs, args.y, ys)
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
        from . import sweep
        from .figures import stability_map_figure

        bar = sweep.ProgressBar(args.progress or sys.stderr.isatty())
        m = _checked(sweep.stability_map, params, args.x, xs, args.y, ys,
                     scheduler=args.scheduler, workers=args.workers, progress=bar)
        stability_map_figure(m, Path(args.map), params)
        print(f"wrote {args.map}")
    return 0


def stability_map_axes_check(params: ShootParams, x_name: str, xs, y_name: str, ys) -> None:
    """``ValueError`` naming the parameter if a map corner is outside the parameter table."""
    from .stability import PSEUDO_PARAMETERS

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
    from .stability import PSEUDO_PARAMETERS

    name, sep, values = text.partition("=")
    name = name.strip()
    if not sep or not name or not values.strip():
        raise UsageError(f"--grid expects NAME=A:B:N or NAME=v1,v2,..., got {text!r}")
    s = None if name in PSEUDO_PARAMETERS else _checked(spec, name)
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


def _cmd_sweep(args) -> int:
    from . import scenarios as S
    from . import sweep

    _checked(sweep.check_dependencies)
    sc = _checked(S.scenario, args.scenario)
    overrides = _overrides(args.set)
    _checked(sc.params, **overrides)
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
    _writable_dir("--out", out)
    bar = sweep.ProgressBar(args.progress or sys.stderr.isatty())
    start = time.perf_counter()
    table = _checked(sweep.sweep, sc.name, grid, args.hours, scheduler=args.scheduler,
                     workers=args.workers, overrides=overrides, n_elements=args.n_elements,
                     out=out, progress=bar)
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
        print(f"\n{PROG}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return 1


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
