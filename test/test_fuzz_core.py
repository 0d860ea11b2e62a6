"""Property-based fuzzing of the parameter table through the library (issue 7).

Requests mix valid, boundary, subnormal, huge, NaN and infinite values, wrong types, read-only
and unknown names, one to three at a time. Properties: every refusal is a ``ValueError`` that
names a parameter of the request and says why, and changes nothing; an accepted request never
leads to a non-finite state, and a step either succeeds with a finite state or raises a
documented :class:`MorphorodError` with the state kept. A new shoot built from fuzzed values
(read-only ones included) is refused with a named reason, or built finite, or refused by a
``MorphorodError``. The CI budget is about a minute; ``MORPHOROD_FUZZ_EXAMPLES=1000`` runs 1000
requests per property.
"""

import math
import os

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from morphorod_core import MorphorodError, Shoot, ShootParams, StepError
from morphorod_core.parameters import BOOL, FLOAT, INT, MIN_STEP, PARAMETERS, STR, VECTOR3

EXAMPLES = int(os.environ.get("MORPHOROD_FUZZ_EXAMPLES", "300"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None,
                derandomize="MORPHOROD_FUZZ_EXAMPLES" not in os.environ,
                suppress_health_check=[HealthCheck.too_slow])
UNKNOWN = ["growth_tim", "radius.x", "does_not_exist", "gravitropism", ""]
SPECIAL = [0.0, -0.0, 5e-324, -5e-324, 1e-310, 2.2250738585072014e-308, 1e-300, 1e-30, 1.0,
           -1.0, 1e30, 1e150, 1e300, 1.7976931348623157e308, -1.7976931348623157e308,
           math.nan, math.inf, -math.inf]
WRONG = st.sampled_from(["abc", "", None, True, False, [1.0, 2.0], {"a": 1}, 1 + 2j, b"1",
                         # containers that are no 3-vector, oversize values (issue 17.1, 17.11)
                         {1: 2, 3: 4, 5: 6}, range(3), frozenset({1.0, 2.0, 3.0}),
                         [0.0] * 100_000, "x" * 100_000, 10 ** 5000])


def _number(spec):
    options = [st.sampled_from(SPECIAL), st.floats(allow_nan=True, allow_infinity=True)]
    bounds = [b for b in (spec.low, spec.high, spec.floor, spec.default) if b is not None]
    options.append(st.sampled_from(bounds + [b * (1 + 1e-12) for b in bounds]
                                   + [b * (1 - 1e-12) for b in bounds]))
    if spec.low is not None and spec.high is not None:
        lo = spec.floor if spec.floor is not None else spec.low
        options.append(st.floats(min_value=lo, max_value=spec.high))
    if spec.kind == INT:
        options += [st.integers(-10, 2000), st.sampled_from([10 ** 400, -(10 ** 30)])]
    return st.one_of(*options)


def value_for(spec):
    """Values a user, a script or a fuzzer could send for ``spec``, valid or not."""
    if spec.kind in (FLOAT, INT):
        return st.one_of(_number(spec), WRONG)
    if spec.kind == BOOL:
        return st.one_of(st.booleans(), WRONG, st.sampled_from([0, 1, "true"]))
    if spec.kind == STR:
        return st.one_of(st.sampled_from(spec.choices or ("x",)), st.text(max_size=8), WRONG)
    component = st.one_of(st.sampled_from(SPECIAL), st.floats(-10.0, 10.0))
    return st.one_of(st.tuples(component, component, component),
                     st.lists(component, min_size=0, max_size=5), WRONG, st.just(spec.default))


ENTRY = st.one_of(
    st.sampled_from(PARAMETERS).flatmap(lambda s: st.tuples(st.just(s.name), value_for(s))),
    st.tuples(st.sampled_from(UNKNOWN), st.floats()))
REQUEST = st.lists(ENTRY, min_size=1, max_size=3).map(dict)


def _snapshot(shoot):
    return (shoot.t, shoot.params, shoot.positions, shoot.quaternions, shoot.rest_curvature,
            shoot.n_elements)


def _unchanged(shoot, before):
    now = _snapshot(shoot)
    return (now[0] == before[0] and now[1] == before[1] and now[5] == before[5]
            and all(np.array_equal(a, b) for a, b in zip(now[2:5], before[2:5])))


def _finite(shoot):
    info = shoot.last_solve
    return (np.all(np.isfinite(shoot.positions)) and np.all(np.isfinite(shoot.quaternions))
            and np.all(np.isfinite(shoot.rest_curvature)) and math.isfinite(shoot.t)
            and math.isfinite(info.residual) and math.isfinite(info.tip_displacement))


def _check_refusal(exc, request):
    text = str(exc)
    assert len(text) < 1000, len(text)  # values are quoted as short excerpts
    assert any(f"'{name}'" in text for name in request), (text, request)
    reason = text.startswith("unknown parameter") or (
        ":" in text and len(text.split(":", 1)[1].strip()) > 3)  # "parameter 'x': why"
    assert reason, text


@FUZZ
@given(request=REQUEST, growing=st.booleans())
def test_runtime_requests_are_all_or_nothing_and_never_break_the_shoot(request, growing):
    preset = ShootParams.paper_growing if growing else ShootParams.paper_constant
    shoot = Shoot(preset(), n_elements=8)
    shoot.step(60.0)
    before = _snapshot(shoot)
    try:
        shoot.update_params(**request)
    except ValueError as exc:
        _check_refusal(exc, request)
        assert _unchanged(shoot, before)
        return
    for name, value in request.items():  # accepted: it reads back, canonical
        assert shoot.params[name] == shoot.params.replace(**{name: value})[name]
    for _ in range(2):
        before = _snapshot(shoot)
        try:
            shoot.step(min(shoot.params["time_step"], 30.0))
        except MorphorodError:
            assert _unchanged(shoot, before)
            return
        assert _finite(shoot)


@FUZZ
@given(request=REQUEST)
def test_a_new_shoot_from_fuzzed_values_is_refused_with_a_reason_or_finite(request):
    try:
        params = ShootParams.paper_constant(**request)
    except ValueError as exc:
        _check_refusal(exc, request)
        return
    try:
        shoot = Shoot(params, n_elements=6)
        shoot.step(min(params["time_step"], 30.0))
    except MorphorodError:
        return
    assert _finite(shoot)


@FUZZ
@given(light=st.one_of(st.none(), st.tuples(*[st.sampled_from(SPECIAL)] * 3),
                       st.tuples(*[st.floats()] * 3), WRONG))
def test_light_is_refused_with_a_reason_or_normalized(light):
    shoot = Shoot(ShootParams.paper_constant(), n_elements=6)
    shoot.set_light((0.0, 1.0, 0.0))
    try:
        shoot.set_light(light)
    except (ValueError, TypeError) as exc:
        assert "light" in str(exc).lower() or "direction" in str(exc).lower(), str(exc)
        assert np.array_equal(shoot.light, [0.0, 1.0, 0.0])
        return
    if light is None:
        assert shoot.light is None
    else:
        assert np.isclose(np.linalg.norm(shoot.light), 1.0)
    shoot.step(30.0)
    assert _finite(shoot)


@FUZZ
@given(dt=st.one_of(st.sampled_from([5e-324, 1e-320, 1e-310, 2.2250738585072014e-308, 1e-300,
                                     1e-9]),
                    st.floats(min_value=5e-324, max_value=MIN_STEP, exclude_max=True)))
def test_a_step_below_the_shortest_one_is_refused_naming_it(dt):
    shoot = Shoot(ShootParams.paper_constant(), n_elements=6)
    before = _snapshot(shoot)
    try:
        shoot.step(dt)
    except StepError as exc:
        assert "MIN_STEP" in str(exc) and "shortest" in str(exc), str(exc)
    else:
        raise AssertionError(f"step({dt!r}) was accepted")
    assert _unchanged(shoot, before)
