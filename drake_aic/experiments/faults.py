"""The sensor-fault study: docs/faults.md and its figures.

``drake-aic reproduce faults --out docs/faults`` injects each fault kind on one
position sensor and on one velocity sensor of the msd (step task) and of the Panda (the
first 10 s of the pick-and-place, the fault spanning the 6 s target switch), runs the AIC
and the unbiased AIC (u-AIC) with each ``fault_response`` and Drake's PidController
beside them, says which residual
flagged each fault (F's, the kinematic one, a rejected sample), and counts the monitor's
false alarms over 20 fault-free seeds. Numbers come from the runs; the prose is the
template ``templates/faults.md``.
"""

import dataclasses
import os
import string
from importlib import resources

from drake_aic.experiments.figures import plt, save  # noqa: E402
import numpy as np  # noqa: E402

from drake_aic.config import FAULT_CHANNELS, FAULT_KINDS, SensorFault, load_scenario  # noqa: E402
from drake_aic.faults.fault_monitor import KINEMATIC_THRESHOLD, KINEMATIC_WINDOW, fault_summary  # noqa: E402
from drake_aic.runs.sweep import simulate_many  # noqa: E402

RESPONSES = ("none", "exclude", "safe_stop")
SEEDS = range(20)
# The u-AIC's F thresholds are set like the AIC's were, from fault-free runs: the margin ×
# the largest residual after arm_time over seeds kept apart from the 20 counted above.
CALIBRATION_SEEDS = range(100, 105)
CALIBRATION_MARGIN = 2.0
RECOVERY_BAND = 0.01  # m or rad: recovered once q stays this close to the fault-free run
# Per plant: run length, fault window, faulted joint, magnitudes, PID baseline settings.
PLANTS = {
    "msd": dict(
        duration=10.0,
        start=4.0,
        length=2.0,
        joint=1,
        magnitude=dict(nan=0.0, dropout=0.5, stuck=0.0, outlier=0.5, bias=0.2, drift=0.2, noise_burst=0.2),
        # The AIC's equivalent PI gains make this loop unstable (docs/msd.md); a damped PD
        # instead (an integral would start from the AIC's first command and unwind slowly).
        pid={"controller": "pd", "gains.kp": [100.0], "gains.kd": [20.0]},
        baseline="Drake's PidController as a PD (kp = 100, kd = 20)",
    ),
    "panda": dict(
        duration=10.0,
        start=5.0,
        length=2.0,
        joint=2,
        magnitude=dict(nan=0.0, dropout=0.5, stuck=0.0, outlier=0.5, bias=0.2, drift=0.2, noise_burst=0.2),
        # The kd = 0 PID with the AIC's equivalent gains diverges on this arm (docs/results.md):
        # the full PID tuned there (its tuning.pid3) instead.
        pid=None,
        baseline="Drake's PidController, the full PID tuned in docs/results.md",
    ),
}
KEEP = ("t", "q", "target", "fault_residuals", "kinematic_residuals", "fault_active", "sample_rejected",
        "sensor_health", "channel_health", "kinematic_alarm")


def _base(plant, baseline=None, changes=None):
    """The plant's shipped scenario (or ``baseline``, a Scenario) with the study's duration and ``changes``."""
    from drake_aic.config import apply

    changes = {"run.duration": PLANTS[plant]["duration"], **(changes or {})}
    return load_scenario(plant, changes=changes) if baseline is None else apply(baseline, changes)


def _pid(plant):
    """The Drake baseline of one plant, as a Scenario."""
    if PLANTS[plant]["pid"] is not None:
        return load_scenario(plant, changes=PLANTS[plant]["pid"])
    from drake_aic.experiments.panda import tuned_scenario

    return tuned_scenario("pid3")


def _fault(plant, kind, channel):
    p = PLANTS[plant]
    fault = SensorFault(kind, channel, [p["joint"]], p["start"], p["length"], p["magnitude"][kind])
    return dataclasses.asdict(fault)


