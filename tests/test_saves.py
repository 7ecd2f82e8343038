"""Saves that keep the old run until the new one is whole: staged commits, the folder
lock, recovery after SIGKILL, and the signal matrix (a subprocess killed at random
moments always leaves one whole run). Every subprocess is bounded in time."""

import os
import random
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pandas as pd
import pytest

from drake_aic.runs import outputs
from drake_aic.runs.outputs import FolderInUse, check_run, lock_folder, recover, run_folder, write_table

TIMEOUT = 60  # s, any one subprocess


def _whole_run(folder) -> dict:
    """The summary of the one whole run in ``folder`` (asserts it is whole: its files
    match their manifest, the arrays have equal lengths, no staging or partial file)."""
    summary = check_run(str(folder))
    with np.load(os.path.join(folder, "trajectory.npz")) as data:
        # Sampled signals only: the npz also names its channels and each one's rows (labels).
        lengths = {data[k].shape[-1] for k in data.files if k != "channels" and not k.endswith(".rows")}
    assert len(lengths) == 1, lengths
    leftovers = [n for n in os.listdir(folder) if n.startswith(".stage-") or ".partial-" in n]
    assert not leftovers, leftovers
    return summary


# ----------------------------------------------------------------------------- in process
def _save(folder, k, size=1000):
    with run_folder(str(folder)) as stage:
        outputs.save_npz(os.path.join(stage, "trajectory.npz"), {"t": np.arange(size) + k, "q": np.full((2, size), k)})
        outputs.write_json(os.path.join(stage, "summary.json"), {"status": "complete", "message": "", "k": k})


def test_a_save_replaces_the_run_whole_and_lists_its_files(tmp_path):
    _save(tmp_path, 1)
    (tmp_path / "notes.txt").write_text("not a run file")
    _save(tmp_path, 2, size=10)
    summary = _whole_run(tmp_path)
    assert summary["k"] == 2 and set(summary["files"]) == {"trajectory.npz"}
    assert summary["files"]["trajectory.npz"]["bytes"] == (tmp_path / "trajectory.npz").stat().st_size
    assert sorted(os.listdir(tmp_path)) == ["notes.txt", "summary.json", "trajectory.npz"]


def test_a_save_that_fails_leaves_the_previous_run(tmp_path):
    _save(tmp_path, 1)
    with pytest.raises(KeyboardInterrupt):
        with run_folder(str(tmp_path)) as stage:
            outputs.write_json(os.path.join(stage, "summary.json"), {"status": "complete", "k": 2})
            raise KeyboardInterrupt
    assert _whole_run(tmp_path)["k"] == 1


def test_files_of_the_previous_run_that_the_new_one_lacks_are_removed(tmp_path):
    with run_folder(str(tmp_path)) as stage:
        (open(os.path.join(stage, "figure.png"), "wb")).close()
        outputs.save_npz(os.path.join(stage, "trajectory.npz"), {"t": np.arange(3)})
        outputs.write_json(os.path.join(stage, "summary.json"), {"status": "complete", "k": 1})
    _save(tmp_path, 2)
    assert not (tmp_path / "figure.png").exists() and _whole_run(tmp_path)["k"] == 2


def test_a_commit_cut_by_sigkill_is_finished_by_the_next_writer(tmp_path, monkeypatch):
    """The seal is the commit point: after it, a kill between two renames leaves a folder
    that recovery completes; before it, the staging folder is discarded."""
    _save(tmp_path, 1)
    real = os.replace
    calls = []

    def dies_after_one(src, dst):
        if os.path.dirname(dst) == str(tmp_path):  # a move of the commit, into the folder
            if calls:
                raise SystemExit("killed")  # stands for SIGKILL between two renames
            calls.append(dst)
        real(src, dst)

    monkeypatch.setattr(outputs.os, "replace", dies_after_one)
    with pytest.raises(SystemExit):
        _save(tmp_path, 2)
    monkeypatch.setattr(outputs.os, "replace", real)
    assert not (tmp_path / "summary.json").exists()  # the old marker went first: no mix
    stage = [n for n in os.listdir(tmp_path) if n.startswith(".stage-")]
    assert len(stage) == 1 and (tmp_path / stage[0] / outputs.SEAL).is_file()
    # The stage belongs to this (live) process; the next writer in another process would
    # see a dead owner. Recovery under the lock finishes it here.
    outputs._finish(str(tmp_path), str(tmp_path / stage[0]))
    assert _whole_run(tmp_path)["k"] == 2


