"""A representative part of the adversarial corpus (tests/adversarial/): every API case in
process, and a sample of each command-line group in forked children with a time limit.
The whole corpus and its table: ``python -m tests.adversarial.corpus --out docs/adversarial.md``."""

import pytest

from adversarial import corpus
from adversarial.harness import ACCEPTED, ONE_LINE, WARNED, run_case

API = corpus.api_cases()


@pytest.mark.parametrize("case", API, ids=[c.name for c in API])
def test_every_api_case_is_one_line_or_accepted(case, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    if case.expect == "ok":
        case.call()
        return
    with pytest.raises(ValueError) as error:
        case.call()
    message = str(error.value)
    assert "\n" not in message and 0 < len(message) <= 400, message


def _sample(cases, every):
    """Every ``every``-th case, and every valid one that runs fast (no cluster, no Panda)."""
    return [c for i, c in enumerate(cases) if i % every == 0 and c.timeout <= 60]


SAMPLE = (_sample(corpus.config_cases(), 4) + _sample(corpus.set_cases(), 8) + _sample(corpus.grid_cases(), 5)
          + [c for c in corpus.option_cases() if "scheduler tcp://127.0.0.1:1" not in c.name][::5])


@pytest.fixture(scope="module")
def warm():
    """One short run in this process before the forks (as the corpus's main does): numba's
    kernels compiled or loaded once, inherited by every child."""
    from drake_aic.config import load_scenario
    from drake_aic.runs.simulate import simulate

    simulate(load_scenario("msd", changes={"run.duration": 0.01}))


@pytest.mark.parametrize("case", SAMPLE, ids=[f"{c.group}: {c.name}"[:80] for c in SAMPLE])
def test_a_sample_of_the_command_line_cases(case, warm):
    result = run_case(case)
    assert result.outcome == {"ok": ACCEPTED, "warn": WARNED, "error": ONE_LINE}[case.expect], result.message[-1500:]
