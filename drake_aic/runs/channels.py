"""The named-channel layer: every logged signal of a run through one logger.

A diagram built with loggers (:func:`drake_aic.runs.diagram.build_diagram`, the default)
stacks every signal it logs (the plant's state, the observation, the target, the
belief, the prediction errors, ...) with one ``Multiplexer`` (``log_channels``) into one
``VectorLogSink`` (``log``) that samples every ``log_period`` seconds. One sink costs one
publish event a sample instead of one per signal; the loggers only read, so every logged
number is what each signal's own logger recorded (tests/test_runs.py compares them).

:class:`ChannelLog` keeps which rows of the stacked log belong to which signal, and is
the one place that reads the log: :func:`drake_aic.runs.simulate.simulate` (through
:meth:`ChannelLog.arrays`), the run-size check (:meth:`ChannelLog.rows`), the soak and
``AicDiagram.log``. Each signal's rows have names (:func:`row_labels`), written into
``trajectory.npz`` beside the arrays (:func:`labelled_arrays`), which summary.json
describes (:func:`describe_arrays`): the file is read without the docs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.primitives import Multiplexer, VectorLogSink

__all__ = ["HOW_TO_READ", "Channel", "ChannelLog", "describe_arrays", "labelled_arrays", "row_labels"]

#: What the rows of a logged signal are, in blocks of n (one entry per joint each).
COMPONENTS = {
    "q": ("q",),
    "v": ("v",),
    "state": ("q", "v"),
    "observation": ("o", "o'"),
    "target": ("μ_d",),
    "belief": ("μ", "μ'", "μ''"),  # the u-AIC's belief is its first two blocks, [μ; μ']
    "prediction_errors": ("ε_o", "ε_o'", "ε_μ", "ε_μ'"),
    "actuation": ("a",),
    "clipped_steps": ("clipped steps",),
    "sensory_precision": ("Σ_o⁻¹", "Σ_o'⁻¹"),
    "applied_precision": ("Σ_o⁻¹ applied", "Σ_o'⁻¹ applied"),
    "tau_inverse": ("τ⁻¹",),
    "equivalent_pid_gains": ("kp", "ki"),
    "torque_command": ("τ",),
    "torque_limit_counts": ("effort-limited steps", "rate-limited steps"),
    "fault_active": ("position fault", "velocity fault"),
    "sample_rejected": ("position rejected", "velocity rejected"),
    "fault_residuals": ("position residual", "velocity residual"),
    "sensor_health": ("position health", "velocity health"),
    "channel_health": ("position health (F)", "velocity health (F)"),
    "kinematic_residuals": ("kinematic residual",),
    "kinematic_alarm": ("kinematic alarm",),
    "fault_detections": ("position detections", "velocity detections"),
    "reference_state": ("reference q", "reference v"),  # the MRAC baseline's reference model
}
#: Signals stored as 1-D arrays (every other signal is rows × samples, one row included).
SCALARS = ("free_energy",)


def row_labels(name: str, size: int, num_joints: int) -> list[str]:
    """Names of the ``size`` rows of logged signal ``name`` (``num_joints`` joints): e.g.
    ``"joint 2 μ'"`` for the belief's row n + 1, ``"free_energy"`` for a scalar; a signal
    this table does not describe has ``"joint j"`` rows when it has n of them, else
    ``"row r"``."""
    n = num_joints
    components = COMPONENTS.get(name, ())
    if components and size % n == 0 and 0 < size // n <= len(components):
        return [f"joint {r % n + 1} {components[r // n]}" for r in range(size)]
    if size == 1 and (name in SCALARS or not components):
        return [name]
    if size == n:
        return [f"joint {r + 1}" for r in range(size)]
    return [f"row {r}" for r in range(size)]


@dataclass(frozen=True)
class Channel:
    """One logged signal: its rows ``start`` … ``start + size − 1`` of the stacked log."""

    name: str
    start: int
    size: int

    @property
    def rows(self) -> slice:
        return slice(self.start, self.start + self.size)


class ChannelLog:
    """Every logged signal of a diagram through one ``Multiplexer`` and one ``VectorLogSink``.

    Args:
        builder: the DiagramBuilder.
        signals: ``{name: output port}``, in the order of the stacked rows.
        publish_period: seconds between samples.
        num_joints: n, for the row names.
    """

    def __init__(self, builder, signals: dict, *, publish_period: float, num_joints: int):
        self.num_joints = num_joints
        self.channels: dict[str, Channel] = {}
        start = 0
        for name, port in signals.items():
            self.channels[name] = Channel(name, start, port.size())
            start += port.size()
        mux = builder.AddNamedSystem("log_channels", Multiplexer([c.size for c in self.channels.values()]))
        for i, port in enumerate(signals.values()):
            builder.Connect(port, mux.get_input_port(i))
        self.sink = builder.AddNamedSystem("log", VectorLogSink(start, publish_period))
        builder.Connect(mux.get_output_port(), self.sink.get_input_port())

    # ------------------------------------------------------------------ what is logged
    def __contains__(self, name: str) -> bool:
        return name in self.channels

    def __iter__(self):
        return iter(self.channels)

    def __len__(self) -> int:
        return len(self.channels)

    @property
    def rows(self) -> int:
        """Rows of the stacked log (the sum of the signals' sizes)."""
        return sum(c.size for c in self.channels.values())

    def labels(self, name: str) -> list[str]:
        """Row names of signal ``name`` (see :func:`row_labels`)."""
        return row_labels(name, self.channels[name].size, self.num_joints)

    # ------------------------------------------------------------------ reading a context
    def reserve(self, context, samples: int) -> None:
        """Room for ``samples`` samples up front (a growing log reallocates and briefly doubles)."""
        self.sink.FindMutableLog(context).Reserve(samples)

    def read(self, name: str, context) -> tuple[np.ndarray, np.ndarray]:
        """(sample times, rows × samples) of signal ``name`` in ``context`` (views of the log)."""
        log = self.sink.FindLog(context)
        return log.sample_times(), log.data()[self.channels[name].rows]

    def arrays(self, context) -> dict:
        """Copies of every signal, keyed as in trajectory.npz: ``t``, the state as ``q`` and
        ``v``, the scalars as 1-D arrays, every other signal as rows × samples."""
        log = self.sink.FindLog(context)
        values = log.data()
        data = {"t": log.sample_times().copy()}
        n = self.num_joints
        for name, channel in self.channels.items():
            rows = values[channel.rows].copy()
            if name == "state":
                data["q"], data["v"] = rows[:n], rows[n:]
            elif name in SCALARS and channel.size == 1:
                data[name] = rows[0]
            else:
                data[name] = rows
        return data


# ---------------------------------------------------------------------- trajectory.npz
#: How trajectory.npz is read, as summary.json says it.
HOW_TO_READ = (
    "f = numpy.load('trajectory.npz'): f['t'] holds the sample times (s); f['channels'] names every "
    "other array, one logged signal each, rows × samples (1-D for a scalar signal); f[name + '.rows'] "
    "names its rows, so dict(zip(f['belief.rows'], f['belief']))['joint 1 μ'] is joint 1's belief μ"
)


def labelled_arrays(data: dict, num_joints: int) -> dict:
    """The arrays of trajectory.npz: ``data`` (``t`` and every signal) plus ``channels``, the
    signals' names, and ``<name>.rows``, the names of each signal's rows (:func:`row_labels`),
    all plain string arrays (``numpy.load`` reads them without pickle)."""
    names = [name for name in data if name != "t"]
    arrays = dict(data)
    arrays["channels"] = np.array(names, dtype=str)
    for name in names:
        rows = np.atleast_2d(data[name]).shape[0]
        arrays[f"{name}.rows"] = np.array(row_labels(name, rows, num_joints), dtype=str)
    return arrays


def describe_arrays(data: dict) -> dict:
    """What summary.json says about trajectory.npz: how to read it and each signal's shape."""
    return {
        "file": "trajectory.npz",
        "how_to_read": HOW_TO_READ,
        "samples": int(len(data["t"])),
        "signals": {name: int(np.atleast_2d(values).shape[0]) for name, values in data.items() if name != "t"},
    }
