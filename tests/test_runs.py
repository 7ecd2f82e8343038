"""Runs end in a known state: complete, diverged, interrupted or fault_stopped, logs kept.

Non-finite observations are injected by wrapping the sensor (there is no fault layer
here); every run is short (≤ 1 s simulated).
"""

import json
import os
import signal

import numpy as np
import pytest
from pydrake.systems.framework import LeafSystem

from drake_aic.runs import diagram as diagram_module
from drake_aic.runs import simulate as simulate_module
from drake_aic.config import load_scenario
from drake_aic.runs.simulate import StopRequest, collect, simulate


class _NanAfter(LeafSystem):
    """y = u, except entry ``index`` is ``value`` from ``start`` on."""

    def __init__(self, size, start, index, value):
        super().__init__()
        self._start, self._index, self._value = start, index, value
        self._u = self.DeclareVectorInputPort("u", size)
        self.DeclareVectorOutputPort("y", size, self._calc)

    def _calc(self, context, output):
        y = self._u.Eval(context).copy()
        if context.get_time() >= self._start - 1e-12:
            y[self._index] = self._value
        output.SetFromVector(y)


@pytest.fixture
def bad_sensor(monkeypatch):
    """Makes the sensor emit ``value`` on entry ``index`` from ``start`` s on."""

    def install(start=0.25, index=0, value=np.nan):
        real = diagram_module.add_sensor

        def add_sensor(builder, state_port, scenario):
            port = real(builder, state_port, scenario)
            bad = builder.AddSystem(_NanAfter(2 * scenario.num_joints, start, index, value))
            builder.Connect(port, bad.get_input_port())
            return bad.get_output_port()

        monkeypatch.setattr(diagram_module, "add_sensor", add_sensor)

    return install


def _same_length(data):
    lengths = {name: np.atleast_2d(values).shape[-1] for name, values in data.items()}
    assert len(set(lengths.values())) == 1, lengths
    return lengths["t"]


def test_complete_run_says_so():
    run = simulate(load_scenario("msd", ["run.duration=0.2"]))
    assert run.status == "complete" and run.summary["simulated_time"] == pytest.approx(0.2)
    assert _same_length(run.data) == 201


def test_infinite_tau_inverse_is_a_mode_not_a_divergence():
    """τ⁻¹ = ∞ (the PID limit) is state and log that start infinite; the run is complete."""
    run = simulate(load_scenario("msd", ["run.duration=0.2", "aic.tau_inv=.inf"]))
    assert run.status == "complete" and np.isinf(run.data["tau_inverse"]).all()


@pytest.mark.parametrize("controller", ["aic", "pid"])
@pytest.mark.parametrize("value, entry, label", [(np.nan, 0, "joint 1 position (o)"), (np.inf, 1, "joint 1 velocity (o')")])
def test_non_finite_observation_stops_the_run_naming_port_joint_and_time(bad_sensor, controller, value, entry, label):
    """No fault layer: the observation guard stops the run before any controller (Drake's
    PID, whose continuous integral used to hang on a NaN, included) computes from it."""
    bad_sensor(start=0.25, index=entry, value=value)
    run = simulate(load_scenario("msd", ["run.duration=1", f"controller={controller}"]))
    assert run.status == "diverged"
    message = run.summary["message"]
    assert "observation" in message and label in message and "t = 0.25 s" in message, message
    n = _same_length(run.data)
    assert run.data["t"][-1] < 0.25 and n == 250  # the samples before the bad one, all of them
    assert np.isfinite(run.data["actuation"]).all() and run.summary["torque_finite"]


def test_non_finite_observation_on_the_panda(bad_sensor):
    bad_sensor(start=0.05, index=7 + 3, value=np.nan)  # joint 4 velocity
    run = simulate(load_scenario("panda", ["task.kind=step", "run.duration=0.2"]))
    assert run.status == "diverged" and "joint 4 velocity (o')" in run.summary["message"]
    assert np.isfinite(run.data["actuation"]).all() and run.summary["torque_finite"]


def test_unread_non_finite_observation_still_marks_the_run(bad_sensor):
    """controller: none reads no observation; a NaN in the logs still makes the run diverged."""
    bad_sensor(start=0.1)
    run = simulate(load_scenario("msd", ["run.duration=0.3", "controller=none"]))
    assert run.status == "diverged" and "observation (joint 1 o)" in run.summary["message"]


def test_divergent_gains_keep_the_logs():
    run = simulate(load_scenario("msd", ["run.duration=1", "aic.kappa_mu=1e6"]))
    assert run.status == "diverged"
    assert "non-finite" in run.summary["message"] and "free_energy" in run.summary["message"]
    n = _same_length(run.data)
    assert 10 < n < 1001 and run.summary["simulated_time"] == pytest.approx(run.data["t"][-1])
    assert np.isfinite(run.data["actuation"]).all()