def _uaic(plant, threshold=None):
    """The u-AIC of one plant, as a Scenario: the published ``franka_dev`` preset, the plant's
    shipped sensor noise, the AIC's monitor settings but F's thresholds ``threshold``
    ([position, velocity], from :func:`calibrate_uaic`; None: the AIC's)."""
    changes = {"controller": "uaic", **({"faults.threshold": [float(x) for x in threshold]} if threshold else {})}
    return load_scenario(plant, changes=changes)


def calibrate_uaic(plant, runner, store=None) -> list[float]:
    """F's [position, velocity] thresholds for the u-AIC on ``plant``: ``CALIBRATION_MARGIN`` ×
    the largest residual after ``arm_time`` over the fault-free ``CALIBRATION_SEEDS`` runs,
    never below the AIC's. The u-AIC's prediction errors are of another scale than the AIC's:
    its velocity belief lags the arm at a goal step (its PID kicks; on the Panda its published
    gains reach joint 6's effort limit at the 6 s switch), so the AIC's thresholds flag
    every fault-free run there (and ``safe_stop`` holds an arm that has no fault)."""
    runs = simulate_many([_base(plant, _uaic(plant), {"faults.monitor": True, "run.seed": s}) for s in CALIBRATION_SEEDS],
                         keep=("t", "fault_residuals"), runner=runner, store=store)
    scenario = runs[0].scenario
    n, armed = scenario.num_joints, runs[0].data["t"] >= scenario.faults.arm_time
    worst = np.max([r.data["fault_residuals"][:, armed].max(axis=1) for r in runs], axis=0)
    return [max(float(CALIBRATION_MARGIN * worst[:n].max()), scenario.faults.threshold[0]),
            max(float(CALIBRATION_MARGIN * worst[n:].max()), scenario.faults.threshold[1])]


#: The controllers and responses of every fault: label suffix → (controller, response).
ROWS = {**{r: ("aic", r) for r in RESPONSES}, **{f"uaic {r}": ("uaic", r) for r in RESPONSES}, "pid": ("pid", "none")}


def cases(plant, uaic_threshold=None):
    """(label, scenario) of every run of one plant, in a fixed order: ``"<channel> <kind>
    <row>"`` for each fault and row of :data:`ROWS`, the nominal runs and the fault-free
    seeds of the AIC and the u-AIC (at F's thresholds ``uaic_threshold``)."""
    base = {"aic": None, "pid": _pid(plant), "uaic": _uaic(plant, uaic_threshold)}
    monitor = {"faults.monitor": True}
    out = [("nominal aic", _base(plant, changes=monitor)), ("nominal pid", _base(plant, base["pid"])),
           ("nominal uaic", _base(plant, base["uaic"], monitor))]
    for channel in FAULT_CHANNELS:
        for kind in FAULT_KINDS:
            fault = [_fault(plant, kind, channel)]
            for row, (controller, response) in ROWS.items():
                changes = {"faults.injected": fault}
                if controller != "pid":
                    changes["faults.response"] = response
                out.append((f"{channel} {kind} {row}", _base(plant, base[controller], changes)))
    for seed in SEEDS:
        if seed:
            out.append((f"seed {seed}", _base(plant, changes={**monitor, "run.seed": seed})))
            out.append((f"uaic seed {seed}", _base(plant, base["uaic"], {**monitor, "run.seed": seed})))
    return out


def _deviation(run, nominal, joint):
    n = run.data["t"].size
    return np.abs(run.data["q"][joint - 1] - nominal.data["q"][joint - 1, :n])


def _response_metrics(plant, run, nominal):
    """Peak deviation from the fault-free run, recovery time, whether the torque stayed finite."""
    p = PLANTS[plant]
    t, dev = run.data["t"], _deviation(run, nominal, p["joint"])
    after = t >= p["start"]
    end = p["start"] + p["length"]
    stopped = run.summary.get("status") == "fault_stopped"
    outside = np.flatnonzero(dev > RECOVERY_BAND)
    if stopped:
        recovery = "held"
    elif len(outside) == 0 or t[outside[-1]] < end:
        recovery = "0"
    elif outside[-1] == len(t) - 1:
        recovery = "not in run"
    else:
        recovery = f"{t[outside[-1] + 1] - end:.2f}"
    return dict(peak=float(dev[after].max()), recovery=recovery, finite=run.summary["torque_finite"])


