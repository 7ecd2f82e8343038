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


def test_readme_first_screen_has_the_picture_the_commands_the_example_and_the_links():
    """What a Drake user looks for first (#22, #17): within the first 40 lines, a picture of
    the arm and of the diagram, the two commands, the ten-line example, and links to the
    tutorial notebook and the reference, each of which exists."""
    first = README.read_text().splitlines()[:40]
    text = "\n".join(first)
    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert any(p.endswith(".png") for p in pictures) and any(p.endswith(".svg") for p in pictures), pictures
    assert "./scripts/demo" in text and "./scripts/test" in text
    assert "```python" in text
    for target in ("docs/tutorial.ipynb", "docs/reference.md"):
        assert f"]({target}" in text, target
    root = README.parent
    for link in pictures + re.findall(r"\]\((docs/[^)#]+)", text):
        assert (root / link).exists(), link


def _what_reproduces_bullets():
    text = README.read_text()
    section = text[text.index("## What reproduces and what does not"):]
    nxt = re.search(r"\n## ", section[3:])
    section = section[: nxt.start() + 3] if nxt else section
    return re.split(r"\n(?=- )", section)[1:]


def test_every_precise_number_in_what_reproduces_is_in_a_page_the_bullet_links():
    """#18: the README's results are copied from committed tables, never typed in. Every
    number with three or more decimals in a "What reproduces" bullet appears verbatim in a
    docs page that bullet links (a derived figure, such as a ratio, has fewer decimals)."""
    root = README.parent
    checked = 0
    for bullet in _what_reproduces_bullets():
        numbers = re.findall(r"(?<![\d.])\d+\.\d{3,}(?!\d)", bullet)
        if not numbers:
            continue
        links = [link for link in re.findall(r"\]\((docs/[^)#]+\.md)\)", bullet) if (root / link).exists()]
        assert links, f"a bullet with numbers links no docs page: {bullet[:80]!r}"
        pages = "\n".join((root / link).read_text() for link in links)
        missing = [n for n in numbers if n not in pages]
        assert not missing, f"{bullet[:60]!r}: not in {links}: {missing}"
        checked += len(numbers)
    assert checked > 50


def test_the_protocol_bullet_is_rendered_from_the_committed_facts():
    """The protocol bullet is written by `reproduce protocol` from docs/protocol/protocol.json
    (between its markers); an edit by hand, or facts committed without the README, fail here."""
    import json

    from drake_aic.config import from_json_safe
    from drake_aic.experiments.protocol_report import README_BEGIN, README_END, readme_block

    text = README.read_text()
    block = text[text.index(README_BEGIN): text.index(README_END) + len(README_END)]
    facts = from_json_safe(json.loads((README.parent / "docs/protocol/protocol.json").read_text()))
    assert block == readme_block(facts)