def test_saved_run_is_strict_json_with_its_status(tmp_path):
    run = simulate(load_scenario("msd", ["run.duration=0.3", "task.target=0"]))  # never moves: settling_time is 0
    run.summary["settling_time"] = float("inf")  # as for a run that never settles
    run.save(str(tmp_path))
    text = (tmp_path / "summary.json").read_text()
    summary = json.loads(text, parse_constant=lambda name: pytest.fail(f"non-strict JSON constant {name}"))
    assert summary["status"] == "complete" and summary["settling_time"] == "inf"
    assert sorted(os.listdir(tmp_path)) == ["scenario.yaml", "summary.json", "trajectory.npz"]  # no temporary file left


def _with_stop_check(monkeypatch, check):
    real = simulate_module.build_diagram

    def build(scenario, **kwargs):
        aic = real(scenario, **kwargs)
        aic.stop_checks.append(lambda context: check(aic, context))
        return aic

    monkeypatch.setattr(simulate_module, "build_diagram", build)


def test_stop_check_ends_the_run_with_its_status(monkeypatch):
    """The hook for the fault layer: a stop check returning a StopRequest."""

    def check(aic, context):
        return StopRequest("fault_stopped", "safe stop: test") if context.get_time() >= 0.1 else None

    _with_stop_check(monkeypatch, check)
    run = simulate(load_scenario("msd", ["run.duration=1"]))
    assert run.status == "fault_stopped" and run.summary["message"] == "safe stop: test"
    assert run.data["t"][-1] == pytest.approx(0.1) and _same_length(run.data) == 101


@pytest.mark.parametrize("signum, name", [(signal.SIGINT, "SIGINT"), (signal.SIGTERM, "SIGTERM")])
def test_signal_interrupts_after_the_current_step(monkeypatch, signum, name):
    sent = []

    def check(aic, context):
        if context.get_time() >= 0.1 and not sent:
            sent.append(True)
            os.kill(os.getpid(), signum)
        return None

    _with_stop_check(monkeypatch, check)
    before = signal.getsignal(signum)
    run = simulate(load_scenario("msd", ["run.duration=1"]))
    assert run.status == "interrupted" and name in run.summary["message"]
    assert 0.1 <= run.data["t"][-1] < 0.2 and _same_length(run.data) > 100
    assert signal.getsignal(signum) is before  # handlers restored


def test_non_finite_plant_state_is_caught_by_the_monitor(monkeypatch):
    """controller: none: nothing refuses the value, the monitor's state check does."""

    def check(aic, context):
        if context.get_time() >= 0.1:
            plant_context = aic.plant_ports.plant.GetMyMutableContextFromRoot(context)
            plant_context.get_mutable_discrete_state(0).SetFromVector([0.0, np.inf])  # [q; v]
        return None

    _with_stop_check(monkeypatch, check)
    run = simulate(load_scenario("msd", ["run.duration=1", "controller=none"]))
    assert run.status == "diverged" and "plant" in run.summary["message"]
    assert run.data["t"][-1] < 0.15


def test_internal_error_is_raised_not_classified(monkeypatch):
    def check(aic, context):
        if context.get_time() >= 0.05:
            raise RuntimeError("an internal error")
        return None

    _with_stop_check(monkeypatch, check)
    with pytest.raises(RuntimeError, match="an internal error"):
        simulate(load_scenario("msd", ["run.duration=1"]))


@pytest.mark.parametrize("controller", ["aic", "pid"])
def test_observation_guard_changes_no_number(monkeypatch, controller):
    """The guard is a pure pass-through: the same run without it gives bit-identical logs."""
    scenario = load_scenario("msd", ["run.duration=0.5", f"controller={controller}"])
    guarded = simulate(scenario).data
    monkeypatch.setattr(diagram_module, "add_finite_guard", lambda builder, name, port, *args: port)
    plain = simulate(scenario).data
    assert set(guarded) == set(plain)
    for name in plain:
        np.testing.assert_array_equal(guarded[name], plain[name], err_msg=name)


def test_run_size_is_refused_before_allocating():
    scenario = load_scenario("msd", ["run.duration=1e5"])
    with pytest.raises(simulate_module.RunTooLarge) as info:
        simulate(scenario)
    message = str(info.value)
    assert "GiB" in message and "max_log_gib = 2" in message and "--set run.log_period=" in message
    # The suggested log period fits.
    period = float(message.split("--set run.log_period=")[1].split()[0])
    aic = diagram_module.build_diagram(scenario.replace({"run.log_period": period}))
    assert simulate_module.log_bytes(aic) <= 2 * 2**30
    assert simulate_module.log_bytes(diagram_module.build_diagram(scenario)) > 2 * 2**30


