"""The ``morphorod`` command line, run in-process on tiny scenarios."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from morphorod_core import cli
from morphorod_core.scenarios import SCENARIOS, scenario_params
from morphorod_core.analysis.recording import CENTERLINE_TYPE, TIP_TYPE, read_bag

TINY = ["--n-elements", "8", "--set", "time_step=300"]


def png_size(path):
    """(width px, height px, dots per inch) of a PNG, from its IHDR and pHYs chunks."""
    import struct

    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    width, height = struct.unpack(">II", data[16:24])
    at = data.index(b"pHYs")
    ppx, _, unit = struct.unpack(">IIB", data[at + 4:at + 13])
    assert unit == 1  # pixels per metre
    return width, height, round(ppx * 0.0254)


def read_mcap(path):
    """Decode an MCAP file with the reference readers (``mcap`` + ``mcap-ros2-support``)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = {"tip_times": [], "tips": [], "log_times": [], "shapes": [], "quaternions": [],
           "schemas": {}, "encodings": set()}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        out["profile"] = reader.get_header().profile
        for schema, channel, message, msg in reader.iter_decoded_messages():
            out["schemas"][channel.topic] = (schema.name, schema.encoding)
            out["encodings"].add(channel.message_encoding)
            if channel.topic == "/tip":
                out["tip_times"].append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
                out["log_times"].append(message.log_time * 1e-9)
                out["tips"].append((msg.point.x, msg.point.y, msg.point.z))
            else:
                out["shapes"].append([(p.position.x, p.position.y, p.position.z)
                                      for p in msg.poses])
                out["quaternions"].append([(p.orientation.x, p.orientation.y, p.orientation.z,
                                            p.orientation.w) for p in msg.poses])
    return {k: (np.array(v) if k in ("tip_times", "tips", "log_times") else v)
            for k, v in out.items()}


