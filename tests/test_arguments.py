"""Every public function of eplab refuses a bad argument at the door: EplabError (a TypeError or a
ValueError too where the kind or the range is wrong) naming the argument, in one line, before any
compiled code runs. hypothesis draws the bad values: strings, None, NaN, infinities, negatives,
zero, huge numbers, wrong shapes."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import eplab
from eplab.arguments import ArgumentTypeError, ArgumentValueError, shown

X0 = [0.0, 1.55, 1.5, 0.0]  # a state of the paper's 4:1 model near the energy-drift start
NOT_A_NUMBER = st.one_of(st.text(max_size=12), st.none(), st.booleans(), st.lists(st.floats(), min_size=1, max_size=3),
                         st.just(object()), st.just(1j))  # fmt: skip
NOT_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
NOT_POSITIVE = st.one_of(st.just(0.0), st.floats(max_value=-1e-300, allow_nan=False, allow_infinity=False),
                         st.integers(max_value=0))  # fmt: skip
BAD_POSITIVE = st.one_of(NOT_A_NUMBER, NOT_FINITE, NOT_POSITIVE)
BAD_TIME = st.one_of(BAD_POSITIVE, st.just(1e300))  # 1e300 / dt steps: more than 2^53
BAD_EPS = st.one_of(NOT_A_NUMBER, NOT_FINITE, NOT_POSITIVE, st.floats(min_value=1.0, allow_nan=False))
BAD_COUNT = st.one_of(NOT_A_NUMBER, NOT_FINITE, st.integers(max_value=0), st.just(10**15), st.just(2.5))
BAD_DEGREE = st.one_of(NOT_A_NUMBER, st.integers(max_value=-1), st.just(10**6), st.just(5.0))
BAD_ROWS = st.one_of(st.text(max_size=12), st.none(), st.just([]), st.just([[1.0, 2.0, 3.0]]), st.just([[[0.0]]]),
                     st.just([1.0, math.nan]), st.just([[math.inf, 0.0]]), st.just({"phi": 1.0}))  # fmt: skip
BAD_STATE = st.one_of(st.text(max_size=12), st.none(), st.just([]), st.just([1.0, 2.0]), st.just([X0, X0[:3]]),
                      st.just([0.0, math.nan, 1.0, 0.0]), st.just(np.zeros((2, 2, 4))))  # fmt: skip
BAD_TIMES = st.one_of(st.text(max_size=12), st.none(), st.just(5.0), st.just([[1.0, 2.0]]), st.just([math.nan]),
                      st.just([-1.0]), st.just([1e9]), st.just(["1"]))  # fmt: skip
BAD_MODEL = st.one_of(st.text(max_size=12), st.integers(), st.just(object()), st.just("4:1"))  # None is the default
BAD_METHOD = st.one_of(st.none(), st.integers(), st.floats(), st.just(["si"]), st.text(max_size=8).filter(
    lambda s: s not in eplab.api.get_method.__globals__["METHODS"]))  # fmt: skip
BAD_RESONANCE = st.one_of(st.none(), st.integers(), st.just("4-1"), st.just("4:2"), st.just(""), st.just("0:1"),
                          st.text(max_size=6).filter(lambda s: ":" not in s))  # fmt: skip

CALLS = {  # function, its valid arguments, and for each argument what is never valid there
    "integrate": (eplab.integrate, {"method": "si", "x0": X0, "t_end": 10.0, "dt": 0.05},
                  {"method": BAD_METHOD, "x0": BAD_STATE, "t_end": BAD_TIME, "dt": BAD_POSITIVE,
                   "rtol": BAD_POSITIVE, "atol": BAD_POSITIVE, "times": BAD_TIMES, "model": BAD_MODEL}),
    "section": (eplab.section, {"method": "si", "points": [[1.0, 0.0]], "returns": 5},
                {"method": BAD_METHOD, "points": BAD_ROWS, "returns": BAD_COUNT, "dt": BAD_POSITIVE, "E0": BAD_POSITIVE,
                 "model": BAD_MODEL}),
    "chaos": (eplab.chaos, {"method": "si", "points": [[1.0, 0.0]], "t_end": 10.0},
              {"method": BAD_METHOD, "points": BAD_ROWS, "t_end": BAD_TIME, "dt": BAD_POSITIVE, "E0": BAD_POSITIVE,
               "direction": st.one_of(BAD_ROWS.filter(lambda v: v is not None), st.just([0.0, 0.0, 0.0, 0.0])),
               "rtol": BAD_POSITIVE,
               "atol": BAD_POSITIVE, "model": BAD_MODEL}),
    "resonance_domain": (eplab.resonance_domain, {"resonance": "4:1", "eps": 0.05},
                         {"resonance": BAD_RESONANCE, "eps": BAD_EPS, "E0": BAD_POSITIVE, "dt": BAD_POSITIVE,
                          "method": BAD_METHOD, "degree": BAD_DEGREE, "k_max": BAD_COUNT}),
    "paper_model": (eplab.paper_model, {"resonance": "4:1", "eps": 0.05},
                    {"resonance": BAD_RESONANCE, "eps": BAD_EPS, "degree": BAD_DEGREE}),
    "run": (eplab.run, {"recipe": "energy-drift"},
            {"recipe": st.one_of(st.none(), st.integers(), st.just(""), st.just("no-such-recipe")),
             "progress": st.one_of(st.integers(), st.text(max_size=5)), "stop": st.one_of(st.integers(), st.just("x")),
             "scheduler": st.one_of(st.integers(), st.just("banana")), "dt": BAD_POSITIVE, "t_end": BAD_TIME,
             "eps": BAD_EPS, "methods": st.one_of(st.none(), st.integers(), st.just([]), st.just(["leapfrog"]))}),
}
CASES = [(name, arg) for name, (_, _, bad) in CALLS.items() for arg in bad]


@pytest.mark.parametrize("name, argument", CASES, ids=[f"{n}-{a}" for n, a in CASES])
@settings(max_examples=25, deadline=2000, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_a_bad_argument_is_refused_by_name(name, argument, data):
    function, valid, bad = CALLS[name]
    value = data.draw(bad[argument], label=argument)
    with pytest.raises(eplab.EplabError) as refused:
        function(**{**valid, argument: value})
    message = str(refused.value)
    assert "\n" not in message and len(message) < 400
    if isinstance(refused.value, (ArgumentTypeError, ArgumentValueError)):
        assert argument in message  # it names what was wrong


def test_the_errors_are_the_builtin_kinds_too():
    with pytest.raises(TypeError, match="dt must be a number"):
        eplab.integrate("si", X0, 10.0, dt="0.05")
    with pytest.raises(ValueError, match="returns must be between 1 and"):
        eplab.section("si", [[1.0, 0.0]], -3)
    with pytest.raises(TypeError, match="eps must be a number"):
        eplab.resonance_domain("4:1", "0.05")


def test_a_bad_value_is_quoted_on_one_short_line():
    huge = "x" * 5_000_000 + "\n"
    assert len(shown(huge)) <= 60 and "\n" not in shown(huge)
    with pytest.raises(eplab.EplabError) as refused:
        eplab.run("energy-drift", methods=huge)
    assert len(str(refused.value)) < 400