def test_log_bytes_counts_what_simulate_holds():
    scenario = load_scenario("msd", ["run.duration=0.5"])
    run = simulate(scenario)
    aic = diagram_module.build_diagram(scenario)
    samples = len(run.data["t"])
    held = sum(a.nbytes for a in run.data.values())  # the returned copy
    in_logger = 8 * samples * (aic.channels.rows + 1)  # the one logger: every channel and the sample times
    assert simulate_module.log_bytes(aic) == pytest.approx(held + in_logger, rel=0.01)


def test_one_logger_reads_every_channel_by_name():
    """Every logged signal goes through one Multiplexer into one VectorLogSink; the channel
    layer gives each signal's rows back by name, the same as ``collect`` and ``AicDiagram.log``."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.primitives import VectorLogSink

    aic = diagram_module.build_diagram(load_scenario("msd", ["run.duration=0.1"]))
    sinks = [s for s in aic.diagram.GetSystems() if isinstance(s, VectorLogSink)]
    assert [s.get_name() for s in sinks] == ["log"]
    assert aic.channels.rows == sinks[0].get_input_port().size() == sum(c.size for c in aic.channels.channels.values())
    context = aic.create_context()
    Simulator(aic.diagram, context).AdvanceTo(0.01)
    data = collect(aic, context)
    assert _same_length(data) == 11
    for name in aic.channels:
        t, rows = aic.log(name, context)
        np.testing.assert_array_equal(t, data["t"])
        if name == "state":
            np.testing.assert_array_equal(rows, np.vstack([data["q"], data["v"]]))
        else:
            np.testing.assert_array_equal(np.atleast_2d(data[name]), rows)
    with pytest.raises(ValueError, match="belief_x.*allowed"):
        aic.log("belief_x", context)


def test_progress_bar_shows_time_and_real_time_factor():
    import io

    buffer = io.StringIO()
    with simulate_module.progress_bar(10.0, desc="simulate msd", file=buffer, delay=0) as bar:
        bar.update_to(5.0)
        bar.refresh()
    text = buffer.getvalue()
    assert "simulate msd" in text and "5.00/10.00 s simulated" in text and "× real time" in text
    quiet = io.StringIO()
    with simulate_module.progress_bar(10.0, desc="x", file=quiet, delay=0, enabled=False) as bar:
        bar.update_to(5.0)
    assert quiet.getvalue() == ""


def test_a_first_run_says_what_it_does_once(monkeypatch, capsys):
    """Before the progress bar, a run whose kernels are not compiled yet (or whose Panda
    meshes are not converted yet) says so on stderr; a warm run says nothing."""
    from drake_aic.aic.fast import compiled
    from drake_aic.plants import meshes

    scenario = load_scenario("panda", ["run.duration=0.002", "learning.learn=[tau]", "learning.kappa_tau=0.01"])  # every kernel runs
    monkeypatch.setattr(compiled, "kernels_cached", lambda: False)
    monkeypatch.setattr(meshes, "is_converted", lambda: False)
    note = simulate_module.first_run_note(scenario)
    assert "numba compiles" in note and "meshes are converted" in note and "once" in note
    assert simulate_module.first_run_note(scenario.replace({"aic.blocks": "reference"})).count("numba") == 0
    monkeypatch.undo()
    simulate(scenario)  # compiles (if needed) and converts (if needed)
    assert compiled.kernels_cached() and meshes.is_converted()
    assert simulate_module.first_run_note(scenario) is None
    simulate(scenario, progress=True)
    assert "first run" not in capsys.readouterr().err


def test_the_demo_figure_does_not_blow_up_a_small_drift():
    """A 0.25 % drift of τ⁻¹ spans under 3 % of the τ⁻¹ panel's height; a slope over the
    last seconds is what the precision panel reports."""
    from drake_aic.experiments.figures import MIN_RELATIVE_SPAN, end_slope, relative_change, tau_axis_limits

    t = np.linspace(0.0, 30.0, 3001)
    tau = np.vstack([np.ones_like(t), 1.0 - 0.0025 * t / 30.0])
    lo, hi = tau_axis_limits(tau)
    assert hi - lo >= MIN_RELATIVE_SPAN and 0.0025 / (hi - lo) < 0.03
    assert relative_change(tau) == pytest.approx(0.0025)
    wide = np.vstack([np.ones_like(t), 1.0 + t])  # a large change keeps the data's own range
    assert tau_axis_limits(wide) == pytest.approx((16.0 - 16.5, 16.0 + 16.5))
    assert end_slope(t, 2.0 + 0.1 * t) == pytest.approx(0.1)