def test_unsealed_stages_and_partial_files_of_dead_processes_are_removed(tmp_path):
    _save(tmp_path, 1)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    (tmp_path / f".stage-{pid}-abc").mkdir()
    (tmp_path / f".stage-{pid}-abc" / "trajectory.npz").write_bytes(b"PK partial")
    (tmp_path / f".trajectory.partial-{pid}.npz").write_bytes(b"PK partial")
    (tmp_path / f".summary.partial-{os.getpid()}-99.json").write_text("{")  # a live process's: kept
    recover(str(tmp_path))
    assert sorted(os.listdir(tmp_path)) == [f".summary.partial-{os.getpid()}-99.json", "summary.json", "trajectory.npz"]


def test_a_second_writer_is_refused_in_one_line(tmp_path):
    code = f"import fcntl, os, time; fd = os.open({str(tmp_path)!r}, os.O_RDONLY); fcntl.flock(fd, fcntl.LOCK_EX); print('locked', flush=True); time.sleep(30)"
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(FolderInUse, match="another drake-aic process"):
            with lock_folder(str(tmp_path)):
                pass
    finally:
        holder.kill()
        holder.wait(timeout=TIMEOUT)
    with lock_folder(str(tmp_path)), lock_folder(str(tmp_path)):  # free again, and re-entrant
        pass


def test_the_tables_come_from_one_frame_committed_together(tmp_path):
    frame = pd.DataFrame({"run_id": ["a", "b"], "mae": [0.1, float("inf")]})
    write_table(frame, str(tmp_path), "results")
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "results.parquet"), frame)
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "results.csv"), frame)
    assert sorted(os.listdir(tmp_path)) == ["results.csv", "results.parquet"]


# ----------------------------------------------------------------------------- the signal matrix
CHILD = textwrap.dedent(
    """
    import os, signal, sys, numpy as np
    # A script started from a shell: SIGINT raises KeyboardInterrupt, SIGTERM kills, neither is
    # blocked, whatever this process inherited from the test run that started it (the signal
    # state before that is printed with "ready", for the failure message).
    status = open("/proc/self/status").read() if os.path.exists("/proc/self/status") else ""
    inherited = " ".join(l.replace(chr(9), "") for l in status.splitlines() if l.startswith(("SigBlk", "SigIgn")))
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    from drake_aic.runs import outputs, signals
    folder, first, api = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "api"
    size = 200_000  # a save takes a noticeable time (compression), so signals land inside it

    def save(k):
        with outputs.run_folder(folder) as stage:
            rng = np.random.default_rng(k)
            outputs.save_npz(os.path.join(stage, "trajectory.npz"), {"t": np.arange(size) * 1.0, "q": rng.random((3, size))})
            outputs.write_json(os.path.join(stage, "summary.json"), {"status": "complete", "message": "", "k": k})

    if api:  # Run.save from a script: signals keep their usual meaning, the commit is shielded
        k = first
        print("ready", inherited, flush=True)
        while True:
            save(k)
            print("saved", k, flush=True)
            k += 1
    with signals.stop_on_signals() as received:  # as the command line does
        print("ready", inherited, flush=True)
        k = first
        while received() is None:
            save(k)
            print("saved", k, flush=True)
            k += 1
    sys.exit(128 + received())
    """
)
SEQUENCES = [
    [signal.SIGINT],
    [signal.SIGTERM],
    [signal.SIGINT, signal.SIGINT],
    [signal.SIGTERM, signal.SIGINT],
    [signal.SIGINT, signal.SIGTERM, signal.SIGINT],
    [signal.SIGKILL],
    [signal.SIGINT, signal.SIGKILL],
]
# A script's own Run.save (no stop_on_signals): SIGINT is a KeyboardInterrupt, SIGTERM kills.
API_SEQUENCES = [[signal.SIGINT], [signal.SIGTERM], [signal.SIGINT, signal.SIGINT], [signal.SIGKILL]]


