"""The studies' run store (drake_aic.runs.store): a record is kept whole or treated as missing."""

import math

import numpy as np
import pytest

from drake_aic.runs.store import CODE_STAMP, RunStore


def test_a_record_comes_back_with_its_arrays_and_its_non_finite_numbers(tmp_path):
    store = RunStore(str(tmp_path))
    store.put("a", {"status": "complete", "metrics": {"mae": math.inf, "x": [1.0, math.nan]}}, {"q": np.arange(3.0)})
    again = RunStore(str(tmp_path))
    assert again.earlier == {"a"}
    record = again.get("a", arrays=True)
    assert record["metrics"]["mae"] == math.inf and math.isnan(record["metrics"]["x"][1])
    assert np.array_equal(record["data"]["q"], np.arange(3.0))
    assert again.get("b") is None


@pytest.mark.parametrize("damage", ["truncated", "not json", "a list", "no status", "binary"])
def test_a_record_that_cannot_be_read_back_is_missing_so_the_run_is_run_again(tmp_path, damage):
    store = RunStore(str(tmp_path))
    store.put("a", {"status": "complete", "metrics": {"mae": 0.1}})
    path = tmp_path / "a.json"
    text = path.read_text()
    path.write_bytes({"truncated": text[: len(text) // 2].encode(), "not json": b"{status: complete",
                      "a list": b"[1, 2]", "no status": b'{"metrics": {}}', "binary": b"\xff\xfe\x00"}[damage])
    assert store.get("a") is None
    store.put("a", {"status": "complete", "metrics": {"mae": 0.2}})  # the rerun replaces it
    assert store.get("a")["metrics"]["mae"] == 0.2


def test_a_record_whose_arrays_are_lost_or_damaged_is_missing(tmp_path):
    store = RunStore(str(tmp_path))
    store.put("a", {"status": "complete"}, {"q": np.zeros(2)})
    (tmp_path / "a.npz").write_bytes(b"PK\x03\x04 damaged")
    assert store.get("a", arrays=True) is None
    (tmp_path / "a.npz").unlink()
    assert store.get("a", arrays=True) is None
    assert store.get("a") == {"status": "complete"}  # the record alone is whole


def test_a_stamped_store_of_other_code_is_emptied(tmp_path, capsys):
    store = RunStore(str(tmp_path / "s"), code_stamp=True)
    store.put("a", {"status": "complete"})
    assert RunStore(str(tmp_path / "s"), code_stamp=True).get("a") is not None  # same code: kept
    (tmp_path / "s" / CODE_STAMP).write_text("other\n")
    assert RunStore(str(tmp_path / "s"), code_stamp=True).get("a") is None
    assert "holds runs of other code" in capsys.readouterr().err
    assert RunStore(str(tmp_path / "u")).code is None and not (tmp_path / "u" / CODE_STAMP).exists()


def test_simulate_many_with_a_store_reads_back_what_an_earlier_start_ran(tmp_path):
    """The second call simulates nothing (no record is written again) and gives the same runs."""
    from drake_aic.config import load_scenario
    from drake_aic.runs.sweep import simulate_many

    scenarios = [load_scenario("msd", ["run.duration=0.2", f"run.seed={s}"]) for s in (0, 1, 0)]
    first = simulate_many(scenarios, max_workers=1, keep=("t", "q"), store=RunStore(str(tmp_path)))
    records = sorted(tmp_path.glob("*.json"))
    assert len(records) == 2  # the repeated scenario is one run
    mtimes = [p.stat().st_mtime_ns for p in records]
    again = simulate_many(scenarios, max_workers=1, keep=("t", "q"), store=RunStore(str(tmp_path)))
    assert [p.stat().st_mtime_ns for p in sorted(tmp_path.glob("*.json"))] == mtimes
    for a, b in zip(first, again):
        assert a.summary["mae"] == b.summary["mae"] and np.array_equal(a.data["q"], b.data["q"])
    assert not np.array_equal(first[0].data["q"], first[1].data["q"])  # the seeds differ
