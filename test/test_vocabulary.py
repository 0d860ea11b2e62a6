"""One vocabulary: every scenario/preset name works in the library, the node and every sub-command."""

import inspect

import pytest

from morphorod_core import cli
from morphorod_core.parameters import DEFAULTS, ShootParams
from morphorod_core.scenarios import ALIASES, NAMES, SCENARIOS, run_scenario, scenario, \
    scenario_params
from morphorod_core.shoot import Shoot
from morphorod_ros.node_parameters import NODE_SPECS, PRESETS, preset_values


def test_one_list_of_names_for_node_library_and_command_line():
    assert PRESETS == NAMES == (*SCENARIOS, *ALIASES)
    assert NODE_SPECS["preset"].choices == NAMES and NODE_SPECS["preset"].default in NAMES
    assert {"paper_constant", "paper_growing"} <= set(SCENARIOS)
    for name in NAMES:
        params = scenario_params(name)
        node = preset_values(name)
        assert {k: v for k, v in params.items() if v != DEFAULTS[k]} == node, name
    assert scenario_params("default") == ShootParams() == scenario_params("paper_growing")
    assert scenario_params("paper_constant") == ShootParams.paper_constant()
    assert scenario("growing") is SCENARIOS["endogenous_growing"]


def test_growing_names_one_thing():
    """'growing' used to name a base, a scenario and a node preset; now only names carry it."""
    assert "growing" not in SCENARIOS and ALIASES["growing"] == "endogenous_growing"
    assert {sc.base for sc in SCENARIOS.values()} == {"paper_constant", "paper_growing"}


@pytest.mark.parametrize("name", NAMES)
def test_every_name_is_accepted_by_the_sub_commands(name, capsys):
    assert cli.main(["scenarios", name]) == 0
    assert capsys.readouterr().out.startswith(scenario(name).name + ": ")
    args = cli._build_parser().parse_args(["simulate", name, "--out", "x"])
    assert args.scenario == name
    args = cli._build_parser().parse_args(["stability", name])
    assert args.scenario == name


def test_simulate_and_stability_take_the_paper_bases(tmp_path, capsys):
    """`morphorod simulate paper_constant` was refused although the node used that name."""
    out = tmp_path / "pc"
    assert cli.main(["simulate", "paper_constant", "--hours", "0.5", "--n-elements", "6",
                     "--set", "time_step=900", "--no-bag", "--no-figures", "--out",
                     str(out)]) == 0
    assert "paper_constant: 0.5 h simulated" in capsys.readouterr().out
    record = run_scenario("default", hours=0.25, n_elements=6, time_step=900.0)
    assert record.scenario == "paper_growing" and record.completed


def test_simulate_help_lists_the_scenarios_and_says_values_are_si(capsys):
    assert cli.main(["simulate", "--help"]) == 0
    text = capsys.readouterr().out
    for name, sc in SCENARIOS.items():
        assert f"\n  {name} " in text, name
    assert "aliases: default = paper_growing" in text
    assert "SI units" in " ".join(text.split())


@pytest.mark.parametrize("params", [
    ShootParams(), ShootParams.paper_constant(), scenario_params("graviceptive"),
    scenario_params("endogenous_reversed", length=0.0712, growth_profile="linear")])
def test_params_repr_is_the_call_that_rebuilds_them(params):
    text = repr(params)
    assert eval(text, {"ShootParams": ShootParams}) == params
    changed = {k for k, v in params.items() if v != DEFAULTS[k]}
    assert all(k in text for k in changed)
    assert text.count("=") + text.count(": ") == len(changed)  # the changed values only


def test_params_repr_of_the_table_and_of_a_change():
    assert repr(ShootParams()) == "ShootParams()"
    assert repr(ShootParams(length=0.05, gravity=0.0)) == "ShootParams(length=0.05, gravity=0.0)"
    assert repr(ShootParams(**{"oscillator.period": 60.0})) == \
        "ShootParams(**{'oscillator.period': 60.0})"


def test_every_public_property_of_shoot_has_a_docstring():
    missing = [name for name, value in inspect.getmembers(Shoot)
               if isinstance(value, property) and not name.startswith("_")
               and not (value.__doc__ or "").strip()]
    assert not missing, f"Shoot properties without a docstring: {missing}"
