"""The ``ground`` scenario (docs/model.md §12): it is data on paper_growing with the ground and
self-contact on, it runs through the command line with its contact figure, and a cheap stand-in
(a heavy rod of the reduced model, no tropisms) lies on the ground with every gap positive where
the same rod without contact passes through it."""

import numpy as np
import pytest

from morphorod_core import Shoot, cli
from morphorod_core.mechanics import contact
from morphorod_core.scenarios import run_scenario, scenario, scenario_params, simulate

#: Ten times the table's density and no tropisms: the 6.8 cm rod is 3.6 (EI/q)^(1/3) long, far
#: past its self-buckling length 1.986 (EI/q)^(1/3), and falls over onto the ground at its base.
HEAVY = {"gravitropism.sensitivity": 0.0, "proprioception.sensitivity": 0.0,
         "oscillator.sensitivity": 0.0, "density": 2e4}


def test_ground_is_paper_growing_for_a_month_with_the_ground_and_self_contact():
    sc = scenario("ground")
    p = sc.params()
    assert sc.base == "paper_growing" and sc.hours == 30 * 24
    assert p["contact.ground"] and p["contact.self"] and p["contact.ground_height"] == 0.0
    assert contact.enabled(p)
    off = scenario_params("paper_growing")
    assert p.replace(**{"contact.ground": False, "contact.self": False}) == off


def test_ground_runs_from_the_command_line_with_its_contact_figure(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["simulate", "ground", "--hours", "2", "--out", str(out), "--n-elements",
                     "8", "--set", "time_step=900", "--no-bag", "--plots", "tip_t,contact"]) == 0
    assert "ground: 2 h simulated" in capsys.readouterr().out
    assert sorted(p.name for p in out.rglob("*.png")) == ["contact.png", "tip_t.png"]
    rec = run_scenario("ground", hours=1, n_elements=8, **{"time_step": 900.0})
    assert rec.completed and rec.min_gaps.shape == rec.times.shape == rec.contact_counts.shape
    assert np.all(rec.contact_counts == 0) and np.all(rec.min_gaps > 0)  # upright, untouched
    plain = run_scenario("paper_growing", hours=1, n_elements=8, **{"time_step": 900.0})
    assert plain.min_gaps is None and plain.contact_counts is None
    np.testing.assert_allclose(rec.tips, plain.tips, rtol=0, atol=1e-12)  # nothing touched


@pytest.mark.parametrize("self_contact", [False, True])
def test_a_heavy_rod_lies_on_the_ground_with_every_gap_positive(self_contact):
    params = scenario_params("paper_constant", **HEAVY, **{"contact.ground": True,
                                                           "contact.self": self_contact})
    r, reach = params["radius"], params["contact.reach"] * params["radius"]
    shoot = Shoot(params, 32)
    for _ in range(3):
        info = shoot.step()
        x = shoot.positions
        gaps = shoot.contacts["gaps"]
        assert info.converged and info.contacts >= 5 and gaps.size == info.contacts
        assert np.all(gaps > 0) and np.all(gaps < reach) and info.min_gap > 0
        assert np.min(x[1:, 2]) > r  # every free node's tube above the ground
        assert info.contact_force[2] > 0  # the ground pushes up
    lying = np.flatnonzero(x[:, 2] < r + reach)
    assert np.hypot(*x[lying[-1], :2]) > 0.5 * shoot.length  # the rod lies, tip included
    # without contact the same rod hangs through the ground
    through = Shoot(params.replace(**{"contact.ground": False, "contact.self": False}), 32)
    assert np.min(through.positions[:, 2]) < -0.1 * shoot.length


def test_the_contact_figure_is_drawn_only_for_a_run_with_contact(tmp_path):
    pytest.importorskip("matplotlib")
    from morphorod_core.analysis.figures import run_figures

    params = scenario_params("paper_constant", **HEAVY, **{"contact.ground": True})
    rec = simulate(params, 2 * 90.0, 16)
    assert rec.contact_counts.min() > 0 and np.all(rec.min_gaps > 0)
    assert run_figures(rec, tmp_path, plots=("contact",)) == {"contact": "contact.png"}
    plain = simulate(scenario_params("paper_constant"), 2 * 90.0, 16)
    assert run_figures(plain, tmp_path, "plain_", plots=("contact",)) == {}
