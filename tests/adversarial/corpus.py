"""The adversarial corpus: hostile inputs through the command line and the API.

``python -m tests.adversarial.corpus --out docs/adversarial.md`` runs every case (each in a
forked child with a time and a memory limit, :mod:`tests.adversarial.harness`) and writes
the table of outcomes. ``tests/test_adversarial.py`` runs a representative part in
process. Cases are grouped by what they attack; every group mixes inputs that must be
refused in one line and valid inputs that must be accepted.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from .harness import GOOD, OUTCOMES, Case, first_line, run_case

SHORT = ["--set", "run.duration=0.01", "--quiet"]  # valid runs are short: the corpus checks answers


def _simulate(*sets, plant="msd", out="out", extra=()):
    argv = ["simulate", plant]
    for s in sets:
        argv += ["--set", s]
    duration = [] if any(s.startswith("run.duration=") for s in sets) else ["--set", "run.duration=0.01"]
    return argv + duration + ["--quiet", "--out", out, *extra]


def _with_file(name, content, argv_of):
    """A case setup that writes ``content`` (str or bytes) to ``name`` in the scratch folder."""

    def setup(scratch):
        path = os.path.join(scratch, name)
        with open(path, "wb" if isinstance(content, bytes) else "w") as f:
            f.write(content)
        return {"argv": argv_of(path)}

    return setup


def _config(name, text, expect="error", plant="msd", group="config file"):
    return Case(name, group, expect, setup=_with_file("config.yaml", text, lambda p: _simulate(plant=plant) + ["--config", p]),
                shown=f"--config with: {text[:60]!r}")


def _alias_bomb(levels: int, width: int = 9) -> str:
    lines = [f"a0: &a0 [{', '.join(['1'] * width)}]"]
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * width)}]")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- config files
def config_cases():
    cases = []
    for levels in range(2, 10):
        cases.append(_config(f"alias bomb {9}^{levels}", _alias_bomb(levels)))
    cases.append(_config("alias bomb inside a group", "aic:\n  kappa_mu: &x [1, 1, 1]\n" +
                         "".join(f"  x{i}: &x{i} [*x, *x, *x, *x, *x, *x, *x, *x]\n" for i in range(12))))
    for depth in (17, 100, 1000, 100_000):
        cases.append(_config(f"flow nesting {depth} deep", "aic: " + "[" * depth + "]" * depth))
    for depth in (20, 60):
        cases.append(_config(f"block nesting {depth} deep", "".join("  " * i + f"k{i}:\n" for i in range(depth)) + "  " * depth + "x: 1\n"))
    cases.append(Case("3,000,000 numbers", "config file", setup=_with_file(
        "big.yaml", "aic:\n  kappa_mu: [" + ", ".join(["1"] * 3_000_000) + "]\n", lambda p: _simulate() + ["--config", p])))
    cases.append(Case("300 kB of comments (under the 1 MiB limit)", "config file", "ok", setup=_with_file(
        "comments.yaml", "# " + "x" * 300_000 + "\n", lambda p: _simulate() + ["--config", p])))
    cases.append(Case("a 200 kB key", "config file", setup=_with_file(
        "key.yaml", "k" * 200_000 + ": 1\n", lambda p: _simulate() + ["--config", p])))

    def fifo(scratch):
        path = os.path.join(scratch, "fifo.yaml")
        os.mkfifo(path)
        return {"argv": _simulate() + ["--config", path]}

    cases.append(Case("a FIFO as --config", "config file", setup=fifo, shown="--config FIFO"))
    cases.append(Case("/dev/zero as --config", "config file", argv=_simulate() + ["--config", "/dev/zero"]))
    cases.append(Case("a folder as --config", "config file", argv=_simulate() + ["--config", "/tmp"]))
    cases.append(Case("a missing --config", "config file", argv=_simulate() + ["--config", "/nonexistent/x.yaml"]))
    cases.append(Case("a binary file", "config file", setup=_with_file("bin.yaml", bytes(range(256)) * 10,
                                                                         lambda p: _simulate() + ["--config", p])))
    cases.append(Case("Latin-1 text", "config file", setup=_with_file("latin.yaml", "aic: {kappa_mu: 1} # caf\xe9\n".encode("latin-1"),
                                                                       lambda p: _simulate() + ["--config", p])))
    cases.append(Case("UTF-16 text", "config file", setup=_with_file("utf16.yaml", "aic: {kappa_mu: 1}\n".encode("utf-16"),
                                                                      lambda p: _simulate() + ["--config", p])))
    texts = {
        "duplicate root key": "aic: {kappa_mu: 1}\naic: {kappa_a: 2}\n",
        "duplicate key in a group": "aic:\n  kappa_mu: 1\n  kappa_mu: 2\n",
        "duplicate nested mapping": "robot:\n  msd: {mass: 2}\n  msd: {damping: 0.3}\n",
        "duplicate key in a fault": "faults:\n  injected:\n  - {kind: bias, kind: drift, magnitude: 0.1}\n",
        "duplicate key in flow style": "run: {duration: 1, duration: 2}\n",
        "root key starting with _": "_template: {kappa_mu: 1}\naic: {kappa_a: 2}\n",
        "only a _ key": "_x: 1\n",
        "_ key inside a group": "aic: {_x: 1}\n",
        "python tag": "aic: !!python/object/apply:os.system ['true']\n",
        "custom tag": "aic: !Gaussian {mean: 1}\n",
        "binary tag": "controller: !!binary aGVsbG8=\n",
        "tab indentation": "aic:\n\tkappa_mu: 1\n",
        "unbalanced bracket": "aic: {kappa_mu: [1, 2}\n",
        "bad indentation": "aic:\n  kappa_mu: 1\n kappa_a: 2\n",
        "unterminated quote": "controller: 'aic\n",
        "colon soup": ": : :\n",
        "a list at the root": "- 1\n- 2\n",
        "a number at the root": "3\n",
        "a string at the root": "hello\n",
        "flat name (kappa_mu)": "kappa_mu: 10\n",
        "flat name (plant)": "plant: msd\n",
        "flat name (fault_window)": "fault_window: 0.1\n",
        "unknown root key": "aics: {kappa_mu: 1}\n",
        "unknown key in a group": "aic: {kapa_mu: 1}\n",
        "unknown key in robot.msd": "robot: {msd: {weight: 1}}\n",
        "a group given a number": "aic: 3\n",
        "a group given a list": "run: [1, 2]\n",
        "robot.msd given a number": "robot: {msd: 3}\n",
        "recursive alias": "aic: &a {kappa_mu: *a}\n",
        "undefined alias": "aic: {kappa_mu: *nope}\n",
        "merge key of a scalar": "aic: {<<: 3}\n",
        "a NUL character": "aic: {kappa_mu: 1}\x00\n",
        "a document separator and a second document": "aic: {kappa_mu: 1}\n---\naic: {kappa_mu: 2}\n",
        "a very long number": "aic: {kappa_mu: " + "9" * 5000 + "}\n",
        "a huge exponent": "aic: {kappa_mu: 1e999999}\n",
        "faults.injected as a mapping": "faults: {injected: {kind: bias}}\n",
        "a fault with an unknown field": "faults: {injected: [{kind: bias, size: 1}]}\n",
    }
    for name, text in texts.items():
        cases.append(_config(name, text))
    valid = {
        "an empty file": "",
        "comments only": "# nothing here\n",
        "an anchor used twice": "aic: {kappa_mu: &k 10.0, kappa_a: 500.0}\nlearning: {precision_max: *k}\n",
        "a merge key": "aic: &base {kappa_mu: 10.0}\n",
        "a per-joint list": "aic: {kappa_mu: [10.0]}\n",
        "inf as .inf": "aic: {tau_inv: .inf}\n",
        "a BOM and nothing else": "\ufeff",
        "a key in two groups": "aic: {tau_inv: 2}\nlearning: {tau_inv_min: 0.5}\n",
    }
    for name, text in valid.items():
        cases.append(_config(name, text, expect="ok"))
    return cases


# ----------------------------------------------------------------------------- --set
NUMBER_FIELDS = {  # dotted field → values that are out of range or of the wrong type for the msd
    "aic.kappa_mu": ["-1", ".nan", "abc", "[1, 2, 3]", "{a: 1}", ".inf", "true"],
    "aic.kappa_a": ["-1", ".nan", "[]", ".inf"],
    "aic.sigma_mu_inv": ["0", "-1", ".nan", ".inf"],
    "aic.sigma_o_inv": ["0", "-0.5", ".inf"],
    "aic.sigma_o_prime_inv": ["0", "1e400"],
    "aic.tau_inv": ["-1", ".nan", "-.inf"],
    "aic.action_limit": ["0", "-1", ".nan"],
    "aic.initial_mu": [".nan", ".inf", "[1, 2]"],
    "aic.initial_action": [".inf", "abc"],
    "learning.kappa_sigma": ["-1", ".inf"],
    "learning.tau_inv_min": ["0", "-1"],
    "learning.precision_min": ["0", "-1", ".inf"],
    "learning.precision_max": ["0.001"],
    "sensor.noise_std": ["-1", ".nan", ".inf"],
    "task.target": [".nan", ".inf", "[1, 2]", "abc"],
    "robot.initial_position": [".nan", "[0, 0]"],
    "robot.initial_velocity": [".inf"],
    "robot.msd.mass": ["0", "-1", ".nan", "abc", ".inf"],
    "robot.msd.stiffness": ["-1", ".nan"],
    "robot.msd.damping": ["-1", ".inf"],
    "robot.payload_mass": ["1", "-1"],
    "run.time_step": ["0", "-1", "0.2", ".nan", "abc", "[0.001]"],
    "run.duration": ["0", "-1", ".inf", ".nan", "0.0105"],
    "run.log_period": ["0.0015", "-1", "100", ".nan"],
    "run.seed": ["1.5", "abc", "1e30", "[1]"],
    "run.max_log_gib": ["0", "-1", ".nan"],
    "run.close_loop": ["maybe", "2"],
    "faults.window": ["0", "-1", ".inf"],
    "faults.threshold": ["[1]", "[1, 2, 3]", "[-1, 1]", "[.nan, 1]"],
    "faults.arm_time": ["-1", ".nan"],
    "faults.safe_stop_damping": ["-1"],
    "controller": ["xyz", "3", "[aic]", "AIC"],
    "task.kind": ["pick_and_place", "walk"],
    "aic.blocks": ["slow"],
    "aic.action_belief": ["later"],
    "learning.learn": ["[xyz]", "[tau]", "[sensory_precision]", "3"],
    "faults.response": ["xyz", "exclude --set controller=pid"],
    "robot.effects": ["franka_like", "real"],
    "robot.friction": ["identified"],
}


def set_cases():
    cases = []
    for field_name, values in NUMBER_FIELDS.items():
        for value in values:
            if " --set " in value:
                first, _, second = value.partition(" --set ")
                argv = _simulate(f"{field_name}={first}", second)
            else:
                argv = _simulate(f"{field_name}={value}")
            cases.append(Case(f"{field_name}={value}", "--set", argv=argv))
    syntax = {
        "no =": "aic.kappa_mu",
        "empty key": "=3",
        "empty part": "aic..kappa_mu=1",
        "trailing dot": "aic.=1",
        "unbalanced": "aic.kappa_mu=[1, 2",
        "two lines": "aic.kappa_mu=1\n2",
        "carriage return": "aic.kappa_mu=1\r2",
        "a 20,000-character value": "aic.kappa_mu=" + "1" * 20_000,
        "a group given a number": "aic=3",
        "a leaf given sub-fields": "aic.kappa_mu.x=1",
        "flat name kappa_mu": "kappa_mu=10",
        "flat name plant": "plant=panda",
        "flat name fault_response": "fault_response=exclude",
        "a change of plant": "robot.plant=panda",
        "an unknown plant": "robot.plant=ur5",
        "a python tag": "controller=!!python/object/apply:os.system ['true']",
        "duplicate keys in a value": "robot.msd={mass: 1, mass: 2}",
        "a recursive alias": "aic.kappa_mu=&a [*a]",
        "an alias bomb in a value": "aic.kappa_mu=[" + ",".join(["&a [1,1,1,1,1,1,1,1,1]"] + ["*a"] * 5) + "]",
        "a deep value": "aic.kappa_mu=" + "[" * 50 + "1" + "]" * 50,
        "an unknown group": "arm.kappa_mu=1",
        "an unknown leaf": "aic.kappa=1",
        "a _ key": "_x=1",
        "faults.injected not a list": "faults.injected=3",
        "a fault on joint 5 of the msd": "faults.injected=[{kind: bias, joints: [5], magnitude: 0.1}]",
        "a fault starting after the run": "faults.injected=[{kind: bias, start: 1.0, magnitude: 0.1}]",
        "a fault off the step grid": "faults.injected=[{kind: bias, start: 0.0005, magnitude: 0.1}]",
        "a fault of an unknown kind": "faults.injected=[{kind: melt}]",
        "a bias of size 0": "faults.injected=[{kind: bias, magnitude: 0}]",
        "a dropout probability of 2": "faults.injected=[{kind: dropout, magnitude: 2}]",
        "a stuck with a magnitude": "faults.injected=[{kind: stuck, magnitude: 1}]",
        "overlapping faults on one channel": "faults.injected=[{kind: nan, start: 0.002, duration: 0.005}, "
        "{kind: stuck, start: 0.004, duration: 0.005}]",
        "a fault on joint 0": "faults.injected=[{kind: bias, joints: [0], magnitude: 0.1}]",
        "a fault on a joint twice": "faults.injected=[{kind: bias, joints: [1, 1], magnitude: 0.1}]",
        "a fault with an inf magnitude": "faults.injected=[{kind: bias, magnitude: .inf}]",
    }
    for name, item in syntax.items():
        cases.append(Case(name, "--set", argv=_simulate(item)))
    contradictions = {
        "close_loop false with pid": ["controller=pid", "run.close_loop=false"],
        "close_loop false with safe_stop": ["faults.response=safe_stop", "run.close_loop=false"],
        "a log_period that would be rounded": ["run.log_period=0.0015"],
        "gains with controller: aic": ["gains.kp=1"],
        "ki with controller: pd": ["controller=pd", "gains.ki=1"],
        "inverse_dynamics without gains": ["controller=inverse_dynamics"],
        "learning with kappa 0": ["learning.learn=[tau]"],
        "tau_inv below tau_inv_min while learning": ["learning.learn=[tau]", "learning.kappa_tau=1", "aic.tau_inv=0.1"],
        "exclude with controller: pd": ["controller=pd", "faults.response=exclude"],
        "linear blocks while learning": ["aic.blocks=linear", "learning.learn=[tau]", "learning.kappa_tau=1"],
        "belief_limit_stop on the msd": ["faults.belief_limit_stop=true"],
        "belief_limit_stop with controller: pid": ["controller=pid", "faults.belief_limit_stop=true"],
        "after_update with controller: pid": ["controller=pid", "aic.action_belief=after_update"],
        "a payload on the msd": ["robot.payload_mass=1"],
    }
    for name, items in contradictions.items():
        cases.append(Case(name, "contradiction", argv=_simulate(*items)))
    no_effect = {  # accepted with a one-line warning (docs/reference.md, Contradictions)
        "action_limit with controller: pid": ["controller=pid", "aic.action_limit=50"],
        "a fault threshold without a fault layer": ["faults.threshold=[0.1, 0.1]"],
        "a fault window without a fault layer": ["faults.window=0.2"],
        "safe_stop_damping without safe_stop": ["faults.safe_stop_damping=3"],
        "safe_stop_damping with response none": ["faults.monitor=true", "faults.safe_stop_damping=3"],
        "kappa_tau without learning tau": ["learning.kappa_tau=1"],
        "fault arm_time beyond the run": ["faults.monitor=true", "faults.arm_time=5"],
        "learning with controller: pid": ["controller=pid", "learning.learn=[tau]", "learning.kappa_tau=1"],
    }
    for name, items in no_effect.items():
        cases.append(Case(name, "no effect", "warn", argv=_simulate(*items)))
    valid = {
        "run.time_step=0.1 (the fault window unused)": ["run.time_step=0.1", "run.duration=0.2"],
        "a scalar for a per-joint field": ["aic.kappa_mu=10"],
        "tau_inv .inf (the PID limit)": ["aic.tau_inv=.inf"],
        "tau_inv 0 (the filter limit)": ["aic.tau_inv=0", "learning.tau_inv_min=0.001"],
        "controller: none": ["controller=none"],
        "controller: pid with gains": ["controller=pid", "gains.kp=10", "gains.ki=1", "gains.kd=1"],
        "a bias fault": ["faults.injected=[{kind: bias, start: 0.002, duration: 0.005, magnitude: 0.1}]"],
        "two faults on two channels at once": ["faults.injected=[{kind: nan, start: 0.002, duration: 0.005}, "
                                               "{kind: stuck, channel: velocity, start: 0.002, duration: 0.005}]"],
        "two faults on one channel one after the other": ["faults.injected=[{kind: nan, start: 0.002, duration: 0.002}, "
                                                           "{kind: bias, start: 0.004, duration: 0.002, magnitude: 0.1}]"],
        "a log period of 2 steps": ["run.log_period=0.002"],
        "learning with a rate": ["learning.learn=[sensory_precision]", "learning.kappa_sigma=1"],
        "a seed": ["run.seed=7"],
    }
    for name, items in valid.items():
        cases.append(Case(name, "--set", "ok", argv=_simulate(*items)))
    return cases


# ----------------------------------------------------------------------------- grids and plans
def grid_cases():
    sweep = ["sweep", "msd", "--set", "run.duration=0.01", "--workers", "1"]
    stability = ["stability", "msd"]
    cases = []
    bad = {
        "an unbalanced grid": ["--grid", "aic.tau_inv=[1,2"],
        "an empty grid": ["--grid", "aic.tau_inv="],
        "a grid without =": ["--grid", "aic.tau_inv"],
        "a grid of a group": ["--grid", "aic=1,2"],
        "duplicate grid values": ["--grid", "aic.tau_inv=1,1"],
        "1 and 1.0": ["--grid", "aic.tau_inv=1,1.0"],
        "a plant axis": ["--grid", "robot.plant=panda"],
        "an unknown field": ["--grid", "x=1,2"],
        "a flat field name": ["--grid", "tau_inv=1,2"],
        "a bad value": ["--grid", "aic.kappa_mu=abc"],
        "an out-of-range value": ["--grid", "aic.kappa_mu=-1,1"],
        "the same key twice": ["--grid", "aic.tau_inv=1", "--grid", "aic.tau_inv=2"],
        "zip of unequal axes": ["--zip", "--grid", "aic.tau_inv=1,2", "--grid", "aic.kappa_mu=1,2,3"],
        "2,000 × 1,000 points": ["--grid", "aic.tau_inv=[" + ",".join(str(i) for i in range(1, 2001)).replace("[", "") + "]",
                                 "--grid", "aic.kappa_mu=" + ",".join(str(i) for i in range(1, 1001))],
        "--seeds 100000000": ["--grid", "aic.tau_inv=1", "--seeds", "100000000"],
        "--seeds 0": ["--grid", "aic.tau_inv=1", "--seeds", "0"],
        "--seeds -1": ["--grid", "aic.tau_inv=1", "--seeds", "-1"],
        "--seeds abc": ["--grid", "aic.tau_inv=1", "--seeds", "abc"],
        "a seed axis and --seeds": ["--grid", "run.seed=1,2", "--seeds", "2"],
        "--max-runs 0": ["--grid", "aic.tau_inv=1", "--max-runs", "0"],
        "more runs than --max-runs": ["--grid", "aic.tau_inv=1,2,3", "--max-runs", "2"],
        "a grid value on two lines": ["--grid", "aic.tau_inv=1,\n2"],
        "a grid with a python tag": ["--grid", "aic.tau_inv=!!python/object/apply:os.system ['true']"],
        "an alias bomb in a grid": ["--grid", "aic.tau_inv=&a [1,1,1,1,1,1,1,1,1]," + ",".join(["*a"] * 9)],
    }
    for name, extra in bad.items():
        cases.append(Case(f"sweep: {name}", "grid", argv=sweep + extra + ["--out", "out"]))
    stability_bad = {
        "a 300 × 300 grid": ["--grid", "aic.tau_inv=" + ",".join(f"{0.01 * i:.2f}" for i in range(1, 301)),
                             "--grid", "aic.kappa_mu=" + ",".join(str(i) for i in range(1, 301))],
        "a grid of faults": ["--grid", "faults=1"],
        "a grid of robot.msd": ["--grid", "robot.msd=1"],
        "an unbalanced grid": ["--grid", "aic.tau_inv=[1,2"],
        "a safe_stop scenario": ["--set", "faults.response=safe_stop"],
        "an injected fault": ["--set", "faults.injected=[{kind: bias, start: 1, duration: 1, magnitude: 0.1}]"],
        "duplicate values": ["--grid", "aic.tau_inv=1,1"],
        "a plant axis": ["--grid", "robot.plant=panda"],
        "--workers 0": ["--grid", "aic.tau_inv=1", "--workers", "0"],
    }
    for name, extra in stability_bad.items():
        cases.append(Case(f"stability: {name}", "grid", argv=stability + extra + ["--out", "out"]))
    ok = {
        "sweep: two values": (sweep + ["--grid", "aic.tau_inv=1,2", "--out", "out"]),
        "sweep: an integer axis stays an integer": (sweep + ["--grid", "run.seed=1,2", "--out", "out"]),
        "stability: --grid run.seed=1,2": (stability + ["--grid", "run.seed=1,2", "--out", "out"]),
        "stability: --grid robot.command_delay_steps=0,1 (panda)": (
            ["stability", "panda", "--set", "robot.effects=ideal", "--grid", "robot.command_delay_steps=0,1", "--out", "out"]),
        "stability: one point": (stability + ["--out", "out"]),
    }
    for name, argv in ok.items():
        cases.append(Case(name, "grid", "ok", argv=argv, timeout=180))
    return cases


# ----------------------------------------------------------------------------- options
def option_cases():
    cases = []
    for command in (["sweep", "msd", "--grid", "aic.tau_inv=1"], ["stability", "msd"], ["reproduce", "faults"],
                    ["reproduce", "msd"]):
        for value in ("0", "-1", "-2", "abc", "1.5"):
            cases.append(Case(f"{command[0]} {command[1]} --workers {value}", "options",
                              argv=command + ["--workers", value, "--out", "out"]))
    for address in ("not-an-address", "tcp://127.0.0.1", "tcp://127.0.0.1:99999", "http://127.0.0.1:1", "tcp://:1",
                    "tcp://127.0.0.1:1"):
        cases.append(Case(f"sweep --scheduler {address}", "options", timeout=90,
                          argv=["sweep", "msd", "--grid", "aic.tau_inv=1", "--scheduler", address, "--out", "out"]))
    cases.append(Case("reproduce stability --scheduler", "options",
                      argv=["reproduce", "stability", "--scheduler", "tcp://127.0.0.1:1", "--out", "out"]))
    cases.append(Case("reproduce stability --quick", "options", argv=["reproduce", "stability", "--quick", "--out", "out"]))
    cases.append(Case("reproduce faults --quick", "options", argv=["reproduce", "faults", "--quick", "--out", "out"]))

    def file_out(command):
        def setup(scratch):
            path = os.path.join(scratch, "taken")
            with open(path, "w") as f:
                f.write("a file")
            return {"argv": command + ["--out", path]}
        return setup

    for command in (["simulate", "msd", *SHORT], ["sweep", "msd", "--grid", "aic.tau_inv=1"], ["stability", "msd"],
                    ["reproduce", "msd"], ["demo", "--quick"]):
        cases.append(Case(f"{command[0]} --out is a file", "options", setup=file_out(command)))

    def summary_folder(scratch):
        os.makedirs(os.path.join(scratch, "out", "summary.json"))
        return {"argv": ["simulate", "msd", *SHORT, "--out", os.path.join(scratch, "out")]}

    cases.append(Case("simulate --out whose summary.json is a folder", "options", setup=summary_folder))

    def results_folder(scratch):
        os.makedirs(os.path.join(scratch, "out", "results.csv"))
        return {"argv": ["sweep", "msd", "--grid", "aic.tau_inv=1", "--out", os.path.join(scratch, "out")]}

    cases.append(Case("sweep --out whose results.csv is a folder", "options", setup=results_folder))
    cases.append(Case("simulate --out under /proc", "options", argv=["simulate", "msd", *SHORT, "--out", "/proc/drake-aic"]))
    cases.append(Case("simulate --screenshot x.txt", "options", argv=["simulate", "msd", *SHORT, "--out", "out",
                                                                        "--screenshot", "x.txt"]))
    cases.append(Case("simulate --html x.png", "options", argv=["simulate", "msd", *SHORT, "--out", "out", "--html", "x.png"]))
    cases.append(Case("simulate --fast without --meshcat", "options", argv=["simulate", "msd", *SHORT, "--out", "out", "--fast"]))
    cases.append(Case("diagram --out without an extension", "options", argv=["diagram", "msd", "--out", "name"]))
    cases.append(Case("diagram --out x.pdf", "options", argv=["diagram", "msd", "--out", "x.pdf"]))
    cases.append(Case("diagram --max-depth -1", "options", argv=["diagram", "msd", "--out", "x.dot", "--max-depth", "-1"]))
    cases.append(Case("diagram --out a folder", "options", argv=["diagram", "msd", "--out", "/tmp"]))
    cases.append(Case("bench --render a missing file", "options", argv=["bench", "--render", "missing.json"]))
    cases.append(Case("bench --render a binary file", "options", setup=_with_file(
        "bench.json", bytes(range(256)), lambda p: ["bench", "--render", p, "--report", "r.md"])))
    cases.append(Case("bench --render JSON that is not a bench", "options", setup=_with_file(
        "bench.json", '{"a": 1}', lambda p: ["bench", "--render", p, "--report", "r.md"])))
    cases.append(Case("bench --render a folder", "options", argv=["bench", "--render", "/tmp"]))
    cases.append(Case("bench --render with --quick", "options", argv=["bench", "--render", "x.json", "--quick"]))
    cases.append(Case("an unknown command", "options", argv=["fly"]))
    cases.append(Case("an unknown option", "options", argv=["simulate", "msd", "--out", "out", "--speed", "2"]))
    cases.append(Case("an unknown shipped scenario", "options", argv=["simulate", "ur5", "--out", "out"]))
    cases.append(Case("simulate without --out (the default out/msd)", "options", "ok",
                      argv=["simulate", "msd", "--set", "run.duration=0.01", "--quiet"]))
    cases.append(Case("a run too large", "options", argv=["simulate", "msd", "--set", "run.duration=1e6", "--out", "out"]))
    cases.append(Case("sweep of a missing YAML file", "options", argv=["sweep", "missing.yaml", "--grid", "aic.tau_inv=1",
                                                                       "--out", "out"]))
    cases.append(Case("diagram msd --out x.dot", "options", "ok", argv=["diagram", "msd", "--out", "x.dot"]))
    cases.append(Case("simulate msd (short)", "options", "ok", argv=["simulate", "msd", *SHORT, "--out", "out"]))
    return cases


# ----------------------------------------------------------------------------- the API
def api_cases():
    from drake_aic.config import RobotConfig, RunConfig, Scenario, load_scenario
    from drake_aic.runs.diagram import build_diagram
    from drake_aic.runs.sweep import Runner, grid, run_sweep

    def msd():
        return load_scenario("msd", changes={"run.duration": 0.01})

    calls = {
        "load_scenario(None)": lambda: load_scenario(None),
        "load_scenario(0)": lambda: load_scenario(0),
        "load_scenario(['msd'])": lambda: load_scenario(["msd"]),
        "load_scenario('msd', config_file=0)": lambda: load_scenario("msd", config_file=0),
        "load_scenario('msd', config_file=b'x')": lambda: load_scenario("msd", config_file=b"x"),
        "load_scenario('msd', 'aic.kappa_mu=1') (a string, not a list)": lambda: load_scenario("msd", "aic.kappa_mu=1"),
        "load_scenario('msd', [3])": lambda: load_scenario("msd", [3]),
        "load_scenario('msd', changes={'aic.kappa_mu': -1})": lambda: load_scenario("msd", changes={"aic.kappa_mu": -1}),
        "load_scenario('msd', changes={'nope': 1})": lambda: load_scenario("msd", changes={"nope": 1}),
        "load_scenario('msd', changes=3)": lambda: load_scenario("msd", changes=3),
        "build_diagram(None)": lambda: build_diagram(None),
        "build_diagram(Scenario(run=RunConfig(time_step=-1)))": lambda: build_diagram(Scenario(run=RunConfig(time_step=-1))),
        "build_diagram(Scenario(robot=RobotConfig(plant='ur5')))": lambda: build_diagram(Scenario(robot=RobotConfig(plant="ur5"))),
        "build_diagram with a fault on joint 5": lambda: build_diagram(_unvalidated_fault()),
        "build_diagram(Scenario(controller='xyz'))": lambda: build_diagram(Scenario(controller="xyz")),
        "Scenario.replace({'aic.kappa_mu': -1})": lambda: msd().replace({"aic.kappa_mu": -1}),
        "Scenario.replace({'robot.plant': 'panda'})": lambda: msd().replace({"robot.plant": "panda"}),
        "Scenario.replace({'aic.kappa_mu': np.array([[1.0]])})": lambda: msd().replace({"aic.kappa_mu": np.array([[1.0]])}),
        "Scenario.replace({'aic.kappa_mu': np.nan})": lambda: msd().replace({"aic.kappa_mu": np.nan}),
        "Scenario.replace({'aic.kappa_mu': 'abc'})": lambda: msd().replace({"aic.kappa_mu": "abc"}),
        "Scenario.replace({'run.seed': 1.5})": lambda: msd().replace({"run.seed": 1.5}),
        "Scenario.replace({'run.seed': np.float64(2.5)})": lambda: msd().replace({"run.seed": np.float64(2.5)}),
        "simulate(None)": lambda: _simulate_api(None),
        "grid(base, {'aic.tau_inv': 1}) (not a list)": lambda: grid(msd(), {"aic.tau_inv": 1}),
        "grid(base, {'robot.plant': ['panda']})": lambda: grid(msd(), {"robot.plant": ["panda"]}),
        "grid(base, {'aic.tau_inv': [1, 1]})": lambda: grid(msd(), {"aic.tau_inv": [1, 1]}),
        "grid(base, 2,000 × 1,000)": lambda: grid(msd(), {"aic.tau_inv": list(range(1, 2001)), "aic.kappa_mu": list(range(1, 1001))}),
        "grid(base, seeds=10**8)": lambda: grid(msd(), {"aic.tau_inv": [1.0]}, seeds=10**8),
        "grid(base, seeds=0)": lambda: grid(msd(), {"aic.tau_inv": [1.0]}, seeds=0),
        "grid(base, seeds=1.5)": lambda: grid(msd(), {"aic.tau_inv": [1.0]}, seeds=1.5),
        "Runner(workers=0)": lambda: Runner(workers=0),
        "Runner(workers=-1)": lambda: Runner(workers=-1),
        "Runner('not-an-address')": lambda: Runner("not-an-address"),
        "run_sweep(points, out, workers=-2)": lambda: run_sweep(grid(msd(), {"aic.tau_inv": [1.0]}), "out", workers=-2,
                                                                progress=False),
    }
    cases = [Case(name, "API", call=call, shown=name) for name, call in calls.items()]
    ok = {
        "replace with numpy scalars": lambda: _ok(msd().replace({"aic.kappa_mu": np.float64(10.0), "run.seed": np.int64(3)})),
        "replace with a numpy array": lambda: _ok(msd().replace({"aic.kappa_mu": np.array([10.0])})),
        "load_scenario with numpy changes": lambda: _ok(load_scenario("msd", changes={"aic.tau_inv": np.float32(2.0)})),
        "grid keeps integers": lambda: _check_int_grid(msd()),
        "grid with numpy values": lambda: _ok(grid(msd(), {"aic.tau_inv": np.array([1.0, 2.0])})),
        "load_scenario(pathlib.Path)": lambda: _ok(_load_path()),
        "build_diagram of a valid scenario": lambda: _ok(build_diagram(msd())),
        "build_diagram('msd') (a shipped name)": lambda: _ok(build_diagram("msd", loggers=False)),
        "simulate of a shipped name": lambda: _ok(_simulate_api(_short_msd_file())),
    }
    cases += [Case(name, "API", "ok", call=call, shown=name) for name, call in ok.items()]
    return cases


def _ok(value):
    return value


def _simulate_api(value):
    from drake_aic.runs.simulate import simulate

    return simulate(value)


def _short_msd_file():
    """A YAML file of a 0.01 s msd run (simulate takes a name or a path as load_scenario does)."""
    with open("short.yaml", "w") as f:
        f.write("robot: {plant: msd}\nrun: {duration: 0.01}\n")
    return "short.yaml"


def _unvalidated_fault():
    from drake_aic.config import FaultsConfig, Scenario, SensorFault

    return Scenario(faults=FaultsConfig(injected=[SensorFault(kind="bias", joints=[5], magnitude=0.1)]))


def _check_int_grid(base):
    from drake_aic.runs.sweep import grid

    points = grid(base, {"run.seed": [1, 2]})
    if not all(isinstance(p.scenario.run.seed, int) and isinstance(p.varied["run.seed"], int) for p in points):
        raise AssertionError("a grid of integers gave non-integers")


def _load_path():
    import pathlib

    from drake_aic.config import load_scenario, scenario_path

    return load_scenario(str(pathlib.Path(scenario_path("msd"))))


def all_cases():
    return config_cases() + set_cases() + grid_cases() + option_cases() + api_cases()


# ----------------------------------------------------------------------------- the report
def write_report(results, path: str, wall: float) -> None:
    counts = {outcome: sum(r.outcome == outcome for r in results) for outcome in OUTCOMES}
    bad = len([r for r in results if r.case.expect == "error"])
    lines = [
        "# The adversarial corpus",
        "",
        "Made by `python -m tests.adversarial.corpus --out docs/adversarial.md` (`tests/adversarial/`): "
        f"{len(results)} inputs ({bad} bad, {len(results) - bad} valid) through the command line and the API, each in a "
        "forked child with a time limit (60 s, longer for the few valid runs) and a 4 GiB address-space limit; "
        f"{wall:.0f} s of wall time on a shared 2-core machine (after one warm-up run that compiles numba's kernels before the forks). `tests/test_adversarial.py` runs a representative "
        "part of it in the test suite.",
        "",
        "A bad input must be refused in one line (exit code 2 from the command line, a `ValueError` with a one-line "
        "message from the API); a valid input must be accepted.",
        "",
        "| outcome | count |",
        "|---|---|",
    ]
    lines += [f"| {outcome} | {counts[outcome]} |" for outcome in OUTCOMES]
    lines += ["", "## Every case", "", "| group | case | expected | outcome | message (first line) |", "|---|---|---|---|---|"]
    for r in results:
        mark = "" if r.outcome in GOOD else "**"
        lines.append(f"| {r.case.group} | {r.case.name.replace('|', '/')} | {r.case.expect} | {mark}{r.outcome}{mark} | "
                     f"{first_line(r.message)} |")
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/adversarial.md")
    parser.add_argument("--only", default=None, help="run the cases whose name contains this")
    args = parser.parse_args(argv)
    os.environ.setdefault("DRAKE_ALLOW_NETWORK", "none")
    import importlib

    for module in ("drake_aic.cli", "drake_aic.runs.sweep", "drake_aic.runs.simulate"):  # once, before the forks
        importlib.import_module(module)
    # Not a case: one short run before the forks, so numba's kernels are compiled (or loaded
    # from its cache) once and every child inherits them; a cold cache would otherwise make
    # the first valid run in a child take minutes on a loaded machine and count as a hang.
    from drake_aic.config import load_scenario
    from drake_aic.runs.simulate import simulate

    simulate(load_scenario("msd", changes={"run.duration": 0.01}))

    cases = [c for c in all_cases() if args.only is None or args.only in c.name]
    start = time.monotonic()
    results = []
    for i, case in enumerate(cases):
        result = run_case(case)
        results.append(result)
        print(f"[{i + 1}/{len(cases)}] {result.outcome:18s} {result.seconds:6.1f} s  {case.group}: {case.name[:70]}",
              file=sys.stderr, flush=True)
    write_report(results, args.out, time.monotonic() - start)
    bad = [r for r in results if r.outcome not in GOOD]
    print(f"{len(results)} cases, {len(bad)} not as they should be; wrote {args.out}", file=sys.stderr)
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