def _flagged_by(run) -> str:
    """Which evidence flagged the fault inside its window: a rejected sample, F's residual,
    the kinematic residual (each scored like the monitor's detection, one sample of grace)."""
    d = run.data
    t, active = d["t"], d["fault_active"]
    n = active.shape[0] // 2
    rejected = (d["sample_rejected"] > 0.5) & (active > 0.5)
    f_only = np.where(rejected, 1.0, d["channel_health"])  # F's residual alone (rejections set apart)
    kinematic = 1.0 - np.tile(d["kinematic_alarm"], (2, 1))
    sources = []
    if rejected.any():
        sources.append("rejected sample")
    if fault_summary(t, active, f_only)["detected"]:
        sources.append("F")
    if fault_summary(t, active, kinematic)["detected"]:
        sources.append("kinematic")
    del n
    return ", ".join(sources) or "—"


def _detection_table(plant, runs):
    rows = [
        "| controller | channel | fault | detected | delay (ms) | flagged by | late flags | false alarms |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for controller in ("", "uaic "):
        for channel in FAULT_CHANNELS:
            for kind in FAULT_KINDS:
                run = runs[f"{channel} {kind} {controller}none"]
                f = run.summary["faults"]
                delay = f"{1000 * f['detection_delay_max']:.0f}" if f["detected"] else "—"
                rows.append(f"| {'u-AIC' if controller else 'AIC'} | {channel} | {kind} | "
                            f"{'yes' if f['detected'] else 'MISSED'} | {delay} | {_flagged_by(run)} | "
                            f"{f['late_flags']} | {f['false_alarms']} |")
    return "\n".join(rows)


def _detection_counts(runs, controller=""):
    """(detected, of) over every fault window of the ``none`` runs, per channel."""
    counts = {}
    for channel in FAULT_CHANNELS:
        found = [runs[f"{channel} {kind} {controller}none"].summary["faults"]["detected"] for kind in FAULT_KINDS]
        counts[channel] = (sum(found), len(found))
    return counts


def _response_table(plant, runs):
    unit = "m" if plant == "msd" else "rad"
    rows = [
        f"| channel | fault | response | peak deviation ({unit}) | recovery after the fault (s) | finite torque |",
        "|---|---|---|---|---|---|",
    ]
    for channel in FAULT_CHANNELS:
        for kind in FAULT_KINDS:
            for row, (controller, _) in ROWS.items():
                m = _response_metrics(plant, runs[f"{channel} {kind} {row}"], runs[f"nominal {controller}"])
                label = {"pid": "Drake PID"}.get(row, row.replace("uaic ", "u-AIC, "))
                rows.append(f"| {channel} | {kind} | {label} | {m['peak']:.3f} | {m['recovery']} | "
                            f"{'yes' if m['finite'] else 'NO'} |")
    return "\n".join(rows)


def _false_alarms(plant, runs, controller="aic"):
    """(false alarms, runs with any, worst residual / threshold: position, velocity, kinematic) over the fault-free seeds."""
    prefix = "" if controller == "aic" else f"{controller} "
    seeds = [runs[f"nominal {controller}"]] + [runs[f"{prefix}seed {s}"] for s in SEEDS if s]
    scenario = seeds[0].scenario
    n = scenario.num_joints
    threshold = np.repeat(scenario.faults.threshold, n)
    alarms = [r.summary["faults"]["false_alarms"] for r in seeds]
    armed = seeds[0].data["t"] >= scenario.faults.arm_time
    ratio = np.max([np.max(r.data["fault_residuals"][:, armed] / threshold[:, None], axis=1) for r in seeds], axis=0)
    kinematic = max(np.max(np.abs(r.data["kinematic_residuals"][:, armed])) for r in seeds) / KINEMATIC_THRESHOLD
    return sum(alarms), sum(a > 0 for a in alarms), float(ratio[:n].max()), float(ratio[n:].max()), float(kinematic)


def plot_plant(plant, runs, channel, path):
    p = PLANTS[plant]
    j = p["joint"] - 1
    fig, axes = plt.subplots(len(FAULT_KINDS), 1, figsize=(8, 2.0 * len(FAULT_KINDS)), sharex=True)
    styles = {"none": "tab:blue", "exclude": "tab:green", "safe_stop": "tab:red", "pid": "tab:gray",
              "uaic none": "tab:purple"}
    nominal = runs["nominal aic"]
    for ax, kind in zip(axes, FAULT_KINDS):
        ax.axvspan(p["start"], p["start"] + p["length"], color="tab:orange", alpha=0.15, lw=0)
        ax.plot(nominal.data["t"], nominal.data["target"][j], "k--", lw=1, label="target")
        ax.plot(nominal.data["t"], nominal.data["q"][j], color="k", lw=0.8, alpha=0.5, label="aic, no fault")
        for response, color in styles.items():
            run = runs[f"{channel} {kind} {response}"]
            label = {"pid": "Drake PID", "uaic none": "u-AIC, none"}.get(response, f"aic, {response}")
            ax.plot(run.data["t"], run.data["q"][j], color=color, lw=1.1, label=label)
        ax.set_ylabel(f"q{p['joint']}")
        ax.set_title(f"{kind} on the joint-{p['joint']} {channel} sensor", fontsize=9)
        ax.grid(alpha=0.3)
        low, high = np.min(nominal.data["q"][j]), np.max(nominal.data["q"][j])
        pad = 0.3 * (high - low) + 0.05  # runs that leave this band are clipped at its edge
        ax.set_ylim(low - pad, high + pad)
    axes[0].legend(fontsize=7, ncol=3, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    save(fig, path)


def plot_residuals(plant, runs, channel, path):
    """F's residual of the faulted channel and the joint's kinematic residual |d|, per fault kind."""
    p = PLANTS[plant]
    j = p["joint"] - 1
    scenario = runs["nominal aic"].scenario
    row = j if channel == "position" else scenario.num_joints + j
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    clean = runs["nominal aic"]
    for kind in FAULT_KINDS:
        run = runs[f"{channel} {kind} none"]
        top.semilogy(run.data["t"], np.maximum(run.data["fault_residuals"][row], 1e-9), lw=1, label=kind)
        bottom.semilogy(run.data["t"], np.maximum(np.abs(run.data["kinematic_residuals"][j]), 1e-9), lw=1, label=kind)
    top.semilogy(clean.data["t"], np.maximum(clean.data["fault_residuals"][row], 1e-9), "k", lw=1, label="no fault")
    bottom.semilogy(clean.data["t"], np.maximum(np.abs(clean.data["kinematic_residuals"][j]), 1e-9), "k", lw=1,
                    label="no fault")
    top.axhline(scenario.faults.threshold[0 if channel == "position" else 1], color="r", ls="--", lw=1, label="threshold")
    bottom.axhline(KINEMATIC_THRESHOLD, color="r", ls="--", lw=1, label="threshold")
    for ax in (top, bottom):
        ax.axvline(scenario.faults.arm_time, color="gray", ls=":", lw=1)
        ax.axvspan(p["start"], p["start"] + p["length"], color="tab:orange", alpha=0.15, lw=0)
        ax.grid(alpha=0.3)
    top.set_ylim(1e-7, 10)
    bottom.set_ylim(1e-7, 10)
    top.set_ylabel(f"F's {channel} residual r")
    bottom.set_ylabel(f"kinematic |d| (joint {p['joint']})")
    bottom.set_xlabel("time (s)")
    top.legend(fontsize=7, ncol=4)
    save(fig, path)


def reproduce(out_dir: str, markdown_path: str, *, workers: int = 2, scheduler: str | None = None) -> None:
    from drake_aic.runs.sweep import Runner

    os.makedirs(out_dir, exist_ok=True)
    values = {}
    from drake_aic.runs.store import RunStore

    # Every run kept as it finishes (emptied when the package's code changes): a stopped
    # study started again runs only what is missing.
    store = RunStore(os.path.join(out_dir, ".runs"), code_stamp=True)
    with Runner(scheduler, workers) as runner:
        thresholds = {plant: calibrate_uaic(plant, runner, store) for plant in PLANTS}
        results = {plant: simulate_many([s for _, s in cases(plant, thresholds[plant])], keep=KEEP, runner=runner,
                                        store=store)
                   for plant in PLANTS}
    for plant in PLANTS:
        labelled = cases(plant, thresholds[plant])
        runs = {label: run for (label, _), run in zip(labelled, results[plant])}
        for channel in FAULT_CHANNELS:
            plot_plant(plant, runs, channel, os.path.join(out_dir, f"{plant}_{channel}_faults.png"))
            plot_residuals(plant, runs, channel, os.path.join(out_dir, f"{plant}_{channel}_residuals.png"))
        total, affected, pos, vel, kin = _false_alarms(plant, runs)
        u_total, u_affected, u_pos, u_vel, u_kin = _false_alarms(plant, runs, "uaic")
        counts, u_counts = _detection_counts(runs), _detection_counts(runs, "uaic ")
        scenario = runs["nominal aic"].scenario
        p = PLANTS[plant]
        values.update(
            {
                f"{plant}_detection_table": _detection_table(plant, runs),
                f"{plant}_table": _response_table(plant, runs),
                f"{plant}_false_alarms": str(total),
                f"{plant}_false_alarm_runs": str(affected),
                f"{plant}_margin_position": f"{pos:.2f}",
                f"{plant}_margin_velocity": f"{vel:.2f}",
                f"{plant}_margin_kinematic": f"{kin:.2f}",
                f"{plant}_detected_position": f"{counts['position'][0]} of {counts['position'][1]}",
                f"{plant}_detected_velocity": f"{counts['velocity'][0]} of {counts['velocity'][1]}",
                f"{plant}_uaic_detected_position": f"{u_counts['position'][0]} of {u_counts['position'][1]}",
                f"{plant}_uaic_detected_velocity": f"{u_counts['velocity'][0]} of {u_counts['velocity'][1]}",
                f"{plant}_uaic_false_alarms": str(u_total),
                f"{plant}_uaic_false_alarm_runs": str(u_affected),
                f"{plant}_uaic_margin_position": f"{u_pos:.2f}",
                f"{plant}_uaic_margin_velocity": f"{u_vel:.2f}",
                f"{plant}_uaic_margin_kinematic": f"{u_kin:.2f}",
                f"{plant}_uaic_threshold_position": f"{thresholds[plant][0]:.3g}",
                f"{plant}_uaic_threshold_velocity": f"{thresholds[plant][1]:.3g}",
                f"{plant}_start": f"{p['start']:g}",
                f"{plant}_end": f"{p['start'] + p['length']:g}",
                f"{plant}_duration": f"{p['duration']:g}",
                f"{plant}_joint": str(p["joint"]),
                f"{plant}_magnitudes": ", ".join(f"{k} {v:g}" for k, v in p["magnitude"].items() if v),
                f"{plant}_noise": f"{scenario.sensor.noise_std[0]:g}",
                f"{plant}_baseline": p["baseline"],
            }
        )
    s = runs["nominal aic"].scenario
    values.update(
        threshold_position=f"{s.faults.threshold[0]:g}",
        threshold_velocity=f"{s.faults.threshold[1]:g}",
        window=f"{1000 * s.faults.window:g}",
        kinematic_window=f"{1000 * KINEMATIC_WINDOW:g}",
        kinematic_threshold=f"{KINEMATIC_THRESHOLD:g}",
        arm_time=f"{s.faults.arm_time:g}",
        seeds=str(len(SEEDS)),
        calibration_seeds=f"{len(CALIBRATION_SEEDS)} (seeds {CALIBRATION_SEEDS[0]}–{CALIBRATION_SEEDS[-1]})",
        calibration_margin=f"{CALIBRATION_MARGIN:g}",
        band=f"{RECOVERY_BAND:g}",
        runs=str(sum(len(cases(plant)) + len(CALIBRATION_SEEDS) for plant in PLANTS)),
        figures=os.path.relpath(out_dir, os.path.dirname(os.path.abspath(markdown_path))),
    )
    template = resources.files("drake_aic") / "experiments" / "templates" / "faults.md"
    text = string.Template(template.read_text()).substitute(values)
    with open(markdown_path, "w") as f:
        f.write(text)
