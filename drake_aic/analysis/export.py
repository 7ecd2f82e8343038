"""Diagram export: Graphviz DOT text from Drake, rendered through pydot when `dot` exists."""

import os
import re
import shutil

_ID = re.compile(r"\b(_|s|cluster|clusters)(\d+)")  # clusters: a subdiagram's port groups
# A Python block's title is its class's full path (drake_aic.aic.fast.blocks.FastEstimator,
# drake_aic.plants.torque_limiter.TorqueLimiter_[float]): the class name says it.
_TITLE = re.compile(r"<B>(?:[A-Za-z_][\w]*\.)+([A-Za-z_]\w*?)(?:_\[\w+\])?</B>")
_EDGE = re.compile(r"^\S+ -> \S+")

GRAPHVIZ_HINT = (
    "the Graphviz program 'dot' is not installed, so only the .dot file was written; "
    "install the Debian package 'graphviz' (apt-get install graphviz) to render .svg/.png"
)


def diagram_dot(diagram, max_depth: int = 2) -> str:
    """``GetGraphvizString`` made readable and reproducible: a Python block is titled by
    its class name (not its module path), Drake's per-process system ids are
    renumbered in order of appearance and each run of edge lines (which Drake emits in
    memory-address order) is sorted, so the same diagram always gives the same text."""
    text = _TITLE.sub(r"<B>\1</B>", diagram.GetGraphvizString(max_depth=max_depth))
    ids: dict[str, str] = {}

    def renumber(match):
        number = ids.setdefault(match.group(2), str(len(ids)))
        return match.group(1) + number

    lines = _ID.sub(renumber, text).split("\n")
    out, edges = [], []
    for line in lines + [""]:
        if _EDGE.match(line):
            edges.append(line)
            continue
        out.extend(sorted(edges))
        edges = []
        out.append(line)
    return "\n".join(out[:-1])


def export_diagram(diagram, path: str, max_depth: int = 2) -> list[str]:
    """Writes ``<stem>.dot`` always and, if ``path`` ends in .svg or .png, the rendering too.

    Returns the files written (each atomically: see :mod:`drake_aic.runs.outputs`). If the
    rendering is asked for and ``dot`` is missing, the .dot is still written and
    RuntimeError says which package to install.
    """
    stem, ext = os.path.splitext(path)
    ext = ext.lower()
    if ext not in (".dot", ".svg", ".png"):
        raise ValueError(f"--out: extension '{ext}' is not supported; allowed: .dot, .svg, .png")
    from drake_aic.runs.outputs import write_atomic

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    dot_text = diagram_dot(diagram, max_depth=max_depth)
    written = [stem + ".dot"]

    def write_dot(tmp):
        with open(tmp, "w") as f:
            f.write(dot_text)

    write_atomic(written[0], write_dot)
    if ext == ".dot":
        return written
    if shutil.which("dot") is None:
        raise RuntimeError(GRAPHVIZ_HINT)
    import pydot

    (graph,) = pydot.graph_from_dot_data(dot_text)
    write_atomic(path, getattr(graph, f"write_{ext[1:]}"))
    written.append(path)
    return written