def test_scenarios_lists_every_preset_with_one_line_each(capsys):
    assert cli.main(["scenarios"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split()[0] for line in lines[:-1]] == list(SCENARIOS)
    for line, sc in zip(lines, SCENARIOS.values()):
        assert line.split(None, 1)[1] == sc.description
    assert lines[-1] == "aliases: default = paper_growing, growing = endogenous_growing"


def test_scenario_detail_and_ros_params_file(tmp_path, capsys):
    assert cli.main(["scenarios", "endogenous_reversed"]) == 0
    out = capsys.readouterr().out
    assert "oscillator.sensitivity = 1" in out and "at 24 h: oscillator.sense = -1" in out
    path = tmp_path / "g.yaml"
    assert cli.main(["scenarios", "graviceptive", "--ros-params", str(path),
                     "--set", "length=0.074"]) == 0
    doc = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    p = scenario_params("graviceptive", length=0.074)
    assert doc["length"] == 0.074 and doc["n_elements"] == SCENARIOS["graviceptive"].n_elements
    assert doc["proprioception.sensitivity"] == 0.0
    assert tuple(doc["perturbation.load"]) == p["perturbation.load"]
    assert doc["reduced_model"] is True


def test_simulate_writes_trajectory_shapes_bag_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    code = cli.main(["simulate", "endogenous_reversed", "--hours", "3", "--out", str(out),
                     "--shapes", "4", "--set", "oscillator.period=3600", "--sample", "300",
                     "--set", "perturbation.load=0,2e-6,0", *TINY])
    assert code == 0
    captured = capsys.readouterr()
    printed = captured.out
    assert captured.err == ""  # no progress bar: stderr is not a terminal
    assert "endogenous_reversed: 3 h simulated" in printed
    with open(out / "tip.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * 3600 // 300 + 1
    assert float(rows[0]["t_s"]) == 0.0 and float(rows[-1]["t_s"]) == 3 * 3600
    tips = np.array([[float(r[k]) for k in ("x_m", "y_m", "z_m")] for r in rows])
    assert np.hypot(tips[:, 0], tips[:, 1]).max() > 1e-4  # the oscillator moves the tip
    run = np.load(out / "run.npz")
    assert np.allclose(run["tips"], tips, rtol=1e-8, atol=1e-12)
    assert run["shapes"].shape == (5, 9, 3) and list(run["shape_nodes"]) == [9] * 5
    params = json.loads(str(run["params"]))
    assert params["oscillator.period"] == 3600.0 and params["perturbation.load"] == [0, 2e-6, 0]
    assert np.allclose(run["shapes"][:, -1], run["tips"][::3 * 3600 // 300 // 4])
    with open(out / "shapes.csv") as fh:
        shape_rows = list(csv.DictReader(fh))
    assert len(shape_rows) == 5 * 9
    summary = json.loads((out / "run.json").read_text())
    assert summary["scenario"] == "endogenous_reversed" and summary["stopped"] is None
    assert summary["params"]["length"] == 0.068
    # the bag: both topics, plant-time stamps, frame world, the same numbers
    bag = read_bag(out / "bag")
    assert bag["topics"] == {"/tip": TIP_TYPE, "/centerline": CENTERLINE_TYPE}
    assert np.allclose(bag["tip_times"], run["times"]) and np.allclose(bag["tips"], tips)
    assert set(bag["tip_frames"]) == {"world"}
    assert np.allclose(bag["shape_times"], run["shape_times"])
    assert np.allclose(bag["shapes"][-1], run["shapes"][-1])
    q = bag["quaternions"][0]
    assert q.shape == (9, 4) and np.allclose(np.linalg.norm(q, axis=1), 1.0)
    # the same bag as rosbag2 / Foxglove see it: MCAP storage, ros2 profile, ros2msg schemas, CDR
    meta = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap" and meta["version"] == 9
    assert meta["relative_file_paths"] == ["bag.mcap"]
    assert meta["message_count"] == len(rows) + 5
    mc = read_mcap(out / "bag" / "bag.mcap")
    assert mc["profile"] == "ros2"
    assert mc["schemas"] == {"/tip": (TIP_TYPE, "ros2msg"), "/centerline": (CENTERLINE_TYPE,
                                                                            "ros2msg")}
    assert mc["encodings"] == {"cdr"}
    assert np.allclose(mc["tip_times"], run["times"]) and np.allclose(mc["tips"], tips)
    start = bag["start_time"]  # receive time = the run's start on the wall clock + plant time
    assert start > 1.7e9 and np.allclose(mc["log_times"] - start, run["times"], atol=1e-6)
    assert np.allclose(mc["shapes"][-1], run["shapes"][-1])
    assert np.allclose(mc["quaternions"][0], q)
    for name in ("tip_xy.png", "tip_t.png", "shapes_3d.png"):
        width, height, dpi = png_size(out / name)
        assert dpi >= 150 and width >= 4 * dpi and height >= 3.5 * dpi, (name, width, height, dpi)
    # the metrics of a window of that run
    assert cli.main(["analyze", str(out), "--from", "1", "--peaks", "1"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("endogenous_reversed: t = 1 .. 3 h (25 samples)")
    assert "spectral peaks of x + iy (1/h, > 0 counter-clockwise): +1.0" in text  # τe = 1 h
    assert cli.main(["analyze", str(tmp_path / "none")]) == 2
    assert "no run.npz" in capsys.readouterr().err


def test_selected_figures_go_to_their_own_directory(tmp_path, capsys):
    out, figs = tmp_path / "run", tmp_path / "figs"
    assert cli.main(["simulate", "graviceptive", "--hours", "6", "--out", str(out), "--no-bag",
                     "--figures-dir", str(figs), "--figure-prefix", "g_",
                     "--plots", "tip_xy,orbit_metrics", "--xy-last", "2", "--progress",
                     *TINY]) == 0
    err = capsys.readouterr().err
    assert err.startswith("\r[") and "100.0%" in err and err.endswith("\n")  # the stderr bar
    assert sorted(p.name for p in figs.iterdir()) == ["g_orbit_metrics.png", "g_tip_xy.png"]
    width, height, dpi = png_size(figs / "g_orbit_metrics.png")
    assert dpi >= 150 and width >= 5 * dpi and height >= 6 * dpi
    assert not list(out.glob("*.png")) and (out / "run.npz").exists()


def test_simulate_without_bag_and_figures_and_a_run_that_stops_early(tmp_path, capsys):
    out = tmp_path / "m"
    code = cli.main(["simulate", "microgravity", "--hours", "40", "--out", str(out),
                     "--no-bag", "--no-figures", "--n-elements", "8", "--set", "time_step=600",
                     "--set", "growth_time=1800", "--set", "solver.max_iterations=4"])
    captured = capsys.readouterr()
    assert code == 1  # the coiling shoot defeats the solver: what was computed is kept
    assert "warning: stopped at t =" in captured.err and "Traceback" not in captured.err
    assert (out / "tip.csv").exists() and not (out / "bag").exists()
    assert not list(out.glob("*.png"))
    assert json.loads((out / "run.json").read_text())["stopped"].startswith("stopped at")


BAD = [
    (["simulate", "nope", "--out", "x"], "unknown scenario 'nope'; valid scenarios: paper_constant, paper_growing, graviceptive"),
    (["simulate", "endogenous_growing", "--out", "x", "--set", "radius=-1"], "parameter 'radius': must be > 0"),
    (["simulate", "endogenous_growing", "--out", "x", "--set", "lenght=1"], "unknown parameter 'lenght'"),
    (["simulate", "endogenous_growing", "--out", "x", "--set", "radius"], "--set expects name=value"),
    (["simulate", "endogenous_growing", "--out", "x", "--set", "radius=thin"], "expected a number"),
    (["simulate", "endogenous_growing", "--out", "x", "--set", "reduced_model=maybe"], "true/false"),
    (["simulate", "endogenous_growing", "--out", "x", "--set", "perturbation.load=1,2"], "3 comma-separated"),
    (["simulate", "endogenous_growing", "--out", "x", "--set", "oscillator.sense=0"], "one of {-1, 1}"),
    (["simulate", "endogenous_growing", "--out", "x", "--hours", "-2"], "--hours: expected a positive"),
    (["simulate", "endogenous_growing", "--out", "x", "--hours", "abc"], "--hours: expected a positive"),
    (["simulate", "endogenous_growing"], "the following arguments are required: --out"),
    (["simulate", "endogenous_growing", "--out", "x", "--n-elements", "1"], "--n-elements must be in"),
    (["simulate", "endogenous_growing", "--out", "x", "--plots", "tip_xy,3d"], "--plots: unknown figure(s) 3d"),
    (["stability", "--set", "youngs_modulus=0"], "parameter 'youngs_modulus': must be > 0"),
    (["stability", "--map", "m.png", "--x", "lenght"], "unknown parameter 'lenght'"),
    (["stability", "--map", "m.png", "--x-range", "1:2"], "--x-range: expected A:B:N"),
    (["stability", "--map", "m.png", "--x-range=-1:0.05:4"], "parameter 'length'"),
    (["scenarios", "nope"], "unknown scenario 'nope'"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    ([], "the following arguments are required: COMMAND"),
]


@pytest.mark.parametrize("argv,message", BAD)
def test_bad_arguments_give_one_line_and_exit_2(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("morphorod: error: ")
    assert message in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())  # nothing written


def test_parse_value_types():
    assert cli.parse_assignment("length=0.07") == ("length", 0.07)
    assert cli.parse_assignment("reduced_model=true") == ("reduced_model", True)
    assert cli.parse_assignment("reduced_model=0") == ("reduced_model", False)
    assert cli.parse_assignment("perturbation.load=0,1e-6,0") == ("perturbation.load",
                                                                   (0.0, 1e-6, 0.0))
    assert cli.parse_assignment("perturbation.load=[0, 1, 2]")[1] == (0.0, 1.0, 2.0)
    assert cli.parse_assignment("solver.max_iterations=40") == ("solver.max_iterations", 40)
    assert cli.parse_assignment("growth_profile=bell") == ("growth_profile", "bell")
    with pytest.raises(ValueError, match="integer"):
        cli.parse_assignment("solver.max_iterations=4.5")


def test_stability_prints_thresholds_and_eigenvalues_and_writes_a_map(tmp_path, capsys):
    path = tmp_path / "map.png"
    assert cli.main(["stability", "-k", "2", "--map", str(path), "--x-range", "0.05:0.075:4",
                     "--y-range", "1e-5:1e-4:3"]) == 0
    out = capsys.readouterr().out
    assert "critical length ℓ* = 6.459" in out
    assert "critical growth rate (microgravity, §9) 1/τg* = 7.88" in out
    eig = [line for line in out.splitlines() if line.startswith("  +") or line.startswith("  -")]
    assert len(eig) == 2 and "straight shoot: UNSTABLE" in out  # Table 1: ℓ = 6.8 cm > ℓ*
    width, height, dpi = png_size(path)
    assert dpi >= 150 and width >= 4 * dpi
    assert cli.main(["stability", "microgravity"]) == 0
    out = capsys.readouterr().out
    assert "critical length ℓ*: none (no weight" in out and "1/τg* = 7.88" in out


def test_console_script_is_declared_and_runs():
    from pathlib import Path

    setup = (Path(__file__).resolve().parents[1] / "setup.py").read_text()
    assert '"morphorod = morphorod_core.cli:main"' in setup
    proc = subprocess.run([sys.executable, "-m", "morphorod_core.cli", "simulate", "nope",
                           "--out", "x"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


# ------------------------------------------------------------------------------------------------
# outputs are checked before the computation (issue 7, item 16)
# ------------------------------------------------------------------------------------------------
@pytest.fixture
def no_computation(monkeypatch):
    """Make any simulation or stability computation fail the test."""
    from morphorod_core import scenarios
    from morphorod_core.analysis import stability

    def boom(*args, **kwargs):
        raise AssertionError("computed before the output was checked")

    monkeypatch.setattr(scenarios, "simulate", boom)
    for name in ("stability_map", "critical_length", "critical_growth_rate",
                 "leading_eigenvalues"):
        monkeypatch.setattr(stability, name, boom)


def _blocked(tmp_path):
    """A path below a regular file: no directory can be created there (even as root)."""
    blocker = tmp_path / "file"
    blocker.write_text("x")
    return blocker / "sub"


@pytest.mark.parametrize("argv,message", [
    (["simulate", "graviceptive", "--out", "{blocked}"], "--out {blocked}: not a writable directory"),
    (["simulate", "graviceptive", "--out", "{file}"], "--out {file}: exists and is not a directory"),
    (["simulate", "graviceptive", "--out", "{tmp}/run", "--figures-dir", "{blocked}"],
     "--figures-dir {blocked}: not a writable directory"),
    (["stability", "--map", "{tmp}/out.txt"], "--map {tmp}/out.txt: unknown format .txt; use one of"),
    (["stability", "--map", "{tmp}/map"], "--map {tmp}/map: unknown format (none)"),
    (["stability", "--map", "{blocked}/map.png"], "--map {blocked}: not a writable directory"),
    (["stability", "--map", "{tmp}"], "--map {tmp}: unknown format"),
    (["scenarios", "graviceptive", "--ros-params", "{blocked}/g.yaml"],
     "--ros-params {blocked}: not a writable directory"),
    (["scenarios", "graviceptive", "--ros-params", "{tmp}/g.txt"], "unknown format .txt"),
])
def test_bad_outputs_are_refused_before_computing(argv, message, tmp_path, capsys,
                                                  no_computation):
    blocked = _blocked(tmp_path)
    subs = {"blocked": str(blocked), "file": str(blocked.parent), "tmp": str(tmp_path)}
    argv = [a.format(**subs) for a in argv]
    assert cli.main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert message.format(**subs) in err
    assert captured.out == ""


def test_map_format_is_any_matplotlib_format(tmp_path, capsys):
    path = tmp_path / "maps" / "m.pdf"  # the directory is created
    assert cli.main(["stability", "-k", "1", "--map", str(path), "--x-range", "0.05:0.07:2",
                     "--y-range", "1e-5:1e-4:2"]) == 0
    assert path.read_bytes()[:5] == b"%PDF-"


def test_orbits_are_sampled_densely_enough_to_be_smooth(tmp_path):
    """The endogenous loops were 16-gons (one sample per 90 s step of a 24 min loop)."""
    p = scenario_params("endogenous")
    assert p["time_step"] == 90.0 and cli.default_sample_interval(p) == 30.0
    assert cli.default_sample_interval(scenario_params("graviceptive")) == 90.0  # no oscillator
    out = tmp_path / "e"
    assert cli.main(["simulate", "endogenous", "--hours", "0.4", "--n-elements", "8", "--out",
                     str(out), "--no-bag", "--no-figures"]) == 0
    t = np.load(out / "run.npz")["times"]
    assert np.allclose(np.diff(t), 30.0) and t.size == 49


def test_stability_map_shows_a_progress_bar(tmp_path, capsys):
    path = tmp_path / "m.png"
    assert cli.main(["stability", "-k", "1", "--map", str(path), "--x-range", "0.05:0.07:3",
                     "--y-range", "1e-5:1e-4:2", "--progress"]) == 0
    err = capsys.readouterr().err
    assert "6/6 points" in err and err.endswith("\n")


def test_analyze_measures_over_whole_periods_and_names_the_window(tmp_path, capsys):
    """A 5.22 cm circle of period 1.61 h: the same amplitude and axis ratio whatever window is
    asked for (5.90 cm and 0.952 before), the whole periods used printed; no period in a
    window shorter than one."""
    t = np.arange(0.0, 48 * 3600.0 + 1, 30.0)
    w = 2 * np.pi / (1.61 * 3600.0)
    tips = np.stack([0.0522 * np.cos(w * t) + 0.003, -0.0522 * np.sin(w * t), 0.07 + 0 * t], 1)
    np.savez(tmp_path / "run.npz", times=t, tips=tips, lengths=np.full(t.size, 0.075),
             scenario=np.array("circle"))
    lines = {}
    for a, b in (("40", "44"), ("42", "48"), ("44.3", "46")):
        assert cli.main(["analyze", str(tmp_path), "--from", a, "--to", b]) == 0
        lines[a] = capsys.readouterr().out.splitlines()
    assert lines["40"][1].startswith("  period (zero crossings) 1.61 h; over the last 2 whole "
                                     "periods (t = 40.78 .. 44 h):")
    assert "over the last 3 whole periods (t = 43.17 .. 48 h)" in lines["42"][1]
    assert "over the last 1 whole period (t = 44.39 .. 46 h)" in lines["44.3"][1]
    for out in lines.values():
        assert out[2] == "  amplitude (max distance from the orbit centre): 5.22 cm"
        assert out[3].startswith("  minor/major axis ratio: 1.0000; winding sense -1 ")
    assert cli.main(["analyze", str(tmp_path), "--from", "10", "--to", "10.9"]) == 0
    out = capsys.readouterr().out
    assert "no period (the orbit does not close within the window)" in out
    assert "pattern: none (no period)" in out
