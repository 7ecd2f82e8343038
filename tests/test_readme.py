"""The README's Python example runs as written and reads a sensible belief."""

import pathlib
import re

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks():
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_snippet_runs_and_belief_reaches_target(capsys):
    blocks = _python_blocks()
    assert blocks, "README has no python example"
    namespace: dict = {}
    exec(compile(blocks[0], str(README), "exec"), namespace)
    belief, t = namespace["belief"], namespace["t"]
    assert belief.shape == (3, len(t))
    assert abs(t[-1] - 5.0) < 1e-9
    # τ⁻¹ = 2 settles in ~4.2 s (docs/msd.md): by 5 s the belief is at the 1 m target.
    assert abs(belief[0, -1] - 1.0) < 0.02
    assert "μ(5 s)" in capsys.readouterr().out


def test_readme_own_diagram_snippet_runs_and_the_arm_reaches_its_goal(capsys):
    """The "controller in your own diagram" example: the user's Parser-loaded Panda."""
    (block,) = [b for b in _python_blocks() if "AicController" in b]
    namespace: dict = {}
    exec(compile(block, str(README), "exec"), namespace)
    assert namespace["error"] < 0.05  # the shipped Center step within 3 s (tests/test_aic_controller.py)
    F = namespace["F"]
    assert F[-1] < F[0]
    assert "after 3 s" in capsys.readouterr().out
