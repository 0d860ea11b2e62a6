"""The figures: axis limits contain the data, every panel is labelled, nothing overlaps, legible
sizes and the units the command line prints; and the benchmark's printed FEniCS column."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from morphorod_core.analysis import figures
from morphorod_core.parameters import HOUR, ShootParams
from morphorod_core.scenarios import Record

pytest.importorskip("matplotlib")


@pytest.fixture
def drawn(monkeypatch):
    """The figures as drawn (laid out, before they are closed): ``{file name: Figure}``."""
    got = {}
    real = figures._save

    def keep(plt, fig, out, name, tight=True, dpi=None):
        if tight:
            fig.tight_layout()
        fig.canvas.draw()
        got[name] = fig
        return name

    monkeypatch.setattr(figures, "_save", keep)
    yield got
    import matplotlib.pyplot as plt

    for fig in got.values():
        plt.close(fig)
    assert real


def _record(shapes, t, tips, name="synthetic", lengths=None):
    st = np.linspace(t[0], t[-1], len(shapes))
    n = len(t)
    return Record(ShootParams.paper_constant(), t[-1], t, tips,
                  np.full(n, 0.07) if lengths is None else lengths, st, shapes,
                  [np.zeros((len(p), 4)) for p in shapes], scenario=name)


def _bending(k_max, length, turns=0.3, n_shapes=9):
    """Centrelines that bend from upright over ``k_max`` half-turns, each in its own azimuth."""
    shapes = []
    for k in range(n_shapes):
        s = np.linspace(0, length, 41)
        ang = k_max * np.pi * (k / (n_shapes - 1)) * s / length
        ds = np.r_[0, np.diff(s)]
        r, z = np.cumsum(ds * np.sin(ang)), np.cumsum(ds * np.cos(ang))
        phi = 2 * np.pi * turns * k
        shapes.append(np.stack([r * np.cos(phi), r * np.sin(phi), z], 1))
    return shapes


def _circle_run(hours=24.0, radius=0.05, period=1.6 * HOUR, dt=120.0):
    t = np.arange(0.0, hours * HOUR + 1, dt)
    w = 2 * np.pi / period
    tips = np.stack([radius * np.cos(w * t), radius * np.sin(w * t), 0.05 + 0 * t], 1)
    return t, tips


def _overlap(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def _ticklabel_boxes(fig, axis):
    """Boxes of the tick labels drawn inside the figure (3D axes keep labels of ticks outside
    their limits, far away and undrawn)."""
    r = fig.canvas.get_renderer()
    page = fig.bbox
    boxes = [lab.get_window_extent(r) for lab in axis.get_ticklabels()
             if lab.get_visible() and lab.get_text()]
    return [b for b in boxes if page.x0 <= b.x0 and b.x1 <= page.x1 and page.y0 <= b.y0
            and b.y1 <= page.y1]


@pytest.mark.parametrize("k_max,length", [(1.3, 1.0), (0.5, 0.075)])
def test_shapes_3d_holds_a_hanging_shoot_and_its_labels_do_not_overlap(drawn, tmp_path, k_max,
                                                                        length):
    shapes = _bending(k_max, length)
    t, tips = _circle_run()
    tips = np.array([np.interp(t, np.linspace(t[0], t[-1], 9), [p[-1, i] for p in shapes])
                     for i in range(3)]).T
    figures.run_figures(_record(shapes, t, tips), tmp_path, plots=("shapes_3d",))
    fig = drawn["shapes_3d.png"]
    ax = fig.axes[0]
    allp = np.concatenate(shapes) * 100
    for lim, k in ((ax.get_xlim(), 0), (ax.get_ylim(), 1), (ax.get_zlim(), 2)):
        assert lim[0] <= allp[:, k].min() and allp[:, k].max() <= lim[1], k
    if k_max > 1:
        assert allp[:, 2].min() < -20  # the hanging tip is in the box, below the base
    r = fig.canvas.get_renderer()
    labels = [a.label.get_window_extent(r) for a in (ax.xaxis, ax.yaxis, ax.zaxis)]
    assert not any(_overlap(a, b) for i, a in enumerate(labels) for b in labels[i + 1:])
    xt, yt = _ticklabel_boxes(fig, ax.xaxis), _ticklabel_boxes(fig, ax.yaxis)
    assert xt and yt and not any(_overlap(a, b) for a in xt for b in yt)
    assert not any(_overlap(lab, b) for lab in labels[:2] for b in xt + yt)


def test_tip_t_legends_are_outside_the_data(drawn, tmp_path):
    t, tips = _circle_run(6.0)
    lengths = 0.07 + 1e-3 * t / HOUR
    figures.run_figures(_record(_bending(0.2, 0.07, n_shapes=3), t, tips, lengths=lengths),
                        tmp_path, plots=("tip_t",))
    fig = drawn["tip_t.png"]
    r = fig.canvas.get_renderer()
    for ax in fig.axes:
        legend = ax.get_legend()
        assert legend is not None
        assert not _overlap(legend.get_window_extent(r), ax.get_window_extent(r))


def test_every_orbit_metrics_panel_has_an_x_label(drawn, tmp_path):
    t, tips = _circle_run(12.0)
    figures.run_figures(_record(_bending(0.2, 0.07, n_shapes=3), t, tips), tmp_path,
                        plots=("orbit_metrics",))
    fig = drawn["orbit_metrics.png"]
    panels = [ax for ax in fig.axes if ax.get_ylabel() != "ℓ [cm]"]  # not the twin axis
    assert len(panels) == 4 and all(ax.get_xlabel() for ax in panels)


def test_orbit_metrics_amplitude_of_a_constant_swing_is_constant(drawn, tmp_path):
    """A pendular swing of constant half-amplitude 5.4 cm: every window of the amplitude panel
    shows 5.4 cm (they wiggled 5.4-5.8 cm when taken over windows that cut a cycle)."""
    t = np.arange(0.0, 24 * HOUR + 1, 60.0)
    x = 0.054 * np.cos(2 * np.pi * t / (1.61 * HOUR))
    tips = np.stack([x, 0.002 + 0 * t, 0.05 + 0 * t], 1)
    figures.run_figures(_record(_bending(0.2, 0.07, n_shapes=3), t, tips), tmp_path,
                        plots=("orbit_metrics",))
    amp = drawn["orbit_metrics.png"].axes[0].lines[0].get_ydata()
    assert len(amp) > 10 and np.allclose(amp, 5.4, rtol=1e-4)
    ratio = drawn["orbit_metrics.png"].axes[1].lines[0].get_ydata()
    assert np.all(np.asarray(ratio) < 1e-6)


BENCH = Path(__file__).resolve().parents[1] / "scripts" / "benchmark_core.py"


def test_benchmark_says_its_fenics_column_divides_a_fixed_figure(monkeypatch, capsys):
    """The "vs FEniCS" ratio is 790 s (measured once, elsewhere) over a time measured now: the
    header and a note say so, with the constant and where it comes from."""
    spec = importlib.util.spec_from_file_location("benchmark_core", BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    ref = np.zeros((5, 3))
    monkeypatch.setattr(bench, "tip_trajectory",
                        lambda n, dt, hours, compiled=True: (ref + 1e-3, 0.5, 0.5))
    monkeypatch.setattr(bench, "CANDIDATES", [(24, 120.0)])
    bench.long_run(40.0, 1)
    out = capsys.readouterr().out
    header = next(line for line in out.splitlines() if line.lstrip().startswith("N "))
    assert "790 s/wall" in header and "vs FEniCS" not in out
    assert "1580x" in out  # 790 s / 0.5 s
    assert "fixed 790 s" in out and "measured once on this machine" in out
    assert "not re-measured" in out


def test_stability_map_is_in_1_per_s_as_the_command_line_prints(drawn, tmp_path):
    from morphorod_core.analysis.stability import StabilityMap

    xs, ys = np.linspace(0.05, 0.08, 4), np.linspace(1e-5, 1e-4, 3)
    rate = (xs[None, :] - 0.06) * 1e-2 + 0 * ys[:, None]  # 1/s, neutral at ℓ = 6 cm
    m = StabilityMap("length", xs, "growth_rate", ys, rate, np.full(rate.shape, 1e-3))
    figures.stability_map_figure(m, tmp_path / "map.png", ShootParams.paper_constant())
    fig = drawn["map.png"]
    ax, bar = fig.axes
    assert ax.get_ylabel() == "1/τg [1/s]" and ax.get_xlabel() == "ℓ [cm]"
    assert bar.get_ylabel() == "Re λ [1/s], unstable region"
    assert bar.get_ylim()[1] == pytest.approx(np.percentile(rate[rate > 0], 95), rel=0.2)
    assert ax.get_ylim()[0] <= 1e-5 and ax.get_ylim()[1] >= 1e-4  # 1/s, not ×3600
    assert ax.get_xlim() == pytest.approx((5.0, 8.0))


def _sweep_table(grid, rows):
    import pandas as pd

    table = pd.DataFrame(rows)
    table.attrs.update(grid=grid, base="graviceptive", hours=36.0)
    return table


def test_phase_diagram_is_legible_in_cm_with_human_labels_and_a_robust_scale(drawn, tmp_path):
    lengths, etas = [0.062, 0.068, 0.072, 0.076], [0.0, 0.5, 1.0]
    amp = {0.062: 3e-7, 0.068: 1.2e-6, 0.072: 0.041, 0.076: 0.052}  # a µm point beside cm cycles
    rows = [{"length": L, "proprioception.sensitivity": e, "amplitude_m": amp[L],
             "period_h": 1.61 if L > 0.07 else math.nan, "sigma_linear": (L - 0.07) * 1e-2,
             "status": "ok"} for L in lengths for e in etas]
    grid = {"length": lengths, "proprioception.sensitivity": etas}
    figures.phase_diagram_figure(_sweep_table(grid, rows), tmp_path / "phase_diagram.png")
    fig = drawn["phase_diagram.png"]
    width = fig.get_size_inches()[0] * figures.PHASE_DPI
    assert width >= 1200
    panels = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert len(panels) == 2 and len(bars) == 2
    for ax in panels:
        assert ax.get_ylabel() == "initial shoot length ℓ0 [cm]"
        assert ax.get_xlabel() == "proprioceptive sensitivity η"
        assert ax.get_ylim()[0] <= 6.2 and ax.get_ylim()[1] >= 7.6  # cm
        assert ax.xaxis.label.get_fontsize() >= 11
    # the amplitude's colours: log scale, so the cm cycles are not one flat colour
    mesh = panels[0].collections[0]
    assert type(mesh.norm).__name__ == "LogNorm"
    assert mesh.norm.vmin == pytest.approx(3e-5) and mesh.norm.vmax == pytest.approx(5.2)


def test_phase_diagram_writes_at_least_1200_px(tmp_path):
    lengths = [0.062, 0.068, 0.072, 0.076]
    rows = [{"length": L, "amplitude_m": 0.04 if L > 0.07 else 1e-6, "period_h": 1.6,
             "sigma_linear": L - 0.07, "status": "ok"} for L in lengths]
    path = tmp_path / "phase_diagram.png"
    figures.phase_diagram_figure(_sweep_table({"length": lengths}, rows), path)
    from PIL import Image

    with Image.open(path) as im:
        assert im.size[0] >= 1200