def _kill_at_random(folder, mode, sequence, rng, first):
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(folder), str(first), mode], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    ready = ""
    try:
        ready = child.stdout.readline().strip()
        assert ready.startswith("ready"), ready
        assert child.stdout.readline().startswith("saved")  # one save done: the folder has a new run
        time.sleep(rng.uniform(0.0, 1.0))
        for signum in sequence:
            child.send_signal(signum)
            time.sleep(rng.uniform(0.0, 0.05))
        # communicate, not wait: the child keeps printing "saved k" (and its traceback on the way
        # out) into pipes nobody else reads; with wait a full pipe blocks the child for ever.
        _, child.stderr_text = child.communicate(timeout=TIMEOUT)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
            pytest.fail(f"the child did not end within {TIMEOUT} s after {sequence} (it inherited: {ready})")
    return child


@pytest.mark.parametrize("mode", ["cli", "api"])
def test_the_signal_matrix_always_leaves_one_whole_run(tmp_path, mode):
    rng = random.Random(21)
    _save(tmp_path, 0, size=300_000)
    seen = set()
    sequences = SEQUENCES if mode == "cli" else API_SEQUENCES
    for i, sequence in enumerate(sequences):
        child = _kill_at_random(tmp_path, mode, sequence, rng, first=100 * (i + 1))
        killed = signal.SIGKILL in sequence or (mode == "api" and signal.SIGTERM in sequence)
        if not killed:  # the process ended itself: the folder holds one whole run as it is
            summary = _whole_run(tmp_path)
        # What the next writer does first (it takes the lock; a killed owner is dead): after
        # SIGKILL, or SIGTERM's default action in a script, it finishes or drops the commit.
        with lock_folder(str(tmp_path)):
            pass
        summary = _whole_run(tmp_path)
        seen.add(summary["k"])
        if mode == "cli" and signal.SIGKILL not in sequence:
            # The signal that stopped it (two that arrive inside one C call are handled in number order).
            assert child.returncode - 128 in sequence, (sequence, child.returncode, child.stderr_text[-2000:])
    assert len(seen) == len(sequences)  # every child saved at least once before its signals came


# ----------------------------------------------------------------------------- the command line
def _simulate(tmp_path, *extra):
    from drake_aic.cli import main

    return main(["simulate", "msd", "--set", "run.duration=0.2", "--quiet", "--out", str(tmp_path / "out"), *extra])


@pytest.mark.parametrize("extra, words", [
    (["--screenshot", "x.txt"], "--screenshot: 'x.txt' has the extension .txt; allowed: .png"),
    (["--html", "replay.png"], "--html: 'replay.png' has the extension .png; allowed: .html"),
    (["--fast"], "--fast: only with --meshcat"),
])
def test_output_options_are_checked_before_simulating(tmp_path, capsys, monkeypatch, extra, words):
    import drake_aic.runs.simulate as simulate_module

    monkeypatch.setattr(simulate_module, "simulate", lambda *a, **k: pytest.fail("simulated"))
    assert _simulate(tmp_path, *extra) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1


def test_an_out_whose_run_file_is_a_folder_is_refused_before_simulating(tmp_path, capsys):
    (tmp_path / "out" / "summary.json").mkdir(parents=True)
    assert _simulate(tmp_path) == 2
    err = capsys.readouterr().err
    assert "summary.json' is a folder" in err and err.count("\n") == 1


def test_a_second_writer_of_one_out_is_refused_before_it_simulates(tmp_path, capsys):
    (tmp_path / "out").mkdir()
    code = f"import fcntl, os, time; fd = os.open({str(tmp_path / 'out')!r}, os.O_RDONLY); fcntl.flock(fd, fcntl.LOCK_EX); print('locked', flush=True); time.sleep(30)"
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert _simulate(tmp_path) == 2
    finally:
        holder.kill()
        holder.wait(timeout=TIMEOUT)
    err = capsys.readouterr().err
    assert "is being written by another drake-aic process" in err and err.count("\n") == 1
    assert os.listdir(tmp_path / "out") == []


def test_a_pid_run_whose_integrator_gives_up_is_saved_as_diverged(tmp_path, capsys):
    """A 1e20 outlier (finite, so no guard refuses it) makes the integrator of Drake's PID
    give up; the run ends diverged, with the logs up to there saved."""
    fault = "faults.injected=[{kind: outlier, channel: position, joints: [1], start: 0.05, duration: 0.1, magnitude: 1e20}]"
    assert _simulate(tmp_path, "--set", "controller=pid", "--set", fault) == 4
    summary = _whole_run(tmp_path / "out")
    assert summary["status"] == "diverged" and "the integrator failed" in summary["message"]
    assert 0.05 <= summary["simulated_time"] < 0.2
