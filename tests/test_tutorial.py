"""docs/tutorial.ipynb runs from top to bottom, offline, as the README says (nbclient + ipykernel).

The kernel inherits this process's environment (tests/conftest.py): DRAKE_ALLOW_NETWORK=none,
so the notebook's Parser and Meshcat go through drake_aic.network (Meshcat on localhost
only), and MPLBACKEND=Agg, so its figures are drawn but shown nowhere."""

import pathlib

import nbformat
from nbclient import NotebookClient

NOTEBOOK = pathlib.Path(__file__).resolve().parents[1] / "docs" / "tutorial.ipynb"


def test_tutorial_notebook_runs_without_error(tmp_path):
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    assert not any(cell.get("outputs") for cell in notebook.cells if cell.cell_type == "code"), (
        "commit the notebook without outputs")
    client = NotebookClient(notebook, timeout=600, kernel_name="python3", allow_errors=False,
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError, naming the cell, on any error
    printed = "".join(out.get("text", "") for cell in notebook.cells if cell.cell_type == "code"
                      for out in cell.outputs if out.get("output_type") == "stream")
    assert "http://localhost:" in printed  # Meshcat served on localhost only
    assert "AIC" in printed and "PID" in printed  # both controllers ran to the end
